"""Benchmark: what the exact logic's margin δ costs an mld-exact optimum, from its run folder.

    python benchmarks/margin_cost.py RUN_DIR

Reads the run folder of ``python -m flightval optimize --formulation mld-exact``
(or ``all``), fixes every binary to the modes of ``mld-exact.csv`` and solves
that LP with the margin and without it (flightval.solution_checks.margin_cost);
prints Ψ(tf) of both, the loss and its LP-sensitivity bound, and the run's own
checks (exact rule against prediction, depth inside the regions in units of δ).
"""

import argparse
import time

import numpy as np

from flightval.logics.exact import GROUPS
from flightval.options import SolverOptions
from flightval.runfolder import read_run
from flightval.solution_checks import margin_cost
from flightval.transcription import transcribe


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--time-limit", type=float, default=300.0, help="per LP, s")
    args = parser.parse_args()
    run = read_run(args.run_dir)
    problem = run.problem()
    history = run.time_history("mld-exact")
    L = problem.block_samples
    logic = [a.name for a in problem.simulated_actuators() if f"{a.name}_stop" in history.modes]
    pattern = {name: {group: history.modes[f"{name}_{group}"][:-1][::L] for group, _ in GROUPS} for name in logic}
    tr = transcribe(problem, "mld-exact", encoding=run.scenario.solver.encoding)
    states = np.column_stack([history[s.name] - run.trim.value(s.name) for s in problem.model.states])
    command = history[f"{problem.control}_cmd"][:-1] - problem.trim_offsets[problem.control]
    started = time.perf_counter()
    cost = margin_cost(tr, tr.mip_start(states, command, pattern),
                       SolverOptions(time_limit_s=args.time_limit, threads=run.scenario.solver.threads))
    summary = run.summary["formulations"]["mld-exact"]
    checks = summary["checks"]
    print(f"mld-exact of {args.run_dir}")
    print(f"  psi(tf) predicted {summary['psi_tf_deg']:.9f} deg, exact rule {summary['psi_tf_simulated_deg']:.9f} deg")
    print(f"  samples whose successor differs: {checks['samples_where_successor_differs_from_exact_rule']}")
    print(f"  depth inside the regions (units of delta): {checks['distance_to_switching_surfaces_in_margins']}")
    print(f"  its modes' LP: {cost['objective_deg']:.9f} deg with the margin, "
          f"{cost['objective_without_margin_deg']:.9f} deg without")
    print(f"  the margin costs {cost['cost_deg']:.3g} deg (sensitivity bound {cost['bound_deg']:.3g} deg), "
          f"{time.perf_counter() - started:.1f} s")


if __name__ == "__main__":
    main()
