"""Scenarios: one optimal-control problem, read from a TOML file and validated.

A scenario names the aircraft and flight condition, the horizon, the command
limits, the terminal conditions, the objective, every actuator's position and
rate limits (a fault is just a limit) and the solver options. The file speaks
degrees and g, with the unit in every key (``limit_deg``, ``rate_limit_deg_s``);
a :class:`Scenario` holds SI values and radians. The shipped reference
scenario (DESIGN.md, "The reference scenario") is
``flightval/scenarios/reference.toml``.

Every problem in a file is a :class:`~flightval.errors.FlightvalError` with a
one-line message naming the file, the key path and what would be valid.
"""

from __future__ import annotations

import math
import os
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

from flightval import __version__
from flightval.transcription.encoders import ENCODINGS
from flightval.errors import FlightvalError
from flightval.options import BACKENDS, SolverOptions

#: Where the shipped scenarios live; a bare name given to :func:`load_scenario` is looked up here.
SHIPPED_SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
REFERENCE_SCENARIO = "reference"

#: States a terminal condition or the objective may name, with the unit
#: suffix their values carry in a scenario file.
STATE_UNITS = {
    "beta": "deg", "p": "deg_s", "r": "deg_s", "phi": "deg", "psi": "deg",
    "airspeed": "mps", "alpha": "deg", "q": "deg_s", "theta": "deg", "altitude": "m",
}


def _exact_degrees(value_rad: float) -> float:
    """Degrees that convert back to exactly ``value_rad``, the shortest to write.

    ``degrees(radians(d)) == d`` fails for about one value in ten, so a
    written scenario would not read back equal; a float a few ulps away does.
    """
    guess = math.degrees(value_rad)
    candidates, below, above = [guess], guess, guess
    for _ in range(4):
        below, above = math.nextafter(below, -math.inf), math.nextafter(above, math.inf)
        candidates += [below, above]
    exact = [d for d in candidates if math.radians(d) == value_rad]
    return min(exact, key=lambda d: len(repr(d))) if exact else guess


def _degrees_range(lower_rad: float, upper_rad: float) -> list[float]:
    """A range in rad (or rad/s) as the file's ``[lower, upper]`` in deg (or deg/s)."""
    return [_exact_degrees(lower_rad), _exact_degrees(upper_rad)]


#: File unit -> (to SI, from SI).
_UNIT_CONVERSIONS = {
    "deg": (math.radians, _exact_degrees),
    "deg_s": (math.radians, _exact_degrees),
    "m": (float, float),
    "mps": (float, float),
}

ACTUATORS = ("aileron_left", "aileron_right", "rudder", "elevator")
CONTROLS = ("roll_angle",)
DISCRETIZATIONS = ("euler", "zoh")
SENSES = ("minimize", "maximize")
#: "mld": the actuator saturates as mixed logical dynamics; "constraints":
#: its limits are state constraints, so the optimum never saturates it.
SATURATIONS = ("mld", "constraints")
TRIM = "trim"

_TOP_KEYS = ("name", "description", "aircraft", "flight_condition", "horizon", "controls",
             "fixed_commands", "terminal", "objective", "actuators", "solver")
_FLIGHT_CONDITION_KEYS = ("altitude_m", "airspeed_mps")
_HORIZON_KEYS = ("final_time_s", "samples", "binary_block_samples", "discretization")
_CONTROL_KEYS = ("limit_deg",)
_FIXED_COMMAND_KEYS = ("lateral_load_factor_g", "normal_load_factor_g")
_OBJECTIVE_KEYS = ("sense", "state")
_ACTUATOR_KEYS = ("position_limit_deg", "rate_limit_deg_s", "saturation")
_SOLVER_KEYS = ("time_limit_s", "mip_gap", "threads", "backend", "encoding")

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
    """Bounds of an optimized command, rad."""

    min_rad: float
    max_rad: float


@dataclass(frozen=True)
class FixedCommands:
    """Commands held constant over the horizon.

    ``normal_load_factor_g`` is None for "the load factor at trim".
    """

    lateral_load_factor_g: float
    normal_load_factor_g: float | None


