"""The formulations flightval solves: one registry of names, aliases, saturation logic and labels.

=============  ======================================================  =====
name           what the actuators do                                   kind
=============  ======================================================  =====
constraints    positions and rates bounded as state constraints        LP
mld-paper      the paper's Algorithm 1 (``mld`` is its alias)          MILP
mld-exact      the exact discrete actuator rule, well posed            MILP
=============  ======================================================  =====

``both`` and ``all`` name the sets the command line offers; ``all`` is
every formulation registered when it is asked for. A formulation names its
logic in :data:`flightval.logics.LOGICS`; adding one is a call of
``FORMULATIONS.register``. Every other module reads formulation names, and
the names of an actuator's saturation, from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightval.actuator_logic import Logic
from flightval.errors import FlightvalError
from flightval.logics import find_logic
from flightval.registry import Registry

#: The LP: every actuator's limits as state constraints. Its optimum starts every MILP's heuristic.
LP_FORMULATION = "constraints"
#: The paper's formulation, Algorithm 1: what ``mld`` names, and the guide of every MILP's heuristic
#: unless its formulation names another (:attr:`Formulation.guide`).
PAPER_FORMULATION = "mld-paper"
#: An actuator's saturation (a scenario's ``saturation``): as mixed logical dynamics, governed by the
#: formulation's logic, or as state constraints, so that the optimum never saturates it.
LOGIC_SATURATION, CONSTRAINT_SATURATION = "mld", "constraints"
SATURATIONS = (LOGIC_SATURATION, CONSTRAINT_SATURATION)


@dataclass(frozen=True)
class Formulation:
    """One formulation: its name, the saturation logic of its MLD actuators, and how figures show it.

    ``logic_name`` names a logic of :data:`flightval.logics.LOGICS`, None
    for saturation as constraints (an LP). ``guide`` is the formulation
    whose pattern search guides this one's heuristic (:mod:`flightval.search`).
    """

    name: str
    label: str
    logic_name: str | None
    color: str
    guide: str = PAPER_FORMULATION

    @property
    def logic(self) -> Logic | None:
        """The registered logic of ``logic_name`` (None for the LP)."""
        return None if self.logic_name is None else find_logic(self.logic_name)

    @property
    def is_milp(self) -> bool:
        """Whether it has a logic, and so binaries: a MILP rather than an LP."""
        return self.logic_name is not None


#: Every formulation, in the order they are solved and shown (the LP first: its optimum starts the MILPs).
FORMULATIONS: Registry[Formulation] = Registry("formulation", (
    Formulation(LP_FORMULATION, "saturation as constraints (LP)", None, "tab:blue"),
    Formulation(PAPER_FORMULATION, "MLD, Algorithm 1 (MILP)", "algorithm1", "tab:red"),
    Formulation("mld-exact", "MLD, exact rule (MILP)", "exact", "tab:green"),
))
#: Other names of a formulation. ``mld`` is Algorithm 1 (README, "Which MLD formulation is `mld`").
ALIASES = {"mld": PAPER_FORMULATION}


def sets() -> dict[str, tuple[str, ...]]:
    """Names of sets of formulations on the command line, and the formulations registered now in each."""
    return {"both": (LP_FORMULATION, PAPER_FORMULATION), "all": FORMULATIONS.names()}


def choices() -> tuple[str, ...]:
    """Everything ``--formulation`` accepts now: the sets, the registered formulations, the aliases."""
    return (*sets(), *FORMULATIONS, *ALIASES)


def formulation(name: str) -> Formulation:
    """The formulation called ``name`` (or an alias of it).

    Raises
    ------
    FlightvalError
        Unknown name; the message lists the known ones.
    """
    resolved = ALIASES.get(name, name)
    if resolved not in FORMULATIONS:
        raise FlightvalError(f"unknown formulation '{name}' (known: {', '.join(choices())})")
    return FORMULATIONS.find(resolved)


def expand(names: list[str] | tuple[str, ...]) -> list[str]:
    """The formulations ``names`` ask for (sets and aliases resolved), each once, in solving order."""
    known_sets, wanted = sets(), set()
    for name in names:
        wanted.update(known_sets[name] if name in known_sets else (formulation(name).name,))
    return [name for name in FORMULATIONS if name in wanted]


def label(name: str) -> str:
    """How a figure or table names formulation ``name``."""
    return formulation(name).label
