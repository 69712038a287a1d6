"""Trim: straight and level flight with the engines running and the FCS in the loop.

The trim is solved on JSBSim's own model. Its unknowns are the angle of
attack, the throttle and the elevator deflection; every other state follows
from straight and level flight (wings level, no sideslip, theta = alpha, no
rates). At trim every loop error of the FCS is zero, so the elevator's
integrator equals the elevator deflection, the actuator sits at its command
with zero rate, and the normal-load-factor command equals the load factor
measured (``nz_c at trim``). JSBSim evaluates the derivatives; a root finder
drives u_dot, w_dot and q_dot to zero, and the result is accepted only when
every derivative of the aircraft, rigid body and FCS, is within tolerance.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import least_squares

from flightval.aircraft import AircraftSpec, RigidBodyState, Simulation, position_state
from flightval.errors import FlightvalError
from flightval.units import degrees, radians

#: Acceptance of a trim: translational (m/s^2) and rotational (rad/s^2) residuals.
ACCEL_TOLERANCE_MPS2 = 1e-3
ANGULAR_ACCEL_TOLERANCE_RAD_S2 = 1e-4
#: Residual allowed on any FCS state derivative, in its unit per second.
FCS_TOLERANCE = 1e-6

ALPHA_BOUNDS_RAD = (radians(-10.0), radians(20.0))
#: The root finder's scale of each unknown (alpha rad, throttle, elevator rad): the size of a step that matters.
_UNKNOWN_SCALES = (0.01, 0.05, 0.01)
#: Altitudes above sea level (m) a trim is tried at: JSBSim's standard atmosphere is the ICAO one to 15 km,
#: well above where a propeller aircraft flies.
ALTITUDE_RANGE_M = (0.0, 15000.0)
#: True airspeeds (m/s) a trim is tried at: above 0 and up to about Mach 3, beyond any aircraft flying level.
AIRSPEED_RANGE_MPS = (0.0, 1000.0)


@dataclass(frozen=True)
class TrimPoint:
    """A trimmed flight condition: what later stages start from (SI, rad).

    ``fcs_states`` holds every FCS state by name and ``commands`` every FCS
    command; with ``rigid_body`` and ``throttle`` they restore the trim in
    JSBSim exactly (see :func:`apply_trim`). ``elevator_rad`` is the trim
    elevator's deflection (the manifest's ``trim.elevator_surface``).
    """

    aircraft: str
    altitude_m: float
    airspeed_mps: float
    alpha_rad: float
    theta_rad: float
    throttle: float
    elevator_rad: float
    rigid_body: RigidBodyState
    fcs_states: dict[str, float]
    commands: dict[str, float]
    residuals: dict[str, float]
    mass_kg: float
    jsbsim_dt_s: float
    surfaces_rad: dict[str, float] = field(default_factory=dict)
    tank_contents_kg: tuple[float, ...] = ()

    def value(self, name: str) -> float:
        """Value at the trim of a linear-model state or input named ``name`` (SI), e.g. ``"alpha"``."""
        rigid = {"airspeed": self.airspeed_mps, "alpha": self.alpha_rad, "q": 0.0, "theta": self.theta_rad,
                 "altitude": self.altitude_m, "beta": 0.0, "p": 0.0, "r": 0.0, "phi": 0.0,
                 "psi": self.rigid_body.psi_rad}
        for table in (rigid, self.fcs_states, self.commands):
            if name in table:
                return table[name]
        raise FlightvalError(f"no trim value for '{name}'")

    def heading_change_rad(self, psi_rad):
        """Heading ``psi_rad`` (rad, a float or an array) minus the trim's: the heading change the optimizer
        minimizes and every file and figure shows, rad."""
        return psi_rad - self.rigid_body.psi_rad

    def to_dict(self) -> dict:
        """Plain-data form for JSON, SI units with the unit in each key."""
        return {
            "aircraft": self.aircraft,
            "altitude_m": self.altitude_m,
            "airspeed_mps": self.airspeed_mps,
            "alpha_rad": self.alpha_rad,
            "theta_rad": self.theta_rad,
            "alpha_deg": degrees(self.alpha_rad),
            "theta_deg": degrees(self.theta_rad),
            "throttle": self.throttle,
            "elevator_rad": self.elevator_rad,
            "elevator_deg": degrees(self.elevator_rad),
            "surfaces_deg": {k: degrees(v) for k, v in self.surfaces_rad.items()},
            "mass_kg": self.mass_kg,
            "tank_contents_kg": list(self.tank_contents_kg),
            "jsbsim_dt_s": self.jsbsim_dt_s,
            "rigid_body": asdict(self.rigid_body),
            "fcs_states": dict(self.fcs_states),
            "commands": dict(self.commands),
            "residuals": dict(self.residuals),
        }

    @classmethod
    def from_dict(cls, data: dict) -> TrimPoint:
        """Inverse of :meth:`to_dict`."""
        return cls(
            aircraft=data["aircraft"], altitude_m=data["altitude_m"], airspeed_mps=data["airspeed_mps"],
            alpha_rad=data["alpha_rad"], theta_rad=data["theta_rad"], throttle=data["throttle"],
            elevator_rad=data["elevator_rad"],
            rigid_body=RigidBodyState(**data["rigid_body"]), fcs_states=dict(data["fcs_states"]),
            commands=dict(data["commands"]), residuals=dict(data["residuals"]),
            mass_kg=data["mass_kg"], jsbsim_dt_s=data["jsbsim_dt_s"],
            tank_contents_kg=tuple(data["tank_contents_kg"]),
            surfaces_rad={k: radians(v) for k, v in data["surfaces_deg"].items()})


def _level_state(altitude_m: float, airspeed_mps: float, alpha_rad: float) -> RigidBodyState:
    return RigidBodyState(altitude_m=altitude_m,
                          u_mps=airspeed_mps * math.cos(alpha_rad), v_mps=0.0,
                          w_mps=airspeed_mps * math.sin(alpha_rad),
                          theta_rad=alpha_rad)


def _fcs_at_rest(spec: AircraftSpec, elevator_rad: float) -> dict[str, float]:
    """FCS states at trim: integrators and surfaces at rest, the elevator holding ``elevator_rad``."""
    states = {s.name: 0.0 for s in spec.fcs_states}
    states[spec.trim_elevator_integrator] = elevator_rad
    states[position_state(spec.trim_elevator_surface)] = elevator_rad
    return states


def apply_trim(sim: Simulation, trim: TrimPoint) -> None:
    """Put ``sim`` exactly at ``trim`` (rigid body, FCS states, commands, throttle, fuel)."""
    sim.set_tank_contents_kg(trim.tank_contents_kg)
    sim.set_throttle(trim.throttle)
    for name, value in trim.commands.items():
        sim.set_command(name, value)
    sim.set_rigid_body(trim.rigid_body)
    sim.set_fcs_states(trim.fcs_states)
    sim.initialize()


def _evaluate(sim: Simulation, altitude_m: float, airspeed_mps: float,
              alpha_rad: float, throttle: float, elevator_rad: float) -> tuple[dict, dict]:
    """Derivatives of the aircraft at a candidate trim, with nz_c set to the measured nz."""
    spec = sim.spec
    sim.set_throttle(throttle)
    sim.set_command(spec.roles.roll_angle, 0.0)
    sim.set_command(spec.roles.lateral_load_factor, 0.0)
    sim.set_rigid_body(_level_state(altitude_m, airspeed_mps, alpha_rad))
    sim.set_fcs_states(_fcs_at_rest(spec, elevator_rad))
    sim.initialize()
    # nz_c at trim is the load factor the aircraft flies; with it the normal
    # loop's error is zero and the elevator command equals the integrator.
    sim.set_command(spec.roles.normal_load_factor, sim.load_factors_g()[1])
    sim.evaluate()
    return sim.rigid_body_derivatives(), sim.fcs_derivatives()


def _scaled_residual(rigid: dict[str, float]) -> np.ndarray:
    """u_dot, w_dot and q_dot, scaled so that one unit is one acceptance tolerance in each row."""
    return np.array([rigid["u_dot"] / ACCEL_TOLERANCE_MPS2,
                     rigid["w_dot"] / ACCEL_TOLERANCE_MPS2,
                     rigid["q_dot"] / ANGULAR_ACCEL_TOLERANCE_RAD_S2])


def _why_not_trimmed(sim: Simulation, altitude_m: float, airspeed_mps: float, found: _Candidate,
                     elevator_bounds: tuple[float, float]) -> str:
    """Why the trim failed: the unknowns a limit holds back, else the residuals; ``sim`` is left anywhere.

    A limit holds an unknown back only when a step off it makes the residual
    worse: an unknown the residual does not depend on (the throttle at 400
    m/s, where it no longer changes the thrust) ends at whichever limit the
    root finder's first steps took it to, and is not why.
    """
    spec = sim.spec
    alpha, throttle, elevator_rad = found.unknowns
    labels = (f"alpha {degrees(alpha):.1f} deg", f"throttle {throttle:.2f}",
              f"{spec.trim_elevator_surface} {degrees(elevator_rad):.1f} deg")
    bounds = (ALPHA_BOUNDS_RAD, (0.0, 1.0), elevator_bounds)
    worst = np.linalg.norm(_scaled_residual(found.residuals))
    held = []
    for i, (value, (low, high), step) in enumerate(zip(found.unknowns, bounds, _UNKNOWN_SCALES)):
        if min(abs(value - low), abs(value - high)) >= 1e-6:
            continue
        moved = list(found.unknowns)
        moved[i] += step if abs(value - low) < 1e-6 else -step
        rigid, _ = _evaluate(sim, altitude_m, airspeed_mps, *moved)
        if np.linalg.norm(_scaled_residual(rigid)) > worst * (1.0 + 1e-6):
            held.append(labels[i])
    if held:
        return f"{', '.join(held)} at its limit"
    residuals = found.residuals
    return (f"residual u_dot {residuals['u_dot']:.2g} m/s2, w_dot {residuals['w_dot']:.2g} m/s2, "
            f"q_dot {residuals['q_dot']:.2g} rad/s2")


@dataclass(frozen=True)
class _Candidate:
    """The root finder's answer at one condition and the derivatives there."""

    unknowns: tuple[float, float, float]  # alpha (rad), throttle, elevator (rad)
    residuals: dict[str, float]
    worst_fcs: float

    @property
    def converged(self) -> bool:
        """Every derivative within the acceptance tolerances."""
        r = self.residuals
        return (max(abs(r[k]) for k in ("u_dot", "v_dot", "w_dot")) < ACCEL_TOLERANCE_MPS2
                and max(abs(r[k]) for k in ("p_dot", "q_dot", "r_dot")) < ANGULAR_ACCEL_TOLERANCE_RAD_S2
                and abs(self.worst_fcs) < FCS_TOLERANCE)


