"""Monte Carlo replay conditions: what one draw changes about the air and the aircraft before it flies.

A draw flies a command open loop from its trim, as :func:`flightval.validate.fly`
does, in perturbed conditions:

- **Turbulence**: JSBSim's own Dryden model (``FGWinds``, MIL-F-8785C scale
  lengths and intensities), ``atmosphere/turb-type`` 3 (``ttMilspec``, the
  MIL-STD-1797A discretization). Its Tustin variant (type 4) divides by the
  time step, and JSBSim's zero-step initialization (``run_ic``) turns its
  state into NaN, so it is not offered. The intensity names are JSBSim's:
  light, moderate and severe set ``windspeed_at_20ft_AGL-fps`` to 25, 50,
  75 ft/s and the probability-of-exceedance curve (``severity``) to 3, 4, 6;
  above 2000 ft only the curve matters. Its random numbers come from a
  generator of its own, seeded through ``atmosphere/randomseed``.
- **Steady wind**, horizontal (JSBSim's initial conditions hold a horizontal
  wind only). The aircraft starts trimmed *relative to the air*: its ground
  velocity is the trim's air velocity plus the wind. A uniform steady wind
  then moves the ground track and nothing else: heading, bank and load
  factors are those of still air (``tests/test_perturbations.py``).
- **Payload**: the point mass of the aircraft's ``mass_balance`` its
  manifest names (``payload_point_mass``; zero weight in the shipped XML),
  given a weight and a location relative to the trim's centre of gravity.
  It moves mass, CG and inertia together, as real payload does; the CG
  shift is m·d/(M + m).

A **discrete gust** (:class:`Gust`) is no draw's but the worst-case
search's (:mod:`flightval.worst_case`): the standard 1-cosine gust, vertical
and lateral, which :func:`flightval.validate.fly` applies sample by sample
through JSBSim's ``atmosphere/gust-*-fps``; JSBSim adds them to the steady
wind and the turbulence (``FGWinds``: total = wind + gust + cosine gust +
turbulence), so a gust leaves both as they were.

Every draw is reproducible: draw k of case c takes its values and its JSBSim
seed from ``numpy.random.SeedSequence(seed, spawn_key=(c, k))``, so it does
not depend on which worker flies it, or when.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace

import numpy as np

from flightval.aircraft import PAYLOAD_KEY, AircraftSpec, Simulation
from flightval.errors import FlightvalError
from flightval.order_statistics import DEFAULT_CONFIDENCE, DEFAULT_COVERAGE, ToleranceBound, draws_needed, percent
from flightval.trim import TrimPoint, apply_trim
from flightval.units import FPS_TO_MPS, INCH_TO_M, MPS_TO_FPS, degrees, inches_from_m, lbs_from_kg

#: ``atmosphere/turb-type`` of JSBSim's Dryden model in its MIL-STD-1797A form.
TURBULENCE_MILSPEC = 3
#: Intensity -> (windspeed at 20 ft, ft/s; probability-of-exceedance curve), JSBSim's FGWinds table.
TURBULENCE_INTENSITIES = {"none": (0.0, 0), "light": (25.0, 3), "moderate": (50.0, 4), "severe": (75.0, 6)}
#: Bounded quantities of a draw, each drawn uniformly within [lower, upper] (SI).
RANGES = ("wind_north_mps", "wind_east_mps", "payload_mass_kg", "payload_x_m", "payload_y_m", "payload_z_m")
#: JSBSim reads its seed as a C int.
_SEED_MASK = 0x7FFFFFFF


@dataclass(frozen=True)
class Perturbation:
    """The conditions of one draw (SI).

    ``payload_offset_m`` locates the payload from the trim's CG in JSBSim's
    structural frame (x aft, y right, z up). ``jsbsim_seed`` seeds the
    turbulence.
    """

    jsbsim_seed: int
    turbulence: str
    wind_north_mps: float
    wind_east_mps: float
    payload_mass_kg: float
    payload_offset_m: tuple[float, float, float]

    @classmethod
    def of(cls, values: dict[str, float], jsbsim_seed: int, turbulence: str) -> Perturbation:
        """The conditions of ``values`` (each name of :data:`RANGES` -> its value, SI) in ``turbulence`` seeded by
        ``jsbsim_seed``."""
        return cls(jsbsim_seed=jsbsim_seed, turbulence=turbulence,
                   wind_north_mps=values["wind_north_mps"], wind_east_mps=values["wind_east_mps"],
                   payload_mass_kg=values["payload_mass_kg"],
                   payload_offset_m=(values["payload_x_m"], values["payload_y_m"], values["payload_z_m"]))

    def to_dict(self) -> dict:
        """Plain data for a CSV row or JSON (SI, the unit in every key)."""
        x, y, z = self.payload_offset_m
        return {"jsbsim_seed": self.jsbsim_seed, "turbulence": self.turbulence,
                "wind_north_mps": self.wind_north_mps,
                "wind_east_mps": self.wind_east_mps, "payload_mass_kg": self.payload_mass_kg,
                "payload_x_m": x, "payload_y_m": y, "payload_z_m": z}


@dataclass(frozen=True)
class MonteCarlo:
    """How many draws, their seed, and the distribution of each draw's conditions.

    ``ranges`` maps each name of :data:`RANGES` to (lower, upper), SI; a
    quantity not perturbed has (0, 0). ``coverage`` and ``confidence`` are the
    statement the draws are to support (:mod:`flightval.order_statistics`), as
    the table gave them (None: not given, :attr:`bound` takes 95 %/95 %).
    """

    draws: int
    seed: int
    turbulence: str
    ranges: dict[str, tuple[float, float]]
    coverage: float | None = None
    confidence: float | None = None

    @property
    def bound(self) -> ToleranceBound:
        """What the draws say: the order statistic that bounds the ``coverage``-quantile with ``confidence``."""
        return ToleranceBound.of(self.draws, DEFAULT_COVERAGE if self.coverage is None else self.coverage,
                                 DEFAULT_CONFIDENCE if self.confidence is None else self.confidence)

    def unit_coordinates(self, case_index: int, draw_index: int) -> tuple[int, np.ndarray]:
        """(JSBSim seed, one uniform number in [0, 1) per name of :data:`RANGES`) of draw ``draw_index`` of case
        ``case_index``: a pure function of (seed, case, draw)."""
        sequence = np.random.SeedSequence(self.seed, spawn_key=(case_index, draw_index))
        jsbsim_sequence, value_sequence = sequence.spawn(2)
        # every range is drawn, perturbed or not, so a draw's values never depend on which others are
        units = np.random.default_rng(value_sequence).random(len(RANGES))
        return int(jsbsim_sequence.generate_state(1)[0]) & _SEED_MASK, units

    def draw(self, case_index: int, draw_index: int) -> Perturbation:
        """The conditions of draw ``draw_index`` of case ``case_index``: its :meth:`unit_coordinates` in the
        ranges."""
        jsbsim_seed, units = self.unit_coordinates(case_index, draw_index)
        return perturbation_at(self.ranges, dict(zip(RANGES, units)), jsbsim_seed, self.turbulence)

    def to_dict(self) -> dict:
        """The ``[monte_carlo]`` table as used."""
        # the statement only where the table gave one: an earlier sweep's folder reads back as the same sweep
        stated = {key: value for key, value in (("coverage", self.coverage), ("confidence", self.confidence))
                  if value is not None}
        return {"draws": self.draws, "seed": self.seed, "turbulence": self.turbulence,
                **{name: list(self.ranges[name]) for name in RANGES}, **stated}


def from_unit(bounds: tuple[float, float], unit: float) -> float:
    """The point ``unit`` (0 to 1) of ``bounds`` (lower, upper): numpy's uniform's own arithmetic, so a number
    numpy drew in [0, 1) is the value its ``uniform`` would have drawn in the bounds, to the last bit."""
    lower, upper = bounds
    return float(lower + (upper - lower) * unit)


def perturbation_at(ranges: dict[str, tuple[float, float]], units: dict[str, float], jsbsim_seed: int,
                    turbulence: str) -> Perturbation:
    """The conditions at ``units`` (name of :data:`RANGES` -> 0 to 1, :func:`from_unit`) of ``ranges`` (SI), with
    the turbulence ``turbulence`` seeded by ``jsbsim_seed``."""
    return Perturbation.of({name: from_unit(ranges[name], units[name]) for name in RANGES}, jsbsim_seed, turbulence)


def monte_carlo_from_dict(data: dict, where: str) -> MonteCarlo:
    """Validate a ``[monte_carlo]`` table: ``draws`` or the statement they are for, ``seed``, optional turbulence,
    wind and payload.

    Parameters
    ----------
    data : dict
        The table: ``draws`` (at least 1) and/or ``coverage`` and ``confidence``
        (fractions in (0, 1); left out, 0.95: without ``draws``, the draws are
        the fewest that make the statement, :func:`flightval.order_statistics.draws_needed`),
        ``seed`` (an integer of at least 0),
        ``turbulence`` (a key of :data:`TURBULENCE_INTENSITIES`, default
        ``"none"``) and any of :data:`RANGES` as ``[lower, upper]`` (a
        quantity left out is not perturbed).
    where : str
        What to name in messages (the file).

    Raises
    ------
    FlightvalError
        An unknown key, or a value of the wrong type or range.
    """
    if not isinstance(data, dict):
        raise FlightvalError(f"{where}: [monte_carlo] must be a table")
    known = ("draws", "coverage", "confidence", "seed", "turbulence", *RANGES)
    for key in data:
        if key not in known:
            raise FlightvalError(f"{where}: unknown key 'monte_carlo.{key}' (known: {', '.join(known)})")
    coverage, confidence = (_fraction(data, key, where) for key in ("coverage", "confidence"))
    draws, seed = _draws(data, coverage, confidence, where), data.get("seed")
    for key, value, minimum in (("draws", draws, 1), ("seed", seed, 0)):
        if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
            raise FlightvalError(f"{where}: monte_carlo.{key} must be an integer of at least {minimum}, "
                                 f"got {value!r}")
    turbulence = data.get("turbulence", "none")
    if turbulence not in TURBULENCE_INTENSITIES:
        raise FlightvalError(f"{where}: monte_carlo.turbulence must be one of {', '.join(TURBULENCE_INTENSITIES)}, "
                             f"got {turbulence!r}")
    ranges = {name: range_from(data.get(name, [0.0, 0.0]), f"monte_carlo.{name}", where) for name in RANGES}
    return MonteCarlo(draws, seed, turbulence, ranges, coverage, confidence)

def _fraction(data: dict, key: str, where: str) -> float | None:
    """``coverage`` or ``confidence`` of the table: a fraction strictly between 0 and 1, or None if not given."""
    value = data.get(key)
    if value is None:
        return None
    if not (isinstance(value, (int, float)) and not isinstance(value, bool) and 0.0 < value < 1.0):
        raise FlightvalError(f"{where}: monte_carlo.{key} must be a fraction between 0 and 1 (0.95 for 95 %), "
                             f"got {value!r}")
    return float(value)


def _draws(data: dict, coverage: float | None, confidence: float | None, where: str):
    """``draws`` as given (checked by the caller), or the fewest the statement asked needs; refused when
    neither is given, or when the draws given are too few for the statement the table asks."""
    if coverage is None and confidence is None:
        if "draws" not in data:
            raise FlightvalError(f"{where}: monte_carlo: give draws, or coverage and confidence (e.g. 0.95 and "
                                 "0.95) for the fewest draws that state them")
        return data["draws"]
    coverage = DEFAULT_COVERAGE if coverage is None else coverage
    confidence = DEFAULT_CONFIDENCE if confidence is None else confidence
    try:
        needed = draws_needed(coverage, confidence)
    except ValueError as error:
        raise FlightvalError(f"{where}: monte_carlo: {error}; ask for less") from None
    draws = data.get("draws", needed)
    if isinstance(draws, int) and not isinstance(draws, bool) and 1 <= draws < needed:
        raise FlightvalError(f"{where}: monte_carlo.draws = {draws} is too few for {percent(coverage)} % of "
                             f"flights with {percent(confidence)} % confidence: it needs at least {needed} "
                             "(leave draws out for exactly that many)")
    return draws


def range_from(value, key: str, where: str) -> tuple[float, float]:
    """A ``[lower, upper]`` of a table (``key`` its dotted name, ``where`` the file), as floats.

    Raises
    ------
    FlightvalError
        Not two finite numbers with lower <= upper, or a negative payload mass.
    """
    if not (isinstance(value, list) and len(value) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
            and value[0] <= value[1]):
        raise FlightvalError(f"{where}: {key} must be [lower, upper], two numbers with lower <= upper, got {value!r}")
    if key.endswith("payload_mass_kg") and value[0] < 0.0:
        raise FlightvalError(f"{where}: {key} must not be negative (a payload adds mass), got {value}")
    return float(value[0]), float(value[1])


def payload_index(spec: AircraftSpec) -> int:
    """Index of the payload point mass (the manifest's ``payload_point_mass``) in the aircraft's ``mass_balance``.

    Raises
    ------
    FlightvalError
        The manifest names no payload point mass, or the model has no point
        mass of that name (a draw with a payload needs one).
    """
    if spec.payload_point_mass is None:
        raise FlightvalError(f"{spec.manifest}: no key {PAYLOAD_KEY}, so aircraft '{spec.name}' takes no payload; "
                             f'name a zero-weight <pointmass> of its mass_balance there ({PAYLOAD_KEY} = "payload", '
                             "as aircraft/twin_turboprop/flightval.toml has) to vary its mass and CG")
    path = spec.model_file
    names = [p.get("name") for p in ET.parse(path).getroot().iter("pointmass")]
    if spec.payload_point_mass not in names:
        raise FlightvalError(f"aircraft '{spec.name}' has no point mass named '{spec.payload_point_mass}' "
                             f"({PAYLOAD_KEY} of {spec.manifest}); add <pointmass name=\"{spec.payload_point_mass}\"> "
                             f"with zero weight to the mass_balance of {path} "
                             "(as aircraft/twin_turboprop/twin_turboprop.xml has) to vary its mass and CG")
    return names.index(spec.payload_point_mass)


def _body_from_ned(trim: TrimPoint, north: float, east: float, down: float) -> np.ndarray:
    """A vector given in north-east-down axes, in the trim attitude's body axes."""
    body = trim.rigid_body
    (cf, sf), (ct, st), (cp, sp) = ((math.cos(a), math.sin(a)) for a in (body.phi_rad, body.theta_rad, body.psi_rad))
    ned_to_body = np.array([
        [ct * cp, ct * sp, -st],
        [sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct],
        [cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct]])
    return ned_to_body @ np.array([north, east, down])


def perturb(sim: Simulation, trim: TrimPoint, perturbation: Perturbation) -> tuple[TrimPoint, dict[str, float]]:
    """Load a draw's conditions into ``sim``; return the start that :func:`flightval.validate.fly` takes.

    The payload is placed from the CG of ``trim``; the wind goes into
    JSBSim's initial conditions with a ground velocity that keeps the trim's
    velocity relative to the air; the turbulence is switched on and seeded.
    ``sim`` must be fresh (one per flight): JSBSim keeps the turbulence
    filters' states from one flight to the next.

    Returns
    -------
    (TrimPoint, dict)
        ``trim`` with the ground-relative body velocities of the wind, and
        the mass properties with the payload (:func:`mass_properties`).
    """
    p = perturbation
    apply_trim(sim, trim)  # the CG with the trim's fuel, before the payload
    if p.payload_mass_kg > 0.0:
        index = payload_index(sim.spec)
        cg_in = [sim.get(f"inertia/cg-{axis}-in") for axis in "xyz"]
        sim.set(f"inertia/pointmass-weight-lbs[{index}]", lbs_from_kg(p.payload_mass_kg))
        for axis, cg, offset_m in zip("XYZ", cg_in, p.payload_offset_m):
            sim.set(f"inertia/pointmass-location-{axis}-inches[{index}]", cg + inches_from_m(offset_m))
        apply_trim(sim, trim)
    mass = mass_properties(sim)
    set_initial_wind(sim, p.wind_north_mps, p.wind_east_mps)
    wind_body_mps = _body_from_ned(trim, p.wind_north_mps, p.wind_east_mps, 0.0)
    body = trim.rigid_body
    start = replace(trim, rigid_body=replace(body, u_mps=body.u_mps + wind_body_mps[0],
                                             v_mps=body.v_mps + wind_body_mps[1],
                                             w_mps=body.w_mps + wind_body_mps[2]))
    windspeed_fps, severity = TURBULENCE_INTENSITIES[p.turbulence]
    if severity:
        sim.set("atmosphere/randomseed", p.jsbsim_seed)
        sim.set("atmosphere/turb-type", TURBULENCE_MILSPEC)
        sim.set("atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps", windspeed_fps)
        sim.set("atmosphere/turbulence/milspec/severity", severity)
    return start, mass


def set_initial_wind(sim: Simulation, north_mps: float, east_mps: float) -> None:
    """Put a steady horizontal wind into JSBSim's initial conditions (north and east the way the air moves, m/s),
    where every initialization, and every restored state, finds it; the initial velocities stay relative to
    the ground."""
    north_fps, east_fps = north_mps * MPS_TO_FPS, east_mps * MPS_TO_FPS
    # the magnitude first: JSBSim points a wind set from zero north, then turns it to the direction,
    # which is where the air goes (north 0, east 90 deg)
    sim.set("ic/vw-mag-fps", math.hypot(north_fps, east_fps))
    sim.set("ic/vw-dir-deg", degrees(math.atan2(east_fps, north_fps)))


def mass_properties(sim: Simulation) -> dict[str, float]:
    """Mass (kg) and CG (m, structural frame: x aft, y right, z up) of ``sim`` now."""
    return {"mass_kg": sim.mass_kg(), **{f"cg_{axis}_m": sim.get(f"inertia/cg-{axis}-in") * INCH_TO_M
                                         for axis in "xyz"}}


#: JSBSim's gust components, north-east-down, ft/s: added to the steady wind and the turbulence, kept until written.
GUST_PROPERTIES = tuple(f"atmosphere/gust-{axis}-fps" for axis in ("north", "east", "down"))
#: What a flight with a :class:`Gust` records at each sample besides its signals: the air's velocity JSBSim flew
#: the sample's last frame in (steady wind, turbulence and gust together), north-east-down, SI.
WIND_SIGNALS = {"wind_north": "m/s", "wind_east": "m/s", "wind_down": "m/s"}


@dataclass(frozen=True)
class Gust:
    """The standard 1-cosine discrete gust, vertical and lateral, over a flight (SI).

    Each component is ``amplitude / 2 * (1 - cos(2 pi (t - start_s) / duration_s))``
    from ``start_s`` to ``start_s + duration_s`` and zero outside: its peak
    (the amplitude) is in the middle. ``vertical_mps`` is positive up (it
    raises the angle of attack); ``lateral_mps`` is horizontal, positive
    towards the right of ``heading_rad`` (the trim's heading, fixed in
    north-east axes while the aircraft turns). A gust of length L met at
    airspeed V lasts L / V.
    """

    vertical_mps: float
    lateral_mps: float
    duration_s: float
    start_s: float
    heading_rad: float

    #: the signals :meth:`sample` adds to each sample of a flight, with their SI units
    signals = WIND_SIGNALS

    def shape(self, time_s: float) -> float:
        """The 1-cosine profile at ``time_s``: 0 outside the gust, 1 at its middle."""
        phase = (time_s - self.start_s) / self.duration_s
        return 0.5 * (1.0 - math.cos(2.0 * math.pi * phase)) if 0.0 <= phase <= 1.0 else 0.0

    def velocity_ned_mps(self, time_s: float) -> tuple[float, float, float]:
        """The gust at ``time_s`` in north-east-down axes, m/s."""
        shape = self.shape(time_s)
        lateral, up = self.lateral_mps * shape, self.vertical_mps * shape
        return -lateral * math.sin(self.heading_rad), lateral * math.cos(self.heading_rad), -up

    def apply(self, sim: Simulation, time_s: float) -> None:
        """Set JSBSim's gust to its value at ``time_s``; zero too, since JSBSim keeps a gust until it is written."""
        for prop, value_mps in zip(GUST_PROPERTIES, self.velocity_ned_mps(time_s)):
            sim.set(prop, value_mps * MPS_TO_FPS)

    def sample(self, sim: Simulation) -> dict[str, float]:
        """:data:`WIND_SIGNALS` now (:func:`total_wind`)."""
        return total_wind(sim)


#: JSBSim's steady wind, north-east-down, ft/s: what a :class:`WindStep` changes.
STEADY_WIND_PROPERTIES = tuple(f"atmosphere/wind-{axis}-fps" for axis in ("north", "east", "down"))


@dataclass(frozen=True)
class WindStep:
    """A steady horizontal wind that starts at ``start_s`` and then blows on (SI; north and east the
    direction the air moves): the simplest disturbance an open-loop command cannot answer."""

    start_s: float
    north_mps: float
    east_mps: float

    #: the signals :meth:`sample` adds to each sample of a flight, with their SI units
    signals = WIND_SIGNALS

    def apply(self, sim: Simulation, time_s: float) -> None:
        """Set JSBSim's steady wind to the step's from ``start_s`` on (before it, as the flight had it)."""
        if time_s >= self.start_s:
            for prop, value_mps in zip(STEADY_WIND_PROPERTIES, (self.north_mps, self.east_mps, 0.0)):
                sim.set(prop, value_mps * MPS_TO_FPS)

    def sample(self, sim: Simulation) -> dict[str, float]:
        """:data:`WIND_SIGNALS` now (:func:`total_wind`)."""
        return total_wind(sim)


def total_wind(sim: Simulation) -> dict[str, float]:
    """:data:`WIND_SIGNALS` of ``sim`` now: JSBSim's total wind (``atmosphere/total-wind-*-fps``), m/s."""
    return {name: sim.get(f"atmosphere/total-wind-{name.removeprefix('wind_')}-fps") * FPS_TO_MPS
            for name in WIND_SIGNALS}
