"""The formulations flightval solves: one registry of names, aliases, saturation logic and labels.

=============  ======================================================  =====
name           what the actuators do                                   kind
=============  ======================================================  =====
constraints    positions and rates bounded as state constraints        LP
mld-paper      the paper's Algorithm 1 (``mld`` is its alias)          MILP
mld-exact      the exact discrete actuator rule, well posed            MILP
=============  ======================================================  =====

``both`` and ``all`` name the sets the command line offers.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightval.actuator_logic import Logic
from flightval.logics import ALGORITHM1, EXACT
from flightval.errors import FlightvalError


@dataclass(frozen=True)
class Formulation:
    """One formulation: its name, the saturation logic of its MLD actuators, and how figures show it.

    ``logic`` is None for saturation as constraints (an LP).
    """

    name: str
    label: str
    logic: Logic | None
    color: str

    @property
    def is_milp(self) -> bool:
        return self.logic is not None


#: Every formulation, in the order they are solved and shown (the LP first: its optimum starts the MILPs).
FORMULATIONS = {f.name: f for f in (
    Formulation("constraints", "saturation as constraints (LP)", None, "tab:blue"),
    Formulation("mld-paper", "MLD, Algorithm 1 (MILP)", ALGORITHM1, "tab:red"),
    Formulation("mld-exact", "MLD, exact rule (MILP)", EXACT, "tab:green"),
)}
#: Other names of a formulation. ``mld`` is Algorithm 1 (README, "Which MLD formulation is `mld`").
ALIASES = {"mld": "mld-paper"}
#: Names of sets of formulations on the command line.
SETS = {"both": ("constraints", "mld-paper"), "all": tuple(FORMULATIONS)}
#: Everything ``--formulation`` accepts.
CHOICES = (*SETS, *FORMULATIONS, *ALIASES)


def formulation(name: str) -> Formulation:
    """The formulation called ``name`` (or an alias of it).

    Raises
    ------
    FlightvalError
        Unknown name; the message lists the known ones.
    """
    found = FORMULATIONS.get(ALIASES.get(name, name))
    if found is None:
        raise FlightvalError(f"unknown formulation '{name}' (known: {', '.join(CHOICES)})")
    return found


def expand(names: list[str] | tuple[str, ...]) -> list[str]:
    """The formulations ``names`` ask for (sets and aliases resolved), each once, in solving order."""
    wanted = set()
    for name in names:
        wanted.update(SETS[name] if name in SETS else (formulation(name).name,))
    return [name for name in FORMULATIONS if name in wanted]


def label(name: str) -> str:
    """How a figure or table names formulation ``name``."""
    return formulation(name).label
