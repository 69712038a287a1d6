"""Re-planning in flight: the scenario's formulation as a shrinking-horizon controller flown in JSBSim.

docs/design.md, "Re-planning in flight". JSBSim flies the scenario from the
trim with a start plan (an optimal command). At every re-plan time
(``0, interval, 2 interval, ...`` before tf) the planner reads JSBSim's full
state and plans the rest of the horizon again:

1. the *continuation*: the plan in force flown on from the measured state in
   a second JSBSim instance, the predictor, which knows the state and the
   steady wind, not the turbulence or gusts to come (:meth:`_Replanner.continuation`);
2. the closed loop linearized along it on the plan grid (its step a whole
   number of the scenario's samples) and the scenario's formulation stated on
   that time-varying model with its terminal conditions and objective
   (:func:`flightval.refine.time_varying_problem`: zero deviation is the
   continuation itself);
3. that problem solved within a trust region about the plan in force, within
   the plan's work budget (:func:`flightval.refine.solve_in_trust_region`:
   an LP by HiGHS, a MILP by the LP of the continuation's modes and the
   pattern search from it);
4. the new plan flown in the predictor from the measured state. It replaces
   the plan in force if that flight betters the continuation's objective by
   at least ``min_gain`` (or brings the terminal states within their
   tolerance where the continuation does not) and misses no terminal
   condition by more than the continuation does or the tolerance allows;
   else the plan in force is kept, and the record says why.

Then JSBSim flies the plan in force to the next re-plan time. Without a
disturbance the predictor's flight of a plan is what JSBSim then flies (the
real aircraft is put at the measured state as the predictor is, so both
restart JSBSim's integrators alike): the error between a plan's prediction and
the state measured at the next re-plan is what the planner had to correct.
The plan's budget is counted in work (:mod:`flightval.budget`), so the same
scenario, versions and thread count give the same flight on any machine; the
clock is a safety cap per plan, recorded where it bit.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightval import interrupt
from flightval.aircraft import SavedState, Simulation
from flightval.budget import Budget
from flightval.errors import FlightvalError
from flightval.linearize import linearize_along
from flightval.perturbations import STEADY_WIND_PROPERTIES, set_initial_wind
from flightval.pipeline import ProblemSetup, problem_from_scenario
from flightval.problem import OptimalControlProblem
from flightval.refine import (
    MIN_RADIUS_RAD,
    STATIONARY_TOLERANCE,
    TerminalAllowance,
    logic_actuators,
    solve_in_trust_region,
    terminal_error,
    time_varying_problem,
)
from flightval.scenario import Scenario
from flightval.trim import TrimPoint
from flightval.units import FPS_TO_MPS, degrees, radians
from flightval.validate import (
    DEFAULT_ENVELOPE,
    FINAL_STATES,
    NO_DISTURBANCE,
    Disturbance,
    Flight,
    Replay,
    final_state_key,
    fly,
)

#: Seconds between re-plans by default.
DEFAULT_INTERVAL_S = 1.0
#: The plan grid's step by default, s: ten of the reference's samples (README, "Re-plan": of the
#: grids measured, the one whose re-planned MLD flight turns furthest within the terminal tolerance).
DEFAULT_PLAN_STEP_S = 0.2
#: Work units per plan by default: this share of the scenario's ``solver.work_limit``.
PLAN_WORK_SHARE = 0.02
#: A solve's safety cap on the clock by default, s (the budget is its work).
DEFAULT_PLAN_TIME_LIMIT_S = 60.0
#: How far a new plan's command may move from the plan in force, by default, rad.
DEFAULT_RADIUS_RAD = radians(5.0)
#: A new plan that misses the terminal conditions by at least this share less (:meth:`_Replanner.miss`) replaces
#: the plan in force whatever it turns: wings level at tf before the heading.
MISS_PROGRESS = 0.01
#: How many trust regions a plan tries at most (:meth:`_Replanner.radii`), each solve with the plan's work limit.
TRIES = 3
#: The states whose prediction error at the next re-plan the records keep (SI: rad, rad/s).
PREDICTED_STATES = ("psi", "phi", "beta", "p", "r")


@dataclass(frozen=True)
class ReplanSettings:
    """How the controller re-plans (s, rad; the gain in the objective's unit).

    ``interval_s``: time between re-plans; ``plan_step_s``: the plan grid's
    step (None: the scenario's sample time); ``block_steps``: plan steps over
    which an MLD formulation's binaries are held; ``work_limit``: work units
    per solve, a plan making at most :data:`TRIES` (None: :data:`PLAN_WORK_SHARE`
    of the scenario's work limit);
    ``time_limit_s``: each solve's safety cap on the clock; ``radius_rad``:
    the widest trust region about the plan in force (a plan whose new command
    is refused tries half of it, at most :data:`TRIES` regions, none below
    :data:`flightval.refine.MIN_RADIUS_RAD`); ``min_gain``: how much a new
    plan must better the plan in force, flown in the predictor, to replace it.
    """

    interval_s: float = DEFAULT_INTERVAL_S
    plan_step_s: float | None = DEFAULT_PLAN_STEP_S
    block_steps: int = 1
    work_limit: int | None = None
    time_limit_s: float = DEFAULT_PLAN_TIME_LIMIT_S
    radius_rad: float = DEFAULT_RADIUS_RAD
    min_gain: float = STATIONARY_TOLERANCE

    def grid(self, scenario: Scenario) -> PlanGrid:
        """The plan grid of these settings on ``scenario``'s horizon; one line on what does not fit.

        Raises
        ------
        FlightvalError
            An interval or plan step that is not positive, not a whole number
            of the scenario's samples (the plan step) or of plan steps (the
            interval, the binary blocks), or a horizon that is not a whole
            number of plan steps.
        """
        dt, samples = scenario.dt_s, scenario.horizon.samples
        step_s = dt if self.plan_step_s is None else self.plan_step_s
        for key, value in (("interval_s", self.interval_s), ("plan_step_s", step_s),
                           ("time_limit_s", self.time_limit_s), ("radius_deg", self.radius_rad)):
            if not (math.isfinite(value) and value > 0.0):
                raise FlightvalError(f"replan.{key} must be a positive number, got {value:g}")
        step = _whole(step_s / dt, f"replan.plan_step_s = {step_s:g} s is not a whole number of the scenario's "
                                   f"samples of {dt:g} s")
        interval = _whole(self.interval_s / (step * dt), f"replan.interval_s = {self.interval_s:g} s is not a "
                                                         f"whole number of plan steps of {step * dt:g} s")
        if samples % step:
            raise FlightvalError(f"the horizon of {samples} samples is not a whole number of plan steps of {step} "
                                 "samples; choose replan.plan_step_s so that it is")
        if self.block_steps < 1 or interval % self.block_steps:
            raise FlightvalError(f"replan.block_steps = {self.block_steps} must be a positive divisor of the "
                                 f"{interval} plan steps of an interval")
        if (samples // step) % self.block_steps:
            raise FlightvalError(f"the horizon's {samples // step} plan steps are not a whole number of binary "
                                 f"blocks of {self.block_steps}")
        if self.work_limit is not None and self.work_limit < 1:
            raise FlightvalError(f"replan.work_limit must be a positive number of work units, got {self.work_limit}")
        return PlanGrid(samples, dt, step, interval * step)

    @classmethod
    def from_table(cls, data, where: str) -> ReplanSettings:
        """Settings from a ``[replan]`` table (``interval_s``, ``plan_step_s``, ``block_steps``, ``work_limit``,
        ``time_limit_s``, ``radius_deg``, ``min_gain``; each optional), checked for unknown keys and types.

        Raises
        ------
        FlightvalError
            One line naming ``where`` and the key.
        """
        if not isinstance(data, dict):
            raise FlightvalError(f"{where}: [replan] must be a table")
        unknown = sorted(set(data) - set(TABLE_KEYS) - {"formulations"})
        if unknown:
            raise FlightvalError(f"{where}: replan.{unknown[0]} is not a key of [replan] (known: "
                                 f"{', '.join(TABLE_KEYS)}, formulations)")
        values = {}
        for key, kind in TABLE_KEYS.items():
            if key in data:
                value = data[key]
                if isinstance(value, bool) or not isinstance(value, (int, float) if kind is float else int):
                    raise FlightvalError(f"{where}: replan.{key} must be a{' whole' if kind is int else ''} "
                                         f"number, got {value!r}")
                values[key] = kind(value)
        if "radius_deg" in values:
            values["radius_rad"] = radians(values.pop("radius_deg"))
        return cls(**values)

    def plan_work_limit(self, scenario: Scenario) -> int | None:
        """Work units per plan: the setting, else :data:`PLAN_WORK_SHARE` of the scenario's (None: the clock)."""
        if self.work_limit is not None:
            return self.work_limit
        limit = scenario.solver.work_limit
        return None if limit is None else max(1, round(PLAN_WORK_SHARE * limit))

    def to_dict(self, scenario: Scenario) -> dict:
        """The settings as run (degrees; the work per plan resolved), for summary.json."""
        return {"interval_s": self.interval_s, "plan_step_s": self.plan_step_s or scenario.dt_s,
                "block_steps": self.block_steps, "work_limit": self.plan_work_limit(scenario),
                "time_limit_s": self.time_limit_s, "radius_deg": degrees(self.radius_rad),
                "min_gain": self.min_gain}


#: The keys of a ``[replan]`` table and their types (``radius_deg`` in degrees).
TABLE_KEYS = {"interval_s": float, "plan_step_s": float, "block_steps": int, "work_limit": int,
              "time_limit_s": float, "radius_deg": float, "min_gain": float}


def _whole(ratio: float, message: str) -> int:
    count = round(ratio)
    if count < 1 or abs(ratio - count) > 1e-9 * ratio:
        raise FlightvalError(message)
    return count


@dataclass(frozen=True)
class PlanGrid:
    """Where plans are made and how they are held: ``samples`` scenario samples of ``dt_s``; a plan step is
    ``step_samples`` of them, a re-plan interval ``interval_samples``."""

    samples: int
    dt_s: float
    step_samples: int
    interval_samples: int

    @property
    def plan_dt_s(self) -> float:
        return self.step_samples * self.dt_s

    def replan_samples(self) -> list[int]:
        """The scenario samples at which a plan is made: 0, one interval, ... before tf."""
        return list(range(0, self.samples, self.interval_samples))

    def on_grid(self, command: np.ndarray) -> np.ndarray:
        """``command`` (one value per scenario sample, a whole number of plan steps) as one value per plan step:
        the mean over each step, which keeps the same area under the command."""
        return np.asarray(command, dtype=float).reshape(-1, self.step_samples).mean(axis=1)

    def held(self, steps: np.ndarray) -> np.ndarray:
        """One value per plan step, held over its scenario samples."""
        return np.repeat(np.asarray(steps, dtype=float), self.step_samples)


@dataclass
class Plan:
    """One re-plan: when, what the solve found, whether it replaced the plan in force, and the prediction.

    Objectives are in the objective's unit as the CSVs hold its state;
    terminal errors SI. ``continuation`` is the plan in force flown on in the
    predictor, ``candidate`` the new plan's command flown there (objective
    None where the solve found none or its flight left the envelope).
    ``predicted`` is the flight of the plan kept, from the measured state to
    tf: what the aircraft flies if nothing disturbs it. ``prediction_error``
    is the state measured at the next re-plan (or tf) minus ``predicted``
    there (:data:`PREDICTED_STATES`, SI). ``plan_time_s`` is the wall-clock
    time from the measured state to the decision; ``work`` the solve's work
    units and ``limit_hit`` whether its work or the clock stopped it.
    """

    number: int
    sample: int
    time_s: float
    status: str
    accepted: bool
    reason: str
    continuation_objective: float | None
    candidate_objective: float | None = None
    predicted_objective: float | None = None
    gain: float | None = None
    continuation_terminal_error: dict = field(default_factory=dict)
    candidate_terminal_error: dict = field(default_factory=dict)
    work: int | None = None
    limit_hit: str | None = None
    radius_rad: float | None = None
    tries: int = 0
    plan_time_s: float = 0.0
    predicted: Replay | None = None
    prediction_error: dict = field(default_factory=dict)

    def to_dict(self, interval_s: float) -> dict:
        """The record for plans.csv and summary.json (SI terminal and prediction errors, the time's ratio to
        the interval as ``realtime_factor``)."""
        return {"plan": self.number, "time_s": self.time_s, "status": self.status, "accepted": self.accepted,
                "reason": self.reason, "continuation_objective": self.continuation_objective,
                "candidate_objective": self.candidate_objective, "predicted_objective": self.predicted_objective,
                "gain": self.gain, "radius_deg": None if self.radius_rad is None else degrees(self.radius_rad),
                "tries": self.tries,
                "work": self.work, "limit_hit": self.limit_hit, "plan_time_s": self.plan_time_s,
                "realtime_factor": self.plan_time_s / interval_s,
                **{f"continuation_{s}_tf_error": v for s, v in self.continuation_terminal_error.items()},
                **{f"candidate_{s}_tf_error": v for s, v in self.candidate_terminal_error.items()},
                **{f"{s}_prediction_error": v for s, v in self.prediction_error.items()}}


@dataclass
class Replanned:
    """A re-planned flight: what JSBSim flew, every plan, and the start plan flown open loop beside it.

    ``flight`` is the re-planned flight; ``open_loop`` the start plan flown
    open loop in the same conditions (same disturbance, a fresh JSBSim);
    ``stopped_by`` None, ``"interrupted"`` (Ctrl-C: the flight up to then)
    or where it left the envelope. ``command_rad`` is the command flown.
    """

    formulation: str
    settings: ReplanSettings
    grid: PlanGrid
    plans: list[Plan]
    flight: Replay
    open_loop: Replay | None
    command_rad: np.ndarray
    stopped_by: str | None = None
    #: the terminal tolerance the plans were judged by (None: no plan was made)
    allowance: TerminalAllowance | None = None

    @property
    def interrupted(self) -> bool:
        return self.stopped_by == "interrupted"

    def realtime_factors(self) -> np.ndarray:
        """Each plan's wall-clock time over the interval."""
        return np.array([plan.plan_time_s for plan in self.plans]) / self.settings.interval_s


class _Replanner:
    """The loop's pieces: the scenario, the predictor and its templates, the allowance, the plan budget."""

    def __init__(self, setup: ProblemSetup, formulation: str, settings: ReplanSettings, log=None):
        self.setup, self.formulation, self.settings, self.log = setup, formulation, settings, log
        self.scenario = scenario = setup.scenario
        self.grid = settings.grid(scenario)
        # a JSBSim of its own, loaded afresh: JSBSim keeps state that restoring a saved one does not set (the
        # same flight re-planned twice on one instance differed by 1e-10 deg and in the solves' work), so the
        # flight is a function of the scenario, not of what the instance flew before
        self.predictor = Simulation(setup.linearization.spec)
        # put at the trim as the aircraft is: what the trim sets and a saved state does not hold (the engines'
        # settled state among it) is then the aircraft's
        Flight.from_trim(self.predictor, setup.trim, scenario)
        self.objective = scenario.objective
        # small LPs solved cold once each: HiGHS's simplex ends them in fewer work units than its interior point
        self.options = scenario.solver
        self.work_limit = settings.plan_work_limit(scenario)
        self._templates: dict[int, OptimalControlProblem] = {}
        first = self.template(0)
        self.offset = setup.trim.value(first.control)
        self.logic = logic_actuators(first, formulation)
        self.units = {state: first.model.states[first.model.state_index(state)].unit for state in first.terminal}
        self.model_error: dict[str, float] = {}
        #: the terminal tolerance: the scenario's, else the start plan's miss and a little (refine's rule)
        self.allowance: TerminalAllowance | None = None

    def template(self, sample: int) -> OptimalControlProblem:
        """The scenario's problem from ``sample`` to tf on the plan grid, on the full closed-loop model."""
        steps = (self.grid.samples - sample) // self.grid.step_samples
        if steps not in self._templates:
            horizon = dataclasses.replace(self.scenario.horizon, final_time_s=steps * self.grid.plan_dt_s,
                                          samples=steps, binary_block_samples=self.settings.block_steps)
            tail = dataclasses.replace(self.scenario, horizon=horizon)
            problem = problem_from_scenario(tail, self.setup.model, self.setup.trim, self.setup.linearization.spec)
            self._templates[steps] = dataclasses.replace(problem, block_samples=self.settings.block_steps)
        return self._templates[steps]

    def continuation(self, state: SavedState, sample: int, psi_rad: float, start: TrimPoint, command: np.ndarray,
                     wind: tuple[float, float], save_states: bool = False) -> Replay:
        """``command`` (absolute, rad, from ``sample`` to tf) flown in the predictor from ``state``; with
        ``save_states``, JSBSim's state at every plan step kept."""
        set_initial_wind(self.predictor, *wind)  # kept by every restore, the linearization's too
        flight = Flight.resumed(self.predictor, state, sample, psi_rad, start, self.scenario, DEFAULT_ENVELOPE,
                                self.grid.step_samples if save_states else 0)
        flight.fly(command)
        return flight.replay(command)

    def final(self, replay: Replay) -> tuple[float | None, dict[str, float]]:
        """A predictor flight's objective and terminal errors (SI); (None, {}) where it did not reach tf."""
        if replay.status != "ok":
            return None, {}
        return (self.objective.final_value(replay.signals),
                {state: float(replay.signals[state][-1] - value) for state, value in self.scenario.terminal.items()})

    def plan(self, number: int, sample: int, state: SavedState, psi_rad: float, start: TrimPoint,
             in_force: np.ndarray, wind: tuple[float, float]) -> tuple[Plan, np.ndarray]:
        """Plan ``number`` at ``sample`` from the measured ``state``: the record and the plan kept (absolute
        command from ``sample`` to tf, rad)."""
        started = time.perf_counter()
        grid = self.grid
        center = grid.held(grid.on_grid(in_force))
        kept = self.continuation(state, sample, psi_rad, start, in_force, wind, save_states=True)
        kept_objective, kept_errors = self.final(kept)
        if self.allowance is None and kept_objective is not None:
            self.allowance = TerminalAllowance.of(self.scenario.terminal_tolerance, kept_errors, self.units)
        record = Plan(number, sample, sample * grid.dt_s, "not solved", False, "", kept_objective,
                      continuation_terminal_error=kept_errors, predicted=kept, predicted_objective=kept_objective)
        if kept_objective is None:
            record.reason = f"kept: the plan in force leaves the envelope in the predictor {kept.diverged}"
            return self._timed(record, started), in_force
        along = kept if np.array_equal(center, in_force) else self.continuation(state, sample, psi_rad, start,
                                                                                center, wind, save_states=True)
        if along.status != "ok":
            record.reason = f"kept: the plan in force on the plan grid leaves the envelope {along.diverged}"
            return self._timed(record, started), in_force
        problem = self._problem(sample, along)
        record.work = 0
        ended = self.final(along)[1]
        for radius_rad in self.radii():
            solved = self._solved(problem, ended, center, radius_rad, record)
            if solved is None:  # none in this region, none in a smaller one
                break
            candidate, predicted_errors = solved
            flown = self.continuation(state, sample, psi_rad, start, candidate, wind)
            record.candidate_objective, record.candidate_terminal_error = self.final(flown)
            self._judge(record, kept_errors, predicted_errors)
            if record.accepted:
                record.predicted, record.predicted_objective = flown, record.candidate_objective
                return self._timed(record, started), candidate
        return self._timed(record, started), in_force

    def radii(self) -> list[float]:
        """The trust regions a plan tries, widest first (rad): the setting, halved while the new plan's flight is
        refused (the model was not right that far), down to refinement's smallest, at most :data:`TRIES`."""
        radii = [self.settings.radius_rad]
        while len(radii) < TRIES and radii[-1] * 0.5 >= MIN_RADIUS_RAD * (1.0 - 1e-9):
            radii.append(radii[-1] * 0.5)
        return radii

    def _problem(self, sample: int, along: Replay) -> OptimalControlProblem:
        """The formulation's problem from ``sample`` to tf on the model linearized along ``along``."""
        linearized = linearize_along(self.predictor, along.saved_states)
        return time_varying_problem(self.template(sample), linearized, self.setup.trim, self.logic)[0]

    def _solved(self, problem: OptimalControlProblem, ended: dict[str, float], center: np.ndarray,
                radius_rad: float, record: Plan) -> tuple[np.ndarray, dict[str, float]] | None:
        """The new plan's command (absolute, rad, held on the scenario's samples) within ``radius_rad`` of
        ``center`` and its predicted terminal errors (SI), the plan in force ending ``ended`` from the terminal
        targets; None, with the record's reason, where the solve found none. Its work is added to the record's."""
        budget = Budget(self.settings.time_limit_s, work_limit=self.work_limit)
        center_dev = self.grid.on_grid(center) - self.offset
        tr, solved = solve_in_trust_region(problem, self.formulation, center_dev, radius_rad,
                                           self.bands(ended), self.options, budget)
        record.radius_rad, record.tries = radius_rad, record.tries + 1
        record.status, record.limit_hit = solved.status, record.limit_hit or budget.limit_hit
        record.work = None if not budget.in_work else (record.work or 0) + budget.work_spent()
        if not solved.has_solution:
            record.reason = f"kept: the solve found no plan within {degrees(radius_rad):g} deg ({solved.status})"
            return None
        states, control, _ = tr.unpack(solved.z)
        return self.grid.held(control + self.offset), terminal_error(problem, states)

    def bands(self, ended: dict[str, float]) -> list[dict[str, tuple[float, float]]]:
        """Where a plan's predicted end may lie about each terminal target (SI offsets), tightest first: within
        the tolerance, shifted by the model's last terminal error (:meth:`TerminalAllowance.predicted`); then
        reaching half of the way out to where the plan in force ends (``ended``), so that a plan that cannot
        reach the tolerance yet still brings the end nearer; then reaching all of it, which the plan in force
        holds."""
        tight = self.allowance.predicted(self.model_error)
        ladder = [tight]
        for share in (0.5, 1.0):
            band = {s: (min(low, share * ended[s]), max(high, share * ended[s])) for s, (low, high) in tight.items()}
            if band != ladder[-1]:
                ladder.append(band)
        return ladder

    def miss(self, errors: dict[str, float]) -> float:
        """How far outside their tolerance a flight's terminal states end: the sum over the states of the miss
        beyond the tolerance in tolerances (0: every one within it)."""
        tolerance = self.allowance.tolerance
        return sum(max(0.0, abs(error) - tolerance[state]) / tolerance[state] for state, error in errors.items())

    def _judge(self, record: Plan, kept_errors: dict[str, float], predicted_errors: dict[str, float]) -> None:
        """Whether the new plan's predictor flight replaces the plan in force; the reason, either way.

        The terminal conditions first: a plan that ends nearer them (:meth:`miss` at least
        :data:`MISS_PROGRESS` smaller) replaces one that misses them, whatever it turns; then the objective:
        at least ``min_gain`` better, ending no further outside the tolerance.
        """
        unit = self.objective.displayed_unit
        if record.candidate_objective is None:
            record.reason = "kept: the new plan leaves the envelope in the predictor"
            return
        # the model's terminal error on this plan: what the next plan's terminal band is shifted by
        self.model_error = {state: record.candidate_terminal_error[state] - predicted
                            for state, predicted in predicted_errors.items()}
        record.gain = self.objective.sign * (record.continuation_objective - record.candidate_objective)
        kept_miss, new_miss = self.miss(kept_errors), self.miss(record.candidate_terminal_error)
        if new_miss < (1.0 - MISS_PROGRESS) * kept_miss:
            record.accepted = True
            record.reason = (f"replaced: ends nearer the terminal conditions (miss {new_miss:.3g} tolerances "
                             f"against {kept_miss:.3g}), gains {record.gain:.3g} {unit}")
        elif new_miss > kept_miss:
            record.reason = (f"kept: the new plan ends further from the terminal conditions (miss {new_miss:.3g} "
                             f"tolerances against {kept_miss:.3g})")
        elif record.gain < self.settings.min_gain:
            record.reason = f"kept: the new plan gains {record.gain:.3g} {unit}, less than {self.settings.min_gain:g}"
        else:
            record.accepted = True
            record.reason = f"replaced: gains {record.gain:.3g} {unit} in the predictor"

    def _timed(self, record: Plan, started: float) -> Plan:
        record.plan_time_s = time.perf_counter() - started
        if self.log:
            self.log(f"  [{self.formulation}] plan {record.number} at t = {record.time_s:g} s: {record.reason} "
                     f"({record.plan_time_s:.2f} s, {record.work if record.work is not None else '-'} work)")
        return record


def steady_wind(sim: Simulation) -> tuple[float, float]:
    """JSBSim's steady horizontal wind now, north and east (m/s, the way the air moves): what the predictor is
    given (a steady vertical wind is not)."""
    north, east, _ = (sim.get(prop) * FPS_TO_MPS for prop in STEADY_WIND_PROPERTIES)
    return north, east


def replan_flight(setup: ProblemSetup, formulation: str, start_command_rad: np.ndarray,
                  settings: ReplanSettings = ReplanSettings(), *, sim: Simulation | None = None,
                  start: TrimPoint | None = None, disturbance: Disturbance = NO_DISTURBANCE,
                  open_loop: bool = True, log=None) -> Replanned:
    """Fly the scenario of ``setup`` in JSBSim with ``formulation`` re-planned every ``settings.interval_s``.

    Parameters
    ----------
    setup : ProblemSetup
        The scenario, its trim and model (:func:`flightval.pipeline.build_problem`);
        the predictor is a new JSBSim instance of its aircraft.
    formulation : str
        The formulation each plan solves (``constraints``, ``mld-paper``, ``mld-exact``, ...).
    start_command_rad : ndarray
        The start plan: the absolute command of each scenario sample, rad.
    settings : ReplanSettings
        Interval, plan grid, work per plan, trust region, least gain.
    sim : Simulation, optional
        The aircraft flown (a fresh JSBSim instance of the scenario's aircraft
        by default); a Monte Carlo draw gives one with its conditions loaded
        (:func:`flightval.perturbations.perturb`) and their ``start``.
    start : TrimPoint, optional
        Where the flight starts (default: the trim of ``setup``).
    disturbance : Disturbance
        What acts on the flown aircraft besides its command (not on the predictor).
    open_loop : bool
        Also fly the start plan open loop in the same conditions (a fresh
        JSBSim, same start and disturbance), for comparison.
    log : callable, optional
        Gets one line per plan.

    Returns
    -------
    Replanned
        The flight and every plan; after Ctrl-C, what was flown up to then.
    """
    scenario = setup.scenario
    command = np.asarray(start_command_rad, dtype=float)
    if command.shape != (scenario.horizon.samples,):
        raise FlightvalError(f"the start plan has {command.size} samples, the scenario {scenario.horizon.samples}")
    replanner = _Replanner(setup, formulation, settings, log)
    grid = replanner.grid
    spec = setup.linearization.spec
    reference = open_loop_flight(spec, start or setup.trim, scenario, command, disturbance) if open_loop else None
    real = Flight.from_trim(sim or Simulation(spec), start or setup.trim, scenario, DEFAULT_ENVELOPE,
                            disturbance=disturbance)
    plans: list[Plan] = []
    for number, sample in enumerate(grid.replan_samples()):
        if interrupt.requested() or real.stopped:
            break
        # read, not restored: the aircraft flies on untouched (its turbulence as an open-loop flight's)
        state, wind = real.sim.save_state(), steady_wind(real.sim)
        try:
            plan, tail = replanner.plan(number, sample, state, real.rows[-1]["psi"], real.start, command[sample:],
                                        wind)
        except interrupt.Interrupted:
            break
        command = np.concatenate([command[:sample], tail])
        plans.append(plan)
        real.fly(command[sample:sample + grid.interval_samples])
        _record_prediction_error(plan, real)
    stopped_by = ("interrupted" if interrupt.requested() and real.sample < grid.samples else real.diverged)
    return Replanned(formulation, settings, grid, plans, real.replay(command), reference, command, stopped_by,
                     replanner.allowance)


def _record_prediction_error(plan: Plan, real: Flight) -> None:
    """The state ``real`` is at now minus ``plan``'s prediction there (SI)."""
    predicted = plan.predicted
    if predicted is None:
        return
    row = real.sample - plan.sample
    if row >= predicted.signals["time"].size:
        return
    plan.prediction_error = {state: float(real.rows[-1][state] - predicted.signals[state][row])
                             for state in PREDICTED_STATES}


def open_loop_flight(spec, start: TrimPoint, scenario: Scenario, command_rad: np.ndarray,
                     disturbance: Disturbance = NO_DISTURBANCE) -> Replay:
    """``command_rad`` flown open loop from ``start`` in a fresh JSBSim with ``disturbance``."""
    return fly(Simulation(spec), start, scenario, command_rad, disturbance=disturbance)


# --- the command ---------------------------------------------------------------------


def flight_result(scenario: Scenario, replay: Replay | None, tolerance: dict[str, float] | None) -> dict | None:
    """What summary.json and ``--json`` say of one flight: its status, Ψ(tf) and the objective, each terminal
    state at tf (in the scenario file's units) and whether all are within ``tolerance`` (SI; None: not judged)."""
    if replay is None:
        return None
    ok = replay.status == "ok"
    finals = {final_state_key(state, "nonlinear"): (float(degrees(replay.signals[state][-1])) if ok else None)
              for state in FINAL_STATES}
    within = None
    if ok and tolerance:
        within = all(abs(replay.signals[state][-1] - value) <= tolerance[state]
                     for state, value in scenario.terminal.items())
    return {"status": replay.status, "diverged": replay.diverged,
            "psi_tf_nonlinear_deg": float(degrees(replay.heading_change_rad[-1])) if ok else None,
            "objective_nonlinear": scenario.objective.final_value(replay.signals) if ok else None,
            **finals, "within_terminal_tolerance": within}


def plans_summary(replanned: Replanned) -> dict:
    """The plans in numbers: how many, accepted, work, limits hit and the real-time factor (plan time over the
    interval): worst and median of all, and of the plans made in flight (after the first, which can be made
    before the manoeuvre starts)."""
    factors = replanned.realtime_factors()
    in_flight = factors[1:] if factors.size > 1 else factors
    return {"plans_made": len(replanned.plans), "accepted": sum(plan.accepted for plan in replanned.plans),
            "work": sum(plan.work or 0 for plan in replanned.plans),
            "limits_hit": sorted({plan.limit_hit for plan in replanned.plans if plan.limit_hit}),
            "realtime_factor_max": float(factors.max()) if factors.size else None,
            "realtime_factor_median": float(np.median(factors)) if factors.size else None,
            "realtime_factor_in_flight_max": float(in_flight.max()) if in_flight.size else None,
            "realtime_factor_in_flight_median": float(np.median(in_flight)) if in_flight.size else None}


def start_plan(setup: ProblemSetup, formulation: str, progress: bool = True):
    """The start plan: ``formulation``'s open-loop optimum on the scenario's problem (the LP first for a MILP,
    whose search starts from it), as :func:`flightval.optimize.solve_formulation` finds it.

    Raises
    ------
    FlightvalError
        No solution: the one line optimize would print.
    """
    from flightval.formulations import LP_FORMULATION
    from flightval.optimize import failure, solve_formulation

    options = setup.scenario.solver
    lp = solve_formulation(setup.problem, LP_FORMULATION, dataclasses.replace(options, backend="highspy"),
                           progress=progress)
    result = lp if formulation == LP_FORMULATION else solve_formulation(setup.problem, formulation, options,
                                                                        lp_result=lp, progress=progress)
    interrupt.check("while solving the start plan; nothing was flown")
    if not result.solve.has_solution:
        raise FlightvalError(failure(result, options, lp.solve, None) or f"{formulation}: no start plan found")
    return result


def run_replan(scenario: Scenario, formulation: str, settings: ReplanSettings = ReplanSettings(),
               out=None, aircraft_dir=None, disturbance: Disturbance = NO_DISTURBANCE,
               progress: bool = True) -> tuple[Replanned, Path, dict]:
    """``python -m flightval replan``: trim, the start plan, the re-planned flight, a new run folder.

    Returns the flight, its run folder and what summary.json says of it.

    Raises
    ------
    FlightvalError
        Settings that do not fit the scenario (before anything is solved), no start plan.
    flightval.interrupt.Interrupted
        Ctrl-C before the flight began (nothing was written).
    """
    from flightval import plots, runfolder
    from flightval.pipeline import build_problem

    settings.grid(scenario)  # the settings' errors before the trim and the solve
    setup = build_problem(scenario, aircraft_dir)
    interrupt.check("during the trim and linearization; nothing was written")
    result = start_plan(setup, formulation, progress)
    run_dir = runfolder.new_run_dir(out, "replan")
    runfolder.write_optimize_inputs(run_dir, scenario, setup.trim, setup.model, setup.problem,
                                    setup.linearization.spec.directory)
    runfolder.write_formulation(run_dir, formulation, setup.problem, setup.trim, result)
    log = _progress if progress else None
    if log:
        log(f"run folder {run_dir}")
    offset = setup.trim.value(setup.problem.control)
    replanned = replan_flight(setup, formulation, result.control + offset, settings, disturbance=disturbance,
                              log=log)
    tolerance = replanned_tolerance(replanned)
    summary = {"run_dir": str(run_dir), "versions": runfolder.versions(), "scenario": scenario.to_dict(),
               "trim": setup.trim.to_dict(), "formulation": formulation, "settings": settings.to_dict(scenario),
               "disturbance": _disturbance_dict(disturbance),
               "start_plan": {key: result.summary()[key] for key in START_PLAN_KEYS},
               "replanned": flight_result(scenario, replanned.flight, tolerance),
               "open_loop": flight_result(scenario, replanned.open_loop, tolerance),
               "terminal_tolerance": None if replanned.allowance is None else replanned.allowance.to_dict(),
               **plans_summary(replanned), "stopped_by": replanned.stopped_by}
    figures = None if replanned.interrupted else plots.replan_figures(replanned, setup.trim, scenario)
    runfolder.write_replan(run_dir, replanned, summary, figures)
    return replanned, run_dir, summary


#: What summary.json keeps of the start plan's solve (:meth:`flightval.results.FormulationResult.summary`).
START_PLAN_KEYS = ("psi_tf_deg", "objective_value", "status", "work", "limit_hit", "gap")


def replanned_tolerance(replanned: Replanned) -> dict[str, float] | None:
    """The terminal tolerance the plans were judged by (SI), None when no plan was made."""
    return None if replanned.allowance is None else dict(replanned.allowance.tolerance)


def _disturbance_dict(disturbance: Disturbance) -> dict | None:
    if disturbance is NO_DISTURBANCE:
        return None
    return {"kind": type(disturbance).__name__, **dataclasses.asdict(disturbance)}


def _progress(message: str) -> None:
    if not interrupt.requested():
        print(message, file=sys.stderr, flush=True)
