"""Clearance criteria: named limits on what a flight in JSBSim did, evaluated on every flight.

A scenario or sweep file's ``[criteria]`` table holds one key per criterion,
``<quantity>_<bound>_<unit>`` (the unit in the key, as everywhere in a
scenario file): ``phi_tf_abs_max_deg = 5.0`` asks |φ(tf)| ≤ 5°,
``airspeed_min_mps = 55.0`` asks the airspeed never below 55 m/s,
``psi_tf_left_min_deg = 30.0`` a heading change of at least 30° to the left
at tf. Every quantity (:data:`QUANTITIES`) is a time history over the flight
(or its value at tf): a ``max`` bound limits its largest value, a ``min``
bound its smallest. A criterion's name is its key without the unit
(``phi_tf_abs_max``).

:func:`evaluate` takes the criteria, a flight's signals (SI, as
:func:`flightval.validate.fly` records them in ``Replay.signals``) and the
trim it started from; the margin of each criterion is in its file unit and
positive when it passes. It knows nothing of sweeps: a sweep's flights, a
refined flight and a worst-case search's flights are all evaluated by it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from flightval.toml_table import Invalid, describe, finite
from flightval.units import displayed_unit, file_unit, from_file_unit, to_file_unit

if TYPE_CHECKING:
    from flightval.trim import TrimPoint

#: The bounds a criterion's key may name: the largest value at most the limit, the smallest at least.
BOUNDS = ("max", "min")
_BOUND_SYMBOLS = {"max": "<=", "min": ">="}


@dataclass(frozen=True)
class Quantity:
    """What a criterion measures: ``series`` of a flight's signals (SI) and its trim, in ``si_unit``.

    ``words`` names it in statements (``"|phi(tf)|"``); ``magnitude`` says it is
    never negative (an absolute value), so a ``max`` limit below zero is refused.
    """

    words: str
    si_unit: str
    series: Callable[[dict, TrimPoint], np.ndarray]
    magnitude: bool = False


def _final_absolute(name: str) -> Callable[[dict, TrimPoint], np.ndarray]:
    """The absolute value of signal ``name`` at tf (its last sample), as a series of one."""
    return lambda signals, trim: np.abs(np.asarray(signals[name], dtype=float)[-1:])


def _heading_change_tf(sign: float) -> Callable[[dict, TrimPoint], np.ndarray]:
    """``sign`` times the heading change from the trim's at tf: JSBSim's heading is clockwise positive,
    so a turn to the left is a negative change and its ``sign`` is -1."""
    def series(signals: dict, trim: TrimPoint) -> np.ndarray:
        return sign * np.asarray(trim.heading_change_rad(np.asarray(signals["psi"], dtype=float)[-1:]))
    return series


def _absolute(name: str) -> Callable[[dict, TrimPoint], np.ndarray]:
    """The absolute value of signal ``name`` at each sample."""
    return lambda signals, trim: np.abs(np.asarray(signals[name], dtype=float))


def _signal(name: str) -> Callable[[dict, TrimPoint], np.ndarray]:
    """Signal ``name`` at each sample."""
    return lambda signals, trim: np.asarray(signals[name], dtype=float)


def _altitude_lost(signals: dict, trim: TrimPoint) -> np.ndarray:
    """Metres below the trim's altitude at each sample (negative above it)."""
    return trim.altitude_m - np.asarray(signals["altitude"], dtype=float)


#: Every quantity a criterion may limit, by the name that starts its key.
QUANTITIES = {
    "phi_tf_abs": Quantity("|phi(tf)|", "rad", _final_absolute("phi"), magnitude=True),
    "p_tf_abs": Quantity("|p(tf)|", "rad/s", _final_absolute("p"), magnitude=True),
    "r_tf_abs": Quantity("|r(tf)|", "rad/s", _final_absolute("r"), magnitude=True),
    "psi_tf_left": Quantity("the turn to the left at tf", "rad", _heading_change_tf(-1.0)),
    "psi_tf_right": Quantity("the turn to the right at tf", "rad", _heading_change_tf(1.0)),
    "phi_abs": Quantity("|phi|", "rad", _absolute("phi"), magnitude=True),
    "beta_abs": Quantity("|beta|", "rad", _absolute("beta"), magnitude=True),
    "altitude_lost": Quantity("the altitude lost", "m", _altitude_lost),
    "airspeed": Quantity("the airspeed", "m/s", _signal("airspeed")),
    "nz": Quantity("nz", "g", _signal("nz")),
}


