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
   state's final value, in its sense), so refinement can only improve the
   flown objective; the trust region shrinks where flight and prediction
   disagree. It stops when an accepted command's flight agrees with its
   prediction within :data:`TOLERANCE` (the objective's unit), after the
   iterations asked for, or when its time budget is spent.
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
from flightval.search import HeuristicOutcome, HeuristicRunner, solve_transcription
from flightval.solution_checks import replay_checks
from flightval.solve import SolveResult, solve
from flightval.transcription import Transcription, transcribe
from flightval.trim import TrimPoint
from flightval.units import degrees, file_unit, radians
from flightval.validate import fly

#: How the model along a flight is sampled: zero-order hold, exact for deviations of the linearized
#: dynamics over a held command; forward Euler turns the servo's fast mode (40 rad/s) too fast.
DISCRETIZATION = "zoh"
#: Converged: the flown objective within this of the prediction, in the objective's unit (deg or deg/s).
TOLERANCE = 0.1
#: How far inside the region of its mode the prediction along a flight is put (rad on p~, rad/s on v~):
#: twice the margin delta the exact logic's MILP keeps (flightval.actuator_logic.RULE_MARGINS), so that zero
#: deviation from the flight is a point of that MILP even after the rounding in c_k.
TARGET_MARGINS = Margins(2 * RULE_MARGINS.position, 2 * RULE_MARGINS.rate)
#: Trust region of the first iteration: how far the command may move from the one refined around, rad.
INITIAL_RADIUS_RAD = radians(5.0)
#: Factors by which the trust region shrinks and grows.
SHRINK, GROW = 0.5, 2.0
#: |flown - predicted| over the predicted gain: above the first the region shrinks, below the second it may grow.
POOR_AGREEMENT, GOOD_AGREEMENT = 0.5, 0.2
#: At most this share of an iteration's budget for the LP of the modes of the command refined around.
START_SHARE = 0.4
#: How much further than the open-loop command's flight a refined command's flight may end from a terminal
#: condition, in the scenario file's unit of the state (deg, deg/s, m/s, m): the model's error on a step.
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


def terminal_within(tr: Transcription, allowed: dict[str, float]) -> Transcription:
    """A copy of ``tr`` whose terminal states may end within ``allowed`` (SI) of their targets, not exactly on them.

    The flights refined end where JSBSim took them, not at the terminal
    values (the reference's linear optimum flies to p(tf) = -4.4 deg/s), and
    holding the prediction to them exactly costs heading no command near the
    flight buys back: with the modes it flew, no trust region closes p(tf)
    and r(tf) (README, "Refine"). So a refined command must end at least as
    close to each terminal condition as the flights it refines
    (:meth:`TerminalAllowance.predicted`), and zero deviation from them stays
    a point of the problem.
    """
    problem, N = tr.problem, tr.problem.samples
    lower, upper = tr.col_lower.copy(), tr.col_upper.copy()
    for state, target in problem.terminal.items():
        column = tr.x_index[N, problem.model.state_index(state)]
        lower[column], upper[column] = target - allowed[state], target + allowed[state]
    return dataclasses.replace(tr, col_lower=lower, col_upper=upper)


@dataclass(frozen=True)
class TerminalAllowance:
    """How far from each terminal condition a refined command may end (SI): no further than the open-loop
    command's flight did, in prediction; in flight, by at most :data:`TERMINAL_TOLERANCE` (in the scenario
    file's unit of the state: deg, deg/s, m/s, m) more, the model's error on a step.

    ``open_loop`` holds the open-loop flight's terminal errors, ``units`` each state's SI unit.
    """

    open_loop: dict[str, float]
    units: dict[str, str]

    def flown(self, state: str) -> float:
        """The most a flight may miss the terminal condition of ``state`` by (SI)."""
        return abs(self.open_loop[state]) + TERMINAL_TOLERANCE / file_unit(self.units[state])[1]

    def predicted(self, best_flown: dict[str, float]) -> dict[str, float]:
        """The most a prediction may miss each terminal condition by, refined around a flight that
        ended ``best_flown`` away (SI): the open loop's miss, or that flight's where larger."""
        return {state: max(abs(error), abs(best_flown[state])) for state, error in self.open_loop.items()}

    def violation(self, flown_errors: dict[str, float]) -> str | None:
        """Which terminal condition a flight missed by more than allowed, in one phrase; None if none."""
        for state, error in flown_errors.items():
            if abs(error) > self.flown(state):
                suffix, factor = file_unit(self.units[state])
                return (f"ends {abs(error) * factor:.3g} {suffix.replace('_', '/')} from its terminal {state}, "
                        f"more than {self.flown(state) * factor:.3g}")
        return None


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
                          allowed: dict[str, float], options: SolverOptions, budget: Budget,
                          log=None) -> tuple[Transcription, SolveResult]:
    """``formulation`` of ``problem`` solved with its command within ``radius_rad`` of ``center`` (rad, deviations).

    The terminal states may end within ``allowed`` of their targets
    (:func:`terminal_within`), which holds where the flight refined around
    ended, so ``center`` with its own modes is a point of the problem. A MILP first
    solves the LP of those modes (every binary fixed to the mode the exact
    rule gives ``center`` at each sample; at most :data:`START_SHARE` of
    ``budget``), then :func:`flightval.search.solve_transcription` runs the
    pattern search from that LP's command (:func:`flightval.heuristic.pattern_search`,
    the scenario's ``solver.heuristic_share`` of what is left) and HiGHS the
    rest, started from the best point found. ``log`` gets the pattern search's lines.
    """
    tr = trust_region(terminal_within(transcribe(problem, formulation, encoding=options.encoding), allowed), center,
                      radius_rad)
    start, lp_optimum = None, None  # an LP has no heuristic: solve_transcription goes to HiGHS alone
    if tr.integer.any():
        own_modes = tr.fixed_modes(simulated_block_modes(tr, center, mixed="complement"))
        start = solve(dataclasses.replace(own_modes, integer=np.zeros_like(tr.integer)), "highspy", options,
                      budget=budget.phase("modes of the command refined around", share=START_SHARE))
        start = start if start.has_solution else None
        # without the LP's point, the search starts from the command refined around as the exact rule flies it
        lp_optimum = tr.unpack(start.z)[:2] if start else (problem.simulate(center)[0], center)
    found = solve_transcription(tr, options, budget, lp_optimum=lp_optimum,
                                heuristic_runner=_pattern_search_beside(start, log))
    return tr, found.solve