@dataclass(frozen=True)
class Objective:
    """Minimize or maximize the final value of one state."""

    sense: str
    state: str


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
class Scenario:
    """One optimal-control problem, in SI units and radians.

    ``terminal`` maps a state name (see :data:`STATE_UNITS`) to its required
    final value in SI; ``controls`` and ``actuators`` map names to limits.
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
    source: str | None = field(default=None, compare=False, repr=False)

    @property
    def dt_s(self) -> float:
        """Sample time of the horizon, s."""
        return self.horizon.dt_s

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
            "controls": {name: {"limit_deg": _degrees_range(c.min_rad, c.max_rad)}
                         for name, c in self.controls.items()},
            "fixed_commands": {"lateral_load_factor_g": self.fixed_commands.lateral_load_factor_g,
                               "normal_load_factor_g": TRIM if normal is None else normal},
            "terminal": {f"{state}_{STATE_UNITS[state]}": _UNIT_CONVERSIONS[STATE_UNITS[state]][1](value)
                         for state, value in self.terminal.items()},
            "objective": {"sense": self.objective.sense, "state": self.objective.state},
            "actuators": {name: {"position_limit_deg": _degrees_range(a.position_min_rad, a.position_max_rad),
                                 "rate_limit_deg_s": _degrees_range(a.rate_min_rad_s, a.rate_max_rad_s),
                                 "saturation": a.saturation}
                          for name, a in self.actuators.items()},
            "solver": {"time_limit_s": self.solver.time_limit_s, "mip_gap": self.solver.mip_gap,
                       "threads": self.solver.threads, "backend": self.solver.backend,
                       "encoding": self.solver.encoding},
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

    def with_overrides(self, *, altitude_m: float | None = None, airspeed_mps: float | None = None,
                       final_time_s: float | None = None, samples: int | None = None,
                       binary_block_samples: int | None = None, discretization: str | None = None,
                       time_limit_s: float | None = None, mip_gap: float | None = None,
                       threads: int | None = None, backend: str | None = None,
                       encoding: str | None = None) -> Scenario:
        """A copy with some values replaced, validated as a file would be.

        Parameters
        ----------
        altitude_m, airspeed_mps : float, optional
            Flight condition, m and m/s.
        final_time_s : float, optional
            Horizon length, s.
        samples, binary_block_samples : int, optional
            Horizon samples and the length of a binary block, in samples.
        discretization : str, optional
            ``"euler"`` or ``"zoh"``.
        time_limit_s, mip_gap, threads, backend, encoding : optional
            Solver options, as in :class:`SolverOptions`.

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
        overrides = {
            "flight_condition": {"altitude_m": altitude_m, "airspeed_mps": airspeed_mps},
            "horizon": {"final_time_s": final_time_s, "samples": samples,
                        "binary_block_samples": binary_block_samples, "discretization": discretization},
            "solver": {"time_limit_s": time_limit_s, "mip_gap": mip_gap, "threads": threads,
                       "backend": backend, "encoding": encoding},
        }
        data = self.to_dict()
        for table, values in overrides.items():
            data[table].update({key: value for key, value in values.items() if value is not None})
        # through the file layout, so an override passes exactly the checks a file does
        scenario = _parse(data, f"{self.source or self.name} (override)")
        return replace(scenario, source=self.source)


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


# --- reading ---------------------------------------------------------------

class _Invalid(Exception):
    """A problem at a key path; :func:`_parse` prefixes the source and makes it a FlightvalError."""


def _describe(value) -> str:
    """A value as TOML would name its type, for "got ..." in messages."""
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, str):
        return f'a string ("{value}")'
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, (int, float)):
        return str(value)
    return f"a {type(value).__name__} ({value})"


def _one_of(options) -> str:
    quoted = [f'"{o}"' for o in options]
    return quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"


def _is_number(value) -> bool:
    # TOML's true/false are Python bools, which are ints: never a number here
    return isinstance(value, (int, float)) and not isinstance(value, bool)


