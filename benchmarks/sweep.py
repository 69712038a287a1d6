"""Benchmark: a sweep on Dask against the same cases run one after another with `optimize`, and Dask's overhead.

    python benchmarks/sweep.py [--workers 2] [--time-limit 10] [--jams 1 2 5 10] [--airspeeds 60 67]

The cases are the reference scenario with the left aileron jammed to each of
``--jams`` (±deg) at each of ``--airspeeds`` (m/s), the MILP limited to
``--time-limit`` s, constraints and mld, each replayed in JSBSim. Both runs
are subprocesses from a fresh interpreter, as a user starts them:
``python -m flightval sweep`` on a LocalCluster of ``--workers`` processes,
then ``python -m flightval optimize --scenario <case>.toml`` once per case,
one after another, with the same scenario files (one HiGHS thread, as the
sweep runs them). Then Dask's own cost per task: 100 trivial tasks mapped
on a fresh LocalCluster, and 20 submitted one at a time (round trip).
Prints the times, their ratio and the overhead.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from flightval.sweep import expand_cases, load_sweep


def _trivial(x):
    return x + 1


def sweep_file(folder: Path, jams, airspeeds, time_limit_s: float) -> Path:
    path = folder / "benchmark.toml"
    limits = ", ".join(f"[{-j:g}, {j:g}]" for j in jams)
    path.write_text(f'name = "benchmark"\nscenario = "reference"\nformulations = ["constraints", "mld"]\n'
                    f"[solver]\ntime_limit_s = {time_limit_s}\n[vary]\n"
                    f'"actuators.aileron_left.position_limit_deg" = [{limits}]\n'
                    f'"flight_condition.airspeed_mps" = [{", ".join(str(float(v)) for v in airspeeds)}]\n')
    return path


def timed(command: list[str]) -> tuple[float, list[str]]:
    """Wall time of ``python -m flightval COMMAND`` and its error lines (exit status 1: e.g. no incumbent in time).

    A run that reports errors still did its work and counts; any other failure ends the benchmark.
    """
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-m", "flightval", *command], capture_output=True, text=True)
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    if result.returncode not in (0, 1) or (result.returncode == 1 and not errors):
        sys.exit(f"{' '.join(command)} failed:\n{result.stderr}")
    return time.perf_counter() - started, errors


def dask_overhead(workers: int) -> tuple[float, float, float]:
    """(cluster start s, s per task of 100 mapped trivial tasks, s per round trip of one task)."""
    from distributed import Client, LocalCluster

    started = time.perf_counter()
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        client.gather(client.map(_trivial, range(workers), pure=False))  # workers warm
        ready = time.perf_counter()
        client.gather(client.map(_trivial, range(100), pure=False))
        mapped = time.perf_counter()
        for i in range(20):
            client.submit(_trivial, i, pure=False).result()
        round_trip = time.perf_counter()
    return ready - started, (mapped - ready) / 100, (round_trip - mapped) / 20


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--time-limit", type=float, default=10.0)
    parser.add_argument("--jams", type=float, nargs="+", default=[1.0, 2.0, 5.0, 10.0])
    parser.add_argument("--airspeeds", type=float, nargs="+", default=[60.0, 67.0])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="flightval-bench-") as tmp:
        folder = Path(tmp)
        path = sweep_file(folder, args.jams, args.airspeeds, args.time_limit)
        cases = expand_cases(load_sweep(path))
        print(f"{len(cases)} cases (jams ±{args.jams} deg x airspeeds {args.airspeeds} m/s), MILP limit "
              f"{args.time_limit:g} s, constraints + mld, replayed in JSBSim; {os.cpu_count()} CPUs, "
              f"load average {os.getloadavg()[0]:.1f} at the start")
        swept, errors = timed(["sweep", str(path), "--workers", str(args.workers), "--out", str(folder / "sweep")])
        print(f"sweep on a LocalCluster of {args.workers} workers: {swept:7.1f} s ({len(errors)} error lines)")
        for line in dict.fromkeys(errors):
            print(f"  {line[:300]}")
        one_by_one, errors = 0.0, []
        for case in cases:
            scenario = folder / f"case-{case.index}.toml"
            scenario.write_text(case.scenario.to_toml())
            seconds, reported = timed(["optimize", "--scenario", str(scenario), "--out", str(folder / "runs"),
                                       "--quiet"])
            one_by_one += seconds
            errors += reported
        print(f"the same cases with optimize, one after another: {one_by_one:7.1f} s ({len(errors)} error lines)")
        for line in dict.fromkeys(errors):
            print(f"  {line[:300]}")
        print(f"ratio sweep / one after another: {swept / one_by_one:.3f} (goal: at most 0.6); "
              f"load average {os.getloadavg()[0]:.1f} at the end")
    start, per_task, round_trip = dask_overhead(args.workers)
    print(f"Dask: LocalCluster of {args.workers} workers ready in {start:.2f} s; 100 trivial tasks mapped: "
          f"{1e3 * per_task:.2f} ms per task; one task submitted and awaited: {1e3 * round_trip:.2f} ms")


if __name__ == "__main__":
    main()