def _solve(sim: Simulation, altitude_m: float, airspeed_mps: float,
           elevator_bounds: tuple[float, float]) -> _Candidate:
    """Drive u_dot, w_dot and q_dot to zero over alpha, throttle and elevator; ``sim`` is left at the answer."""

    def residual(x: np.ndarray) -> np.ndarray:
        return _scaled_residual(_evaluate(sim, altitude_m, airspeed_mps, *x)[0])

    lower = [ALPHA_BOUNDS_RAD[0], 0.0, elevator_bounds[0]]
    upper = [ALPHA_BOUNDS_RAD[1], 1.0, elevator_bounds[1]]
    x0 = np.array([radians(4.0), 0.5, 0.0])
    solution = least_squares(residual, x0, bounds=(lower, upper), method="trf",
                             x_scale=_UNKNOWN_SCALES, diff_step=1e-7,
                             xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=200)
    unknowns = tuple(float(v) for v in solution.x)
    rigid, fcs = _evaluate(sim, altitude_m, airspeed_mps, *unknowns)
    return _Candidate(unknowns, {k: rigid[k] for k in ("u_dot", "v_dot", "w_dot", "p_dot", "q_dot", "r_dot")},
                      max(fcs.values(), key=abs))


#: How far below the trim altitude the terrain is moved to trim in the air (see :func:`_on_the_ground`), m.
_TERRAIN_OUT_OF_THE_WAY_M = 1000.0