def _pattern_search_beside(start: SolveResult | None, log) -> HeuristicRunner:
    """The heuristic of :func:`solve_in_trust_region`: the pattern search from the command of ``lp_optimum``
    (the LP of the modes refined around), whose best point is the better of its own and ``start``, that LP's."""
    def heuristic(tr: Transcription, lp_optimum: tuple[np.ndarray, np.ndarray], budget: Budget,
                  options: SolverOptions, _line=None, _guide=None) -> HeuristicOutcome:
        found = pattern_search(tr, lp_optimum[1], budget, options=options, log=log, amplifications=(1.0,))
        best = found.best if found.best is not None and (start is None or found.best.objective < start.objective) \
            else start
        summary = {"patterns_tried": len(found.tried), "time_s": budget.spent_s(),
                   "best_deg": None if best is None else best.objective}
        return HeuristicOutcome(best, summary, list(found.improvements), list(found.points), found.cold_lp_s,
                                found.cold_lp_work)
    return heuristic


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
    around; ``accepted`` says whether it became the best. A solve without
    a command leaves ``command_rad``, the headings and the objective None.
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

    @property
    def disagreement_rad(self) -> float | None:
        """|flown - predicted| heading change at tf, rad (None without both)."""
        if self.predicted_psi_tf_rad is None or self.flown_psi_tf_rad is None:
            return None
        return abs(self.flown_psi_tf_rad - self.predicted_psi_tf_rad)

    @property
    def disagreement(self) -> float | None:
        """|flown - predicted| objective at tf, in its unit (None without both): what convergence is judged by."""
        if self.predicted_objective is None or self.flown_objective is None:
            return None
        return abs(self.flown_objective - self.predicted_objective)

    def to_dict(self) -> dict:
        """The iteration for summary.json (degrees; the objective in its unit; the command is in the CSV files)."""
        deg = _degrees_or_none
        return {"iteration": self.number, "status": self.status, "radius_deg": deg(self.radius_rad),
                "psi_tf_predicted_deg": deg(self.predicted_psi_tf_rad), "psi_tf_flown_deg": deg(self.flown_psi_tf_rad),
                "difference_deg": deg(self.disagreement_rad), "objective_predicted": self.predicted_objective,
                "objective_flown": self.flown_objective, "objective_difference": self.disagreement,
                "accepted": self.accepted,
                "step_deg": deg(self.step_rad), "rejected": self.rejected,
                "predicted_terminal_error": self.predicted_terminal_error,
                "flown_terminal_error": self.flown_terminal_error, "diverged": self.diverged, "time_s": self.time_s}


