"""Root LP relaxation of each MLD configuration and tightening: the bound before any branching, and its time.

    python benchmarks/relaxation.py [--scenario reference] [--configs paper exact ...]
                                    [--tightenings none vi cuts obbt envelope vi+obbt ...] [--incumbent -45.118]
                                    [--solver simplex|ipm] [--time-limit 300] [--obbt-lp-time 60]
                                    [--branch-and-bound 120] [--csv FILE]

The configurations are those of benchmarks/milp.py. The relaxation drops
integrality only; its optimum is a dual bound of the MILP it relaxes
(degrees of psi(tf), minimized: less negative is tighter): of Algorithm 1's
MILP for ``paper`` (not of the exact rule's problem), of the exact rule's
for ``exact``. Tightenings, alone or joined by ``+`` (``vi+cuts``):

- ``none``: the transcription as optimize builds it;
- ``vi``: the valid inequalities |p(k+1) - p(k)| <= dt v_lim;
- ``cuts``: the mode-sequence cuts (:mod:`flightval.transcription.cuts`);
- ``obbt``: optimization-based bound tightening with the incumbent as
  cutoff: every non-actuator state at every ``--obbt-stride``-th sample
  minimized and maximized over the relaxation (with the other tightenings
  named) plus "psi(tf) at least as good as ``--incumbent``", by interior
  point, each LP within ``--obbt-lp-time``; the
  samples in between bounded by stepping the box before through the
  dynamics with the actuator states and command in their boxes; then every
  M rebuilt from the tightened boxes, the boxes imposed as column bounds
  too, and the relaxation solved again (``--rounds`` times). Valid for every
  solution better than the cutoff, so min(bound, cutoff) is a bound of the
  MILP whatever the cutoff (if the optimum is worse than the cutoff, the
  cutoff is below it);
- ``envelope``: NOT a bound: every state boxed to ``--envelope-factor``
  times the largest value the LP optimum and the heuristic's trajectory
  take, M rebuilt and columns bounded from that: an optimistic estimate of
  what any tightening of the state boxes can do.

``--branch-and-bound S`` then runs HiGHS (the scenario's threads) for S
seconds on each tightened MILP, from the heuristic's point of that
configuration (found once per configuration within ``--heuristic-time``,
as optimize finds it; dropped where the tightening cuts it off), and adds
its bound and incumbent.

Timings are HiGHS's alone, the root LP one thread, the transcription built
beforehand; every figure is wall-clock time on whatever else the machine runs.
"""

import argparse
import dataclasses
import time
from contextlib import contextmanager

import numpy as np
from milp import CONFIGS

import flightval.transcription.bounds as bounds
from flightval.heuristic import row_violation
from flightval.optimize import solve_formulation
from flightval.options import SolverOptions
from flightval.pipeline import build_problem
from flightval.runfolder import versions, write_table
from flightval.scenario import load_scenario
from flightval.solve import highs_model, highs_options, run_highs, solve
from flightval.transcription import transcribe
from flightval.transcription.cuts import mode_sequence_rows, with_rows

TIGHTENINGS = ("none", "vi", "cuts", "obbt", "envelope")
#: How far a start may be off the tightened MILP's rows and still be given to HiGHS.
START_TOLERANCE = 1e-7
#: Relative widening of each obbt bound, so that LP tolerances do not cut off the incumbent itself.
BOX_MARGIN = 1e-6


def tightening_parts(text):
    """The set of tightenings ``text`` names ("vi+cuts" -> {"vi", "cuts"}; "none" -> empty)."""
    parts = set(text.split("+")) - {"none"}
    unknown = parts - set(TIGHTENINGS)
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown tightening {', '.join(sorted(unknown))} "
                                         f"(known: {', '.join(TIGHTENINGS)}, joined by +)")
    return text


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


def boxed(tr, lower, upper):
    """``tr`` with every state column bounded by ``lower``/``upper`` ((N+1) x n) as well."""
    col_lower, col_upper = tr.col_lower.copy(), tr.col_upper.copy()
    col_lower[tr.x_index] = np.maximum(col_lower[tr.x_index], lower)
    col_upper[tr.x_index] = np.minimum(col_upper[tr.x_index], upper)
    return dataclasses.replace(tr, col_lower=col_lower, col_upper=col_upper)


