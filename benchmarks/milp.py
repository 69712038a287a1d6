"""Benchmark of the MLD MILP: formulations and tightening switches, on both shipped scenarios.

    python benchmarks/milp.py [--time-limit 120] [--scenarios reference fault-logic-only]
                              [--configs paper paper-hull exact exact-hull ...] [--backends highspy casadi]
                              [--csv benchmarks/results/milp.csv]

For each scenario the LP (saturation as constraints) is solved first; each
MILP configuration then runs as ``optimize`` runs it (highspy: pattern
heuristic, MIP start, HiGHS; casadi: HiGHS alone), within one time limit
that includes build and heuristic. Columns: time to the first incumbent
better than the LP, incumbent at 10, 30 and 120 s, final dual bound and gap,
nodes, size. All headings in degrees of psi(tf) (minimized: more negative
is better). Threads are the scenario's (2 in the shipped ones); run
configurations one at a time for comparable timings.
"""

import argparse
import dataclasses
import math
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
    "exact-vi": ("mld-exact", {"per_sample_bounds": True, "valid_inequalities": True}),
    "paper-hull": ("mld-paper", {"per_sample_bounds": True, "encoding": "hull", "hull_dynamics": False}),
    "exact-hull": ("mld-exact", {"per_sample_bounds": True, "encoding": "hull", "hull_dynamics": False}),
    "paper-hull-dynamics": ("mld-paper", {"per_sample_bounds": True, "encoding": "hull", "hull_dynamics": True}),
}


def incumbent_at(timeline, seconds):
    found = [obj for t, obj in timeline if t <= seconds]
    return min(found) if found else None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-limit", type=float, default=120.0)
    parser.add_argument("--scenarios", nargs="+", default=["reference", "fault-logic-only"])
    parser.add_argument("--configs", nargs="+",
                        default=["paper", "paper-hull", "exact-global", "exact", "exact-vi", "exact-hull"],
                        choices=sorted(CONFIGS))
    parser.add_argument("--backends", nargs="+", default=["highspy"])
    parser.add_argument("--csv", default="benchmarks/results/milp.csv")
    args = parser.parse_args()
    print(f"versions: {versions()}")
    header = ["scenario", "config", "formulation", "backend", "binaries", "rows", "lp_psi_deg",
              "first_better_than_lp_s", "incumbent_10s_deg", "incumbent_30s_deg", "incumbent_120s_deg",
              "final_psi_deg", "dual_bound_deg", "gap", "status", "nodes", "total_s"]
    rows = []
    for name in args.scenarios:
        scenario = load_scenario(name)
        problem = build_problem(scenario).problem
        options = dataclasses.replace(scenario.solver, time_limit_s=args.time_limit)
        lp = solve_formulation(problem, "constraints", dataclasses.replace(options, backend="highspy"),
                               progress=False)
        for config in args.configs:
            formulation, switches = CONFIGS[config]
            switches = dict(switches)
            encoding = switches.pop("encoding", "big-m")
            for backend in args.backends:
                r = solve_formulation(problem, formulation,
                                      dataclasses.replace(options, backend=backend, encoding=encoding),
                                      lp_result=lp, progress=False, transcription_options=switches)
                better = [t for t, obj in r.timeline if obj < lp.solve.objective - 1e-6]
                rows.append([name, config, formulation, backend, r.transcription.stats["binaries"],
                             r.transcription.stats["rows"], lp.psi_tf_deg, min(better) if better else None,
                             incumbent_at(r.timeline, 10), incumbent_at(r.timeline, 30),
                             incumbent_at(r.timeline, 120), r.psi_tf_deg, r.solve.dual_bound, r.solve.gap,
                             r.solve.status, r.solve.nodes, r.total_time_s])
                print(" ".join(str(v) for v in rows[-1]), flush=True)

    def show(v, fmt):
        return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, fmt)

    print(f"\n{'scenario':<17}{'config':<13}{'backend':<8}{'bin':>5}{'LP':>8}{'first<LP':>9}{'@10s':>8}"
          f"{'@30s':>8}{'@120s':>8}{'bound':>9}{'gap':>9}{'nodes':>7}")
    for r in rows:
        gap = f"{100 * r[13]:.1f}%" if r[13] is not None else "-"
        print(f"{r[0]:<17}{r[1]:<13}{r[3]:<8}{r[4]:>5}{show(r[6], '8.2f'):>8}{show(r[7], '9.1f'):>9}"
              f"{show(r[8], '8.2f'):>8}{show(r[9], '8.2f'):>8}{show(r[10], '8.2f'):>8}{show(r[12], '9.2f'):>9}"
              f"{gap:>9}{show(r[15], '7d'):>7}")
    out = Path(args.csv)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_table(out, header, rows)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