def _degrees_or_none(value: float | None) -> float | None:
    return None if value is None else degrees(value)


@dataclass
class Refinement:
    """A formulation's command refined: every iteration, which one is kept and whether it converged.

    ``kept`` indexes ``iterations``: the best flown command (0, the open
    loop, when no refined command flew better). ``result`` is the kept
    refined command as a formulation result on the model it was solved on
    (``problem``), None when the open loop is kept. ``message`` is one line
    when refinement did not converge.
    """

    formulation: str
    objective: Objective
    iterations: list[Iteration]
    kept: int
    converged: bool
    result: FormulationResult | None = None
    problem: OptimalControlProblem | None = None
    message: str | None = None
    time_s: float = 0.0
    #: Ctrl-C ended it: the iterations are the ones done before (:mod:`flightval.interrupt`)
    interrupted: bool = False

    @property
    def best(self) -> Iteration:
        return self.iterations[self.kept]

    @property
    def tolerance(self) -> float:
        """The agreement that counts as converged, in the objective's unit (:data:`TOLERANCE`)."""
        return TOLERANCE

    def summary(self) -> dict:
        """For summary.json and ``--json`` (degrees; ``objective_*`` and ``tolerance`` in ``objective_unit``): the
        kept command's prediction and flight, every iteration."""
        best = self.best
        return {"psi_tf_refined_deg": _degrees_or_none(best.predicted_psi_tf_rad),
                "psi_tf_refined_nonlinear_deg": _degrees_or_none(best.flown_psi_tf_rad),
                **self.objective.summary_keys(), "objective_refined": best.predicted_objective,
                "objective_refined_nonlinear": best.flown_objective,
                "refine_iterations": len(self.iterations) - 1, "kept_iteration": self.kept,
                "refine_converged": self.converged, "refine_message": self.message,
                "refine_interrupted": self.interrupted, "time_s": self.time_s,
                "tolerance": TOLERANCE,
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
        # the LPs of these problems are solved cold a few times each: the interior point is the quicker
        self.options = scenario.solver.with_interior_point()
        self.offset = setup.trim.value(template.control)
        self.logic = logic_actuators(template, formulation)
        self.units = {state: template.model.states[template.model.state_index(state)].unit
                      for state in template.terminal}
        self.allowance: TerminalAllowance | None = None  # set once the open loop has flown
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
        """Accept ``iteration`` if it flew the objective at least as well as ``best`` within the terminal allowance;
        else say why."""
        if iteration.step_rad is not None and iteration.step_rad <= NO_STEP_RAD:
            # the solve ended on the command it started from (out of work or time): its prediction is that
            # very flight, so it "agrees" without being refined at all
            limit = "work" if self.budget.in_work else "time"
            iteration.rejected = f"no other command found within the iteration's {limit}"
        elif iteration.flown_objective is None:
            iteration.rejected = f"left the envelope {iteration.diverged}"
        elif self.objective.sign * (iteration.flown_objective - best.flown_objective) > 0.0:
            side = "above" if self.objective.sign > 0 else "below"
            iteration.rejected = f"flew {self.objective.state}(tf) {side} iteration {best.number}'s"
        else:
            iteration.rejected = self.allowance.violation(iteration.flown_terminal_error)
        iteration.accepted = iteration.rejected is None

    def linearized(self) -> tuple[OptimalControlProblem, np.ndarray]:
        """The problem on the model linearized along the best command's flight (made once per best command)."""
        if self.model is None:
            flight = linearize_along(self.setup.linearization.sim, self.flight.saved_states)
            self.model = time_varying_problem(self.template, flight, self.setup.trim, self.logic)
        return self.model

    def solve(self, number: int, best: Iteration, radius_rad: float, budget: Budget):
        """Iteration ``number``'s command, refined around ``best`` within ``radius_rad``: (Iteration, result or
        None)."""
        problem, _ = self.linearized()
        tr, solved = solve_in_trust_region(problem, self.formulation, best.command_rad - self.offset, radius_rad,
                                           self.allowance.predicted(best.flown_terminal_error), self.options, budget,
                                           self.heuristic_log)
        if not solved.has_solution:
            return Iteration(number, radius_rad, solved.status, None, None), None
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
                              predicted_objective=result.objective_tf())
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
        iteration.time_s = self.budget.elapsed_s()
        return iteration, candidate, replay


