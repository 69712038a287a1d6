"""Root LP relaxation of each MLD configuration: the bound before any branching, and its solve time.

    python benchmarks/relaxation.py [--scenario fault-logic-only] [--configs paper paper-hull ...]
                                    [--solver simplex|ipm] [--time-limit 300]

The configurations are those of benchmarks/milp.py. The relaxation drops
integrality only; its optimum is a valid dual bound of the MILP (degrees of
psi(tf), minimized: less negative is tighter). Timings are HiGHS's alone,
one thread, the transcription built beforehand.
"""

import argparse
import dataclasses
import time

import numpy as np

from flightval.pipeline import build_problem
from flightval.problem import transcribe
from flightval.runfolder import versions
from flightval.scenario import load_scenario
from flightval.options import SolverOptions
from flightval.solve import highs_model, highs_options

from milp import CONFIGS


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="fault-logic-only")
    parser.add_argument("--configs", nargs="+", default=["paper", "paper-hull", "exact", "exact-vi", "exact-hull"],
                        choices=sorted(CONFIGS))
    parser.add_argument("--solver", default="simplex", choices=("simplex", "ipm"))
    parser.add_argument("--time-limit", type=float, default=300.0)
    args = parser.parse_args()
    print(f"versions: {versions()}")
    scenario = load_scenario(args.scenario)
    problem = build_problem(scenario).problem
    print(f"{'config':<21}{'rows':>8}{'columns':>9}{'root bound deg':>16}{'LP s':>8}  status")
    for config in args.configs:
        formulation, switches = CONFIGS[config]
        tr = transcribe(problem, formulation, **switches)
        relaxed = dataclasses.replace(tr, integer=np.zeros_like(tr.integer))
        h = highs_model(relaxed, highs_options(SolverOptions(args.time_limit, threads=1)), integer=False)
        if args.solver == "ipm":
            h.setOptionValue("solver", "ipm")
            h.setOptionValue("run_crossover", "off")
        started = time.perf_counter()
        h.run()
        elapsed = time.perf_counter() - started
        status = h.modelStatusToString(h.getModelStatus())
        bound = h.getInfo().objective_function_value if status == "Optimal" else float("nan")
        print(f"{config:<21}{tr.A.shape[0]:>8}{tr.A.shape[1]:>9}{bound:>16.3f}{elapsed:>8.1f}  {status}", flush=True)


if __name__ == "__main__":
    main()
