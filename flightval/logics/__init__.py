"""The saturation logics, as data: one module each, registered here by name.

A :class:`flightval.actuator_logic.Logic` carries everything the rest of
flightval knows of a logic: its groups of modes, auxiliary variables,
disjunctions and successor, how its points carry to and from another logic
(the exact rule's mode names), its margins and its cuts on mode sequences.
Nothing outside this package names a logic. Adding one is a module here
that defines its ``Logic``, registered with ``LOGICS.register`` (the shipped
ones are registered below), and a formulation that names it
(:mod:`flightval.formulations`).
"""

from __future__ import annotations

from flightval.actuator_logic import Logic
from flightval.logics.algorithm1 import ALGORITHM1
from flightval.logics.exact import EXACT
from flightval.registry import Registry

#: Every logic, by name.
LOGICS: Registry[Logic] = Registry("logic", (ALGORITHM1, EXACT))
#: The logic called ``name``; raises FlightvalError for an unknown one.
find_logic = LOGICS.find