def _on_the_ground(sim: Simulation, altitude_m: float, airspeed_mps: float,
                   elevator_bounds: tuple[float, float]) -> str:
    """Why a trim with a contact point in the ground is refused, with the lowest altitude where it is clear.

    The trim is solved once more with the terrain moved out of the way, so
    that no ground reaction acts: the attitude of level flight in the air.
    At that attitude the lowest contact point is ``depth`` below the centre
    of gravity (JSBSim computes its height from the contact locations of the
    model), so the gear is clear above the terrain plus ``depth``.
    """
    terrain_m = sim.terrain_elevation_m()
    moved_m = altitude_m - _TERRAIN_OUT_OF_THE_WAY_M
    sim.set_terrain_elevation_m(moved_m)
    try:
        in_the_air = _solve(sim, altitude_m, airspeed_mps, elevator_bounds)
        depth_m = altitude_m - moved_m - sim.gear_clearance_m()
        why = None if in_the_air.converged else _why_not_trimmed(sim, altitude_m, airspeed_mps, in_the_air,
                                                                 elevator_bounds)
    finally:
        sim.set_terrain_elevation_m(terrain_m)
    where = f"the landing gear is on the ground there (terrain at {terrain_m:g} m above sea level)"
    if why is not None:
        return f"{where}, and the condition does not trim in the air either ({why})"
    # rounded up to the centimetre, so that the altitude printed does trim
    lowest_cm = math.ceil(100.0 * (terrain_m + depth_m))
    return (f"{where}: in level flight at {airspeed_mps:g} m/s (alpha {degrees(in_the_air.unknowns[0]):.2f} "
            f"deg) its lowest contact point is {depth_m:.3f} m below the centre of gravity, so the gear is clear "
            f"from {lowest_cm / 100:.2f} m up")


