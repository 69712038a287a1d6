"""Solver options: what a solve may spend and aim for, and how it is done.

One definition, read from a scenario's ``[solver]`` table
(:mod:`flightval.scenario`) and handed to :mod:`flightval.solve`.
"""

from __future__ import annotations

from dataclasses import dataclass

#: HiGHS through highspy (MIP start) or through CasADi's ``conic`` interface.
BACKENDS = ("highspy", "casadi")


@dataclass(frozen=True)
class SolverOptions:
    """Time limit (s), relative MIP gap, HiGHS threads, backend and the MLD logic's encoding.

    ``encoding`` names how the disjunctions become rows (``"big-m"`` or
    ``"hull"``, see :mod:`flightval.actuator_logic`).
    """

    time_limit_s: float = 120.0
    mip_gap: float = 1e-4
    threads: int = 1
    backend: str = "highspy"
    encoding: str = "big-m"
    #: HiGHS's algorithm for an LP solved cold (highspy): "choose" (its default, the dual simplex here)
    #: or "ipm"; warm re-solves (:class:`flightval.solve.FixedBinaryLP`) always take the simplex.
    lp_solver: str = "choose"
