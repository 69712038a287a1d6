"""The optimize stage: scenario -> trim -> lateral model -> each formulation solved -> run folder.

For every formulation it records the optimizer's prediction, what the hybrid
simulator (the exact discrete actuator rule) gives for the same command,
and, for Algorithm 1, the samples where the optimizer's successor is not the
one the exact rule gives.

The LP gets its own time limit (``solver.lp_time_limit_s``), the MILPs the
scenario's ``solver.time_limit_s``. A formulation without a solution is one
line in ``errors`` saying why, fit to the case: proven infeasible (with which
terminal conditions and limits take part, :mod:`flightval.infeasibility`),
no answer within its limit, or none from HiGHS at all. Ctrl-C
(:mod:`flightval.interrupt`) stops the formulation being solved, keeps its
incumbent and everything finished, lists the formulations never started as
"not run", and writes summary.json marked interrupted.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightval import interrupt
from flightval.actuator_logic import Logic, Margins, exact_successor
from flightval.budget import Budget
from flightval.errors import FlightvalError
from flightval.formulations import expand, formulation
from flightval.infeasibility import ANALYSIS_TIME_LIMIT_S, diagnose
from flightval.linearize import LinearModel
from flightval.logics.exact import MARGINS, depth_in_margins
from flightval.objective import Objective
from flightval.options import SolverOptions
from flightval.pipeline import build_problem
from flightval.problem import OptimalControlProblem, Transcription, transcribe
from flightval.scenario import Scenario
from flightval.search import Guide, search
from flightval.solve import SolveResult, highs_model, highs_options, run_highs, solve
from flightval.transcription.dynamics import numeric_predictions
from flightval.transcription.logic import trajectory_margins
from flightval.trim import TrimPoint
from flightval.units import degrees

#: The status of a formulation asked for but never started (Ctrl-C came first).
NOT_RUN = "not run"


@dataclass
class FormulationResult:
    """One formulation's solve and what its command does."""

    name: str
    transcription: Transcription
    solve: SolveResult
    time_s: np.ndarray
    states: np.ndarray | None = None          # (N+1) x n, deviations (SI)
    control: np.ndarray | None = None         # N, deviation (rad)
    modes: dict | None = None
    simulated_states: np.ndarray | None = None
    checks: dict = field(default_factory=dict)
    heuristic: dict | None = None
    total_time_s: float = 0.0
    timeline: list = field(default_factory=list)
    guide: Guide | None = None  # its points, for another formulation's heuristic
    #: what stopped the search: "time" (the clock: not reproducible), "work" (its work limit), None (it ended)
    limit_hit: str | None = None
    work: int = 0               # work units spent (flightval.budget.WORK_UNIT)
    work_limit: int | None = None  # the work it could spend (None: counted in seconds)

    def value(self, state: str, simulated: bool = False) -> np.ndarray:
        X = self.simulated_states if simulated else self.states
        return X[:, self.transcription.problem.model.state_index(state)]

    @property
    def psi_tf_deg(self) -> float | None:
        return None if self.states is None else degrees(self.value("psi")[-1])

    @property
    def psi_tf_simulated_deg(self) -> float | None:
        return None if self.simulated_states is None else degrees(self.value("psi", True)[-1])

    @property
    def objective(self) -> Objective:
        return self.transcription.problem.objective

    def objective_tf(self, simulated: bool = False) -> float | None:
        """The objective's state at tf as the CSV holds it (the trim's value plus the deviation), in the
        objective's unit; None without a solution."""
        X = self.simulated_states if simulated else self.states
        if X is None:
            return None
        problem = self.transcription.problem
        state = problem.objective_state
        return float(X[-1, problem.model.state_index(state)] + problem.trim_offsets.get(state, 0.0)) * \
            self.objective.factor

    def as_asked(self, minimized: float | None) -> float | None:
        """A value or bound the solver minimized (deg or deg/s) as the objective's state in the sense asked."""
        return self.transcription.problem.as_asked(minimized)

    def objective_summary(self) -> dict:
        """The objective's keys of :meth:`summary`: what was asked, and the values and bound in its unit and sense."""
        return {**self.objective.summary_keys(), "objective_value": self.objective_tf(),
                "objective_simulated": self.objective_tf(simulated=True),
                "dual_bound": self.as_asked(self.solve.dual_bound)}

    def actuator_models(self) -> dict[str, str]:
        """How each actuator's saturation was modelled: "logic" or "constraints" (must never saturate).

        An MLD result with any "constraints" actuator solved a restricted
        problem: its command is feasible for the full one, its bound is not.
        """
        logic = set(self.transcription.stats.get("logic_actuators", []))
        return {a.name: "logic" if a.name in logic else "constraints" for a in self.transcription.problem.actuators}

    def summary(self) -> dict:
        return {"formulation": self.name, "psi_tf_deg": self.psi_tf_deg,
                "psi_tf_simulated_deg": self.psi_tf_simulated_deg, "status": self.solve.status,
                "solve_time_s": self.total_time_s, "gap": self.solve.gap, "limit_hit": self.limit_hit,
                "work": self.work, "work_limit": self.work_limit,
                "objective_deg": self.solve.objective, "dual_bound_deg": self.solve.dual_bound,
                "solver": self.solve.to_dict(), "size": self.transcription.stats,
                "actuator_models": self.actuator_models(),
                "checks": self.checks, "heuristic": self.heuristic, **self.objective_summary()}


