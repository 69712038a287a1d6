"""The post-solve checks: what a solved command does on the discrete model, against the exact actuator rule.

A stage of its own between solving and the run folder: :func:`replay_checks`
replays a formulation's command through the hybrid simulator (the exact
discrete actuator rule) and with the optimizer's own modes, counts the
samples where its successor is not the rule's (:func:`successor_differences`)
and measures how deep inside the rule's regions the flight stays
(:func:`margin_depths`); :func:`margin_cost` prices the exact logic's margin
δ at a point (benchmarks/margin_cost.py). The optimize stage and refinement
both use it; it uses neither.
"""

from __future__ import annotations

import numpy as np

from flightval.actuator_logic import RULE_MARGINS, Logic, Margins, depth_in_margins, exact_successor
from flightval.errors import FlightvalError
from flightval.options import SolverOptions
from flightval.problem import OptimalControlProblem
from flightval.results import FormulationResult
from flightval.solve import highs_model, highs_options, run_highs
from flightval.transcription import Transcription, transcribe
from flightval.transcription.dynamics import numeric_predictions
from flightval.transcription.logic import trajectory_margins
from flightval.units import degrees


def replay_checks(problem: OptimalControlProblem, result: FormulationResult) -> tuple[np.ndarray, dict]:
    """The command of ``result`` replayed through the discrete model, with the exact rule and with its modes.

    Returns the states by the exact rule (N+1 x n, deviations, SI) and the
    checks: Ψ(tf) by the exact rule, how far the optimizer's own modes
    replayed stray from its trajectory, the samples where its successor is
    not the exact rule's (:func:`successor_differences`), how deep inside
    the rule's regions the simulation stays (:func:`margin_depths`), the
    fastest change of the command, every actuator's ranges and the terminal
    errors.
    """
    model = problem.model
    exact, _ = problem.simulate(result.control)
    checks = {"psi_tf_simulated_deg": degrees(exact[-1, model.state_index("psi")]),
              "command_rate_max_deg_s": degrees(
                  np.abs(np.diff(result.control, prepend=0.0)).max() / problem.dt_s)}
    if result.modes is not None:
        logic = result.transcription.logic
        # the optimizer's own modes, replayed: reproduces its trajectory if the encoding is right
        replay, _ = problem.simulate(result.control, modes=result.modes, logic=logic)
        checks["mode_replay_max_deviation"] = float(np.max(np.abs(replay - result.states)))
        checks["samples_where_successor_differs_from_exact_rule"] = successor_differences(
            problem, logic, result.modes, replay, result.control)
        checks["distance_to_switching_surfaces_in_margins"] = margin_depths(problem, exact, result.control,
                                                                            list(result.modes))
    for a in problem.simulated_actuators():
        pos = result.states[1:, a.position_index]
        rate = result.states[1:, a.rate_index]
        checks[f"{a.name}_position_range_deg"] = [degrees(pos.min()), degrees(pos.max())]
        checks[f"{a.name}_rate_range_deg_s"] = [degrees(rate.min()), degrees(rate.max())]
    terminal = {s: float(result.states[-1, model.state_index(s)] - v) for s, v in problem.terminal.items()}
    checks["terminal_error"] = terminal
    return exact, checks


#: Successors further apart than this (rad, rad/s) count as different.
SUCCESSOR_TOLERANCE = 1e-6


def successor_differences(problem: OptimalControlProblem, logic: Logic, modes: dict, X: np.ndarray,
                          control: np.ndarray) -> dict[str, int]:
    """Per actuator of ``modes``, the samples where the exact rule does not do what ``logic`` in ``modes`` does.

    ``X`` is the trajectory the modes give (their replay through the model,
    (N+1) x n, deviations) under ``control`` (N, rad). A sample counts where
    the rule, at the same prediction, gives a successor more than
    :data:`SUCCESSOR_TOLERANCE` away, or where the two successors are closer
    than that but the rule's next step from them is not: a stop held at a
    predicted rate of -7e-13 rad/s is nearly the successor a release is,
    but from the released one the next push moves the surface. A surface
    on its stop at zero rate is the same successor held or "free", and
    does not count.
    """
    inputs = problem.input_sequence(control)
    predicted = numeric_predictions(problem, X, inputs)
    counts = {}
    for a in problem.simulated_actuators():
        if a.name not in modes:
            continue
        count = 0
        for k in range(problem.samples):
            given = {group: per_sample[k] for group, per_sample in modes[a.name].items()}
            p_pred, v_pred = predicted[k, a.position_index], predicted[k, a.rate_index]
            rule = exact_successor(p_pred, v_pred, a.limits)[:2]
            held = logic.successor(given, p_pred, v_pred, a.limits)
            if _apart(rule, held):
                count += 1
            elif k + 1 < problem.samples and rule != held:
                count += _apart(*(_next_rule_step(problem, a, X[k + 1], successor, inputs[k + 1], k + 1)
                                  for successor in (rule, held)))
        counts[a.name] = int(count)
    return counts


def _apart(first: tuple[float, float], second: tuple[float, float]) -> bool:
    """Whether two (position rad, rate rad/s) pairs differ by more than :data:`SUCCESSOR_TOLERANCE`."""
    return max(abs(first[0] - second[0]), abs(first[1] - second[1])) > SUCCESSOR_TOLERANCE


