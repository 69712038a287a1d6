"""Scenarios: one optimal-control problem, read from a TOML file and validated.

A scenario names the aircraft and flight condition, the horizon, the command
limits, the terminal conditions, the objective, every actuator's position and
rate limits (a fault is just a limit) and the solver options. The file speaks
degrees and g, with the unit in every key (``limit_deg``, ``rate_limit_deg_s``);
a :class:`Scenario` holds SI values and radians. The shipped reference
scenario (docs/design.md, "The reference scenario") is
``flightval/scenarios/reference.toml``.

The command it optimizes and the surfaces it limits are named as the
aircraft's manifest names them; reading a file checks only that they are
names, :meth:`Scenario.check_aircraft` checks them against the aircraft
where the two meet (the problem's building, the replay).

Every problem in a file is a :class:`~flightval.errors.FlightvalError` with a
one-line message naming the file, the key path and what would be valid.
"""

from __future__ import annotations

import os
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

from flightval import __version__
from flightval.criteria import Criterion, criteria_from_table, criteria_to_table
from flightval.errors import FlightvalError
from flightval.formulations import CONSTRAINT_SATURATION, LOGIC_SATURATION, SATURATIONS
from flightval.objective import OBJECTIVE_STATES, SENSES, Objective
from flightval.options import BACKENDS, HEURISTIC_SHARE, SolverOptions
from flightval.toml_table import Invalid, Table, describe, finite, is_number, one_of
from flightval.transcription.encoders import ENCODERS
from flightval.trim import AIRSPEED_RANGE_MPS, ALTITUDE_RANGE_M
from flightval.units import exact_degrees, radians

if TYPE_CHECKING:
    from flightval.aircraft import AircraftSpec

#: Where the shipped scenarios live; a bare name given to :func:`load_scenario` is looked up here.
SHIPPED_SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
REFERENCE_SCENARIO = "reference"

#: States trim and linearize know, with the unit suffix their values carry in a
#: scenario file; a terminal condition or the objective may name only those of
#: the lateral problem (:data:`flightval.objective.OBJECTIVE_STATES`).
STATE_UNITS = {
    "beta": "deg", "p": "deg_s", "r": "deg_s", "phi": "deg", "psi": "deg",
    "airspeed": "mps", "alpha": "deg", "q": "deg_s", "theta": "deg", "altitude": "m",
}


def _degrees_range(lower_rad: float, upper_rad: float) -> list[float]:
    """A range in rad (or rad/s) as the file's ``[lower, upper]`` in deg (or deg/s)."""
    return [exact_degrees(lower_rad), exact_degrees(upper_rad)]


#: File unit -> (to SI, from SI).
_UNIT_CONVERSIONS = {
    "deg": (radians, exact_degrees),
    "deg_s": (radians, exact_degrees),
    "m": (float, float),
    "mps": (float, float),
}

DISCRETIZATIONS = ("euler", "zoh")
TRIM = "trim"

_TOP_KEYS = ("name", "description", "aircraft", "flight_condition", "horizon", "controls",
             "fixed_commands", "terminal", "objective", "actuators", "solver")
#: Tables a scenario may leave out: [terminal_tolerance] (how closely a flight must end at the terminal
#: conditions; without it refinement holds the open-loop flight's miss), [refine] (refinement on the nonlinear
#: aircraft) and [criteria] (the clearance criteria).
_OPTIONAL_TOP_KEYS = ("terminal_tolerance", "refine", "criteria")
_FLIGHT_CONDITION_KEYS = ("altitude_m", "airspeed_mps")
_HORIZON_KEYS = ("final_time_s", "samples", "binary_block_samples", "discretization")
_CONTROL_KEYS = ("limit_deg",)
#: Optional: without it the command may jump between its limits from one sample to the next (the paper's problem).
_CONTROL_OPTIONAL_KEYS = ("rate_limit_deg_s",)
_FIXED_COMMAND_KEYS = ("lateral_load_factor_g", "normal_load_factor_g")
_OBJECTIVE_KEYS = ("sense", "state")
_ACTUATOR_KEYS = ("position_limit_deg", "rate_limit_deg_s", "saturation")
_SOLVER_KEYS = ("time_limit_s", "mip_gap", "threads", "backend", "encoding")
#: The optional [refine] table: ``iterations`` required, the others optional (:class:`RefineSettings`).
_REFINE_KEYS = ("iterations", "time_limit_s", "work_limit", "stationary_tolerance", "min_radius_deg")
#: Iterations of refinement when ``--refine`` is given without a number: at most so many, since refinement stops
#: at stationarity (flightval.refine.stationary).
DEFAULT_REFINE_ITERATIONS = 20
#: Without ``[refine] work_limit``, each refinement iteration may spend this share of ``solver.work_limit``: an
#: iteration's solve is an LP, or for a MILP the LP of the flown modes and the pattern search from it (no branch
#: and bound), which on the reference found its point within 5000 of the MILP's 100000 units.
REFINE_ITERATION_WORK_SHARE = 0.1
#: Keys a [solver] table may leave out, with the value it then gets.
_SOLVER_DEFAULTS = {"lp_time_limit_s": SolverOptions.lp_time_limit_s, "heuristic_share": HEURISTIC_SHARE}