def not_run_summary(name: str, objective: Objective) -> dict:
    """The summary of a formulation that was never started: :meth:`FormulationResult.summary`'s keys, no values."""
    return {"formulation": name, "psi_tf_deg": None, "psi_tf_simulated_deg": None, "status": NOT_RUN,
            "solve_time_s": 0.0, "gap": None, "limit_hit": None, "work": 0, "work_limit": None, "objective_deg": None, "dual_bound_deg": None, "solver": None,
            "size": None, "actuator_models": None, "checks": {}, "heuristic": None,
            **objective.summary_keys(), "objective_value": None, "objective_simulated": None, "dual_bound": None}


@dataclass
class OptimizeRun:
    """The optimize stage's outcome; ``not_run`` lists the formulations Ctrl-C kept from starting.

    ``interrupted`` names the formulation being solved when Ctrl-C came
    (None: no Ctrl-C during the solves); ``interrupted_run`` says whether
    that cost anything (a formulation stopped or not run: summary.json is
    marked interrupted).
    """

    scenario: Scenario
    trim: TrimPoint
    model: LinearModel
    problem: OptimalControlProblem
    results: dict[str, FormulationResult]
    run_dir: Path
    errors: list[str] = field(default_factory=list)
    #: formulation -> its refinement on the nonlinear aircraft (flightval.refine.Refinement), with [refine]
    refinements: dict = field(default_factory=dict)
    not_run: list[str] = field(default_factory=list)
    interrupted: str | None = None
    #: formulations solved whose refinement Ctrl-C kept from starting
    not_refined: list[str] = field(default_factory=list)

    @property
    def interrupted_run(self) -> bool:
        return (bool(self.not_run) or any(r.solve.status == "interrupted" for r in self.results.values())
                or any(r.interrupted for r in self.refinements.values()) or bool(self.not_refined))

    def summaries(self) -> dict[str, dict]:
        """Every formulation asked for, in order: its :meth:`FormulationResult.summary` or :func:`not_run_summary`."""
        found = {name: r.summary() for name, r in self.results.items()}
        return {**found, **{name: not_run_summary(name, self.scenario.objective) for name in self.not_run}}