@dataclass(frozen=True)
class Criterion:
    """One limit on a flown quantity: ``quantity`` (a key of :data:`QUANTITIES`) bounded by ``bound``
    (``"max"``: its largest value at most ``limit_si``; ``"min"``: its smallest at least) in SI units.

    ``name`` is the key without its unit (``phi_tf_abs_max``); ``unit`` the key's unit suffix
    (``"deg"``), in which values and margins are shown.
    """

    name: str
    quantity: str
    bound: str
    limit_si: float
    unit: str

    @property
    def key(self) -> str:
        """The file's key: ``phi_tf_abs_max_deg``."""
        return f"{self.name}_{self.unit}"

    @property
    def si_unit(self) -> str:
        return QUANTITIES[self.quantity].si_unit

    @property
    def factor(self) -> float:
        """From SI to :attr:`unit`."""
        return file_unit(self.si_unit)[1]

    @property
    def limit(self) -> float:
        """The limit in :attr:`unit`, as the file wrote it."""
        return to_file_unit(self.limit_si, self.si_unit)

    @property
    def displayed_unit(self) -> str:
        """:attr:`unit` as text shows it (``deg/s``)."""
        return displayed_unit(self.unit)

    @property
    def symbol(self) -> str:
        """``"<="`` for a ``max`` bound, ``">="`` for a ``min`` bound."""
        return _BOUND_SYMBOLS[self.bound]

    def words(self, value: float | None = None) -> str:
        """The criterion as text, ``"|phi(tf)| <= 5 deg"``; with ``value`` (in :attr:`unit`) in place of the limit."""
        shown = self.limit if value is None else value
        return f"{QUANTITIES[self.quantity].words} {self.symbol} {shown:.4g} {self.displayed_unit}"

    def margin(self, value: float) -> float:
        """How far ``value`` (in :attr:`unit`) is inside the limit, in :attr:`unit`: negative beyond it."""
        return self.limit - value if self.bound == "max" else value - self.limit

    @property
    def larger_is_worse(self) -> bool:
        """Whether a larger value is nearer the limit (a ``max`` bound)."""
        return self.bound == "max"

    def column(self, kind: str) -> str:
        """A flight's column of this criterion: ``kind`` "value" or "margin" (``<name>_<kind>_<unit>``), or
        "passed" (``<name>_passed``)."""
        return f"{self.name}_passed" if kind == "passed" else f"{self.name}_{kind}_{self.unit}"

    def to_dict(self) -> dict:
        """What a summary says of the criterion (its limit in :attr:`unit`)."""
        return {"name": self.name, "key": self.key, "quantity": self.quantity, "bound": self.bound,
                "limit": self.limit, "unit": self.unit, "displayed_unit": self.displayed_unit, "words": self.words()}


@dataclass(frozen=True)
class CriterionResult:
    """One criterion on one flight: the flown value (SI and in the criterion's unit), the margin (in the
    criterion's unit, positive: passed) and whether it passed (a margin of zero passes)."""

    value_si: float
    value: float
    margin: float
    passed: bool

    def to_dict(self) -> dict:
        return {"value": self.value, "margin": self.margin, "passed": self.passed}


def evaluate(criteria, signals: dict, trim: TrimPoint) -> dict[str, CriterionResult]:
    """Each criterion on one flight.

    Parameters
    ----------
    criteria : iterable of Criterion
        From :func:`criteria_from_table` (a scenario's ``criteria``).
    signals : dict
        The flight's arrays over its samples, SI (``Replay.signals`` of
        :func:`flightval.validate.fly`: ``psi`` the heading unwrapped, ``phi``,
        ``beta``, ``p``, ``r``, ``altitude``, ``airspeed``, ``nz``, ...).
    trim : TrimPoint
        Where the flight started: its heading and altitude are the references of
        the heading change and the altitude lost.

    Returns
    -------
    dict
        Criterion name -> :class:`CriterionResult`, in the order given.
    """
    results = {}
    for criterion in criteria:
        series = QUANTITIES[criterion.quantity].series(signals, trim)
        value_si = float(series.max() if criterion.bound == "max" else series.min())
        value = value_si * criterion.factor
        margin = criterion.margin(value)
        results[criterion.name] = CriterionResult(value_si, value, margin, margin >= 0.0)
    return results


#: A flight's column that says whether it passed every criterion.
ALL_PASSED = "criteria_passed"