#: A refined command that moves no sample by more than this (rad) is the command it was refined around.
NO_STEP_RAD = 1e-9


def agrees(iteration: Iteration) -> bool:
    """Whether ``iteration`` converged: its flown objective within :data:`TOLERANCE` of its prediction."""
    difference = iteration.disagreement
    return difference is not None and difference <= TOLERANCE


def next_radius(radius_rad: float, iteration: Iteration, best: Iteration, widest_rad: float) -> float:
    """The trust region after ``iteration``, refined around ``best``.

    The flown objective's gain over ``best`` against the predicted gain: where they
    differ by more than :data:`POOR_AGREEMENT` of the predicted gain (or the
    flight was rejected) the model is not to be trusted that far and the
    region shrinks; where they agree to within :data:`GOOD_AGREEMENT` of it
    and the step used the whole region, it grows (to at most ``widest_rad``).
    A disagreement within :data:`TOLERANCE` never shrinks it. A solve
    that found no command leaves it as it was.
    """
    if iteration.command_rad is None:
        return radius_rad
    if not iteration.accepted:
        return radius_rad * SHRINK
    predicted_gain = abs(best.flown_objective - iteration.predicted_objective)
    relative = iteration.disagreement / max(predicted_gain, TOLERANCE)
    if relative > POOR_AGREEMENT and iteration.disagreement > TOLERANCE:
        return radius_rad * SHRINK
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
    unrefined = _not_to_refine(name, refiner.objective, open_loop, refiner.flight.interrupted)
    if unrefined is not None:
        unrefined.time_s = refiner.budget.elapsed_s()
        return unrefined
    refiner.allowance = TerminalAllowance(open_loop.flown_terminal_error, refiner.units)
    return _iterated(refiner, open_loop, setup.scenario.refine.iterations)


