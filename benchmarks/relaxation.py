"""Root LP relaxation of each MLD configuration and tightening: the bound before any branching, and its time.

    python benchmarks/relaxation.py [--scenario reference] [--configs paper exact ...]
                                    [--tightenings none vi cuts obbt envelope] [--incumbent -45.29]
                                    [--solver simplex|ipm] [--time-limit 300] [--csv FILE]

The configurations are those of benchmarks/milp.py. The relaxation drops
integrality only; its optimum is a dual bound of the MILP it relaxes
(degrees of psi(tf), minimized: less negative is tighter): of Algorithm 1's
MILP for ``paper`` (not of the exact rule's problem), of the exact rule's
for ``exact``. Tightenings (each alone):

- ``none``: the transcription as optimize builds it;
- ``vi``: the valid inequalities |p(k+1) - p(k)| <= dt v_lim;
- ``cuts``: the mode-sequence cuts (:mod:`flightval.transcription.cuts`);
- ``obbt``: optimization-based bound tightening with the incumbent as
  cutoff: every non-actuator state at every block start minimized and
  maximized over the relaxation plus "psi(tf) at least as good as
  ``--incumbent``" (valid for every solution better than the incumbent,
  so the bound of the rebuilt relaxation is a bound of the MILP as long as
  it is below the incumbent), warm-started one objective after the other;
  the samples inside a block bounded by stepping the block start's box
  through the dynamics with the actuator states and command in their boxes;
  then every M rebuilt from the tightened boxes and the relaxation solved
  again (``--rounds`` times);
- ``envelope``: NOT a bound: every state boxed to 1.5 times the largest
  value the LP optimum and a -45 deg trajectory take, M rebuilt from that:
  an optimistic estimate of what any tightening of the state boxes can do.

Timings are HiGHS's alone, one thread, the transcription built beforehand.
"""

import argparse
import dataclasses
import time
from contextlib import contextmanager

import numpy as np

import flightval.transcription.bounds as bounds
from flightval.optimize import solve_formulation
from flightval.options import SolverOptions
from flightval.pipeline import build_problem
from flightval.problem import transcribe
from flightval.runfolder import versions, write_table
from flightval.scenario import load_scenario
from flightval.solve import highs_model, highs_options, run_highs
from flightval.transcription.cuts import mode_sequence_rows, with_rows

from milp import CONFIGS

#: How much wider than the good trajectories' envelope the (not valid) envelope boxes are.
ENVELOPE_FACTOR = 1.5


def relaxation_bound(tr, solver, time_limit_s):
    """(bound deg or nan, seconds, HiGHS's status) of the root LP of ``tr``."""
    relaxed = dataclasses.replace(tr, integer=np.zeros_like(tr.integer))
    extra = {"solver": "ipm", "run_crossover": "off"} if solver == "ipm" else {}
    h = highs_model(relaxed, highs_options(SolverOptions(time_limit_s, threads=1), extra=extra), integer=False)
    started = time.perf_counter()
    run_highs(h)
    status = h.modelStatusToString(h.getModelStatus())
    bound = h.getInfo().objective_function_value if status == "Optimal" else float("nan")
    return bound, time.perf_counter() - started, status


@contextmanager
def state_boxes(lower, upper):
    """Every transcription built inside gets its state bounds intersected with ``lower``/``upper`` ((N+1) x n)."""
    original = bounds.state_bounds

    def tightened(problem, per_sample=False):
        lo, hi = original(problem, per_sample)
        return np.maximum(lo, lower), np.minimum(hi, upper)

    bounds.state_bounds = tightened
    try:
        yield
    finally:
        bounds.state_bounds = original


def obbt_boxes(tr, incumbent_deg, time_limit_s, stride):
    """State bounds ((N+1) x n lower, upper) valid for every point of ``tr`` with objective <= the incumbent.

    Each non-actuator state at every ``stride``-th sample is minimized and
    maximized over the LP relaxation with the cutoff row; the samples in
    between come from interval steps of the dynamics from the box before.
    """
    problem = tr.problem
    relaxed = dataclasses.replace(tr, integer=np.zeros_like(tr.integer))
    h = highs_model(relaxed, highs_options(SolverOptions(time_limit_s, threads=1)), integer=False)
    columns = np.flatnonzero(tr.c)
    h.addRow(-np.inf, incumbent_deg, len(columns), columns, tr.c[columns])  # psi(tf) at least as good
    actuated = {i for a in problem.simulated_actuators() for i in (a.position_index, a.rate_index)}
    free = [i for i in range(len(problem.model.states)) if i not in actuated]
    lower, upper = bounds.state_bounds(problem, per_sample=True)
    n_columns = len(tr.c)
    for k in range(stride, problem.samples + 1, stride):
        for i in free:
            for sense, target in ((1.0, lower), (-1.0, upper)):
                cost = np.zeros(n_columns)
                cost[tr.x_index[k, i]] = sense
                h.changeColsCost(n_columns, np.arange(n_columns), cost)
                run_highs(h)
                if h.modelStatusToString(h.getModelStatus()) == "Optimal":
                    value = sense * h.getInfo().objective_function_value
                    target[k, i] = max(target[k, i], value) if sense > 0 else min(target[k, i], value)
    return _stepped(problem, lower, upper, free)