def flight_columns(criteria, signals: dict | None, trim: TrimPoint) -> dict:
    """Each criterion on one flight as flat columns, for a table row or JSON.

    Parameters
    ----------
    criteria : sequence of Criterion
    signals : dict or None
        As :func:`evaluate` takes them; None for a flight that did not reach tf
        (it left the envelope): every criterion fails, with no value or margin.
    trim : TrimPoint
        As :func:`evaluate` takes it.

    Returns
    -------
    dict
        Per criterion its value and margin in its unit and whether it passed
        (:meth:`Criterion.column`), then :data:`ALL_PASSED`; empty without criteria.
    """
    results = evaluate(criteria, signals, trim) if signals is not None else {}
    columns = {}
    for criterion in criteria:
        result = results.get(criterion.name)
        columns[criterion.column("value")] = None if result is None else result.value
        columns[criterion.column("margin")] = None if result is None else result.margin
        columns[criterion.column("passed")] = result is not None and result.passed
    if criteria:
        columns[ALL_PASSED] = all(columns[criterion.column("passed")] for criterion in criteria)
    return columns


def tightest(criteria, columns: dict) -> Criterion | None:
    """The criterion of a flight's ``columns`` (:func:`flight_columns`) nearest to failing, or furthest past it:
    the smallest margin relative to its limit (margins in different units compare so); None with no margin."""
    scored = [(columns[c.column("margin")] / (abs(c.limit) or 1.0), c) for c in criteria
              if columns.get(c.column("margin")) is not None]
    return min(scored, key=lambda pair: pair[0])[1] if scored else None


# --- reading ---------------------------------------------------------------

def criteria_from_table(data, path: str = "criteria") -> tuple[Criterion, ...]:
    """The ``[criteria]`` table: ``<quantity>_<max|min>_<unit> = limit`` -> criteria, in the file's order.

    Raises
    ------
    Invalid
        A key that names no quantity, bound or the wrong unit, a limit that is
        not a finite number, a ``max`` below zero on an absolute value, or a
        ``min`` above the ``max`` of the same quantity (one line, the key path first).
    """
    if not isinstance(data, dict):
        raise Invalid(f"{path} must be a table of <quantity>_<max|min>_<unit> = limit, got {describe(data)}")
    criteria = tuple(_criterion(key, value, f"{path}.{key}") for key, value in data.items())
    limits = {(c.quantity, c.bound): c for c in criteria}
    for quantity in QUANTITIES:
        low, high = limits.get((quantity, "min")), limits.get((quantity, "max"))
        if low is not None and high is not None and low.limit_si > high.limit_si:
            raise Invalid(f"{path}: {low.key} ({data[low.key]}) is above {high.key} ({data[high.key]}): "
                          "no flight passes both")
    return criteria


def _criterion(key: str, value, where: str) -> Criterion:
    """One key of the table and its limit, checked."""
    # the longest first: "phi_tf_abs" before a quantity it might begin with
    quantity = next((q for q in sorted(QUANTITIES, key=len, reverse=True) if key.startswith(f"{q}_")), None)
    if quantity is None:
        raise Invalid(f"unknown criterion '{where}': no quantity of that name (known: {', '.join(QUANTITIES)}; "
                      "write <quantity>_<max|min>_<unit>, e.g. phi_tf_abs_max_deg)")
    bound, _, unit = key[len(quantity) + 1:].partition("_")
    expected = file_unit(QUANTITIES[quantity].si_unit)[0]
    if bound not in BOUNDS:
        raise Invalid(f"{where}: no bound after {quantity}; write {quantity}_max_{expected} (at most) or "
                      f"{quantity}_min_{expected} (at least)")
    if unit != expected:
        got = f"unit suffix '_{unit}'" if unit else "no unit suffix"
        raise Invalid(f"{where}: {got} for {quantity}; write {quantity}_{bound}_{expected} "
                      f"({quantity} is in {expected})")
    limit = finite(value, where)
    if QUANTITIES[quantity].magnitude and bound == "max" and limit < 0.0:
        raise Invalid(f"{where} must not be negative ({QUANTITIES[quantity].words} never is), got {value}")
    return Criterion(name=f"{quantity}_{bound}", quantity=quantity, bound=bound,
                     limit_si=from_file_unit(limit, QUANTITIES[quantity].si_unit), unit=unit)


def criteria_to_table(criteria) -> dict[str, float]:
    """The ``[criteria]`` table of ``criteria``, in the file's units: :func:`criteria_from_table` reads it back."""
    return {c.key: c.limit for c in criteria}