def obbt_boxes(tr, incumbent_deg, lp_time_limit_s, stride):
    """State bounds ((N+1) x n lower, upper) valid for every point of ``tr`` with objective <= the incumbent,
    and (LPs solved to optimality, LPs run).

    Each non-actuator state at every ``stride``-th sample is minimized and
    maximized over the LP relaxation with the cutoff row by interior point,
    each LP within ``lp_time_limit_s`` (an LP that does not end optimal
    leaves its bound as it was); the samples in between come from interval
    steps of the dynamics from the box before.
    """
    problem = tr.problem
    relaxed = dataclasses.replace(tr, integer=np.zeros_like(tr.integer))
    # interior point: the dual simplex did not finish one of these LPs in 120 s on the reference, the
    # interior point method takes 3 to 6 s (crossover off: the value is all that is used, BOX_MARGIN
    # covers its tolerance)
    extra = {"solver": "ipm", "run_crossover": "off"}
    h = highs_model(relaxed, highs_options(SolverOptions(lp_time_limit_s, threads=1), extra=extra), integer=False)
    columns = np.flatnonzero(tr.c)
    h.addRow(-np.inf, incumbent_deg - tr.offset, len(columns), columns, tr.c[columns])  # psi(tf) at least as good
    actuated = {i for a in problem.simulated_actuators() for i in (a.position_index, a.rate_index)}
    free = [i for i in range(len(problem.model.states)) if i not in actuated]
    lower, upper = bounds.state_bounds(problem, per_sample=True)
    lower, upper = np.maximum(lower, tr.col_lower[tr.x_index]), np.minimum(upper, tr.col_upper[tr.x_index])
    n_columns, solved, run = len(tr.c), 0, 0
    for k in range(stride, problem.samples + 1, stride):
        for i in free:
            for sense, target in ((1.0, lower), (-1.0, upper)):
                cost = np.zeros(n_columns)
                cost[tr.x_index[k, i]] = sense
                h.changeColsCost(n_columns, np.arange(n_columns), cost)
                # HiGHS holds its time limit against the run time summed over every run of the model
                h.setOptionValue("time_limit", h.getRunTime() + float(lp_time_limit_s))
                run_highs(h)
                run += 1
                if h.modelStatusToString(h.getModelStatus()) == "Optimal":
                    solved += 1
                    value = sense * h.getInfo().objective_function_value
                    value -= sense * BOX_MARGIN * (1.0 + abs(value))
                    target[k, i] = max(target[k, i], value) if sense > 0 else min(target[k, i], value)
    return (*_stepped(problem, lower, upper, free), (solved, run))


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


def envelope_boxes(problem, factor, lp_states, good_states):
    """NOT valid bounds: every state within ``factor`` times its largest |value| on two trajectories."""
    amplitude = factor * np.maximum(np.abs(lp_states).max(axis=0), np.abs(good_states).max(axis=0))
    lower, upper = np.tile(-amplitude, (problem.samples + 1, 1)), np.tile(amplitude, (problem.samples + 1, 1))
    x0 = problem.initial_vector()
    lower[0], upper[0] = x0, x0
    return lower, upper


def tightened(problem, config, tightening, args, context):
    """The transcription of ``config`` with ``tightening`` ("vi+obbt", ...), and a note on what it did."""
    parts = set(tightening.split("+")) - {"none"}
    formulation, switches = CONFIGS[config]
    switches = dict(switches)
    encoding = switches.pop("encoding", "big-m")
    switches["valid_inequalities"] = "vi" in parts or switches.get("valid_inequalities", False)

    def build():
        tr = transcribe(problem, formulation, encoding=encoding, **switches)
        return with_rows(tr, *mode_sequence_rows(tr)[:3]) if "cuts" in parts else tr

    tr, note = build(), ""
    for _ in range(args.rounds if "obbt" in parts else 1 if "envelope" in parts else 0):
        if "obbt" in parts:
            lower, upper, (solved, run) = obbt_boxes(tr, context["incumbent"], args.obbt_lp_time, args.obbt_stride)
            note = f"obbt LPs optimal {solved}/{run}"
        else:
            lower, upper = envelope_boxes(problem, args.envelope_factor, *context["envelope"])
        with state_boxes(lower, upper):
            tr = boxed(build(), lower, upper)
    return tr, note


def branch_and_bound(tr, start, seconds, threads):
    """HiGHS on ``tr`` for ``seconds`` from ``start`` (dropped when ``tr`` cuts it off): (result, start given)."""
    given = start is not None and row_violation(tr, start) <= START_TOLERANCE
    options = SolverOptions(seconds, threads=threads)
    return solve(tr, "highspy", options, mip_start=start if given else None), given