def _next_rule_step(problem: OptimalControlProblem, actuator, x: np.ndarray, successor: tuple[float, float],
                    u: np.ndarray, k: int) -> tuple[float, float]:
    """The exact rule's (p+, v+) of ``actuator`` at sample ``k`` from the state ``x`` with the actuator's
    (position, rate) replaced by ``successor``, under the inputs ``u``."""
    x = x.copy()
    x[actuator.position_index], x[actuator.rate_index] = successor
    A, B, c = problem.sample_model(k)
    rows = [actuator.position_index, actuator.rate_index]
    p_pred, v_pred = A[rows] @ x + B[rows] @ u + c[rows]
    return exact_successor(p_pred, v_pred, actuator.limits)[:2]


def margin_depths(problem: OptimalControlProblem, X: np.ndarray, control: np.ndarray,
                  actuators: list[str]) -> dict[str, float]:
    """Per actuator named, how deep inside the exact rule's regions the predictions of ``X`` (the rule's
    own trajectory under ``control``) stay, in units of the margin δ (:data:`flightval.actuator_logic.RULE_MARGINS`):
    the smallest :func:`flightval.actuator_logic.depth_in_margins` over the samples. At least 1: a perturbation
    that moves no prediction by δ keeps every mode."""
    predicted = numeric_predictions(problem, X, problem.input_sequence(control))
    depths = {}
    for a in problem.simulated_actuators():
        if a.name in actuators:
            margins = trajectory_margins(problem, a, X, RULE_MARGINS)
            # 0.0 + : a trajectory on a surface (Algorithm 1's) is at depth 0, not -0
            depths[a.name] = 0.0 + min(depth_in_margins(predicted[k, a.position_index], predicted[k, a.rate_index],
                                                        a.limits, margins[k]) for k in range(problem.samples))
    return depths


#: A margin below the resolution of every row's constant (none of which is below 1e-20 unless 0): the
#: closed regions, but a row whose largest value over the box is 0, which big-M drops, is kept.
UNRESOLVED_MARGIN = 1e-300


def margin_cost(tr: Transcription, z: np.ndarray, options: SolverOptions) -> dict:
    """What the exact logic's margin δ costs the point ``z`` of ``tr``: the LP of z's modes with and without it.

    Both LPs fix every binary to z's; the one without margin states the
    exact rule's closed regions (with margins of :data:`UNRESOLVED_MARGIN`,
    so that both keep the same rows). Returns ``cost_deg`` (the
    objective's loss, deg; never negative: the margined regions lie inside
    the others) and ``bound_deg``, the LP sensitivity bound sum |y_i| |db_i|
    over every row i, y the duals of the margined LP and db how far the
    margin moved that row's bound: the objective, convex in the bounds, is
    worse by at most that (docs/design.md, "The margin δ"). HiGHS (highspy,
    which gives the duals) solves the two LPs within ``options``' time limit each.
    """
    stats = tr.stats
    plain = transcribe(tr.problem, tr.formulation, margins=Margins(UNRESOLVED_MARGIN, UNRESOLVED_MARGIN),
                       encoding=stats["encoding"],
                       per_sample_bounds=stats["bounds"] == "per sample",
                       valid_inequalities="valid_inequality_rows" in stats,
                       hull_dynamics=bool(stats.get("hull_dynamics", False)))
    if plain.A.shape != tr.A.shape:
        raise FlightvalError(f"margin cost: the transcription without margin has {plain.A.shape} rows and "
                             f"columns, the one with it {tr.A.shape}; they cannot be compared row by row")
    binaries = np.round(z[tr.integer])
    fixed = [plain.fixed_binaries(binaries), tr.fixed_binaries(binaries)]
    values, duals = [], None
    for lp in fixed:
        h = highs_model(lp, highs_options(options), integer=False)
        run_highs(h)
        if h.modelStatusToString(h.getModelStatus()) != "Optimal":
            raise FlightvalError(f"margin cost: the LP of the point's modes is not optimal "
                                 f"({h.modelStatusToString(h.getModelStatus())})")
        values.append(float(h.getInfo().objective_function_value))
        duals = np.array(h.getSolution().row_dual)
    shift = np.zeros(tr.A.shape[0])
    for b_margin, b_plain in zip(_effective_bounds(tr, binaries), _effective_bounds(plain, binaries)):
        finite = np.isfinite(b_margin) & np.isfinite(b_plain)
        shift[finite] = np.maximum(shift[finite], np.abs(b_margin[finite] - b_plain[finite]))
    bound = float(np.abs(duals) @ shift)
    return {"cost_deg": values[1] - values[0], "bound_deg": bound, "objective_deg": values[1],
            "objective_without_margin_deg": values[0]}


def _effective_bounds(tr: Transcription, binaries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The row bounds of ``tr`` with its binaries fixed to ``binaries`` moved to the right-hand side."""
    moved = tr.A[:, np.flatnonzero(tr.integer)] @ binaries
    return tr.row_lower - moved, tr.row_upper - moved