def _stepped(problem, lower, upper, free):
    """The bounds of the free states intersected with one interval step of the dynamics from the sample before."""
    act = [i for a in problem.simulated_actuators() for i in (a.position_index, a.rate_index)]
    u_lo, u_hi = problem.control_bounds
    ju = problem.model.input_index(problem.control)
    fixed = problem.input_sequence(np.zeros(problem.samples))[0]
    lo, hi = lower.copy(), upper.copy()
    for k in range(problem.samples):
        A, B, c = problem.sample_model(k)
        center, radius = (lo[k] + hi[k]) / 2, (hi[k] - lo[k]) / 2
        u_center, u_radius = (u_lo + u_hi) / 2, (u_hi - u_lo) / 2
        shift = B @ fixed + c + B[:, ju] * u_center
        next_center = A @ center + shift
        next_radius = np.abs(A) @ radius + np.abs(B[:, ju]) * u_radius
        lo[k + 1, free] = np.maximum(lo[k + 1, free], (next_center - next_radius)[free])
        hi[k + 1, free] = np.minimum(hi[k + 1, free], (next_center + next_radius)[free])
    lo[:, act], hi[:, act] = lower[:, act], upper[:, act]
    return lo, hi


def envelope_boxes(problem, lp_states, good_states):
    """NOT valid bounds: every state within ENVELOPE_FACTOR times its largest |value| on two trajectories."""
    amplitude = ENVELOPE_FACTOR * np.maximum(np.abs(lp_states).max(axis=0), np.abs(good_states).max(axis=0))
    lower, upper = np.tile(-amplitude, (problem.samples + 1, 1)), np.tile(amplitude, (problem.samples + 1, 1))
    x0 = problem.initial_vector()
    lower[0], upper[0] = x0, x0
    return lower, upper


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="reference")
    parser.add_argument("--configs", nargs="+", default=["paper", "exact"], choices=sorted(CONFIGS))
    parser.add_argument("--tightenings", nargs="+", default=["none", "vi", "cuts", "envelope"],
                        choices=("none", "vi", "cuts", "obbt", "envelope"))
    parser.add_argument("--incumbent", type=float, default=None,
                        help="cutoff for obbt, deg (default: the heuristic's answer within --heuristic-time)")
    parser.add_argument("--heuristic-time", type=float, default=60.0)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--obbt-stride", type=int, default=50, help="samples between the ones obbt bounds by LPs")
    parser.add_argument("--solver", default="ipm", choices=("simplex", "ipm"))
    parser.add_argument("--time-limit", type=float, default=300.0)
    parser.add_argument("--csv", default=None)
    args = parser.parse_args()
    print(f"versions: {versions()}")
    scenario = load_scenario(args.scenario)
    problem = build_problem(scenario).problem
    options = dataclasses.replace(scenario.solver, time_limit_s=args.heuristic_time, heuristic_share=1.0)
    lp = solve_formulation(problem, "constraints", options, progress=False)
    if {"obbt", "envelope"} & set(args.tightenings):
        good = solve_formulation(problem, "mld-paper", options, lp_result=lp, progress=False)
        incumbent = args.incumbent if args.incumbent is not None else good.psi_tf_deg
        print(f"LP {lp.psi_tf_deg:.3f} deg; incumbent {incumbent:.3f} deg (heuristic, {args.heuristic_time:g} s)")
    header = ["scenario", "config", "tightening", "rows", "root_bound_deg", "lp_s", "tightening_s", "status"]
    rows = []
    for config in args.configs:
        formulation, switches = CONFIGS[config]
        switches = dict(switches)
        encoding = switches.pop("encoding", "big-m")
        for tightening in args.tightenings:
            started = time.perf_counter()
            tr = transcribe(problem, formulation, encoding=encoding, **dict(switches, valid_inequalities=(
                tightening == "vi" or switches.get("valid_inequalities", False))))
            if tightening == "cuts":
                tr = with_rows(tr, *mode_sequence_rows(tr)[:3])
            for _ in range(args.rounds if tightening == "obbt" else 1 if tightening == "envelope" else 0):
                lower, upper = (obbt_boxes(tr, incumbent, args.time_limit, args.obbt_stride) if tightening == "obbt"
                                else envelope_boxes(problem, lp.states, good.simulated_states))
                with state_boxes(lower, upper):
                    tr = transcribe(problem, formulation, encoding=encoding, **switches)
            tightening_s = time.perf_counter() - started
            bound, lp_s, status = relaxation_bound(tr, args.solver, args.time_limit)
            rows.append([scenario.name, config, tightening, tr.A.shape[0], bound, lp_s, tightening_s, status])
            print(f"{config:<12}{tightening:<10}{tr.A.shape[0]:>8}{bound:>12.3f}{lp_s:>8.1f} s "
                  f"(tightening {tightening_s:.1f} s)  {status}", flush=True)
    if args.csv:
        write_table(args.csv, header, rows)
        print(f"wrote {args.csv}")


if __name__ == "__main__":
    main()
