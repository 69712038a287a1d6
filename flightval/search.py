"""How one formulation is solved within its time limit: heuristic, MIP start, branch and bound, polish.

The time limit is one :class:`flightval.budget.Budget`, counted from the
transcription to the polished answer, and every phase draws from what is
left of it, in this order:

================  ===========================================================
phase             what it gets
================  ===========================================================
transcription     what it takes (the matrices of the formulation)
heuristic         ``heuristic_share`` (:data:`HEURISTIC_SHARE`) of what is left, for the pattern
                  search (:mod:`flightval.heuristic`) on the guide, Algorithm 1 with big-M: the
                  MILP itself when it is that, else transcribed within this phase. Algorithm 1 in
                  another encoding takes the guide's best point over with its modes; the exact
                  logic gives the guide :data:`GUIDE_SHARE` of the phase, then carries the guide's
                  commands over to its own modes ("carry-over", best first) and searches its own
                  neighbourhood ("native search") with the rest of the phase
branch and bound  HiGHS, started from the heuristic's point or a fallback start
                  (:func:`mip_start`), with 1 - POLISH_SHARE of what is left
polish            the rest (:func:`flightval.solve.polish`)
================  ===========================================================

No phase starts a solve whose time limit exceeds what is left, so the
limit holds by construction (HiGHS itself may overrun a limit by the time
its presolve takes). Only highspy runs the heuristic: CasADi passes no MIP
start. Where HiGHS lost the heuristic's point or ended worse, that point is
the answer (:func:`keep_heuristic_incumbent`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightval.budget import Budget
from flightval.heuristic import (PATTERN_TIME_LIMIT_S, HeuristicResult, pattern_search, project_to,
                                 solution_block_modes)
from flightval.options import SolverOptions
from flightval.problem import OptimalControlProblem, Transcription, transcribe
from flightval.solve import ProgressPrinter, SolveResult, relative_gap, solve

#: Share of the time left after the transcription given to the pattern heuristic before HiGHS starts.
HEURISTIC_SHARE = 0.5
#: The exact logic: share of the heuristic's time for Algorithm 1's search on the guide (the rest
#: carries its commands over and searches the exact logic's own neighbourhood).
GUIDE_SHARE = 0.5
#: At most this long to carry one of the guide's commands over to the exact logic, s.
CARRY_OVER_TIME_LIMIT_S = 2 * PATTERN_TIME_LIMIT_S
#: The exact logic's fallback MIP start: the LP optimum scaled by 1 minus this.
LP_START_MARGIN = 1e-3

Log = Callable[[str], None]


@dataclass
class SearchResult:
    """One formulation solved: its transcription, the final solve, the heuristic's record, the timeline.

    ``timeline`` lists (seconds since the budget began, objective in deg)
    as better points of this MILP were found (heuristic, then HiGHS);
    ``heuristic`` is None where no heuristic ran (an LP, CasADi, no LP optimum).
    """

    transcription: Transcription
    solve: SolveResult
    heuristic: dict | None = None
    timeline: list = field(default_factory=list)


@dataclass
class HeuristicOutcome:
    """The heuristic's best point of the MILP (None: none found), its summary and its timeline."""

    best: SolveResult | None
    summary: dict
    timeline: list


def search(problem: OptimalControlProblem, formulation: str, options: SolverOptions, budget: Budget, *,
           lp_optimum: tuple[np.ndarray, np.ndarray] | None = None, transcription_options: dict | None = None,
           log: Log | None = None, heuristic_share: float = HEURISTIC_SHARE) -> SearchResult:
    """Transcribe ``formulation`` of ``problem`` and solve it within ``budget`` (see module docstring).

    Parameters
    ----------
    options : SolverOptions
        Backend, encoding (given to :func:`flightval.problem.transcribe`),
        MIP gap and threads; its time limit is ``budget``'s business.
    budget : Budget
        What every phase draws from, transcription included.
    lp_optimum : (states, control), optional
        The ``constraints`` optimum (deviations, SI): the heuristic's start
        and the fallback MIP start. Without it a MILP goes to HiGHS alone.
    transcription_options : dict, optional
        Tightening switches of :func:`flightval.problem.transcribe` (not ``encoding``).
    log : callable, optional
        Gets one-line progress messages; None is quiet.
    heuristic_share : float
        Share of what is left after the transcription for the heuristic.
    """
    tr = transcribe(problem, formulation, encoding=options.encoding, **(transcription_options or {}))
    if log:
        log(f"{formulation}: {tr.stats['variables']} variables ({tr.stats['binaries']} binary), "
            f"{tr.stats['rows']} rows, built in {budget.elapsed_s():.1f} s")
    is_mip = bool(tr.integer.any())
    heuristic, start = None, None
    if is_mip and options.backend == "highspy" and lp_optimum is not None:
        heuristic_log = (lambda m: log(f"  [{formulation}] heuristic {m}")) if log else None
        heuristic = run_heuristic(tr, lp_optimum[1], budget.phase("heuristic", share=heuristic_share), options,
                                  heuristic_log)
        start = mip_start(tr, heuristic.best, lp_optimum)
    solve_started_s = budget.elapsed_s()
    printer = ProgressPrinter(formulation) if log and is_mip else None
    result = solve(tr, options.backend, options, progress=printer, mip_start=start, budget=budget)
    timeline = list(heuristic.timeline) if heuristic else []
    timeline += [(solve_started_s + t, incumbent) for t, incumbent, _ in result.history or [] if incumbent is not None]
    if heuristic is not None:
        result = keep_heuristic_incumbent(result, heuristic.best)
    if result.has_solution:
        timeline.append((budget.elapsed_s(), result.objective))
    return SearchResult(tr, result, heuristic.summary if heuristic else None, timeline)


