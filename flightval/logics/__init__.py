"""The saturation logics, as data: one module each, registered here by name.

A :class:`flightval.actuator_logic.Logic` carries its groups of modes, its
auxiliary variables, its disjunctions and its successor; the transcription
and the simulator read only those. Adding a logic is one new module here
plus an entry in ``LOGICS`` (and a formulation in
:mod:`flightval.formulations` that uses it).
"""

from __future__ import annotations

from flightval.logics.algorithm1 import ALGORITHM1
from flightval.logics.exact import EXACT

#: Every logic, by name.
LOGICS = {logic.name: logic for logic in (ALGORITHM1, EXACT)}
