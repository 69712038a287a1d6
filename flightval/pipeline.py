"""From a scenario to its optimal control problem: aircraft, trim, closed-loop model, lateral problem.

Every command and benchmark that needs the problem of a scenario builds it
here, with :func:`build_problem`; :func:`problem_from_scenario` is the last
step, the scenario's values turned into deviations from the trim on a
discrete model.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightval.actuator_logic import Limits
from flightval.aircraft import AircraftSpec, Simulation, load_spec, position_state, rate_state
from flightval.errors import FlightvalError
from flightval.linearize import LinearModel, lateral_state_names, linearize
from flightval.problem import ActuatorSpec, OptimalControlProblem
from flightval.scenario import Scenario
from flightval.trim import TrimPoint, trim
from flightval.units import degrees


@dataclass(frozen=True)
class Linearization:
    """An aircraft trimmed at a flight condition and its closed loop linearized there.

    ``model`` is the full closed-loop model (continuous), ``lateral`` its
    lateral subsystem; ``sim`` is the JSBSim instance used, left at the trim.
    """

    spec: AircraftSpec
    sim: Simulation
    trim: TrimPoint
    model: LinearModel
    lateral: LinearModel


def linearize_at(spec: AircraftSpec, altitude_m: float, airspeed_mps: float) -> Linearization:
    """Trim ``spec`` in level flight at ``altitude_m`` (m) and ``airspeed_mps`` (m/s) and linearize there.

    Raises
    ------
    FlightvalError
        The aircraft cannot be loaded or trimmed there.
    """
    sim = Simulation(spec)
    point = trim(spec, altitude_m, airspeed_mps, sim)
    model = linearize(sim, point)
    return Linearization(spec, sim, point, model, model.subsystem(lateral_state_names(spec)))


@dataclass(frozen=True)
class ProblemSetup:
    """A scenario's optimal control problem and the linearization it was built on."""

    scenario: Scenario
    linearization: Linearization
    problem: OptimalControlProblem

    @property
    def trim(self) -> TrimPoint:
        return self.linearization.trim

    @property
    def model(self) -> LinearModel:
        """The full closed-loop model (continuous) at the trim."""
        return self.linearization.model


def build_problem(scenario: Scenario, aircraft_dir: str | None = None) -> ProblemSetup:
    """Load the scenario's aircraft, trim it, linearize the closed loop and state the lateral problem.

    Parameters
    ----------
    scenario : Scenario
        The problem to build (aircraft, flight condition, horizon, limits).
    aircraft_dir : path, optional
        Folder that holds aircraft (see :func:`flightval.aircraft.aircraft_dir`).

    Raises
    ------
    FlightvalError
        Unknown aircraft, a scenario that does not fit the aircraft (see
        :meth:`Scenario.check_aircraft`), or a failed trim.
    """
    spec = load_spec(scenario.aircraft, aircraft_dir)
    scenario.check_aircraft(spec)  # before the trim: a misnamed surface is the first thing to hear about
    found = linearize_at(spec, scenario.flight_condition.altitude_m, scenario.flight_condition.airspeed_mps)
    return ProblemSetup(scenario, found, problem_from_scenario(scenario, found.lateral, found.trim, spec))


def held_commands(scenario: Scenario, spec: AircraftSpec, trim: TrimPoint) -> dict[str, float]:
    """The commands the scenario holds over the horizon, by the aircraft's command names (absolute, in g).

    The lateral load factor command at the scenario's value, the normal one
    at the scenario's or, for ``"trim"``, at the trim's (see the manifest's roles).
    """
    roles, nz = spec.roles, scenario.fixed_commands.normal_load_factor_g
    return {roles.lateral_load_factor: scenario.fixed_commands.lateral_load_factor_g,
            roles.normal_load_factor: trim.commands[roles.normal_load_factor] if nz is None else nz}


def problem_from_scenario(scenario: Scenario, lateral: LinearModel, trim: TrimPoint,
                          spec: AircraftSpec) -> OptimalControlProblem:
    """The scenario's problem on the continuous ``lateral`` model, discretized as the scenario says.

    Values become deviations from ``trim``. Actuators of the scenario that
    are not in the model (the elevator, for the lateral problem) are left
    out here; their limits act in the replay. ``spec`` is the aircraft
    trimmed and linearized (its command roles and surfaces).

    Raises
    ------
    FlightvalError
        A scenario that does not fit ``spec``, a trim deflection outside its
        limits, or a terminal state the model lacks.
    """
    scenario.check_aircraft(spec)
    model = lateral.discretize(scenario.dt_s, scenario.horizon.discretization)
    offsets = {}

    def deviation(name: str, value: float) -> float:
        offsets[name] = trim.value(name)
        return value - offsets[name]

    (control_name, limits), = scenario.controls.items()
    fixed_dev = {name: deviation(name, value) for name, value in held_commands(scenario, spec, trim).items()
                 if name in model.input_names}
    actuators = []
    for name, lim in scenario.actuators.items():
        position, rate = position_state(name), rate_state(name)
        if position not in model.state_names:
            continue
        p0 = trim.value(position)
        actuators.append(ActuatorSpec(
            name, position, rate,
            Limits(lim.position_min_rad - p0, lim.position_max_rad - p0, lim.rate_min_rad_s, lim.rate_max_rad_s),
            lim.saturation))
        if not (lim.position_min_rad < p0 < lim.position_max_rad):
            raise FlightvalError(f"scenario {scenario.source or scenario.name}: actuators.{name}: the trim "
                                 f"position {degrees(p0):.2f} deg is outside the position limits")
    for state in scenario.terminal:
        model.state_index(state)
    # the objective is reported as the CSVs hold its state: the trim's value plus the deviation
    offsets.setdefault(scenario.objective.state, trim.value(scenario.objective.state))
    return OptimalControlProblem(
        model=model, samples=scenario.horizon.samples, block_samples=scenario.horizon.binary_block_samples,
        control=control_name,
        control_bounds=(deviation(control_name, limits.min_rad), limits.max_rad - offsets[control_name]),
        fixed_inputs=fixed_dev,
        terminal={state: deviation(state, value) for state, value in scenario.terminal.items()},
        objective_state=scenario.objective.state, objective_sense=scenario.objective.sense,
        actuators=tuple(actuators), trim_offsets=offsets, command_rate_limit_rad_s=limits.rate_limit_rad_s)