class _Table:
    """A TOML table being read, with its key path for messages; its keys are checked on entry.

    ``keys`` are the required and only allowed keys; ``what`` names them in
    messages ("key", "actuator", ...).
    """

    def __init__(self, data, path: str, keys: tuple[str, ...], what: str = "key"):
        if not isinstance(data, dict):
            raise _Invalid(f"{path} must be a table, got {_describe(data)}")
        known = ", ".join(keys)
        for key in data:
            if key not in keys:
                raise _Invalid(f"unknown {what} '{self._join(path, key)}' (known: {known})")
        for key in keys:
            if key not in data:
                raise _Invalid(f"missing {what} '{self._join(path, key)}' (required: {known})")
        self.data = data
        self.path = path

    @staticmethod
    def _join(path: str, key: str) -> str:
        return f"{path}.{key}" if path else key

    def where(self, key: str) -> str:
        """The key path of ``key``."""
        return self._join(self.path, key)

    def table(self, key: str, keys: tuple[str, ...], what: str = "key") -> _Table:
        """The sub-table ``key``, its keys checked."""
        return _Table(self.data[key], self.where(key), keys, what)

    def number(self, key: str) -> float:
        """A finite number (an integer is accepted as a float)."""
        return _finite(self.data[key], self.where(key))

    def positive(self, key: str) -> float:
        """A finite number above zero."""
        value = self.number(key)
        if value <= 0.0:
            raise _Invalid(f"{self.where(key)} must be positive, got {self.data[key]}")
        return value

    def integer(self, key: str, minimum: int = 1) -> int:
        """An integer of at least ``minimum``."""
        value = self.data[key]
        if not isinstance(value, int) or isinstance(value, bool):
            raise _Invalid(f"{self.where(key)} must be an integer, got {_describe(value)}")
        if value < minimum:
            raise _Invalid(f"{self.where(key)} must be at least {minimum}, got {value}")
        return value

    def string(self, key: str, empty_ok: bool = False) -> str:
        """A string, non-empty unless ``empty_ok``."""
        value = self.data[key]
        if not isinstance(value, str):
            raise _Invalid(f"{self.where(key)} must be a string, got {_describe(value)}")
        if not (empty_ok or value.strip()):
            raise _Invalid(f"{self.where(key)} must not be empty")
        return value

    def choice(self, key: str, options: tuple[str, ...]) -> str:
        """One string of ``options``."""
        value = self.data[key]
        if value not in options:
            raise _Invalid(f"{self.where(key)} must be {_one_of(options)}, got {_describe(value)}")
        return value

    def limits_rad(self, key: str, *, contains_zero: str | None = None) -> tuple[float, float]:
        """A range ``[lower, upper]`` in degrees (or deg/s), returned in radians.

        ``contains_zero``, if given, requires lower <= 0 <= upper and says why.
        """
        value, where = self.data[key], self.where(key)
        if not (isinstance(value, list) and len(value) == 2):
            raise _Invalid(f"{where} must be an array [lower, upper] of two numbers, got {_describe(value)}")
        lower, upper = (_finite(v, f"{where}[{i}]") for i, v in enumerate(value))
        if lower > upper:
            raise _Invalid(f"{where}: lower limit {value[0]} is above upper limit {value[1]}")
        if lower == upper:
            raise _Invalid(f"{where}: lower and upper limit are both {value[0]}; "
                           "a range needs a positive width (lower < upper)")
        if contains_zero and not lower <= 0.0 <= upper:
            raise _Invalid(f"{where}: the range [{value[0]}, {value[1]}] must contain 0 ({contains_zero})")
        return math.radians(lower), math.radians(upper)


def _finite(value, where: str) -> float:
    if not _is_number(value):
        raise _Invalid(f"{where} must be a number, got {_describe(value)}")
    if not math.isfinite(value):
        raise _Invalid(f"{where} must be a finite number, got {value}")
    return float(value)


def _parse(data: dict, label: str) -> Scenario:
    """Validate the parsed layout of a scenario file and build the Scenario."""
    try:
        return _build(_Table(data, "", _TOP_KEYS))
    except _Invalid as issue:
        raise FlightvalError(f"scenario {label}: {issue}") from None


