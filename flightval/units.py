"""Units: SI and radians inside flightval, degrees and JSBSim's imperial units at its edges, defined here once.

A signal carries its SI unit (``"rad"``, ``"rad/s"``, ``"m"``, ``"m/s"``,
``"g"``, ``"s"``); :data:`FILE_UNITS` says how it is written where a person
reads it: the suffix of its column or key name and the factor from SI.
Every conversion flightval makes, to degrees for a file or a message and to
JSBSim's feet, inches, pounds and slugs, goes through this module.
"""

from __future__ import annotations

import math

#: Degrees per radian: ``math.degrees`` and ``numpy.degrees`` multiply by this same factor.
RAD_TO_DEG = 180.0 / math.pi
#: Radians per degree: the factor of ``math.radians`` and ``numpy.radians`` (dividing by
#: :data:`RAD_TO_DEG` instead gives another float for about one value in nine).
DEG_TO_RAD = math.pi / 180.0

#: Metres per foot (exact, the international foot), and feet per metre.
FT_TO_M = 0.3048
M_TO_FT = 1.0 / FT_TO_M
#: Metres per inch: JSBSim's centre of gravity and point-mass locations are in inches.
INCH_TO_M = FT_TO_M / 12.0
#: m/s per ft/s, and ft/s per m/s: JSBSim's velocities and winds are in ft/s.
FPS_TO_MPS = FT_TO_M
MPS_TO_FPS = M_TO_FT
#: Knots per m/s (a knot is 1852 m per hour, exactly): winds as a pilot reads them.
MPS_TO_KT = 3600.0 / 1852.0
#: Kilograms per pound (exact, the international avoirdupois pound): JSBSim's weights and fuel.
LB_TO_KG = 0.45359237
#: Kilograms per slug: JSBSim's mass.
SLUG_TO_KG = 14.593902937

#: SI unit -> (suffix of a file's column or key name, factor from SI to that unit).
FILE_UNITS = {
    "s": ("s", 1.0),
    "rad": ("deg", RAD_TO_DEG),
    "rad/s": ("deg_s", RAD_TO_DEG),
    "m": ("m", 1.0),
    "m/s": ("mps", 1.0),
    "g": ("g", 1.0),
}


def file_unit(si_unit: str) -> tuple[str, float]:
    """(column suffix, factor from SI) of a signal in ``si_unit``; see :data:`FILE_UNITS`."""
    try:
        return FILE_UNITS[si_unit]
    except KeyError:
        raise ValueError(f"no file unit for SI unit '{si_unit}' (known: {', '.join(FILE_UNITS)})") from None


#: How a file unit suffix reads in a table, a message or a figure's axis (a suffix not here reads as itself).
_DISPLAYED_UNITS = {"deg_s": "deg/s", "mps": "m/s"}


def displayed_unit(suffix: str) -> str:
    """A file unit suffix as text shows it: ``"deg_s"`` -> ``"deg/s"``, ``"mps"`` -> ``"m/s"``, ``"deg"`` as it is."""
    return _DISPLAYED_UNITS.get(suffix, suffix)


def from_file_unit(value: float, si_unit: str) -> float:
    """A value written in the file unit of ``si_unit`` (:data:`FILE_UNITS`), in SI: an angle by :func:`radians`."""
    _, factor = file_unit(si_unit)
    return radians(value) if factor == RAD_TO_DEG else value / factor


def to_file_unit(value_si: float, si_unit: str) -> float:
    """A value in SI, in the file unit of ``si_unit``; :func:`from_file_unit` of it is ``value_si`` exactly
    (an angle by :func:`exact_degrees`)."""
    _, factor = file_unit(si_unit)
    return exact_degrees(value_si) if factor == RAD_TO_DEG else value_si * factor


def degrees(value_rad):
    """An angle (rad) or angular rate (rad/s), a float or an array, in deg (or deg/s): ``math.degrees``'s value."""
    return value_rad * RAD_TO_DEG


def radians(value_deg):
    """An angle (deg) or angular rate (deg/s), a float or an array, in rad (or rad/s): ``math.radians``'s value."""
    return value_deg * DEG_TO_RAD


def exact_degrees(value_rad: float) -> float:
    """Degrees that :func:`radians` turns back into exactly ``value_rad``, the shortest to write.

    ``radians(degrees(r)) == r`` fails for about one value in ten, so a
    written scenario would not read back equal; a float a few ulps away does.
    """
    guess = degrees(value_rad)
    candidates, below, above = [guess], guess, guess
    for _ in range(4):
        below, above = math.nextafter(below, -math.inf), math.nextafter(above, math.inf)
        candidates += [below, above]
    exact = [d for d in candidates if radians(d) == value_rad]
    return min(exact, key=lambda d: len(repr(d))) if exact else guess


def lbs_from_kg(mass_kg: float) -> float:
    """A mass in kg as JSBSim's pounds (lbs)."""
    return mass_kg / LB_TO_KG


def inches_from_m(length_m: float) -> float:
    """A length in m as JSBSim's inches."""
    return length_m / INCH_TO_M