def heuristic_starts(problem, configs, options, lp):
    """Per configuration, the heuristic's answer (a FormulationResult, None if it found none), as optimize finds it."""
    starts = {}
    for config in configs:
        formulation, switches = CONFIGS[config]
        switches = dict(switches)
        encoding = switches.pop("encoding", "big-m")
        found = solve_formulation(problem, formulation, dataclasses.replace(options, encoding=encoding),
                                  lp_result=lp, progress=False, transcription_options=switches)
        starts[config] = found if found.solve.has_solution else None
    return starts


def parse_arguments():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="reference")
    parser.add_argument("--configs", nargs="+", default=["paper", "exact"], choices=sorted(CONFIGS))
    parser.add_argument("--tightenings", nargs="+", default=["none", "vi", "cuts", "envelope"],
                        type=tightening_parts,
                        help="each one of " + ", ".join(TIGHTENINGS) + ", or several joined by +")
    parser.add_argument("--incumbent", type=float, default=None,
                        help="cutoff for obbt, deg (default: the heuristic's answer within --heuristic-time)")
    parser.add_argument("--heuristic-time", type=float, default=60.0)
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--obbt-stride", type=int, default=50, help="samples between the ones obbt bounds by LPs")
    parser.add_argument("--obbt-lp-time", type=float, default=60.0, help="time limit of each obbt LP, s")
    parser.add_argument("--envelope-factor", type=float, default=1.5)
    parser.add_argument("--solver", default="ipm", choices=("simplex", "ipm"))
    parser.add_argument("--time-limit", type=float, default=300.0, help="time limit of each root LP, s")
    parser.add_argument("--branch-and-bound", type=float, default=0.0, metavar="S",
                        help="then run HiGHS for S seconds on each tightened MILP from the heuristic's point")
    parser.add_argument("--csv", default=None)
    return parser.parse_args()


def main():
    args = parse_arguments()
    print(f"versions: {versions()}")
    scenario = load_scenario(args.scenario)
    problem = build_problem(scenario).problem
    options = dataclasses.replace(scenario.solver, time_limit_s=args.heuristic_time, heuristic_share=1.0)
    lp = solve_formulation(problem, "constraints", options, progress=False)
    context, starts = {}, {}
    if any(p in t for t in args.tightenings for p in ("obbt", "envelope")) or args.branch_and_bound > 0:
        starts = heuristic_starts(problem, args.configs, options, lp)
        found = [result for result in starts.values() if result is not None]
        best = min(found, key=lambda result: result.psi_tf_deg)
        context = {"incumbent": args.incumbent if args.incumbent is not None else best.psi_tf_deg,
                   "envelope": (lp.states, best.simulated_states)}
        print(f"LP {lp.psi_tf_deg:.3f} deg; heuristic ({args.heuristic_time:g} s) "
              + ", ".join(f"{c} {r.psi_tf_deg:.3f}" for c, r in starts.items() if r is not None)
              + f" deg; cutoff {context['incumbent']:.3f} deg")
    header = ["scenario", "config", "tightening", "rows", "root_bound_deg", "lp_s", "tightening_s", "status",
              "note", "start_deg", "bb_s", "bb_bound_deg", "bb_incumbent_deg", "bb_nodes", "bb_start_given"]
    rows = []
    for config in args.configs:
        for tightening in args.tightenings:
            started = time.perf_counter()
            tr, note = tightened(problem, config, tightening, args, context)
            tightening_s = time.perf_counter() - started
            bound, lp_s, status = relaxation_bound(tr, args.solver, args.time_limit)
            row = [scenario.name, config, tightening, tr.A.shape[0], bound, lp_s, tightening_s, status, note]
            line = (f"{config:<12}{tightening:<14}{tr.A.shape[0]:>8}{bound:>12.3f}{lp_s:>8.1f} s "
                    f"(tightening {tightening_s:.1f} s)  {status}  {note}")
            if args.branch_and_bound > 0:
                start = starts[config]
                z, start_deg = (start.solve.z, start.psi_tf_deg) if start is not None else (None, None)
                result, given = branch_and_bound(tr, z, args.branch_and_bound, scenario.solver.threads)
                row += [start_deg, result.solve_time_s, result.dual_bound, result.objective, result.nodes, given]
                line += (f"  | B&B {result.solve_time_s:.0f} s: bound {result.dual_bound or float('nan'):.3f}, "
                         f"incumbent {result.objective or float('nan'):.3f}, nodes {result.nodes}, start given {given}")
            rows.append(row + [None] * (len(header) - len(row)))
            print(line, flush=True)
    if args.csv:
        write_table(args.csv, header, rows)
        print(f"wrote {args.csv}")


if __name__ == "__main__":
    main()
