"""Refining a command on the nonlinear aircraft: fly it, linearize along the flight, solve again, fly again.

docs/design.md, "Refining on the nonlinear aircraft". One iteration for a
formulation's command:

1. fly it in JSBSim (:func:`flightval.validate.fly`), saving JSBSim's full
   state at every sample;
2. linearize the closed loop, all states, at every sample of that flight
   (:func:`flightval.linearize.linearize_along`) and discretize it: a
   time-varying model x_{k+1} = A_k x_k + B_k u_k + c_k whose affine term
   makes zero deviation from the flight land on the flown samples
   (:func:`time_varying_problem`);
3. solve the same formulation on that model, with blocks of one sample,
   inside a trust region |u_k - u_k,flown| <= radius, starting from the
   flown command and its modes (:func:`solve_in_trust_region`);
4. fly the new command. It is accepted only if JSBSim flies it at least as
   well as the best command so far, judged by the scenario's objective (its
   state's final value, in its sense), agrees with its prediction
   (:func:`agreement_tolerance`) and ends within the terminal tolerance
   (:class:`TerminalAllowance`), so refinement can only improve the flown
   objective; the trust region shrinks where flight and prediction disagree,
   down to its smallest radius.

It stops at stationarity (:func:`stationary`): when an iteration at the
smallest radius improves the flown objective by less than
:data:`STATIONARY_TOLERANCE`, or when the time-varying problem's own optimum
is the command refined around; else when its budget (work, the clock a cap)
is spent, after the iterations asked for, or at Ctrl-C. Agreement between
flight and prediction is a condition for accepting a step, not a reason to
stop.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from flightval import interrupt, runfolder
from flightval.actuator_logic import RULE_MARGINS, Limits, Margins
from flightval.budget import Budget
from flightval.formulations import LOGIC_SATURATION
from flightval.formulations import formulation as find_formulation
from flightval.heuristic import pattern_search, simulated_block_modes
from flightval.linearize import TrajectoryLinearization, discrete_matrices, linearize_along
from flightval.objective import Objective
from flightval.options import SolverOptions
from flightval.pipeline import ProblemSetup, problem_from_scenario
from flightval.problem import OptimalControlProblem, TimeVaryingModel
from flightval.results import FormulationResult
from flightval.runfolder import refined_name
from flightval.search import solve_transcription
from flightval.solution_checks import replay_checks
from flightval.solve import SolveResult, solve
from flightval.transcription import Transcription, transcribe
from flightval.trim import TrimPoint
from flightval.units import degrees, file_unit, radians
from flightval.validate import fly

#: How the model along a flight is sampled: zero-order hold, exact for deviations of the linearized
#: dynamics over a held command; forward Euler turns the servo's fast mode (40 rad/s) too fast.
DISCRETIZATION = "zoh"
#: A step is accepted only if its flight agrees with its prediction within this share of the predicted
#: objective (the goal of docs/design.md, "Refining on the nonlinear aircraft": 0.5 %) ...
AGREEMENT_SHARE = 0.005
#: ... or within this, in the objective's unit (deg or deg/s), where that share is smaller (a small objective).
TOLERANCE = 0.1
#: Stationary: an iteration at the smallest trust radius improved the flown objective by less than this
#: (its unit); ``[refine] stationary_tolerance`` in a scenario.
STATIONARY_TOLERANCE = 0.01
#: How far inside the region of its mode the prediction along a flight is put (rad on p~, rad/s on v~):
#: twice the margin delta the exact logic's MILP keeps (flightval.actuator_logic.RULE_MARGINS), so that zero
#: deviation from the flight is a point of that MILP even after the rounding in c_k.
TARGET_MARGINS = Margins(2 * RULE_MARGINS.position, 2 * RULE_MARGINS.rate)
#: Trust region of the first iteration: how far the command may move from the one refined around, rad.
INITIAL_RADIUS_RAD = radians(5.0)
#: Factors by which the trust region shrinks and grows.
SHRINK, GROW = 0.5, 2.0
#: The trust region's smallest radius, rad (three halvings of the first); ``[refine] min_radius_deg``.
MIN_RADIUS_RAD = INITIAL_RADIUS_RAD * SHRINK ** 3
#: |flown - predicted| over the predicted gain: above the first the region shrinks, below the second it may grow.
POOR_AGREEMENT, GOOD_AGREEMENT = 0.5, 0.2
#: At most this share of an iteration's budget for the LP of the modes of the command refined around.
START_SHARE = 0.4
#: Without ``[terminal_tolerance]`` for a state: how much further than the open-loop command's flight
#: a refined command's flight may end from its terminal condition, in the scenario file's unit of the state
#: (deg, deg/s, m/s, m).
TERMINAL_TOLERANCE = 0.1
#: A flown actuator state within this of a limit is at the limit (JSBSim sets it there exactly), rad or rad/s.
AT_LIMIT = 1e-12


def _at(value: np.ndarray, limit: float) -> np.ndarray:
    return np.abs(value - limit) <= AT_LIMIT


def saturated_predictions(taylor: np.ndarray, flown: np.ndarray, limits: Limits,
                          margins: Margins = TARGET_MARGINS) -> tuple[np.ndarray, np.ndarray]:
    """The prediction (p~, v~) of one actuator at every sample whose successor is the flown one, and that successor.

    Parameters
    ----------
    taylor : ndarray
        (N x 2) the unsaturated one-sample prediction (position rad, rate
        rad/s) of the model linearized at each flown sample: how hard the
        command pushes.
    flown : ndarray
        (N x 2) the flown successor (p+, v+) of each sample.
    limits : Limits
        The actuator's limits, in the same coordinates.
    margins : Margins
        How far inside its region each prediction must lie (``position``
        rad, ``rate`` rad/s).

    Returns
    -------
    (ndarray, ndarray)
        The predictions (N x 2): resting on a stop (p+ at a limit, v+ = 0),
        the Taylor prediction pushed at least the margins into the stop;
        else p~ = p+ and, where the rate is at its limit, v~ the Taylor rate
        at least the margin beyond it, otherwise v~ = v+; a free v~ is kept
        the margin inside the rate limits, and p~ the margin below the upper
        limit unless falling, above the lower one unless rising (the moving
        regions of :func:`flightval.actuator_logic.exact_regions`). Each is the point of the
        region whose successor is the flown one (docs/design.md, "The exact
        discrete actuator rule") nearest the Taylor prediction, up to the
        margins. Then their successors by the exact rule (N x 2): the flown
        ones, but where the flight passed within the margins of a limit
        without reaching it, which move onto the margin's edge.
    """
    p_hat, v_hat = taylor[:, 0], taylor[:, 1]
    p_next, v_next = flown[:, 0], flown[:, 1]
    mp, mv = margins.position, margins.rate
    lo, hi = limits.position_min, limits.position_max
    resting = np.abs(v_next) <= AT_LIMIT
    upper, lower = resting & _at(p_next, hi), resting & _at(p_next, lo)
    on_stop = upper | lower
    free = np.clip(v_next, limits.rate_min + mv, limits.rate_max - mv)
    v_pred = np.where(_at(v_next, limits.rate_max), np.maximum(v_hat, limits.rate_max + mv),
                      np.where(_at(v_next, limits.rate_min), np.minimum(v_hat, limits.rate_min - mv), free))
    v_pred = np.where(upper, np.maximum(v_hat, mv), np.where(lower, np.minimum(v_hat, -mv), v_pred))
    # moving: rising (v~ >= m) may reach the lower limit and falling the upper one, otherwise m inside both
    rising, falling = v_pred >= mv, v_pred <= -mv
    moving = np.clip(p_next, np.where(rising, lo, lo + mp), np.where(falling, hi, hi - mp))
    p_pred = np.where(upper, np.maximum(p_hat, hi + mp), np.where(lower, np.minimum(p_hat, lo - mp), moving))
    successor = np.column_stack([np.where(on_stop, p_next, p_pred),
                                 np.where(on_stop, 0.0, np.clip(v_pred, limits.rate_min, limits.rate_max))])
    return np.column_stack([p_pred, v_pred]), successor


def time_varying_problem(template: OptimalControlProblem, flight: TrajectoryLinearization, trim: TrimPoint,
                         logic: set[str],
                         discretization: str = DISCRETIZATION) -> tuple[OptimalControlProblem, np.ndarray]:
    """The problem ``template`` on the model linearized along ``flight``; and the flight, in its coordinates.

    Coordinates stay deviations from the trim, so limits, terminal values
    and the objective keep their meaning; the initial state is the flight's
    first sample. Each (A_k, B_k) is discretized as ``template``'s model was,
    and the affine term c_k = target_k - A_k x_k - B_k u_k puts the
    prediction at zero deviation on the flown successor x_{k+1}; for an
    actuator whose saturation is logic (``logic`` names them) the target is
    :func:`saturated_predictions`, so the logic maps it onto the flown
    sample while the prediction still says how far the command pushes
    beyond a limit. JSBSim's 1 kHz servo and the 0.02 s discrete rule then
    agree on the flown samples, and the difference of their dynamics is in
    c_k only.

    Returns
    -------
    (OptimalControlProblem, ndarray)
        The problem, and the flight in it (N+1 x n, deviations from the
        trim), which it reproduces at zero deviation: the flown states, but
        where a logic actuator passed within the margins of a limit without
        reaching it (moved onto the margin's edge, :func:`saturated_predictions`).
    """
    model = template.model
    if flight.state_names != model.state_names:
        raise ValueError("the flight was linearized on other states than the problem's model has")
    x = flight.x - np.array([trim.value(s.name) for s in model.states])
    u = flight.u - np.array([trim.value(s.name) for s in model.inputs])
    N, n, m = flight.B.shape
    if N != template.samples:
        raise ValueError(f"the flight has {N} samples, the problem {template.samples}")
    A, B, taylor_offset = np.empty((N, n, n)), np.empty((N, n, m)), np.empty((N, n))
    for k in range(N):
        # the continuous Taylor model's affine part, discretized as a held input beside u
        affine = flight.f[k] - flight.A[k] @ x[k] - flight.B[k] @ u[k]
        A[k], held = discrete_matrices(flight.A[k], np.column_stack([flight.B[k], affine]), template.dt_s,
                                       discretization)
        B[k], taylor_offset[k] = held[:, :m], held[:, m]
    taylor = np.einsum("kij,kj->ki", A, x[:-1]) + np.einsum("kij,kj->ki", B, u) + taylor_offset
    target, reference = x[1:].copy(), x.copy()
    for a in template.simulated_actuators():
        if a.name in logic:
            columns = [a.position_index, a.rate_index]
            target[:, columns], reference[1:, columns] = saturated_predictions(taylor[:, columns], x[1:, columns],
                                                                               a.limits)
    linear = np.einsum("kij,kj->ki", A, reference[:-1]) + np.einsum("kij,kj->ki", B, u)
    initial = {s.name: float(value) for s, value in zip(model.states, x[0]) if value != 0.0}
    problem = dataclasses.replace(template, time_varying=TimeVaryingModel(A, B, target - linear),
                                  initial_state=initial)
    return problem, reference


def terminal_within(tr: Transcription, bands: dict[str, tuple[float, float]]) -> Transcription:
    """A copy of ``tr`` whose terminal states may end within ``bands`` of their targets, not exactly on them:
    state -> (lower, upper) offset from its target (SI).

    The flights refined end where JSBSim took them, not at the terminal
    values (the reference's linear optimum flies to p(tf) = -4.4 deg/s), and
    the model along a flight errs at the end of a step by about what it
    erred by at the end of the last one. So a refined command's prediction
    is held in a band about the target shifted by that error
    (:meth:`TerminalAllowance.predicted`), so that what it predicts plus what
    the model gets wrong lands within the tolerance; where the flight
    refined around ends outside that band, the band is widened to it
    (:func:`solve_in_trust_region`), so that zero deviation stays a point.
    """
    lower, upper = tr.col_lower.copy(), tr.col_upper.copy()
    for state, column in _terminal_columns(tr).items():
        low, high = bands[state]
        lower[column], upper[column] = tr.problem.terminal[state] + low, tr.problem.terminal[state] + high
    return dataclasses.replace(tr, col_lower=lower, col_upper=upper)


def _terminal_columns(tr: Transcription) -> dict[str, int]:
    """The column of each terminal state's final value in ``tr``."""
    problem = tr.problem
    return {state: int(tr.x_index[problem.samples, problem.model.state_index(state)]) for state in problem.terminal}


@dataclass(frozen=True)
class TerminalAllowance:
    """How far from each terminal condition a refined command may end (SI), in flight and in prediction.

    ``tolerance`` holds, per terminal state, the most a flight may miss it by:
    the scenario's ``[terminal_tolerance]``, or for a state it leaves
    out, the open-loop flight's miss plus :data:`TERMINAL_TOLERANCE` (in the
    scenario file's unit of the state). A flight is within it, or, while the
    best command so far is not, no further outside than that one
    (:meth:`flown`). A prediction is held :meth:`predicted` inside it, by the
    terminal error the model made on its last step. ``units`` is each state's
    SI unit.
    """

    tolerance: dict[str, float]
    units: dict[str, str]

    @classmethod
    def of(cls, stated: dict[str, float] | None, open_loop: dict[str, float], units: dict[str, str]):
        """The allowance of a scenario's ``stated`` tolerances (SI; None: none) about the open-loop flight that
        missed each terminal condition by ``open_loop`` (SI)."""
        stated = stated or {}
        return cls({state: stated[state] if state in stated else
                    abs(error) + TERMINAL_TOLERANCE / file_unit(units[state])[1]
                    for state, error in open_loop.items()}, units)

    def flown(self, state: str, best_flown: dict[str, float]) -> float:
        """The most a flight may miss the terminal condition of ``state`` by (SI), refined around a flight
        that missed it by ``best_flown[state]``: the tolerance, or that flight's miss where larger."""
        return max(self.tolerance[state], abs(best_flown[state]))

    def predicted(self, model_error: dict[str, float]) -> dict[str, tuple[float, float]]:
        """Where a prediction may end about each terminal condition: (lower, upper) offsets from its target
        (SI). With ``model_error``, the flown minus the predicted end the model made on its last step (SI), the
        band is centred on minus that error, so that prediction plus error lands on the target, and reaches
        the tolerance less twice that error to either side, at least half the tolerance: the optimum rides the
        band's edge, and the next step errs differently from the last. Without an estimate, half the
        tolerance to either side of the target."""
        bands = {}
        for state, tolerance in self.tolerance.items():
            error = model_error.get(state)
            half_width = 0.5 * tolerance if error is None else max(tolerance - 2.0 * abs(error), 0.5 * tolerance)
            center = 0.0 if error is None else -error
            bands[state] = (center - half_width, center + half_width)
        return bands

    def within(self, flown_errors: dict[str, float]) -> bool:
        """Whether a flight that missed each terminal condition by ``flown_errors`` (SI) is within the tolerance."""
        return all(abs(error) <= self.tolerance[state] for state, error in flown_errors.items())

    def violation(self, flown_errors: dict[str, float], best_flown: dict[str, float]) -> str | None:
        """Which terminal condition a flight missed by more than allowed (:meth:`flown`), in one phrase; None
        if none."""
        for state, error in flown_errors.items():
            if abs(error) > self.flown(state, best_flown):
                suffix, factor = file_unit(self.units[state])
                return (f"ends {abs(error) * factor:.3g} {suffix.replace('_', '/')} from its terminal {state}, "
                        f"more than {self.flown(state, best_flown) * factor:.3g}")
        return None

    def to_dict(self) -> dict[str, float]:
        """The tolerance per terminal state, ``<state>_tf_tolerance_<unit>`` in the scenario file's unit."""
        return {f"{state}_tf_tolerance_{file_unit(self.units[state])[0]}": value * file_unit(self.units[state])[1]
                for state, value in self.tolerance.items()}


def _ends_within(tr: Transcription, ended: dict[str, float]) -> bool:
    """Whether ``tr``'s terminal bounds hold a flight that ended ``ended`` (SI) from each terminal condition."""
    return all(tr.col_lower[column] <= tr.problem.terminal[state] + ended[state] <= tr.col_upper[column]
               for state, column in _terminal_columns(tr).items())


def terminal_error(problem: OptimalControlProblem, states: np.ndarray) -> dict[str, float]:
    """Each terminal state's final value minus its target (SI) along ``states`` ((N+1) x n)."""
    return {state: float(states[-1, problem.model.state_index(state)] - value)
            for state, value in problem.terminal.items()}


def trust_region(tr: Transcription, center: np.ndarray, radius_rad: float) -> Transcription:
    """A copy of ``tr`` whose command keeps |u_k - center_k| <= ``radius_rad`` (and its own bounds)."""
    lower, upper = tr.col_lower.copy(), tr.col_upper.copy()
    lower[tr.u_index] = np.maximum(lower[tr.u_index], center - radius_rad)
    upper[tr.u_index] = np.minimum(upper[tr.u_index], center + radius_rad)
    return dataclasses.replace(tr, col_lower=lower, col_upper=upper)


def solve_in_trust_region(problem: OptimalControlProblem, formulation: str, center: np.ndarray, radius_rad: float,
                          allowances: list[dict[str, tuple[float, float]]], options: SolverOptions, budget: Budget,
                          log=None, warm_lps: bool = True) -> tuple[Transcription, SolveResult]:
    """``formulation`` of ``problem`` solved with its command within ``radius_rad`` of ``center`` (rad, deviations).

    The terminal states may end within the first of ``allowances`` (state ->
    band about its target, SI, :func:`terminal_within`) that has a point: the next one is tried
    where the LP of ``center``'s own modes (for an LP, the problem itself)
    has none, so the last should hold where the flight refined around ended,
    which makes ``center`` with its own modes a point of the problem. An LP is
    solved by HiGHS. A MILP first solves the LP of those modes (every binary
    fixed to the mode the exact rule gives ``center`` at each sample; at most
    :data:`START_SHARE` of ``budget``), then the pattern search runs from that
    LP's command with the rest (:func:`flightval.heuristic.pattern_search`), and
    the better of the two is the answer, status ``"heuristic"``. HiGHS's
    branch and bound is not run: on the reference's one-sample-block MILP its
    root node alone ran for minutes, bounded by nothing but the clock, where
    the search had found its point in about 5000 work units (README,
    "Refine"). ``log`` gets the pattern search's lines; ``warm_lps`` is the
    pattern search's (:func:`flightval.heuristic.pattern_search`).
    """
    region = trust_region(transcribe(problem, formulation, encoding=options.encoding), center, radius_rad)
    for number, allowed in enumerate(allowances, start=1):
        tr, last = terminal_within(region, allowed), number == len(allowances)
        if not tr.integer.any():
            found = solve_transcription(tr, options, budget if last else budget.phase("terminal", share=0.5))
            if found.solve.has_solution or last:
                return tr, found.solve
            continue
        own_modes = tr.fixed_modes(simulated_block_modes(tr, center, mixed="complement"))
        start = solve(dataclasses.replace(own_modes, integer=np.zeros_like(tr.integer)), "highspy", options,
                      budget=budget.phase("modes of the command refined around", share=START_SHARE))
        if start.has_solution or last:
            return tr, _searched_from(tr, start, center, options, budget, log, warm_lps)
    raise ValueError("solve_in_trust_region needs at least one terminal allowance")


def _searched_from(tr: Transcription, start: SolveResult, center: np.ndarray, options: SolverOptions,
                   budget: Budget, log, warm_lps: bool) -> SolveResult:
    """The better of ``start`` (the LP of the modes refined around) and the pattern search's best from its
    command (without a point of that LP, from ``center``), status ``"heuristic"``; ``start`` where neither has
    a point."""
    command = tr.unpack(start.z)[1] if start.has_solution else center
    found = pattern_search(tr, command, budget, options=options, log=log, amplifications=(1.0,), warm_lps=warm_lps)
    candidates = [r for r in (found.best, start) if r is not None and r.has_solution]
    if not candidates:
        return start
    best = min(candidates, key=lambda result: result.objective)
    return dataclasses.replace(best, status="heuristic", work=budget.work_spent() - budget.work_started)


# --- the iterations ------------------------------------------------------------


@dataclass
class Iteration:
    """One iteration: the command tried, what its model predicted and what JSBSim flew.

    The heading changes at tf are in rad; ``predicted_objective`` and
    ``flown_objective`` are the objective's state at tf as the CSVs hold it,
    in the objective's unit (:attr:`flightval.objective.Objective.unit`).
    Iteration 0 is the open-loop command, the linear optimum, predicted by
    the trim's model. ``radius_rad`` is the trust region the command was
    solved in and ``step_rad`` its largest change from the command refined
    around; ``accepted`` says whether it became the best, ``improvement`` by
    how much its flight bettered the best one before it (the objective's
    unit; negative: worse), ``predicted_improvement`` by how much its
    prediction did, ``held_center`` whether the problem it was solved on held
    the command refined around (its terminal band held where that flight
    ended), and ``restored`` that it was accepted for ending
    within the terminal tolerance where that one did not. ``work`` is the
    work units its solve spent. A solve without a command leaves
    ``command_rad``, the headings and the objective None.
    """

    number: int
    radius_rad: float | None
    status: str
    command_rad: np.ndarray | None
    predicted_psi_tf_rad: float | None
    flown_psi_tf_rad: float | None = None
    accepted: bool = False
    step_rad: float | None = None
    predicted_terminal_error: dict = field(default_factory=dict)
    flown_terminal_error: dict = field(default_factory=dict)
    diverged: str | None = None
    rejected: str | None = None   # why it was not accepted (None: accepted, or never flown)
    time_s: float = 0.0
    predicted_objective: float | None = None
    flown_objective: float | None = None
    improvement: float | None = None
    restored: bool = False
    work: int | None = None
    predicted_improvement: float | None = None
    held_center: bool = False

    @property
    def disagreement_rad(self) -> float | None:
        """|flown - predicted| heading change at tf, rad (None without both)."""
        if self.predicted_psi_tf_rad is None or self.flown_psi_tf_rad is None:
            return None
        return abs(self.flown_psi_tf_rad - self.predicted_psi_tf_rad)

    @property
    def disagreement(self) -> float | None:
        """|flown - predicted| objective at tf, in its unit (None without both): what agreement is judged by."""
        if self.predicted_objective is None or self.flown_objective is None:
            return None
        return abs(self.flown_objective - self.predicted_objective)

    @property
    def agreement_tolerance(self) -> float | None:
        """The disagreement a step may show and be accepted (:func:`agreement_tolerance`; None unpredicted)."""
        return None if self.predicted_objective is None else agreement_tolerance(self.predicted_objective)

    @property
    def no_step(self) -> bool:
        """Whether the solve ended on the command refined around (moved no sample by more than NO_STEP_RAD)."""
        return self.step_rad is not None and self.step_rad <= NO_STEP_RAD

    def to_dict(self) -> dict:
        """The iteration for summary.json (degrees; the objective in its unit; the command is in the CSV files)."""
        deg = _degrees_or_none
        return {"iteration": self.number, "status": self.status, "radius_deg": deg(self.radius_rad),
                "psi_tf_predicted_deg": deg(self.predicted_psi_tf_rad), "psi_tf_flown_deg": deg(self.flown_psi_tf_rad),
                "difference_deg": deg(self.disagreement_rad), "objective_predicted": self.predicted_objective,
                "objective_flown": self.flown_objective, "objective_difference": self.disagreement,
                "agreement_tolerance": self.agreement_tolerance, "improvement": self.improvement,
                "predicted_improvement": self.predicted_improvement, "held_center": self.held_center,
                "accepted": self.accepted, "restored": self.restored,
                "step_deg": deg(self.step_rad), "rejected": self.rejected,
                "predicted_terminal_error": self.predicted_terminal_error,
                "flown_terminal_error": self.flown_terminal_error, "diverged": self.diverged, "time_s": self.time_s,
                "work": self.work}


def agreement_tolerance(predicted_objective: float) -> float:
    """How far a step's flight may end from its predicted objective and be accepted, in the objective's unit:
    :data:`AGREEMENT_SHARE` of the prediction, at least :data:`TOLERANCE`."""
    return max(TOLERANCE, AGREEMENT_SHARE * abs(predicted_objective))


def _degrees_or_none(value: float | None) -> float | None:
    return None if value is None else degrees(value)


#: Why a refinement stopped (:attr:`Refinement.stopped_by`).
STOPS = ("stationary", "work", "time", "iterations", "interrupted", "not flown")


@dataclass
class Refinement:
    """A formulation's command refined: every iteration, which one is kept and why it stopped.

    ``kept`` indexes ``iterations``: the best flown command (0, the open
    loop, when no refined command flew better). ``stopped_by`` is one of
    :data:`STOPS`: at stationarity (:func:`stationary`), its budget spent
    (work, or the clock's cap), the iterations asked for run, Ctrl-C, or the
    open-loop command could not be flown. ``result`` is the kept refined
    command as a formulation result on the model it was solved on
    (``problem``), None when the open loop is kept. ``message`` says in one
    line how it ended. ``allowance`` is the terminal tolerance it judged by.
    """

    formulation: str
    objective: Objective
    iterations: list[Iteration]
    kept: int
    stopped_by: str
    result: FormulationResult | None = None
    problem: OptimalControlProblem | None = None
    message: str | None = None
    time_s: float = 0.0
    stationary_tolerance: float = STATIONARY_TOLERANCE
    min_radius_rad: float = MIN_RADIUS_RAD
    allowance: TerminalAllowance | None = None
    work: int | None = None

    @property
    def best(self) -> Iteration:
        return self.iterations[self.kept]

    @property
    def converged(self) -> bool:
        """Whether it stopped at stationarity."""
        return self.stopped_by == "stationary"

    @property
    def interrupted(self) -> bool:
        """Whether Ctrl-C ended it: the iterations are the ones done before (:mod:`flightval.interrupt`)."""
        return self.stopped_by == "interrupted"

    def summary(self) -> dict:
        """For summary.json and ``--json`` (degrees; ``objective_*``, ``improvement`` and the tolerances in
        ``objective_unit``): the kept command's prediction and flight, how it stopped, every iteration."""
        best, final = self.best, self.iterations[-1]
        allowance = self.allowance
        return {"psi_tf_refined_deg": _degrees_or_none(best.predicted_psi_tf_rad),
                "psi_tf_refined_nonlinear_deg": _degrees_or_none(best.flown_psi_tf_rad),
                **self.objective.summary_keys(), "objective_refined": best.predicted_objective,
                "objective_refined_nonlinear": best.flown_objective,
                "refine_iterations": len(self.iterations) - 1, "kept_iteration": self.kept,
                "refine_converged": self.converged, "refine_stopped_by": self.stopped_by,
                "refine_message": self.message, "refine_interrupted": self.interrupted, "time_s": self.time_s,
                "work": self.work, "stationary_tolerance": self.stationary_tolerance,
                "min_radius_deg": degrees(self.min_radius_rad), "agreement_share": AGREEMENT_SHARE,
                "tolerance": TOLERANCE,
                "last_improvement": best.improvement if self.kept else None,
                "last_improvement_radius_deg": _degrees_or_none(best.radius_rad),
                "final_improvement": final.improvement if final.number else None,
                "final_radius_deg": _degrees_or_none(final.radius_rad),
                "terminal_tolerance": None if allowance is None else allowance.to_dict(),
                "kept_within_terminal_tolerance": (None if allowance is None or best.flown_objective is None
                                                   else allowance.within(best.flown_terminal_error)),
                "iterations": [iteration.to_dict() for iteration in self.iterations]}


def refine_template(setup: ProblemSetup) -> OptimalControlProblem:
    """The scenario's problem on the full closed-loop model (every state, longitudinal ones too), modes per sample.

    The flown trajectory changes mode at any sample, not at the ends of the
    scenario's binary blocks, so blocks of one sample are what keeps it a
    point of the MILP.
    """
    problem = problem_from_scenario(setup.scenario, setup.model, setup.trim, setup.linearization.spec)
    return dataclasses.replace(problem, block_samples=1)


def logic_actuators(template: OptimalControlProblem, formulation: str) -> set[str]:
    """The actuators whose saturation ``formulation`` states as logic (none for the LP)."""
    if find_formulation(formulation).logic is None:
        return set()
    return {a.name for a in template.actuators if a.saturation == LOGIC_SATURATION}


class _Refiner:
    """One formulation's refinement under way: the scenario's pieces, its budget and the model of the best flight."""

    def __init__(self, setup: ProblemSetup, template: OptimalControlProblem, formulation: str, log=None):
        self.setup, self.template, self.formulation, self.log = setup, template, formulation, log
        scenario = setup.scenario
        self.objective = scenario.objective
        self.budget = Budget(scenario.refine_time_limit_s, work_limit=scenario.refine_work_limit)
        settings = scenario.refine
        self.stationary_tolerance = (STATIONARY_TOLERANCE if settings.stationary_tolerance is None
                                     else settings.stationary_tolerance)
        self.min_radius_rad = MIN_RADIUS_RAD if settings.min_radius_rad is None else settings.min_radius_rad
        # the LPs of these problems are solved cold a few times each: the interior point is the quicker
        self.options = scenario.solver.with_interior_point()
        self.offset = setup.trim.value(template.control)
        self.logic = logic_actuators(template, formulation)
        self.units = {state: template.model.states[template.model.state_index(state)].unit
                      for state in template.terminal}
        self.allowance: TerminalAllowance | None = None  # set once the open loop has flown
        self.model_error: dict[str, float] | None = None  # the last step's terminal error, flown - predicted (SI)
        self.flight = None       # the best command's flight, with JSBSim's state at every sample
        self.model = None        # (problem, flown states) linearized along self.flight, made when needed
        # the pattern search's lines, named as the search's are (its own lines carry no formulation, no clock)
        self.heuristic_log = (lambda line: log(f"  [{formulation}] refine heuristic {line} after "
                                               f"{self.budget.elapsed_s():.1f} s")) if log else None

    def fly(self, iteration: Iteration):
        """Fly ``iteration``'s command and fill in its flight (heading change, objective, terminal errors); the
        replay."""
        setup = self.setup
        replay = fly(setup.linearization.sim, setup.trim, setup.scenario, iteration.command_rad, save_states=True)
        iteration.diverged = replay.diverged
        if replay.status == "ok":  # neither diverged nor cut short by Ctrl-C
            iteration.flown_psi_tf_rad = float(replay.heading_change_rad[-1])
            iteration.flown_objective = self.objective.final_value(replay.signals)
            iteration.flown_terminal_error = {state: float(replay.signals[state][-1] - value)
                                              for state, value in setup.scenario.terminal.items()}
        return replay

    def judge(self, iteration: Iteration, best: Iteration) -> None:
        """Accept ``iteration`` if it flew the objective at least as well as ``best`` (or brought the terminal
        conditions within their tolerance where ``best`` was not), ends within the terminal allowance and
        agrees with its prediction (:func:`agreement_tolerance`); else say why."""
        unit = self.objective.displayed_unit
        iteration.predicted_improvement = self.objective.sign * (best.flown_objective - iteration.predicted_objective)
        if iteration.no_step:
            # the solve ended on the command it started from: its prediction is that very flight, so it
            # "agrees" without being refined at all
            iteration.rejected = ("the time-varying problem's optimum is the command refined around"
                                  if iteration.status == "optimal" else
                                  f"no other command found within the iteration's {self._currency()}")
        elif iteration.flown_objective is None:
            iteration.rejected = f"left the envelope {iteration.diverged}"
        else:
            iteration.improvement = self.objective.sign * (best.flown_objective - iteration.flown_objective)
            allowance, ended = self.allowance, iteration.flown_terminal_error
            iteration.restored = not allowance.within(best.flown_terminal_error) and allowance.within(ended)
            if iteration.improvement < 0.0 and not iteration.restored:
                side = "above" if self.objective.sign > 0 else "below"
                iteration.rejected = f"flew {self.objective.state}(tf) {side} iteration {best.number}'s"
            elif (violation := allowance.violation(ended, best.flown_terminal_error)) is not None:
                iteration.rejected = violation
            elif iteration.disagreement > iteration.agreement_tolerance:
                iteration.rejected = (f"flew {iteration.disagreement:.3g} {unit} from its prediction, more than "
                                      f"{iteration.agreement_tolerance:.3g}")
        iteration.accepted = iteration.rejected is None

    def _currency(self) -> str:
        return "work" if self.budget.in_work else "time"

    def linearized(self) -> tuple[OptimalControlProblem, np.ndarray]:
        """The problem on the model linearized along the best command's flight (made once per best command)."""
        if self.model is None:
            flight = linearize_along(self.setup.linearization.sim, self.flight.saved_states)
            self.model = time_varying_problem(self.template, flight, self.setup.trim, self.logic)
        return self.model

    def allowances(self, best: Iteration) -> list[dict[str, tuple[float, float]]]:
        """The terminal bands of a step around ``best`` (SI offsets from the targets), tightest first:
        :meth:`TerminalAllowance.predicted` with the terminal error of the last step flown, then, where
        ``best`` itself ends outside it, widened to where ``best`` ends."""
        tight = self.allowance.predicted(self.model_error or {})
        ended = best.flown_terminal_error
        relaxed = {state: (min(low, ended[state]), max(high, ended[state])) for state, (low, high) in tight.items()}
        return [tight] if relaxed == tight else [tight, relaxed]

    def solve(self, number: int, best: Iteration, radius_rad: float, budget: Budget):
        """Iteration ``number``'s command, refined around ``best`` within ``radius_rad``: (Iteration, result or
        None)."""
        problem, _ = self.linearized()
        # every pattern LP cold, by interior point: on the model along the flight (every A_k full, the
        # matrix's coefficients 1e-9 to 1e2) HiGHS's warm dual simplex stalled on 6 of 21 pattern LPs of one
        # iteration of tests/scenarios/refine_short.toml, each until its 16 to 24 s cap, where interior point
        # solved each in 0.4 to 0.9 s and 900 to 1100 work units, as many as a warm LP that did not stall.
        # Re-planning's plans keep them warm: on their coarser grid none stalled, and cold they took 1.2 to 1.4
        # times as long (median, benchmarks/replan.py)
        tr, solved = solve_in_trust_region(problem, self.formulation, best.command_rad - self.offset, radius_rad,
                                           self.allowances(best), self.options, budget,
                                           self.heuristic_log, warm_lps=False)
        work = budget.work_spent() - budget.work_started if budget.in_work else None
        if not solved.has_solution:
            return Iteration(number, radius_rad, solved.status, None, None, work=work), None
        result = FormulationResult(refined_name(self.formulation), tr, solved,
                                   np.arange(problem.samples + 1) * problem.dt_s)
        result.states, result.control, result.modes = tr.unpack(solved.z)
        result.simulated_states, result.checks = replay_checks(problem, result)
        result.total_time_s = budget.spent_s()  # this iteration's, from its linearization to its command
        command = result.control + self.offset
        iteration = Iteration(number, radius_rad, solved.status, command,
                              float(result.states[-1, problem.model.state_index("psi")]),
                              step_rad=float(np.max(np.abs(command - best.command_rad))),
                              predicted_terminal_error=terminal_error(problem, result.states),
                              predicted_objective=result.objective_tf(), work=work,
                              held_center=_ends_within(tr, best.flown_terminal_error))
        return iteration, result

    def iterate(self, number: int, best: Iteration, radius_rad: float, budget: Budget):
        """Iteration ``number``: solved around ``best``, flown and judged; (Iteration, result, replay), the
        result and replay None where no command was found. None when Ctrl-C cut the solve or the flight short."""
        try:
            iteration, candidate = self.solve(number, best, radius_rad, budget)
        except interrupt.Interrupted:  # while linearizing along the flight
            return None
        replay = self.fly(iteration) if candidate is not None else None
        if interrupt.requested():
            return None
        if candidate is not None:
            self.judge(iteration, best)
            if iteration.flown_objective is not None and not iteration.no_step:
                self.model_error = {state: iteration.flown_terminal_error[state] - predicted
                                    for state, predicted in iteration.predicted_terminal_error.items()}
        iteration.time_s = self.budget.elapsed_s()
        return iteration, candidate, replay


#: A refined command that moves no sample by more than this (rad) is the command it was refined around.
NO_STEP_RAD = 1e-9


def stationary(iteration: Iteration, min_radius_rad: float, tolerance: float) -> bool:
    """Whether refinement stops at ``iteration`` (``tolerance`` in the objective's unit).

    Either the time-varying problem's optimum within the trust region, proven
    (the solve ended optimal on a problem that held the command refined
    around: its terminal band held where that flight ended), betters the best flight by less than
    ``tolerance`` in prediction and the flight does not better it by as much:
    no step the model knows of is worth flying, and none in a smaller region
    either (the command refined around as its optimum is the extreme case); or
    the iteration was solved at the smallest radius ``min_radius_rad`` and
    bettered the flown objective by less than ``tolerance`` (a rejected one by
    nothing). An iteration that brought the terminal conditions within their
    tolerance is progress, whatever it cost.
    """
    if iteration.restored:
        return False
    improved = iteration.accepted and iteration.improvement >= tolerance
    proven = (iteration.status == "optimal" and iteration.held_center and iteration.predicted_improvement is not None
              and iteration.predicted_improvement < tolerance)
    return not improved and (proven or at_smallest_radius(iteration, min_radius_rad))


def at_smallest_radius(iteration: Iteration, min_radius_rad: float) -> bool:
    """Whether ``iteration`` was solved at the trust region's smallest radius ``min_radius_rad`` (rad)."""
    return iteration.radius_rad is not None and iteration.radius_rad <= min_radius_rad * (1.0 + 1e-9)


def next_radius(radius_rad: float, iteration: Iteration, best: Iteration, widest_rad: float,
                smallest_rad: float = MIN_RADIUS_RAD) -> float:
    """The trust region after ``iteration``, refined around ``best``, within [``smallest_rad``, ``widest_rad``].

    The flown objective's gain over ``best`` against the predicted gain: where they
    differ by more than :data:`POOR_AGREEMENT` of the predicted gain (or the
    flight was rejected, or the solve found no command) the model is not to be
    trusted that far and the region shrinks; where they agree to within
    :data:`GOOD_AGREEMENT` of it and the step used the whole region, it grows.
    A disagreement within :data:`TOLERANCE` never shrinks it.
    """
    if iteration.command_rad is None or not iteration.accepted:
        return max(radius_rad * SHRINK, smallest_rad)
    predicted_gain = abs(best.flown_objective - iteration.predicted_objective)
    relative = iteration.disagreement / max(predicted_gain, TOLERANCE)
    if relative > POOR_AGREEMENT and iteration.disagreement > TOLERANCE:
        return max(radius_rad * SHRINK, smallest_rad)
    if relative < GOOD_AGREEMENT and iteration.step_rad >= 0.9 * radius_rad:
        return min(radius_rad * GROW, widest_rad)
    return radius_rad


def refine_formulation(setup: ProblemSetup, result: FormulationResult, template: OptimalControlProblem | None = None,
                       log=None) -> Refinement:
    """Refine ``result``'s command on the nonlinear aircraft as the scenario's ``[refine]`` says (module docstring).

    Parameters
    ----------
    setup : ProblemSetup
        The scenario, trim, models and JSBSim instance of the optimize run.
    result : FormulationResult
        A solved formulation of the lateral problem: its command is iteration 0.
    template : OptimalControlProblem, optional
        :func:`refine_template` of ``setup``, when already made.
    log : callable, optional
        Gets one line per iteration.

    Returns
    -------
    Refinement
        Every iteration; the kept command is the best flown one. After
        Ctrl-C (:mod:`flightval.interrupt`) the iterations done before it,
        the one under way dropped, marked ``interrupted``.
    """
    name = result.name
    refiner = _Refiner(setup, template or refine_template(setup), name, log)
    open_loop = Iteration(0, None, "open loop", result.control + refiner.offset, radians(result.psi_tf_deg),
                          accepted=True, predicted_terminal_error=dict(result.checks["terminal_error"]),
                          predicted_objective=result.objective_tf())
    refiner.flight = refiner.fly(open_loop)
    if refiner.flight.interrupted or open_loop.flown_objective is None:
        interrupted = refiner.flight.interrupted
        why = (f"{interrupt.cause()} during the flight of its open-loop command" if interrupted else
               f"its open-loop command leaves the envelope in JSBSim {open_loop.diverged}")
        return Refinement(name, refiner.objective, [open_loop], 0, "interrupted" if interrupted else "not flown",
                          message=f"{name}: not refined: {why}", time_s=refiner.budget.elapsed_s())
    refiner.allowance = TerminalAllowance.of(setup.scenario.terminal_tolerance, open_loop.flown_terminal_error,
                                             refiner.units)
    return _iterated(refiner, open_loop, setup.scenario.refine.iterations)


def _iterated(refiner: _Refiner, open_loop: Iteration, asked: int) -> Refinement:
    """The iterations of ``refiner`` from ``open_loop`` (flown: ``refiner.flight``), up to ``asked`` of them,
    each with an equal share of what is left of its budget, until :func:`stationary`, the budget is spent or
    Ctrl-C comes; the refinement they make."""
    name, iterations, budget = refiner.formulation, [open_loop], refiner.budget
    kept, kept_result, kept_problem, stopped_by = 0, None, None, "iterations"
    radius, widest = INITIAL_RADIUS_RAD, float(np.diff(refiner.template.control_bounds)[0])
    for number in range(1, asked + 1):
        if budget.exhausted:  # out of work or time, or Ctrl-C
            stopped_by = "interrupted" if interrupt.requested() else budget.limit_hit or refiner._currency()
            break
        best = iterations[kept]
        done = refiner.iterate(number, best, radius,
                               budget.phase(f"iteration {number}", share=1.0 / (asked - number + 1)))
        if done is None:  # Ctrl-C cut it short: not an iteration done
            stopped_by = "interrupted"
            break
        iteration, candidate, replay = done
        iterations.append(iteration)
        if refiner.log:
            refiner.log(f"  [{name}] refine {_iteration_line(iteration)}")
        if iteration.accepted:
            kept, kept_result, kept_problem = number, candidate, refiner.model[0]
            refiner.flight, refiner.model = replay, None
        if stationary(iteration, refiner.min_radius_rad, refiner.stationary_tolerance):
            stopped_by = "stationary"
            break
        radius = next_radius(radius, iteration, best, widest, refiner.min_radius_rad)
    refinement = Refinement(name, refiner.objective, iterations, kept, stopped_by, kept_result, kept_problem,
                            time_s=budget.elapsed_s(), stationary_tolerance=refiner.stationary_tolerance,
                            min_radius_rad=refiner.min_radius_rad, allowance=refiner.allowance,
                            work=budget.work_spent() if budget.in_work else None)
    refinement.message = _ending(refinement)
    return refinement


def _iteration_line(iteration: Iteration) -> str:
    """Iteration k: radius (deg), predicted and flown objective (its unit), accepted or not."""
    deg = _degrees_or_none
    if iteration.command_rad is None:
        return f"{iteration.number}: no command ({iteration.status}) within {deg(iteration.radius_rad):.3g} deg"
    flown = "diverged" if iteration.flown_objective is None else f"flew {iteration.flown_objective:.3f}"
    radius = "" if iteration.radius_rad is None else f" within {deg(iteration.radius_rad):.3g} deg"
    verdict = "accepted" if iteration.accepted else f"rejected ({iteration.rejected})"
    return f"{iteration.number}{radius}: predicted {iteration.predicted_objective:.3f}, {flown}, {verdict}"


def _stationary_evidence(refinement: Refinement) -> str:
    """Why the last iteration of ``refinement`` made it stationary (:func:`stationary`), in one phrase."""
    final, objective = refinement.iterations[-1], refinement.objective
    gained = f"{max(final.improvement, 0.0) if final.accepted else 0.0:.3g} {objective.displayed_unit}"
    tolerance = f"less than {refinement.stationary_tolerance:g}"
    if final.no_step and final.status == "optimal":
        return f"iteration {final.number}'s time-varying problem has the command refined around as its optimum"
    if at_smallest_radius(final, refinement.min_radius_rad):
        where = f"iteration {final.number} at the smallest radius {degrees(refinement.min_radius_rad):.3g} deg"
        if final.accepted:
            return f"{where} bettered {objective.state}(tf) by {gained}, {tolerance}"
        return f"{where} was rejected ({final.rejected})"
    return (f"the optimum of iteration {final.number} within {degrees(final.radius_rad):.3g} deg bettered "
            f"{objective.state}(tf) by {final.predicted_improvement:.3g} {objective.displayed_unit} predicted and "
            f"{gained} flown, {tolerance}")


def _ending(refinement: Refinement) -> str:
    """The one line on how ``refinement`` ended: why it stopped, with the evidence, and what is kept."""
    name, objective, done = refinement.formulation, refinement.objective, len(refinement.iterations) - 1
    unit, final, best = objective.displayed_unit, refinement.iterations[-1], refinement.best
    count = f"{done} iteration{'s' if done != 1 else ''}"
    if refinement.stopped_by == "stationary":
        why = f"stationary after {count}: {_stationary_evidence(refinement)}"
    elif refinement.stopped_by == "interrupted":
        why = f"stopped by {interrupt.cause()} after {count} done"
    elif refinement.stopped_by == "iterations":
        why = f"not stationary after the {count} asked for (iteration {_iteration_line(final)})"
    else:
        why = f"stopped, not stationary: its {refinement.stopped_by} budget was spent after {count}"
    if refinement.kept == 0:
        return (f"{name}: refinement {why}; no refined command was accepted: keeping iteration 0's command (the "
                f"open loop's), flown {best.flown_objective:.3f} {unit}")
    return (f"{name}: refinement {why}; keeping iteration {best.number}'s command, predicted "
            f"{best.predicted_objective:.3f} and flown {best.flown_objective:.3f} {unit} (last improvement "
            f"{best.improvement:.3g} {unit} within {degrees(best.radius_rad):.3g} deg)")


# --- a run's refinements ---------------------------------------------------------


def refine_run(setup: ProblemSetup, results: dict[str, FormulationResult], run_dir, log=None) -> dict[str, Refinement]:
    """Refine every formulation of ``results`` and write what it did into the run folder ``run_dir``.

    Each formulation's iterations (:func:`flightval.runfolder.write_refinement`),
    its kept refined command as the entry ``<formulation>-refined`` (its time
    history on the model it was solved on) and the convergence figure.
    Returns each formulation's :class:`Refinement`. After Ctrl-C the
    formulation under way keeps its iterations done, the ones after it are
    not refined (not in the result), and no figure is drawn.
    """
    from flightval import plots

    template = refine_template(setup)
    units = {state: template.model.states[template.model.state_index(state)].unit for state in template.terminal}
    refinements = {}
    for name, result in results.items():
        if interrupt.requested():
            break
        refinement = refine_formulation(setup, result, template, log)
        runfolder.write_refinement(run_dir, name, refinement, template.control, result.time_s, units)
        if refinement.result is not None:
            runfolder.write_formulation(run_dir, refined_name(name), refinement.problem, setup.trim, refinement.result)
        if log and refinement.message:
            log(refinement.message)
        refinements[name] = refinement
    if refinements and not interrupt.requested():
        runfolder.write_figures(run_dir, "refine", plots.refine_figures(refinements))
    return refinements


def with_refined(formulations: dict, solved: list[str], refinements: dict[str, Refinement]) -> tuple[dict, list[str]]:
    """summary.json's formulations and solved entries with the refinements: each formulation's ``refine``
    record, and an entry ``<formulation>-refined`` for each kept refined command."""
    formulations, solved = {name: dict(entry) for name, entry in formulations.items()}, list(solved)
    for name, refinement in refinements.items():
        formulations[name]["refine"] = refinement.summary()
        if refinement.result is not None:
            entry = refined_name(name)
            formulations[entry] = {**refinement.result.summary(), "refined_from": name,
                                   "refine_iteration": refinement.kept}
            solved.append(entry)
    return formulations, solved
