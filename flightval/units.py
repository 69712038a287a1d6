"""Units: SI and radians inside flightval, degrees at its edges, one table for every file and figure.

A signal carries its SI unit (``"rad"``, ``"rad/s"``, ``"m"``, ``"m/s"``,
``"g"``, ``"s"``); :data:`FILE_UNITS` says how it is written where a person
reads it: the suffix of its column or key name and the factor from SI.
"""

from __future__ import annotations

import math

RAD_TO_DEG = 180.0 / math.pi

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