def run_heuristic(tr: Transcription, lp_control: np.ndarray, budget: Budget, options: SolverOptions,
                  log: Log | None = None) -> HeuristicOutcome:
    """The pattern heuristic for the MILP ``tr`` within ``budget``: a feasible point of ``tr``, not a bound.

    Algorithm 1's patterns are the easy ones to complete, and its big-M LP
    the quickest to re-solve, so Algorithm 1 with big-M is the guide of every
    encoding and logic (see the module docstring for what follows).

    Parameters
    ----------
    lp_control : array
        The ``constraints`` optimum's command, rad per sample.
    """
    algorithm1 = tr.logic.name == "algorithm1"
    guide_budget = budget.phase("guide", share=1.0 if algorithm1 else GUIDE_SHARE)
    guide = tr if algorithm1 and tr.stats["encoding"] == "big-m" else transcribe(tr.problem, "mld-paper")
    found = pattern_search(guide, lp_control, guide_budget, options=options, log=log)
    if algorithm1:
        best = found.best if guide is tr else mapped_to(tr, guide, found.best)
        # the guide's improvements are points of this same problem
        timeline = list(found.improvements)
    else:
        best, timeline = exact_from_guide(tr, found, budget, options, log)
    if best is not None:
        timeline.append((budget.elapsed_s(), best.objective))
    summary = {"time_s": budget.spent_s(),
               "patterns_tried": len(found.tried), "best_deg": best.objective if best else None,
               "guide": guide.formulation, "guide_best_deg": found.best.objective if found.best else None}
    return HeuristicOutcome(best, summary, timeline)


def mapped_to(tr: Transcription, guide: Transcription, point: SolveResult | None) -> SolveResult | None:
    """A point of ``guide`` as the same point of ``tr`` (the same logic in another encoding)."""
    if point is None:
        return None
    X, U, _ = guide.unpack(point.z)
    return dataclasses.replace(point, z=tr.mip_start(X, U, solution_block_modes(guide, point.z)))


def exact_from_guide(tr: Transcription, found: HeuristicResult, budget: Budget, options: SolverOptions,
                     log: Log | None = None) -> tuple[SolveResult | None, list]:
    """The exact logic's point from the guide's commands: carried over, then its own neighbourhood searched.

    Returns the best point of ``tr`` (None if no command carried over) and
    its timeline (seconds since the budget began, objective).
    """
    carried = carry_over(tr, found.commands, budget, options)
    if log:
        log(f"carried over to {tr.formulation}: {carried.objective:.3f}" if carried
            else f"could not be carried over to {tr.formulation}")
    if carried is None:
        return None, []
    timeline = [(budget.elapsed_s(), carried.objective)]
    if budget.exhausted:
        return carried, timeline
    native = pattern_search(tr, tr.unpack(carried.z)[1], budget.phase("native search"), options=options, log=log,
                            amplifications=(1.0,))
    if native.best is None or native.best.objective >= carried.objective - 1e-9:
        return carried, timeline
    return native.best, timeline + native.improvements


def carry_over(tr: Transcription, commands: list, budget: Budget, options: SolverOptions) -> SolveResult | None:
    """The first of ``commands``, best (last) first, whose exact-rule modes give a point of ``tr``, as that point.

    Each command may take at most :data:`CARRY_OVER_TIME_LIMIT_S` of ``budget``.
    """
    for control in reversed(commands):
        if budget.exhausted:
            return None
        carried = project_to(tr, control, budget.phase("carry-over", at_most_s=CARRY_OVER_TIME_LIMIT_S), options)
        if carried is not None and carried.has_solution:
            return carried
    return None


def mip_start(tr: Transcription, best: SolveResult | None, lp_optimum: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The point HiGHS starts from: the heuristic's ``best``, else a feasible point made from the LP optimum.

    The LP's own trajectory with every binary zero ("free") is feasible for
    Algorithm 1. The exact logic puts a surface that touches its limit in a
    stop, which blocking may not allow there; the LP's trajectory scaled by
    1 - :data:`LP_START_MARGIN` keeps every surface strictly inside its
    limits (the model is linear from a zero deviation), so every block is "core".
    """
    if best is not None:
        return best.z
    X, U = lp_optimum
    scale = 1.0 if tr.logic.name == "algorithm1" else 1.0 - LP_START_MARGIN
    return tr.mip_start(scale * X, scale * U)


def keep_heuristic_incumbent(result: SolveResult, best: SolveResult | None) -> SolveResult:
    """HiGHS's ``result``, or the heuristic's ``best`` where HiGHS has none or ended worse.

    HiGHS may drop a MIP start it finds a hair infeasible, or end on a worse
    incumbent; the heuristic's point is a solution of this same problem, with
    its binaries fixed. HiGHS's status and dual bound are kept, the gap is
    the heuristic's objective to that bound.
    """
    if best is None or (result.has_solution and best.objective >= result.objective - 1e-9):
        return result
    return dataclasses.replace(result, has_solution=True, z=best.z, objective=best.objective,
                               gap=relative_gap(best.objective, result.dual_bound),
                               message=result.message + "; heuristic's incumbent")