#: Ranges beyond which a value never makes sense, whatever the aircraft (README, "When something goes wrong").
#: Limit load factors: transport category -1 to 2.5 g, aerobatic -3 to 6 g, fighters up to 9 g.
NORMAL_LOAD_FACTOR_RANGE_G = (-3.0, 9.0)
#: Sideslip gives no aircraft more than about 1 g sideways.
LATERAL_LOAD_FACTOR_RANGE_G = (-2.0, 2.0)
#: The linear model holds around one trim; its slow modes have left it long before an hour.
MAX_FINAL_TIME_S = 3600.0
#: An angle beyond half a turn is the same angle again.
MAX_ANGLE_DEG = 180.0
#: A week; a solve that long is a cluster job's, not flightval's.
MAX_TIME_LIMIT_S = 7 * 86400.0
#: The largest work limit accepted (work units, flightval.budget.WORK_UNIT): a week of this
#: 2-core machine's LP iterations, at about 1 ms each on the reference, is under 1e9.
MAX_WORK_LIMIT = 10**9
#: The [solver] table's optional work limit (work units); without it a MILP's budget is counted in seconds.
_SOLVER_WORK_KEY = "work_limit"
#: HiGHS threads a file may ask for; optimize uses at most the machine's processors (and says so).
MAX_THREADS = 256

#: An aircraft is a folder name (see flightval.aircraft), never a path.
_FOLDER_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")


@dataclass(frozen=True)
class FlightCondition:
    """Where the problem is trimmed: straight and level flight."""

    altitude_m: float
    airspeed_mps: float


@dataclass(frozen=True)
class Horizon:
    """The discretized horizon: ``samples`` steps of ``dt_s`` up to ``final_time_s``.

    Binaries of the MLD actuators are held constant over blocks of
    ``binary_block_samples`` samples; ``discretization`` is ``"euler"``
    (forward Euler, the paper's) or ``"zoh"`` (zero-order hold).
    """

    final_time_s: float
    samples: int
    binary_block_samples: int
    discretization: str

    @property
    def dt_s(self) -> float:
        """Sample time, s."""
        return self.final_time_s / self.samples

    @property
    def blocks(self) -> int:
        """Number of binary blocks over the horizon."""
        return self.samples // self.binary_block_samples


@dataclass(frozen=True)
class ControlLimits:
    """Bounds of an optimized command, rad, and the largest rate of change between samples, rad/s.

    ``rate_limit_rad_s`` None: no rate limit (docs/design.md, "The command rate limit").
    """

    min_rad: float
    max_rad: float
    rate_limit_rad_s: float | None = None


@dataclass(frozen=True)
class FixedCommands:
    """Commands held constant over the horizon.

    ``normal_load_factor_g`` is None for "the load factor at trim".
    """

    lateral_load_factor_g: float
    normal_load_factor_g: float | None


@dataclass(frozen=True)
class ActuatorLimits:
    """Position (rad) and rate (rad/s) limits of one surface, and how its saturation is modelled.

    ``saturation`` is ``"mld"`` (mixed logical dynamics) or ``"constraints"``
    (the limits are state constraints: the optimum must never saturate it).
    """

    position_min_rad: float
    position_max_rad: float
    rate_min_rad_s: float
    rate_max_rad_s: float
    saturation: str


@dataclass(frozen=True)
class RefineSettings:
    """Refinement of each formulation's command on the nonlinear aircraft (docs/design.md, "Refining on the
    nonlinear aircraft"): at most ``iterations`` iterations, all of them within ``time_limit_s`` seconds
    and ``work_limit`` work units per formulation (None: the solver's limit per iteration, see
    :attr:`Scenario.refine_time_limit_s` and :attr:`Scenario.refine_work_limit`).

    It stops earlier at stationarity (:func:`flightval.refine.stationary`), judged with the smallest
    trust radius ``min_radius_rad`` and ``stationary_tolerance`` (the objective's unit). None: the
    defaults of :mod:`flightval.refine` (``MIN_RADIUS_RAD``, ``STATIONARY_TOLERANCE``)."""

    iterations: int
    time_limit_s: float | None = None
    work_limit: int | None = None
    stationary_tolerance: float | None = None
    min_radius_rad: float | None = None