def _iterated(refiner: _Refiner, open_loop: Iteration, asked: int) -> Refinement:
    """The iterations of ``refiner`` from ``open_loop`` (flown: ``refiner.flight``), up to ``asked`` of them,
    each with an equal share of what is left of its budget, until an accepted command flies as predicted
    (:func:`agrees`), the budget is spent or Ctrl-C comes; the refinement they make."""
    name, iterations = refiner.formulation, [open_loop]
    kept, kept_result, kept_problem, converged, interrupted = 0, None, None, False, False
    radius, widest = INITIAL_RADIUS_RAD, float(np.diff(refiner.template.control_bounds)[0])
    for number in range(1, asked + 1):
        interrupted = interrupt.requested()
        if refiner.budget.exhausted:  # out of time, or Ctrl-C
            break
        best = iterations[kept]
        part = refiner.budget.phase(f"iteration {number}", share=1.0 / (asked - number + 1))
        done = refiner.iterate(number, best, radius, part)
        if done is None:  # Ctrl-C cut it short: not an iteration done
            interrupted = True
            break
        iteration, candidate, replay = done
        iterations.append(iteration)
        if refiner.log:
            refiner.log(f"  [{name}] refine {_iteration_line(iteration)}")
        radius = next_radius(radius, iteration, best, widest)
        if iteration.accepted:
            kept, kept_result, kept_problem = number, candidate, refiner.model[0]
            refiner.flight, refiner.model = replay, None
            if agrees(iteration):
                converged = True
                break
    message = None if converged else _not_converged(name, refiner.objective, iterations, kept, asked,
                                                    refiner.budget.exhausted, interrupted)
    return Refinement(name, refiner.objective, iterations, kept, converged, kept_result, kept_problem, message,
                      refiner.budget.elapsed_s(), interrupted)


def _not_to_refine(name: str, objective: Objective, open_loop: Iteration, interrupted: bool) -> Refinement | None:
    """The refinement that ends with the open-loop flight ``open_loop``, if it does: cut short by Ctrl-C,
    left the envelope, or already flew within the tolerance of its prediction (converged); else None."""
    if interrupted:
        return Refinement(name, objective, [open_loop], 0, False, interrupted=True, message=(
            f"{name}: not refined: {interrupt.cause()} during the flight of its open-loop command"))
    if open_loop.flown_objective is None:
        return Refinement(name, objective, [open_loop], 0, False, message=(
            f"{name}: not refined: its open-loop command leaves the envelope in JSBSim {open_loop.diverged}"))
    if agrees(open_loop):  # the linear optimum already flies as predicted
        return Refinement(name, objective, [open_loop], 0, True)
    return None


def _iteration_line(iteration: Iteration) -> str:
    """Iteration k: radius (deg), predicted and flown objective (its unit), accepted or not."""
    deg = _degrees_or_none
    if iteration.command_rad is None:
        return f"{iteration.number}: no command ({iteration.status}) within {deg(iteration.radius_rad):.3g} deg"
    flown = "diverged" if iteration.flown_objective is None else f"flew {iteration.flown_objective:.3f}"
    radius = "" if iteration.radius_rad is None else f" within {deg(iteration.radius_rad):.3g} deg"
    verdict = "accepted" if iteration.accepted else f"rejected ({iteration.rejected})"
    return f"{iteration.number}{radius}: predicted {iteration.predicted_objective:.3f}, {flown}, {verdict}"


def _not_converged(name: str, objective: Objective, iterations: list[Iteration], kept: int, asked: int,
                   out_of_time: bool, interrupted: bool = False) -> str:
    """The one line for a refinement that did not converge: why, the last two iterations, what is kept."""
    done = len(iterations) - 1
    why = (f"{interrupt.cause()} after {done} iteration{'s' if done != 1 else ''} done" if interrupted else
           "its time limit ran out" if out_of_time and done < asked else f"{asked} iterations")
    last = "; ".join(_iteration_line(i) for i in iterations[-2:])
    unit = objective.displayed_unit
    return (f"{name}: refinement did not converge within {TOLERANCE:g} {unit} of {objective.state}(tf) ({why}): "
            f"iteration {last}; keeping iteration {kept}'s command, which flew {iterations[kept].flown_objective:.3f} "
            f"{unit}")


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
