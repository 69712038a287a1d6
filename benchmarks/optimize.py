"""Benchmark: build and solve time of both formulations on a scenario, per backend.

    python benchmarks/optimize.py [--scenario reference] [--time-limit 120] [--backends highspy casadi]

Prints one table; the MILP rows report the incumbent, bound and gap HiGHS
reached within the time limit (highspy: after the pattern heuristic, whose
time is included; casadi: no MIP start).
"""

import argparse
import dataclasses
import math
import platform
import time

from flightval.optimize import solve_formulation
from flightval.pipeline import build_problem
from flightval.runfolder import versions
from flightval.scenario import load_scenario
from flightval.transcription import transcribe


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--time-limit", type=float, default=120.0)
    parser.add_argument("--backends", nargs="+", default=["highspy", "casadi"])
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    t0 = time.perf_counter()
    problem = build_problem(scenario).problem
    print(f"scenario {scenario.name}; load, trim and linearize {time.perf_counter() - t0:.3f} s; "
          f"{platform.processor() or platform.machine()}, {versions()}")
    options = dataclasses.replace(scenario.solver, time_limit_s=args.time_limit)
    rows = []
    for backend in args.backends:
        lp = None
        for name in ("constraints", "mld-paper"):
            start = time.perf_counter()
            tr = transcribe(problem, name)
            build = time.perf_counter() - start
            result = solve_formulation(problem, name, dataclasses.replace(options, backend=backend), lp_result=lp,
                                       progress=False)
            if name == "constraints":
                lp = result
            s = result.solve
            rows.append((backend, name, tr.stats["variables"], tr.stats["binaries"], tr.stats["rows"], build,
                         result.total_time_s, s.status, result.psi_tf_deg, s.dual_bound, s.gap,
                         (result.heuristic or {}).get("best_deg")))
    print(f"{'backend':<8} {'formulation':<12} {'vars':>6} {'bin':>4} {'rows':>6} {'build s':>8} "
          f"{'total s':>8} {'status':<11} {'psi(tf)':>9} {'bound':>9} {'gap':>9} {'heuristic':>9}")

    def f(v, fmt):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    for r in rows:
        gap = f"{100 * r[10]:.1f}%" if r[10] is not None else "-"
        print(f"{r[0]:<8} {r[1]:<12} {r[2]:>6} {r[3]:>4} {r[4]:>6} {r[5]:8.2f} {r[6]:8.1f} {r[7]:<11} "
              f"{f(r[8], '9.3f'):>9} {f(r[9], '9.3f'):>9} {gap:>9} {f(r[11], '9.3f'):>9}")


if __name__ == "__main__":
    main()