@dataclass(frozen=True)
class Scenario:
    """One optimal-control problem, in SI units and radians.

    ``terminal`` maps a state name (see :data:`STATE_UNITS`) to its required
    final value in SI; ``controls`` and ``actuators`` map names to limits.
    ``refine`` is the optional ``[refine]`` table (None without one);
    ``criteria`` the optional ``[criteria]`` table's clearance criteria
    (:mod:`flightval.criteria`; empty without one), which every flight is judged by.
    ``source`` is the file it was read from (not part of equality).
    Build one with :func:`load_scenario`, :meth:`from_dict` or
    :meth:`with_overrides`, which validate it; not by hand.
    """

    name: str
    description: str
    aircraft: str
    flight_condition: FlightCondition
    horizon: Horizon
    controls: dict[str, ControlLimits]
    fixed_commands: FixedCommands
    terminal: dict[str, float]
    objective: Objective
    actuators: dict[str, ActuatorLimits]
    solver: SolverOptions
    refine: RefineSettings | None = None  # the [refine] table; None: no refinement
    terminal_tolerance: dict[str, float] | None = None  # the [terminal_tolerance] table (SI); None: not stated
    criteria: tuple[Criterion, ...] = ()
    source: str | None = field(default=None, compare=False, repr=False)

    @property
    def dt_s(self) -> float:
        """Sample time of the horizon, s."""
        return self.horizon.dt_s

    @property
    def refine_time_limit_s(self) -> float | None:
        """Seconds the refinement of one formulation may take: ``[refine] time_limit_s``, else the solver's
        time limit for each iteration (``iterations`` times ``solver.time_limit_s``). None without refinement.
        """
        if self.refine is None:
            return None
        if self.refine.time_limit_s is not None:
            return self.refine.time_limit_s
        return self.refine.iterations * self.solver.time_limit_s

    @property
    def refine_work_limit(self) -> int | None:
        """Work units the refinement of one formulation may take: ``[refine] work_limit``, else
        :data:`REFINE_ITERATION_WORK_SHARE` of the solver's work limit for each iteration. None without
        refinement, or without a work limit (counted in seconds).
        """
        if self.refine is None:
            return None
        if self.refine.work_limit is not None:
            return self.refine.work_limit
        if self.solver.work_limit is None:
            return None
        return self.refine.iterations * max(round(REFINE_ITERATION_WORK_SHARE * self.solver.work_limit), 1)

    def to_dict(self) -> dict:
        """The scenario in its file's layout and units (degrees, g, the unit in every key), for JSON.

        :meth:`from_dict` of the result gives an equal scenario.
        """
        normal = self.fixed_commands.normal_load_factor_g
        return {
            "name": self.name,
            "description": self.description,
            "aircraft": self.aircraft,
            "flight_condition": {"altitude_m": self.flight_condition.altitude_m,
                                 "airspeed_mps": self.flight_condition.airspeed_mps},
            "horizon": {"final_time_s": self.horizon.final_time_s,
                        "samples": self.horizon.samples,
                        "binary_block_samples": self.horizon.binary_block_samples,
                        "discretization": self.horizon.discretization},
            "controls": {name: _control_dict(c) for name, c in self.controls.items()},
            "fixed_commands": {"lateral_load_factor_g": self.fixed_commands.lateral_load_factor_g,
                               "normal_load_factor_g": TRIM if normal is None else normal},
            "terminal": _state_values_dict(self.terminal),
            "objective": {"sense": self.objective.sense, "state": self.objective.state},
            "actuators": {name: {"position_limit_deg": _degrees_range(a.position_min_rad, a.position_max_rad),
                                 "rate_limit_deg_s": _degrees_range(a.rate_min_rad_s, a.rate_max_rad_s),
                                 "saturation": a.saturation}
                          for name, a in self.actuators.items()},
            "solver": {"time_limit_s": self.solver.time_limit_s, "mip_gap": self.solver.mip_gap,
                       "threads": self.solver.threads, "backend": self.solver.backend,
                       "encoding": self.solver.encoding, "lp_time_limit_s": self.solver.lp_time_limit_s,
                       "heuristic_share": self.solver.heuristic_share,
                       **({} if self.solver.work_limit is None else {"work_limit": self.solver.work_limit})},
            **({} if self.terminal_tolerance is None else {
                "terminal_tolerance": _state_values_dict(self.terminal_tolerance)}),
            **({} if self.refine is None else {"refine": _refine_dict(self.refine)}),
            **({"criteria": criteria_to_table(self.criteria)} if self.criteria else {}),
        }

    @classmethod
    def from_dict(cls, data: dict, source: str = "from dict") -> Scenario:
        """Validate and build a scenario from the layout of :meth:`to_dict`.

        Parameters
        ----------
        data : dict
            The scenario, as a parsed scenario file or :meth:`to_dict` gives it.
        source : str
            What the data came from, for error messages.

        Raises
        ------
        FlightvalError
            Any key unknown, missing, of the wrong type or out of range.
        """
        return _parse(data, source)

    def to_toml(self) -> str:
        """The scenario as a scenario file, in the layout and units of the shipped ones.

        :func:`load_scenario` of the text gives an equal scenario.
        """
        lines = [f"# flightval scenario '{self.name}', as used (written by flightval {__version__}).",
                 "# Degrees and g at this edge, SI inside; flightval.scenario.load_scenario reads it.", ""]
        lines += _toml_lines(self.to_dict(), ())
        return "\n".join(lines).rstrip("\n") + "\n"

    def with_overrides(self, *, aircraft: str | None = None, altitude_m: float | None = None,
                       airspeed_mps: float | None = None,
                       final_time_s: float | None = None, samples: int | None = None,
                       binary_block_samples: int | None = None, discretization: str | None = None,
                       time_limit_s: float | None = None, mip_gap: float | None = None,
                       threads: int | None = None, backend: str | None = None,
                       encoding: str | None = None, lp_time_limit_s: float | None = None,
                       heuristic_share: float | None = None, refine_iterations: int | None = None,
                       refine_time_limit_s: float | None = None, work_limit: int | None = None,
                       refine_work_limit: int | None = None) -> Scenario:
        """A copy with some values replaced, validated as a file would be.

        Parameters
        ----------
        aircraft : str, optional
            The aircraft's folder name (see :mod:`flightval.aircraft`).
        altitude_m, airspeed_mps : float, optional
            Flight condition, m and m/s.
        final_time_s : float, optional
            Horizon length, s.
        samples, binary_block_samples : int, optional
            Horizon samples and the length of a binary block, in samples.
        discretization : str, optional
            ``"euler"`` or ``"zoh"``.
        time_limit_s, mip_gap, threads, backend, encoding, lp_time_limit_s, heuristic_share, work_limit : optional
            Solver options, as in :class:`SolverOptions`.
        refine_iterations, refine_time_limit_s, refine_work_limit : optional
            The ``[refine]`` table's keys (either creates the table; see :class:`RefineSettings`).

        Returns
        -------
        Scenario
            None keeps a value as it is.

        Raises
        ------
        FlightvalError
            An override out of range, or one that breaks a rule between keys
            (e.g. samples no longer a multiple of the block length).
        """
        tables = {
            "flight_condition": {"altitude_m": altitude_m, "airspeed_mps": airspeed_mps},
            "horizon": {"final_time_s": final_time_s, "samples": samples,
                        "binary_block_samples": binary_block_samples, "discretization": discretization},
            "solver": {"time_limit_s": time_limit_s, "mip_gap": mip_gap, "threads": threads,
                       "backend": backend, "encoding": encoding, "lp_time_limit_s": lp_time_limit_s,
                       "heuristic_share": heuristic_share, "work_limit": work_limit},
            "refine": {"iterations": refine_iterations, "time_limit_s": refine_time_limit_s,
                       "work_limit": refine_work_limit},
        }
        # through the file layout, so an override passes exactly the checks a file does
        scenario = _parse(_overridden(self.to_dict(), aircraft, tables), f"{self.source or self.name} (override)")
        return replace(scenario, source=self.source)

    def check_aircraft(self, spec: AircraftSpec) -> None:
        """Check that the scenario fits aircraft ``spec``: the control and every actuator are the aircraft's.

        The control must be the aircraft's roll-angle command (its manifest's
        ``role = "roll_angle"``); ``actuators`` must limit every surface of
        the aircraft and no other.

        Raises
        ------
        FlightvalError
            One line naming the scenario file, the key and what the aircraft has.
        """
        label = f"scenario {self.source or self.name}"
        surfaces = ", ".join(spec.surfaces)
        for name in self.actuators:
            if name not in spec.surfaces:
                raise FlightvalError(f"{label}: actuators.{name}: aircraft '{spec.name}' has no such surface "
                                     f"(its surfaces: {surfaces})")
        for name in spec.surfaces:
            if name not in self.actuators:
                raise FlightvalError(f"{label}: actuators: no table actuators.{name}, but aircraft '{spec.name}' "
                                     f"has surface '{name}' (its surfaces: {surfaces}; the scenario limits each)")
        roll = spec.roles.roll_angle
        for name in self.controls:
            if name != roll:
                raise FlightvalError(f"{label}: controls.{name}: aircraft '{spec.name}' has no such command to "
                                     f"optimize; its roll-angle command is '{roll}' ([controls.{roll}])")