def trim(spec: AircraftSpec, altitude_m: float, airspeed_mps: float,
         sim: Simulation | None = None) -> TrimPoint:
    """Trim straight and level flight.

    Parameters
    ----------
    spec : AircraftSpec
        The aircraft.
    altitude_m : float
        Altitude above sea level, m (within :data:`ALTITUDE_RANGE_M`, and
        high enough for the landing gear to be clear of the terrain).
    airspeed_mps : float
        True airspeed, m/s (within :data:`AIRSPEED_RANGE_MPS`).
    sim : Simulation, optional
        A loaded instance to use; a new one is made otherwise. It is left at the trim.

    Returns
    -------
    TrimPoint

    Raises
    ------
    FlightvalError
        Invalid condition, a landing gear in the ground (with the lowest
        altitude where it is clear), or no trim within the tolerances
        (outside the aircraft's envelope).
    """
    low, high = ALTITUDE_RANGE_M
    if not (math.isfinite(altitude_m) and low <= altitude_m <= high):
        raise FlightvalError(f"altitude must be between {low:g} and {high:g} m, got {altitude_m} m")
    if not (math.isfinite(airspeed_mps) and 0.0 < airspeed_mps <= AIRSPEED_RANGE_MPS[1]):
        raise FlightvalError(f"airspeed must be positive and at most {AIRSPEED_RANGE_MPS[1]:g} m/s "
                             f"(about Mach 3), got {airspeed_mps} m/s")
    if sim is None:
        sim = Simulation(spec)
    elevator = spec.surfaces[spec.trim_elevator_surface]
    elevator_bounds = (sim.get(elevator.prop("position-min-rad")),
                       sim.get(elevator.prop("position-max-rad")))
    found = _solve(sim, altitude_m, airspeed_mps, elevator_bounds)
    failure = f"cannot trim {spec.name} in level flight at {altitude_m:g} m, {airspeed_mps:g} m/s"
    clearance_m = sim.gear_clearance_m()
    if clearance_m is not None and clearance_m <= 0.0:
        # ground reactions hold the aircraft up: whatever the root finder found is not flight
        raise FlightvalError(f"{failure}: {_on_the_ground(sim, altitude_m, airspeed_mps, elevator_bounds)}")
    if not found.converged:
        why = _why_not_trimmed(sim, altitude_m, airspeed_mps, found, elevator_bounds)
        raise FlightvalError(f"{failure} ({why}); the condition is outside its envelope, try another airspeed "
                             "or altitude")
    alpha, throttle, elevator_rad = found.unknowns
    commands = {name: sim.command(name) for name in spec.commands}
    states = sim.fcs_states()
    return TrimPoint(
        aircraft=spec.name, altitude_m=altitude_m, airspeed_mps=airspeed_mps,
        alpha_rad=alpha, theta_rad=alpha, throttle=throttle, elevator_rad=elevator_rad,
        rigid_body=_level_state(altitude_m, airspeed_mps, alpha),
        fcs_states=states, commands=commands, residuals=found.residuals,
        mass_kg=sim.mass_kg(), jsbsim_dt_s=sim.dt_s, tank_contents_kg=sim.tank_contents_kg(),
        surfaces_rad={name: states[position_state(name)] for name in spec.surfaces})
