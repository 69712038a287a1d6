"""Benchmark of the MLD MILP: incumbent and bound per formulation, backend, heuristic share and time limit.

    python benchmarks/milp.py [--scenarios reference fault-logic-only] [--configs paper exact-after-paper ...]
                              [--backends highspy casadi] [--heuristic-shares 0.5] [--time-limits 10 30 120]
                              [--targets -44.95 -45.2] [--csv benchmarks/results/milp.csv]
    python benchmarks/milp.py --work-limits 100000 [--scenarios reference] [--targets -45.2 -45.259]
    python benchmarks/milp.py --cli [--repository PATH] [--formulation all] [--validate]
                              [--scenarios ...] [--time-limits 10 30 120] [--csv benchmarks/results/milp-cli.csv]

In-process (the default): per scenario the LP (saturation as constraints)
is solved first; then every combination of configuration, backend,
heuristic share and time limit is one run, solved as ``optimize`` solves
it (:func:`flightval.optimize.solve_formulation`, its own budget from the
transcription to the polished answer). ``exact-after-paper`` is mld-exact
started from the points of the mld-paper run with the same settings, as
``optimize --formulation all`` runs it. Columns: time to the first
incumbent better than the LP and to each target, the incumbent the run had
at 10, 30 and 120 s, its answer, the exact rule's heading of that command,
dual bound, gap, wall and CPU time, and the load average when it started.
With ``--work-limits`` each run is counted in work (the scenario's time
limit its safety cap) instead of one per time limit, and the work units to
each target (the heuristic's timeline; branch and bound's incumbents carry
no work count) are columns too: the figures that do not depend on the load.

``--cli`` runs ``python -m flightval optimize --scenario S --formulation F
--time-limit T --json`` (``--no-validate`` unless ``--validate``) in the
repository given, with its own package on the path: any commit with that
command line, so the same command measures an older commit ("before") and
this one. Columns: each formulation's answer and reported time, and the wall
time of the whole command.

All headings are degrees of psi(tf) (minimized: more negative is better).
Threads are the scenario's (2 in the shipped ones). Run one benchmark at a
time: every figure is a wall-clock time.
"""

import argparse
import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from flightval.optimize import solve_formulation
from flightval.pipeline import build_problem
from flightval.runfolder import versions, write_table
from flightval.scenario import load_scenario

#: name -> (formulation, transcription switches)
CONFIGS = {
    "paper": ("mld-paper", {"per_sample_bounds": False}),
    "paper-per-sample": ("mld-paper", {"per_sample_bounds": True}),
    "exact-global": ("mld-exact", {"per_sample_bounds": False}),
    "exact": ("mld-exact", {"per_sample_bounds": True}),
    "exact-after-paper": ("mld-exact", {"per_sample_bounds": True}),
    "exact-vi": ("mld-exact", {"per_sample_bounds": True, "valid_inequalities": True}),
    "paper-hull": ("mld-paper", {"per_sample_bounds": True, "encoding": "hull", "hull_dynamics": False}),
    "exact-hull": ("mld-exact", {"per_sample_bounds": True, "encoding": "hull", "hull_dynamics": False}),
    "paper-hull-dynamics": ("mld-paper", {"per_sample_bounds": True, "encoding": "hull", "hull_dynamics": True}),
}
#: Configurations solved from another's points: config -> the configuration it starts from.
AFTER = {"exact-after-paper": "paper"}
CHECKPOINTS_S = (10.0, 30.0, 120.0)


def incumbent_at(timeline, seconds):
    """The best objective of ``timeline`` ((s, work, objective) triples) found within ``seconds``."""
    found = [obj for t, _, obj in timeline if t <= seconds]
    return min(found) if found else None


def time_to(timeline, target):
    """Seconds until ``timeline`` first reached ``target`` (None: never)."""
    reached = [t for t, _, obj in timeline if obj <= target + 1e-9]
    return min(reached) if reached else None


def work_to(timeline, target):
    """Work units until ``timeline`` first reached ``target`` (None: never, or only where no work was counted)."""
    reached = [work for _, work, obj in timeline if work is not None and obj <= target + 1e-9]
    return min(reached) if reached else None


def load_1min():
    return os.getloadavg()[0]


def in_process(args):
    header = ["scenario", "config", "formulation", "backend", "heuristic_share", "time_limit_s", "work_limit",
              "binaries", "rows", "lp_psi_deg", "first_better_than_lp_s"] + [
              f"time_to_{t:g}_deg_s" for t in args.targets] + [f"work_to_{t:g}_deg" for t in args.targets] + [
              f"incumbent_{c:g}s_deg" for c in CHECKPOINTS_S] + [
              "final_psi_deg", "simulated_psi_deg", "dual_bound_deg", "gap", "status", "nodes", "total_s", "cpu_s",
              "load_1min", "work", "limit_hit"]
    rows = []
    for name in args.scenarios:
        scenario = load_scenario(name)
        problem = build_problem(scenario).problem
        lp = solve_formulation(problem, "constraints", dataclasses.replace(scenario.solver, backend="highspy"),
                               progress=False)
        for backend in args.backends:
            for share in args.heuristic_shares:
                for limit in args.work_limits or args.time_limits:
                    counted = {"work_limit": int(limit)} if args.work_limits else {"time_limit_s": limit,
                                                                                     "work_limit": None}
                    options = dataclasses.replace(scenario.solver, backend=backend, heuristic_share=share, **counted)
                    solved = {}
                    for config in args.configs:
                        formulation, switches = CONFIGS[config]
                        guide = None
                        if config in AFTER:
                            before = (solved.get(AFTER[config])
                                      or _solve(problem, *CONFIGS[AFTER[config]], options, lp)[0])
                            guide = before.guide
                        result, load, cpu_s = _solve(problem, formulation, switches, options, lp, guide)
                        solved[config] = result
                        rows.append(_row(name, config, formulation, options, result, lp, args.targets, load, cpu_s))
                        print(" ".join(str(v) for v in rows[-1]), flush=True)
    return header, rows