def _log(message: str) -> None:
    """A progress line on stderr; none after Ctrl-C, when the command prints its one line."""
    if not interrupt.requested():
        print(message, file=sys.stderr, flush=True)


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
    own trajectory under ``control``) stay, in units of the margin δ (:data:`flightval.logics.exact.MARGINS`):
    the smallest :func:`flightval.logics.exact.depth_in_margins` over the samples. At least 1: a perturbation
    that moves no prediction by δ keeps every mode."""
    predicted = numeric_predictions(problem, X, problem.input_sequence(control))
    depths = {}
    for a in problem.simulated_actuators():
        if a.name in actuators:
            margins = trajectory_margins(problem, a, X, MARGINS)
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


def solve_formulation(problem: OptimalControlProblem, name: str, options: SolverOptions, *,
                      lp_result: FormulationResult | None = None, progress: bool = True,
                      transcription_options: dict | None = None, budget: Budget | None = None,
                      guide: Guide | None = None) -> FormulationResult:
    """Transcribe, solve and check one formulation within its time limit (:func:`flightval.search.search`).

    Parameters
    ----------
    options : SolverOptions
        Backend, encoding, MIP gap, threads, and the time limits (s) that
        count from the transcription to the polished answer: ``lp_time_limit_s``
        for the LP, ``time_limit_s`` for a MILP.
    lp_result : FormulationResult, optional
        The ``constraints`` optimum, which starts a MILP's heuristic (highspy).
    progress : bool
        Progress lines on stderr.
    transcription_options : dict, optional
        Tightening switches of :func:`flightval.problem.transcribe` (the encoding is ``options``').
    budget : Budget, optional
        The time to draw from instead of the formulation's time limit from now.
    guide : Guide, optional
        Points another MLD formulation of this problem found, for the heuristic to start from.

    Returns
    -------
    FormulationResult
        ``timeline`` lists (seconds since the start, incumbent in deg) as better commands were found.
    """
    is_milp = formulation(name).is_milp
    if budget is None:
        # an LP is solved to its optimum, the same on any machine: only a MILP's search draws from a work limit
        budget = (Budget(options.time_limit_s, work_limit=options.work_limit) if is_milp
                  else Budget(options.lp_time_limit_s))
    lp = None if lp_result is None or lp_result.control is None else (lp_result.states, lp_result.control)
    log = _log if progress else None
    found = search(problem, name, options, budget, lp_optimum=lp, transcription_options=transcription_options,
                   log=log, guide=guide)
    if not is_milp and found.solve.status == "error":
        found = dataclasses.replace(found, solve=_by_interior_point(found, options, budget))
    time_s = np.arange(problem.samples + 1) * problem.dt_s
    result = FormulationResult(name, found.transcription, found.solve, time_s, heuristic=found.heuristic,
                               timeline=found.timeline, guide=Guide(found.transcription, found.points))
    if found.solve.has_solution:
        result.states, result.control, result.modes = found.transcription.unpack(found.solve.z)
        result.simulated_states, result.checks = replay_checks(problem, result)
    result.total_time_s = budget.elapsed_s()
    result.limit_hit = budget.limit_hit
    result.work, result.work_limit = budget.work_spent(), budget.work_limit
    if log:
        log(_outcome(result, is_milp, budget))
    return result


def _by_interior_point(found, options: SolverOptions, budget: Budget) -> SolveResult:
    """The LP HiGHS's dual simplex ended without a verdict ("Solve error"), solved again by its interior point method.

    On an infeasible LP of this badly scaled kind (coefficients from 3e-8 to
    60, states without bounds) the dual simplex can lose its way; the
    interior point method gives the verdict in seconds (README, "When
    something goes wrong"). Its result keeps both messages.
    """
    first = found.solve
    again = solve(found.transcription, "highspy", options.with_interior_point(), budget=budget)
    return dataclasses.replace(again, message=f"{first.message} by dual simplex, then {again.message} by interior "
                                              "point", solve_time_s=first.solve_time_s + again.solve_time_s)


def _outcome(result: FormulationResult, is_milp: bool, budget: Budget) -> str:
    """The progress line that ends a formulation: status, objective (and bound and gap), time and work
    against their limits, and which limit stopped it."""
    s, unit = result.solve, result.objective.displayed_unit
    text = f"{result.name}: {s.status}"
    text += f", objective {result.as_asked(s.objective):.3f} {unit}" if s.has_solution else ", no solution"
    if is_milp:
        bound = f"{result.as_asked(s.dual_bound):.3f} {unit}" if s.dual_bound is not None else "none"
        text += f", bound {bound}, gap " + (f"{100 * s.gap:.2f} %" if s.gap is not None else "-")
    text += f", after {result.total_time_s:.1f} s of its {budget.limit_s:g} s"
    if budget.in_work:
        text += f", {result.work} of {budget.work_limit} work units"
    if result.limit_hit == "time":
        text += "; stopped by the clock: not reproducible" + ("" if budget.in_work else " (no work limit)")
    return text


class _Diagnosis:
    """Which conditions make the problem infeasible (:func:`flightval.infeasibility.diagnose`), found once if asked."""

    def __init__(self, problem: OptimalControlProblem, scenario: Scenario, progress: bool):
        self.problem, self.scenario, self.progress, self.text = problem, scenario, progress, None

    def __call__(self) -> str:
        if self.text is None:
            if self.progress:
                _log(f"infeasible: relaxing each terminal condition and limit in turn (up to "
                     f"{ANALYSIS_TIME_LIMIT_S:g} s)")
            self.text = diagnose(self.problem, self.scenario, self.scenario.solver).sentence()
        return self.text


def failure(result: FormulationResult, options: SolverOptions, lp: SolveResult | None,
            diagnosis) -> str | None:
    """Why ``result`` has no solution, in one line that fits the case; None if it has one or Ctrl-C stopped it.

    Parameters
    ----------
    options : SolverOptions
        The backend and time limits the formulation ran with.
    lp : SolveResult, optional
        The LP's outcome (which starts a MILP's heuristic).
    diagnosis : callable
        Returns which terminal conditions and limits make the LP infeasible (one clause).
    """
    s, name = result.solve, result.name
    if s.has_solution or s.status == "interrupted":
        return None
    is_milp = formulation(name).is_milp
    if s.status == "infeasible" and not is_milp:
        return (f"{name}: infeasible: no command within the scenario's limits meets its terminal conditions "
                f"(HiGHS: {s.message}); {diagnosis()}")
    if s.status == "infeasible":
        return (f"{name}: infeasible: HiGHS found that no command meets the terminal conditions with the actuators "
                f"saturating as logic (HiGHS: {s.message}); {_what_the_lp_says(result, lp, diagnosis)}")
    if s.status == "time_limit" and not is_milp:
        return (f"{name}: the LP was not solved within its time limit of {options.lp_time_limit_s:g} s; raise "
                "solver.lp_time_limit_s in the scenario")
    if s.status in ("time_limit", "work_limit"):
        return (f"{name}: no feasible command found within {_which_limit(result, options)}, and no "
                f"proof that none exists ({_why_no_start(lp, diagnosis)}); raise "
                + ("--work-limit" if result.limit_hit == "work" else "--time-limit"))
    return (f"{name}: HiGHS ended without a solution and without a verdict on feasibility (HiGHS: {s.message}); "
            "this is numerical trouble in HiGHS, not a property of the problem")


def _which_limit(result: FormulationResult, options: SolverOptions) -> str:
    """The limit that stopped a MILP's search, in words: its work limit, or its time limit (the safety cap)."""
    if result.limit_hit == "work":
        return f"the work limit of {result.work_limit} work units"
    cap = " (the safety cap of its work limit)" if result.work_limit is not None else ""
    return f"the time limit of {options.time_limit_s:g} s{cap}"


def _what_the_lp_says(result: FormulationResult, lp: SolveResult | None, diagnosis) -> str:
    """For a MILP proven infeasible: what the LP, saturation as constraints, says of the same conditions."""
    if lp is not None and lp.status == "infeasible":
        return f"with the limits as constraints (the LP), {diagnosis()}"
    if lp is not None and lp.has_solution:
        return ("yet with the limits as constraints (the LP) it is feasible: the saturation logic over blocks of "
                f"{result.transcription.problem.block_samples} samples excludes every such command")
    return "the LP was not solved either"


def _why_no_start(lp: SolveResult | None, diagnosis) -> str:
    """For a MILP without a command at its time limit (highspy): why the heuristic found none."""
    if lp is not None and lp.status == "infeasible":
        return f"the heuristic could not run: it starts from the LP's optimum, and the LP is infeasible: {diagnosis()}"
    if lp is None or not lp.has_solution:
        return "the heuristic could not run: the LP, whose optimum it starts from, has no solution"
    return "neither the heuristic nor HiGHS found one"


def run_optimize(scenario: Scenario, formulations: list[str], out: str | None = None,
                 aircraft_dir: str | None = None, progress: bool = True) -> OptimizeRun:
    """Run the optimize stage on ``scenario``; writes a new run folder.

    Parameters
    ----------
    formulations : list of str
        Names, aliases or sets of :mod:`flightval.formulations` (``constraints``
        always runs first when an MLD formulation is asked for: its optimum starts the MILP).
    out : path, optional
        Folder that collects run folders (``runs/`` by default).

    Raises
    ------
    flightval.interrupt.Interrupted
        Ctrl-C during the trim and linearization, before anything was written.
    """
    from flightval import plots, runfolder

    order = expand(formulations)
    setup = build_problem(scenario, aircraft_dir)
    interrupt.check("during the trim and linearization; nothing was written")
    point, model, problem = setup.trim, setup.model, setup.problem
    options = scenario.solver
    run_dir = runfolder.new_run_dir(out, "optimize")
    runfolder.write_optimize_inputs(run_dir, scenario, point, model, problem, setup.linearization.spec.directory)
    if progress:
        _log(f"run folder {run_dir}")
    run = OptimizeRun(scenario, point, model, problem, {}, run_dir)
    lp = None
    if "constraints" not in order:
        # the MILP starts from the LP's optimum, so it is solved even when not asked for
        lp = solve_formulation(problem, "constraints", dataclasses.replace(options, backend="highspy"),
                               progress=progress)
        run.interrupted = "constraints" if interrupt.requested() else None
    diagnosis = _Diagnosis(problem, scenario, progress)
    histories, guide = {}, None
    for name in order:
        if interrupt.requested():
            run.not_run.append(name)
            continue
        # a later MLD formulation starts from the points of the one before (mld-exact from mld-paper's)
        result = solve_formulation(problem, name, options, lp_result=lp, progress=progress, guide=guide)
        run.interrupted = run.interrupted or (name if interrupt.requested() else None)
        lp = result if name == "constraints" else lp
        if name != "constraints" and result.guide is not None and result.guide.points:
            guide = result.guide
        run.results[name] = result
        error = failure(result, options, lp.solve if lp else None, diagnosis)
        if error:
            run.errors.append(error)
        elif result.solve.has_solution:
            histories[name] = runfolder.write_formulation(run_dir, name, problem, point, result)
    if histories and not run.interrupted_run:  # after Ctrl-C, only what is needed to read the results back
        runfolder.write_figures(run_dir, "optimize", plots.optimize_figures(histories, scenario, point))
    formulations = run.summaries()
    if scenario.refine is not None and histories and not run.interrupted_run:
        from flightval import refine

        run.refinements = refine.refine_run(setup, {n: run.results[n] for n in histories}, run_dir,
                                            _log if progress else None)
        run.not_refined = [name for name in histories if name not in run.refinements]
        stopped = [name for name, r in run.refinements.items() if r.interrupted] + run.not_refined[:1]
        run.interrupted = f"the refinement of {stopped[0]}" if stopped else None
        formulations, histories = refine.with_refined(formulations, list(histories), run.refinements)
    runfolder.write_summary(run_dir, {
        "run_dir": str(run_dir), "versions": runfolder.versions(), "scenario": scenario.to_dict(),
        "trim": point.to_dict(), "formulations": formulations,
        "errors": run.errors,
        "notes": {"objective": f"{scenario.objective.sense} {scenario.objective.state}(tf); JSBSim heading "
                               "is clockwise positive, so minimizing psi is a turn to the left"}},
        solved=histories, interrupted=run.interrupted if run.interrupted_run else None)
    return run