def list_shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped with flightval (each loadable by name)."""
    return sorted(p.stem for p in SHIPPED_SCENARIO_DIR.glob("*.toml"))


def load_scenario(path: str | os.PathLike | None = None) -> Scenario:
    """Read and validate a scenario file.

    Parameters
    ----------
    path : path or str, optional
        A scenario file, or the name of a shipped scenario (see
        :func:`list_shipped_scenarios`); the reference scenario by default.
        An existing file takes precedence over a shipped name.

    Returns
    -------
    Scenario

    Raises
    ------
    FlightvalError
        File not found or unreadable, invalid TOML, or any invalid key.
    """
    if path is None:
        path = REFERENCE_SCENARIO
    file = Path(path)
    if not file.is_file() and str(path) in list_shipped_scenarios():
        file = SHIPPED_SCENARIO_DIR / f"{path}.toml"
    label = str(file) if file.is_file() else str(path)
    try:
        with file.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        shipped = ", ".join(list_shipped_scenarios()) or "none"
        raise FlightvalError(f"scenario {label}: file not found (give a path to a scenario file "
                             f"or a shipped scenario's name: {shipped})") from None
    except OSError as error:
        raise FlightvalError(f"scenario {label}: cannot read the file ({error.strerror})") from None
    except UnicodeDecodeError:
        raise FlightvalError(f"scenario {label}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as error:
        raise FlightvalError(f"scenario {label}: invalid TOML: {error}") from None
    return replace(_parse(data, label), source=label)


#: The optional tables an override creates when it gives one of their values: what the table then starts from.
_OPTIONAL_TABLES = {"refine": {"iterations": DEFAULT_REFINE_ITERATIONS}}


def _overridden(data: dict, aircraft: str | None, tables: dict[str, dict]) -> dict:
    """``data`` (a scenario in its file's layout, changed in place) with ``aircraft`` and each value of
    ``tables`` (table -> key -> value) that is not None; None keeps a value as it is. An optional table
    (:data:`_OPTIONAL_TABLES`) is created for the first value given of it."""
    if aircraft is not None:
        data["aircraft"] = aircraft
    for table, values in tables.items():
        given = {key: value for key, value in values.items() if value is not None}
        if given:
            data.setdefault(table, dict(_OPTIONAL_TABLES.get(table, {}))).update(given)
    return data


def _refine_dict(refine: RefineSettings) -> dict:
    """The [refine] table in its file's layout and units: only the keys given."""
    given = {"iterations": refine.iterations, "time_limit_s": refine.time_limit_s, "work_limit": refine.work_limit,
             "stationary_tolerance": refine.stationary_tolerance,
             "min_radius_deg": None if refine.min_radius_rad is None else exact_degrees(refine.min_radius_rad)}
    return {key: value for key, value in given.items() if value is not None}


def _state_values_dict(values: dict[str, float]) -> dict[str, float]:
    """State -> SI value as a file's table holds it: ``<state>_<unit>`` -> value in that unit."""
    return {f"{state}_{STATE_UNITS[state]}": _UNIT_CONVERSIONS[STATE_UNITS[state]][1](value)
            for state, value in values.items()}


# --- reading ---------------------------------------------------------------

def _parse(data: dict, label: str) -> Scenario:
    """Validate the parsed layout of a scenario file and build the Scenario."""
    try:
        if not isinstance(data, dict):
            raise Invalid(f"a scenario must be a table, got {describe(data)}")
        required = {key: value for key, value in data.items() if key not in _OPTIONAL_TOP_KEYS}
        scenario = _build(Table(required, "", _TOP_KEYS))
        return replace(scenario, refine=refine_from_table(data.get("refine")),
                       terminal_tolerance=_terminal_tolerance(data.get("terminal_tolerance"), scenario.terminal),
                       criteria=criteria_from_table(data["criteria"]) if "criteria" in data else ())
    except Invalid as issue:
        raise FlightvalError(f"scenario {label}: {issue}") from None


def refine_from_table(data) -> RefineSettings | None:
    """The optional [refine] table of a scenario or sweep file: ``iterations`` (at least 1), the other keys
    optional (:class:`RefineSettings`; ``time_limit_s`` in s, ``min_radius_deg`` in deg). None for None.

    Raises
    ------
    Invalid
        An unknown or missing key, a value out of range.
    """
    if data is None:
        return None
    present = tuple(key for key in _REFINE_KEYS if key == "iterations" or (isinstance(data, dict) and key in data))
    unknown = [key for key in (data if isinstance(data, dict) else ()) if key not in _REFINE_KEYS]
    if unknown:
        raise Invalid(f"unknown key 'refine.{unknown[0]}' (known: {', '.join(_REFINE_KEYS)}; all but iterations "
                      "are optional)")
    if isinstance(data, dict) and "iterations" not in data:
        raise Invalid("missing key 'refine.iterations' (a [refine] table needs it; the other keys are optional)")
    r = Table(data, "refine", present)
    limit = (_within(r, "time_limit_s", r.positive("time_limit_s"), (0.0, MAX_TIME_LIMIT_S),
                     "a week at most, as for solver.time_limit_s", " s") if "time_limit_s" in present else None)
    work = _work_limit(r) if "work_limit" in present else None
    stationary = r.positive("stationary_tolerance") if "stationary_tolerance" in present else None
    radius = (radians(_within(r, "min_radius_deg", r.positive("min_radius_deg"), (0.0, MAX_ANGLE_DEG),
                              "a change of the command per sample", " deg"))
              if "min_radius_deg" in present else None)
    return RefineSettings(iterations=r.integer("iterations"), time_limit_s=limit, work_limit=work,
                          stationary_tolerance=stationary, min_radius_rad=radius)


def _terminal_tolerance(data, terminal: dict[str, float]) -> dict[str, float] | None:
    """The optional [terminal_tolerance] table: ``<state>_<unit> = positive value`` for terminal states only."""
    if data is None:
        return None
    tolerance = _state_values(data, "terminal_tolerance")
    for key, value in data.items():
        if not value > 0.0:
            raise Invalid(f"terminal_tolerance.{key} must be positive, got {describe(value)}")
    for state in tolerance:
        if state not in terminal:
            raise Invalid(f"terminal_tolerance: {state} has no terminal condition (terminal: "
                          f"{', '.join(terminal) or 'none'}); a tolerance is for a terminal state")
    return tolerance


def _work_limit(table: Table) -> int:
    """A table's ``work_limit``: a whole number of work units, at least 1."""
    return _within(table, "work_limit", table.integer("work_limit"), (1, MAX_WORK_LIMIT),
                   "work units (one per LP iteration): a week of this machine's iterations is fewer")


def _within(table: Table, key: str, value: float, bounds: tuple[float, float], why: str, unit: str = "") -> float:
    """``value`` of ``key``, or :class:`Invalid` naming the range that makes sense and why."""
    lower, upper = bounds
    if not lower <= value <= upper:
        raise Invalid(f"{table.where(key)} must be within {lower:g} to {upper:g}{unit} ({why}), "
                      f"got {describe(table.data[key])}")
    return value


def _angle_range_rad(table: Table, key: str) -> tuple[float, float]:
    """A position range [lower, upper] in deg, as :meth:`Table.limits_rad`, within +-:data:`MAX_ANGLE_DEG`."""
    lower, upper = table.limits_rad(key)
    if max(abs(lower), abs(upper)) > radians(MAX_ANGLE_DEG):
        raise Invalid(f"{table.where(key)} must lie within -{MAX_ANGLE_DEG:g} to {MAX_ANGLE_DEG:g} deg (an angle "
                      f"beyond half a turn is the same angle again), got {table.data[key]}")
    return lower, upper


def _build(top: Table) -> Scenario:
    """The scenario of a file's top-level table (without its [refine] table), every key checked."""
    # checked in the order of the file, so the first problem in it is the one reported
    name = top.string("name")
    description = top.string("description", empty_ok=True)
    aircraft = top.string("aircraft")
    if not _FOLDER_NAME.fullmatch(aircraft):
        raise Invalid(f"aircraft must be an aircraft's folder name (letters, digits, _ . -), "
                       f'got "{aircraft}"')

    flight_condition = _flight_condition(top.table("flight_condition", _FLIGHT_CONDITION_KEYS))
    horizon = _horizon(top.table("horizon", _HORIZON_KEYS))

    # names of commands and surfaces are the aircraft's: Scenario.check_aircraft checks them
    c = top.table("controls", None, what="control")
    if len(c.data) != 1:
        raise Invalid(f"controls must hold exactly one table, the command to optimize (as [controls.<command>]), "
                      f"got {len(c.data)}")
    controls = {control: _control(c.table(control, _CONTROL_KEYS, optional=_CONTROL_OPTIONAL_KEYS))
                for control in c.data}

    fixed = _fixed_commands(top.table("fixed_commands", _FIXED_COMMAND_KEYS))

    terminal = _state_values(top.data["terminal"])

    o = top.table("objective", _OBJECTIVE_KEYS)
    objective = Objective(sense=o.choice("sense", SENSES), state=_objective_state(o))
    if objective.state in terminal:
        key = f"{objective.state}_{STATE_UNITS[objective.state]}"
        raise Invalid(f"objective.state: {objective.state} is fixed by terminal.{key}, so the "
                       "objective would be constant; optimize another state or drop the terminal value")

    actuators = _actuators(top.table("actuators", None, what="actuator"))

    solver = _solver(top.table("solver", _SOLVER_KEYS, optional=(*_SOLVER_DEFAULTS, _SOLVER_WORK_KEY)))

    return Scenario(name=name, description=description, aircraft=aircraft,
                    flight_condition=flight_condition, horizon=horizon, controls=controls,
                    fixed_commands=fixed, terminal=terminal, objective=objective,
                    actuators=actuators, solver=solver)


def _flight_condition(fc: Table) -> FlightCondition:
    """The [flight_condition] table: altitude (m) and true airspeed (m/s) within the ranges the trim tries."""
    # the envelope is the trim's to judge (and the landing gear's); here only the ranges the trim tries
    return FlightCondition(
        altitude_m=_within(fc, "altitude_m", fc.number("altitude_m"), ALTITUDE_RANGE_M,
                           "above sea level, where flightval trims", " m"),
        airspeed_mps=_within(fc, "airspeed_mps", fc.positive("airspeed_mps"), AIRSPEED_RANGE_MPS,
                             "true airspeed up to about Mach 3", " m/s"))


def _horizon(h: Table) -> Horizon:
    """The [horizon] table: final time (s), samples a whole number of binary blocks, discretization."""
    final_time_s = _within(h, "final_time_s", h.positive("final_time_s"), (0.0, MAX_FINAL_TIME_S),
                           "the linear model holds around one trim, not for hours", " s")
    horizon = Horizon(final_time_s=final_time_s, samples=h.integer("samples"),
                      binary_block_samples=h.integer("binary_block_samples"),
                      discretization=h.choice("discretization", DISCRETIZATIONS))
    if horizon.samples % horizon.binary_block_samples:
        raise Invalid(f"horizon.samples ({horizon.samples}) must be a multiple of "
                      f"horizon.binary_block_samples ({horizon.binary_block_samples})")
    return horizon


def _actuators(a: Table) -> dict[str, ActuatorLimits]:
    """The [actuators.<surface>] tables: position (deg) and rate (deg/s) limits and saturation of each surface."""
    if not a.data:
        raise Invalid("actuators must hold a table [actuators.<surface>] for each surface of the aircraft, got none")
    actuators = {}
    for actuator in a.data:
        t = a.table(actuator, _ACTUATOR_KEYS)
        position = _angle_range_rad(t, "position_limit_deg")
        rate = t.limits_rad("rate_limit_deg_s", contains_zero="a surface at rest has zero rate")
        actuators[actuator] = ActuatorLimits(*position, *rate, saturation=t.choice("saturation", SATURATIONS))
    return actuators


def _objective_state(t: Table) -> str:
    """``state`` of the [objective] table: a state of the lateral model, the only one optimize solves."""
    state = t.data["state"]
    _refuse_longitudinal(t.where("state"), state)
    return t.choice("state", OBJECTIVE_STATES)


def _refuse_longitudinal(where: str, state) -> None:
    """Refuse a state trim and linearize know but the lateral problem optimize solves has not (``altitude``).

    Refused when the scenario is read, naming the key: the problem would
    otherwise fail later on a model without that state, naming neither.
    """
    if state in STATE_UNITS and state not in OBJECTIVE_STATES:
        raise Invalid(f"{where}: {state} is not a state of the lateral problem optimize solves; "
                      f"it must be {one_of(OBJECTIVE_STATES)}")


def _control(t: Table) -> ControlLimits:
    """A command's limits: ``limit_deg`` and, if given, ``rate_limit_deg_s`` (positive)."""
    rate = radians(t.positive("rate_limit_deg_s")) if "rate_limit_deg_s" in t.data else None
    return ControlLimits(*_angle_range_rad(t, "limit_deg"), rate_limit_rad_s=rate)


def _control_dict(limits: ControlLimits) -> dict:
    """A command's limits in the file's layout: the rate limit only where there is one."""
    written = {"limit_deg": _degrees_range(limits.min_rad, limits.max_rad)}
    if limits.rate_limit_rad_s is not None:
        written["rate_limit_deg_s"] = exact_degrees(limits.rate_limit_rad_s)
    return written


def _fixed_commands(f: Table) -> FixedCommands:
    """The [fixed_commands] table: load factors in g, the normal one a number or "trim"."""
    normal = f.data["normal_load_factor_g"]
    if not (normal == TRIM or is_number(normal)):
        raise Invalid(f'{f.where("normal_load_factor_g")} must be "{TRIM}" or a number in g, '
                      f"got {describe(normal)}")
    return FixedCommands(
        lateral_load_factor_g=_within(f, "lateral_load_factor_g", f.number("lateral_load_factor_g"),
                                      LATERAL_LOAD_FACTOR_RANGE_G, "sideslip gives no aircraft more", " g"),
        normal_load_factor_g=None if normal == TRIM else _within(
            f, "normal_load_factor_g", f.number("normal_load_factor_g"), NORMAL_LOAD_FACTOR_RANGE_G,
            "beyond every aircraft's limit load factors", " g"))


def _solver(s: Table) -> SolverOptions:
    """The [solver] table; ``lp_time_limit_s`` and ``heuristic_share`` may be left out (:data:`_SOLVER_DEFAULTS`)."""
    time_limit_s = _within(s, "time_limit_s", s.positive("time_limit_s"), (0.0, MAX_TIME_LIMIT_S),
                           "a week at most", " s")
    s.data = {**_SOLVER_DEFAULTS, **s.data}
    lp_time_limit_s = _within(s, "lp_time_limit_s", s.positive("lp_time_limit_s"), (0.0, MAX_TIME_LIMIT_S),
                              "a week at most", " s")
    mip_gap = s.number("mip_gap")
    if not 0.0 <= mip_gap < 1.0:
        raise Invalid(f"solver.mip_gap must be in [0, 1) (a relative gap), got {s.data['mip_gap']}")
    heuristic_share = s.number("heuristic_share")
    if not 0.0 <= heuristic_share <= 1.0:
        raise Invalid(f"solver.heuristic_share must be in [0, 1] (the heuristic's share of a MILP's time), "
                      f"got {s.data['heuristic_share']}")
    work_limit = _work_limit(s) if _SOLVER_WORK_KEY in s.data else None
    return SolverOptions(time_limit_s=time_limit_s, lp_time_limit_s=lp_time_limit_s, mip_gap=mip_gap,
                         heuristic_share=heuristic_share, work_limit=work_limit,
                         threads=_within(s, "threads", s.integer("threads"), (1, MAX_THREADS),
                                         "optimize uses at most the processors of the machine it runs on"),
                         backend=s.choice("backend", BACKENDS), encoding=s.choice("encoding", ENCODERS.names()))


def _state_values(data, table: str = "terminal") -> dict[str, float]:
    """A table of state values, as the terminal conditions: ``<state>_<unit> = value`` -> {state: SI value}."""
    if not isinstance(data, dict):
        raise Invalid(f"{table} must be a table, got {describe(data)}")
    terminal = {}
    for key, value in data.items():
        where = f"{table}.{key}"
        # state names hold no underscore, so the first one starts the unit suffix
        state, _, unit = key.partition("_")
        _refuse_longitudinal(where, state)
        if state not in STATE_UNITS:
            examples = ", ".join(f"{s}_{STATE_UNITS[s]}" for s in OBJECTIVE_STATES)
            raise Invalid(f"unknown key '{where}': '{state}' is not a state (known: {examples})")
        expected = STATE_UNITS[state]
        if unit != expected:
            got = f"unit suffix '_{unit}'" if unit else "no unit suffix"
            raise Invalid(f"{where}: {got} for {state}; write {state}_{expected} ({state} is in {expected})")
        terminal[state] = _UNIT_CONVERSIONS[unit][0](finite(value, where))
    return terminal


# --- writing ---------------------------------------------------------------

def _key_comments() -> dict[str, str]:
    """The comment written after each key, saying what would be valid (the encodings registered now)."""
    return {
        "discretization": one_of(DISCRETIZATIONS),
        "normal_load_factor_g": f'"{TRIM}" or a number in g',
        "sense": one_of(SENSES),
        "state": "final value of this state",
        "saturation": f'"{LOGIC_SATURATION}" (saturates as logic) or "{CONSTRAINT_SATURATION}" (must never saturate)',
        "mip_gap": "relative",
        "time_limit_s": "the MILPs' (heuristic, branch and bound, polish); with work_limit, a safety cap",
        "work_limit": "work units per MILP (one per LP iteration): the same answer on any machine (optional)",
        "lp_time_limit_s": "the LP's (optional, default 600)",
        "backend": one_of(BACKENDS),
        "encoding": one_of(ENCODERS.names()) + " (the MLD logic's rows)",
        "heuristic_share": "of a MILP's time, for the pattern heuristic before branch and bound",
        "iterations": "refinement on the nonlinear aircraft, at most this many iterations",
        # a key of the same name in another table: its table's path first
        "refine.time_limit_s": "all iterations of one formulation (optional; default iterations x solver's)",
        "refine.work_limit": ("work units of all iterations of one formulation (optional; default iterations x "
                              "a tenth of solver's)"),
        "stationary_tolerance": ("optional: stop when an iteration at the smallest radius improves the flown "
                                 "objective by less (its unit)"),
        "min_radius_deg": "optional: the trust region's smallest radius",
    }


_TOML_ESCAPES = {'"': '\\"', "\\": "\\\\", "\n": "\\n", "\t": "\\t", "\r": "\\r"}


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string."""
    characters = []
    for ch in text:
        if ch in _TOML_ESCAPES:
            characters.append(_TOML_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            # TOML forbids raw control characters in a basic string
            characters.append(f"\\u{ord(ch):04x}")
        else:
            characters.append(ch)
    return '"' + "".join(characters) + '"'


def _toml_value(value) -> str:
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    # repr of a finite float or an int is valid TOML and reads back to the same value
    return repr(value)


def _toml_lines(table: dict, path: tuple[str, ...]) -> list[str]:
    """Lines of ``table`` at ``path``: its values under its header, then its sub-tables."""
    values = {k: v for k, v in table.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in table.items() if isinstance(v, dict)}
    lines, comments = [], _key_comments()
    # a table holding only tables needs no header; an empty one (no terminal condition) does
    if path and (values or not tables):
        lines += [f"[{'.'.join(path)}]"]
    for key, value in values.items():
        line = f"{key} = {_toml_value(value)}"
        comment = comments.get(".".join(path + (key,)), comments.get(key))
        lines.append(f"{line:<30} # {comment}" if comment else line)
    if lines:
        lines.append("")
    for key, sub in tables.items():
        lines += _toml_lines(sub, path + (key,))
    return lines