def _solve(problem, formulation, switches, options, lp, guide=None):
    switches = dict(switches)
    encoding = switches.pop("encoding", "big-m")
    load, cpu = load_1min(), time.process_time()
    result = solve_formulation(problem, formulation, dataclasses.replace(options, encoding=encoding), lp_result=lp,
                               progress=False, transcription_options=switches, guide=guide)
    return result, load, time.process_time() - cpu


def _row(scenario, config, formulation, options, r, lp, targets, load, cpu_s):
    better = [t for t, _, obj in r.timeline if obj < lp.solve.objective - 1e-6]
    s = r.solve
    return ([scenario, config, formulation, options.backend, options.heuristic_share, options.time_limit_s,
             options.work_limit, r.transcription.stats["binaries"], r.transcription.stats["rows"], lp.psi_tf_deg,
             min(better) if better else None] + [time_to(r.timeline, t) for t in targets]
            + [work_to(r.timeline, t) for t in targets]
            + [incumbent_at(r.timeline, c) if c <= options.time_limit_s else None for c in CHECKPOINTS_S]
            + [r.psi_tf_deg, r.psi_tf_simulated_deg, s.dual_bound, s.gap, s.status, s.nodes, r.total_time_s, cpu_s,
               load, r.work, r.limit_hit])


def cli(args):
    repository = Path(args.repository).resolve()
    header = ["repository_commit", "scenario", "formulation", "time_limit_s", "wall_s", "load_1min", "psi_deg",
              "simulated_psi_deg", "reported_s", "dual_bound_deg", "gap", "status"]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repository, capture_output=True,
                            text=True).stdout.strip() or "unknown"
    rows = []
    env = dict(os.environ, PYTHONPATH=str(repository))
    for name in args.scenarios:
        for limit_s in args.time_limits:
            command = [sys.executable, "-m", "flightval", "optimize", "--scenario", name, "--formulation",
                       args.formulation, "--time-limit", f"{limit_s:g}", "--json", "--out", args.runs_dir]
            if not args.validate:
                command.append("--no-validate")
            load, started = load_1min(), time.perf_counter()
            done = subprocess.run(command, cwd=repository, env=env, capture_output=True, text=True)
            wall_s = time.perf_counter() - started
            if done.returncode not in (0, 1) or not done.stdout.strip():
                raise SystemExit(f"{' '.join(command)} failed: {done.stderr.strip().splitlines()[-1:]}")
            answer = json.loads(done.stdout)
            for formulation, r in answer.items():
                if not isinstance(r, dict):
                    continue
                rows.append([commit, name, formulation, limit_s, wall_s, load, r["psi_tf_deg"],
                             r["psi_tf_simulated_deg"], r["solve_time_s"], r["dual_bound_deg"], r["gap"], r["status"]])
                print(" ".join(str(v) for v in rows[-1]), flush=True)
    return header, rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["reference", "fault-logic-only"])
    parser.add_argument("--configs", nargs="+", default=["paper", "exact-after-paper"], choices=sorted(CONFIGS))
    parser.add_argument("--backends", nargs="+", default=["highspy"], choices=("highspy", "casadi"))
    parser.add_argument("--heuristic-shares", nargs="+", type=float, default=[0.5])
    parser.add_argument("--time-limits", nargs="+", type=float, default=[10.0, 30.0, 120.0])
    parser.add_argument("--work-limits", nargs="+", type=int, default=None,
                        help="count each run in work units instead (the scenario's time limit is the cap)")
    parser.add_argument("--targets", nargs="+", type=float, default=[-44.95, -45.2])
    parser.add_argument("--cli", action="store_true", help="time `python -m flightval optimize` runs instead")
    parser.add_argument("--repository", default=str(Path(__file__).resolve().parent.parent))
    parser.add_argument("--formulation", default="all")
    parser.add_argument("--validate", action="store_true")
    parser.add_argument("--runs-dir", default="/tmp/flightval-benchmark-runs")
    parser.add_argument("--csv", default=None)
    args = parser.parse_args()
    print(f"versions: {versions()}; load average {os.getloadavg()}")
    header, rows = cli(args) if args.cli else in_process(args)
    out = Path(args.csv or ("benchmarks/results/milp-cli.csv" if args.cli else "benchmarks/results/milp.csv"))
    out.parent.mkdir(parents=True, exist_ok=True)
    write_table(out, header, rows)
    show = [i for i, h in enumerate(header) if h not in ("binaries", "rows", "nodes")]

    def cell(v):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else (
            f"{v:.3f}" if isinstance(v, float) else str(v))

    print("\n" + " | ".join(header[i] for i in show))
    for r in rows:
        print(" | ".join(cell(r[i]) for i in show))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
