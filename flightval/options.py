"""Solver options: what a solve may spend and aim for, and how it is done.

One definition, read from a scenario's ``[solver]`` table
(:mod:`flightval.scenario`) and handed to :mod:`flightval.solve`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

#: HiGHS through highspy or through CasADi's ``conic`` interface (both take a MIP start).
BACKENDS = ("highspy", "casadi")
#: Default share of a MILP's time, after its transcription, for the pattern heuristic (README,
#: "The MILP, measured": the split that gave the best incumbents).
HEURISTIC_SHARE = 0.5
#: ``lp_method``: HiGHS chooses how to solve an LP (its dual simplex).
HIGHS_CHOOSES = "choose"
#: ``lp_method``: HiGHS's interior point method, with crossover.
INTERIOR_POINT = "ipm"


@dataclass(frozen=True)
class SolverOptions:
    """Time and work limits, relative MIP gap, HiGHS threads, backend, the MLD logic's encoding, heuristic share.

    ``time_limit_s`` is a MILP's (heuristic, branch and bound, polish),
    ``lp_time_limit_s`` the LP formulation's. ``encoding`` names how the
    disjunctions become rows (``"big-m"`` or ``"hull"``, see
    :mod:`flightval.transcription.encoders`). ``lp_method`` is HiGHS's ``solver``
    option for LPs (:data:`HIGHS_CHOOSES`: its dual simplex; :data:`INTERIOR_POINT`).
    ``heuristic_share`` is the share of a MILP's time (after its
    transcription) that the pattern heuristic gets before branch and bound
    (:mod:`flightval.search`). ``work_limit`` is a MILP's work, in work units
    (:data:`flightval.budget.WORK_UNIT`): given, every phase draws from it and
    the same inputs give the same answer on any machine, ``time_limit_s``
    being a safety cap; None counts the MILP's budget in seconds.
    """

    time_limit_s: float = 120.0
    mip_gap: float = 1e-4
    threads: int = 1
    backend: str = "highspy"
    encoding: str = "big-m"
    lp_time_limit_s: float = 600.0
    lp_method: str = HIGHS_CHOOSES
    heuristic_share: float = HEURISTIC_SHARE
    work_limit: int | None = None

    def with_interior_point(self) -> SolverOptions:
        """These options with every LP solved by HiGHS's interior point method (with crossover).

        The one place flightval forces it: for LPs solved cold whose dual
        simplex is slow or loses its way on their bad scaling (README,
        "When something goes wrong").
        """
        return replace(self, lp_method=INTERIOR_POINT)
