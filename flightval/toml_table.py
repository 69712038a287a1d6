"""Reading a parsed TOML file key by key, with the key path in every message.

The one reader of flightval's input files: scenarios (:mod:`flightval.scenario`)
and aircraft manifests (:mod:`flightval.aircraft`). A problem raises
:class:`Invalid` with a one-line message that starts at the key path
(``actuators.rudder.position_limit_deg: ...``); the caller prefixes the file
and turns it into a :class:`~flightval.errors.FlightvalError`.
"""

from __future__ import annotations

import math
import re

from flightval.units import radians

#: A name a file chooses (a surface, a command, an FCS state): it becomes part of
#: CSV headers, model signal names and TOML keys, so letters, digits and _ only.
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")


class Invalid(Exception):
    """A problem at a key path; the reader of the file prefixes the file and makes it a FlightvalError."""


def describe(value) -> str:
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


def one_of(options) -> str:
    """``"a", "b" or "c"``: the valid strings, for messages and comments."""
    quoted = [f'"{o}"' for o in options]
    return quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"


def is_number(value) -> bool:
    """True for a TOML integer or float; TOML's true/false are Python bools, which are ints: never a number."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def finite(value, where: str) -> float:
    """``value`` as a float, or :class:`Invalid` at ``where`` if it is not a finite number."""
    if not is_number(value):
        raise Invalid(f"{where} must be a number, got {describe(value)}")
    if not math.isfinite(value):
        raise Invalid(f"{where} must be a finite number, got {value}")
    return float(value)


class Table:
    """A TOML table being read, with its key path for messages; its keys are checked on entry.

    ``keys`` are the required and only allowed keys, besides ``optional``
    ones; None allows any keys that are names (:data:`NAME`), chosen by the
    file (surfaces, commands). ``what`` names the keys in messages ("key",
    "actuator", ...).
    """

    def __init__(self, data, path: str, keys: tuple[str, ...] | None, what: str = "key",
                 optional: tuple[str, ...] = ()):
        if not isinstance(data, dict):
            raise Invalid(f"{path} must be a table, got {describe(data)}")
        if keys is None:
            for key in data:
                if not NAME.fullmatch(key):
                    raise Invalid(f"{what} '{self._join(path, key)}' is not a name "
                                  "(a letter, then letters, digits or _)")
        else:
            known = ", ".join(keys + optional)
            for key in data:
                if key not in keys + optional:
                    raise Invalid(f"unknown {what} '{self._join(path, key)}' (known: {known})")
            for key in keys:
                if key not in data:
                    raise Invalid(f"missing {what} '{self._join(path, key)}' (required: {', '.join(keys)})")
        self.data = data
        self.path = path

    @staticmethod
    def _join(path: str, key: str) -> str:
        return f"{path}.{key}" if path else key

    def where(self, key: str) -> str:
        """The key path of ``key``."""
        return self._join(self.path, key)

    def table(self, key: str, keys: tuple[str, ...] | None, what: str = "key",
              optional: tuple[str, ...] = ()) -> Table:
        """The sub-table ``key``, its keys checked (see the class)."""
        return Table(self.data[key], self.where(key), keys, what, optional)

    def tables(self, key: str, keys: tuple[str, ...]) -> list[Table]:
        """The array of tables ``key`` (``[[key]]`` in the file), each one's keys checked."""
        value = self.data[key]
        if not isinstance(value, list):
            raise Invalid(f"{self.where(key)} must be an array of tables ([[{key}]]), got {describe(value)}")
        return [Table(item, f"{self.where(key)}[{i}]", keys) for i, item in enumerate(value)]

    def number(self, key: str) -> float:
        """A finite number (an integer is accepted as a float)."""
        return finite(self.data[key], self.where(key))

    def positive(self, key: str) -> float:
        """A finite number above zero."""
        value = self.number(key)
        if value <= 0.0:
            raise Invalid(f"{self.where(key)} must be positive, got {self.data[key]}")
        return value

    def integer(self, key: str, minimum: int = 1) -> int:
        """An integer of at least ``minimum``."""
        value = self.data[key]
        if not isinstance(value, int) or isinstance(value, bool):
            raise Invalid(f"{self.where(key)} must be an integer, got {describe(value)}")
        if value < minimum:
            raise Invalid(f"{self.where(key)} must be at least {minimum}, got {value}")
        return value

    def string(self, key: str, empty_ok: bool = False) -> str:
        """A string, non-empty unless ``empty_ok``."""
        value = self.data[key]
        if not isinstance(value, str):
            raise Invalid(f"{self.where(key)} must be a string, got {describe(value)}")
        if not (empty_ok or value.strip()):
            raise Invalid(f"{self.where(key)} must not be empty")
        return value

    def name(self, key: str) -> str:
        """A string that is a name (:data:`NAME`)."""
        value = self.string(key)
        if not NAME.fullmatch(value):
            raise Invalid(f'{self.where(key)} must be a name (a letter, then letters, digits or _), got "{value}"')
        return value

    def strings(self, key: str) -> tuple[str, ...]:
        """A non-empty array of non-empty strings, none repeated."""
        value, where = self.data[key], self.where(key)
        if not (isinstance(value, list) and value):
            raise Invalid(f"{where} must be a non-empty array of strings, got {describe(value)}")
        for i, item in enumerate(value):
            if not (isinstance(item, str) and item.strip()):
                raise Invalid(f"{where}[{i}] must be a non-empty string, got {describe(item)}")
            if item in value[:i]:
                raise Invalid(f'{where}[{i}]: "{item}" is listed twice')
        return tuple(value)

    def choice(self, key: str, options: tuple[str, ...]) -> str:
        """One string of ``options``."""
        value = self.data[key]
        if value not in options:
            raise Invalid(f"{self.where(key)} must be {one_of(options)}, got {describe(value)}")
        return value

    def choices(self, key: str, options: tuple[str, ...]) -> tuple[str, ...]:
        """An array of distinct strings of ``options`` (possibly empty)."""
        value, where = self.data[key], self.where(key)
        if not isinstance(value, list):
            raise Invalid(f"{where} must be an array of strings, got {describe(value)}")
        for i, item in enumerate(value):
            if item not in options:
                raise Invalid(f"{where}[{i}] must be {one_of(options)}, got {describe(item)}")
            if item in value[:i]:
                raise Invalid(f'{where}[{i}]: "{item}" is listed twice')
        return tuple(value)

    def limits_rad(self, key: str, *, contains_zero: str | None = None) -> tuple[float, float]:
        """A range ``[lower, upper]`` in degrees (or deg/s), returned in radians.

        ``contains_zero``, if given, requires lower <= 0 <= upper and says why.
        """
        value, where = self.data[key], self.where(key)
        if not (isinstance(value, list) and len(value) == 2):
            raise Invalid(f"{where} must be an array [lower, upper] of two numbers, got {describe(value)}")
        lower, upper = (finite(v, f"{where}[{i}]") for i, v in enumerate(value))
        if lower > upper:
            raise Invalid(f"{where}: lower limit {value[0]} is above upper limit {value[1]}")
        if lower == upper:
            raise Invalid(f"{where}: lower and upper limit are both {value[0]}; "
                          "a range needs a positive width (lower < upper)")
        if contains_zero and not lower <= 0.0 <= upper:
            raise Invalid(f"{where}: the range [{value[0]}, {value[1]}] must contain 0 ({contains_zero})")
        return radians(lower), radians(upper)