def _build(top: _Table) -> Scenario:
    # checked in the order of the file, so the first problem in it is the one reported
    name = top.string("name")
    description = top.string("description", empty_ok=True)
    aircraft = top.string("aircraft")
    if not _FOLDER_NAME.fullmatch(aircraft):
        raise _Invalid(f"aircraft must be an aircraft's folder name (letters, digits, _ . -), "
                       f'got "{aircraft}"')

    fc = top.table("flight_condition", _FLIGHT_CONDITION_KEYS)
    # the envelope is the trim's to judge; here only what is never a flight condition
    flight_condition = FlightCondition(altitude_m=fc.number("altitude_m"),
                                       airspeed_mps=fc.positive("airspeed_mps"))

    h = top.table("horizon", _HORIZON_KEYS)
    horizon = Horizon(final_time_s=h.positive("final_time_s"), samples=h.integer("samples"),
                      binary_block_samples=h.integer("binary_block_samples"),
                      discretization=h.choice("discretization", DISCRETIZATIONS))
    if horizon.samples % horizon.binary_block_samples:
        raise _Invalid(f"horizon.samples ({horizon.samples}) must be a multiple of "
                       f"horizon.binary_block_samples ({horizon.binary_block_samples})")

    c = top.table("controls", CONTROLS, what="control")
    controls = {control: ControlLimits(*c.table(control, _CONTROL_KEYS).limits_rad("limit_deg"))
                for control in CONTROLS}

    f = top.table("fixed_commands", _FIXED_COMMAND_KEYS)
    normal = f.data["normal_load_factor_g"]
    if not (normal == TRIM or _is_number(normal)):
        raise _Invalid(f'{f.where("normal_load_factor_g")} must be "{TRIM}" or a number in g, '
                       f"got {_describe(normal)}")
    fixed = FixedCommands(lateral_load_factor_g=f.number("lateral_load_factor_g"),
                          normal_load_factor_g=None if normal == TRIM else f.number("normal_load_factor_g"))

    terminal = _terminal(top.data["terminal"])

    o = top.table("objective", _OBJECTIVE_KEYS)
    objective = Objective(sense=o.choice("sense", SENSES), state=o.choice("state", tuple(STATE_UNITS)))
    if objective.state in terminal:
        key = f"{objective.state}_{STATE_UNITS[objective.state]}"
        raise _Invalid(f"objective.state: {objective.state} is fixed by terminal.{key}, so the "
                       "objective would be constant; optimize another state or drop the terminal value")

    a = top.table("actuators", ACTUATORS, what="actuator")
    actuators = {}
    for actuator in ACTUATORS:
        t = a.table(actuator, _ACTUATOR_KEYS)
        position = t.limits_rad("position_limit_deg")
        rate = t.limits_rad("rate_limit_deg_s", contains_zero="a surface at rest has zero rate")
        actuators[actuator] = ActuatorLimits(*position, *rate, saturation=t.choice("saturation", SATURATIONS))

    s = top.table("solver", _SOLVER_KEYS)
    time_limit_s = s.positive("time_limit_s")
    mip_gap = s.number("mip_gap")
    if not 0.0 <= mip_gap < 1.0:
        raise _Invalid(f"solver.mip_gap must be in [0, 1) (a relative gap), got {s.data['mip_gap']}")
    solver = SolverOptions(time_limit_s=time_limit_s, mip_gap=mip_gap,
                           threads=s.integer("threads"), backend=s.choice("backend", BACKENDS),
                           encoding=s.choice("encoding", ENCODINGS))

    return Scenario(name=name, description=description, aircraft=aircraft,
                    flight_condition=flight_condition, horizon=horizon, controls=controls,
                    fixed_commands=fixed, terminal=terminal, objective=objective,
                    actuators=actuators, solver=solver)


def _terminal(data) -> dict[str, float]:
    """Terminal conditions: ``<state>_<unit> = value`` -> {state: SI value}."""
    if not isinstance(data, dict):
        raise _Invalid(f"terminal must be a table, got {_describe(data)}")
    terminal = {}
    for key, value in data.items():
        where = f"terminal.{key}"
        # state names hold no underscore, so the first one starts the unit suffix
        state, _, unit = key.partition("_")
        if state not in STATE_UNITS:
            examples = ", ".join(f"{s}_{u}" for s, u in STATE_UNITS.items())
            raise _Invalid(f"unknown key '{where}': '{state}' is not a state (known: {examples})")
        expected = STATE_UNITS[state]
        if unit != expected:
            got = f"unit suffix '_{unit}'" if unit else "no unit suffix"
            raise _Invalid(f"{where}: {got} for {state}; write {state}_{expected} ({state} is in {expected})")
        terminal[state] = _UNIT_CONVERSIONS[unit][0](_finite(value, where))
    return terminal


# --- writing ---------------------------------------------------------------

#: The comment written after a key, saying what would be valid.
_KEY_COMMENTS = {
    "discretization": _one_of(DISCRETIZATIONS),
    "normal_load_factor_g": f'"{TRIM}" or a number in g',
    "sense": _one_of(SENSES),
    "state": "final value of this state",
    "saturation": '"mld" (saturates as logic) or "constraints" (must never saturate)',
    "mip_gap": "relative",
    "backend": _one_of(BACKENDS),
    "encoding": _one_of(ENCODINGS) + " (the MLD logic's rows)",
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
    lines = []
    # a table holding only tables needs no header; an empty one (no terminal condition) does
    if path and (values or not tables):
        lines += [f"[{'.'.join(path)}]"]
    for key, value in values.items():
        line = f"{key} = {_toml_value(value)}"
        comment = _KEY_COMMENTS.get(key)
        lines.append(f"{line:<30} # {comment}" if comment else line)
    if lines:
        lines.append("")
    for key, sub in tables.items():
        lines += _toml_lines(sub, path + (key,))
    return lines
