"""How one formulation is solved within its time limit: heuristic, MIP start, branch and bound, polish.

The time limit is one :class:`flightval.budget.Budget`, counted from the
transcription to the polished answer, and every phase draws from what is
left of it, in this order:

================  ===========================================================
phase             what it gets
================  ===========================================================
transcription     what it takes (the matrices of the formulation)
heuristic         ``options.heuristic_share`` of what is left
                  (:data:`flightval.options.HEURISTIC_SHARE` unless the scenario says), for the
                  pattern search (:mod:`flightval.heuristic`), both backends:

                  - *guide*: the formulation's guide (Algorithm 1 unless it names another) with
                    big-M on the problem restricted to the actuators
                    the LP optimum drives to a position limit (:func:`guide_transcription`;
                    the MILP itself where that is what it is), searched from the LP's command
                    amplified to its first local optimum, at most :data:`GUIDE_SHARE` of the
                    phase; skipped when another formulation's points are given (:class:`Guide`,
                    ``optimize --formulation all``: mld-exact starts from mld-paper's);
                  - *native search*: the guide's points carried over to this MILP, best first
                    (by simulation, else the LP of the carried pattern), and this MILP's own
                    neighbourhood searched from the first that carries, most promising move
                    first, to a local optimum
branch and bound  HiGHS (highspy, or CasADi's HiGHS, started through a solution file), from
                  the heuristic's point or a fallback start (:func:`mip_start`), with
                  1 - POLISH_SHARE of what is left; not started when that is less than
                  HiGHS's setup on this matrix, estimated by the heuristic's first (cold)
                  LP of it: presolve and the first factorization do not look at the clock
polish            the rest, only where HiGHS found a better point (:func:`flightval.solve.polish`)
================  ===========================================================

No phase starts a solve whose time limit exceeds what is left, so the
limit holds by construction, up to what HiGHS spends before it first looks
at its clock in the one solve that runs when the limit falls. Where HiGHS
lost the heuristic's point or ended worse, that point is the answer
(:func:`keep_heuristic_incumbent`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flightval.budget import Budget
from flightval.formulations import formulation as find_formulation
from flightval.heuristic import (
    POINT_TOLERANCE,
    Start,
    carried_pattern,
    pattern_search,
    restricted,
    row_violation,
    saturating_actuators,
)
from flightval.options import SolverOptions
from flightval.problem import OptimalControlProblem
from flightval.solve import ProgressPrinter, SolveResult, relative_gap, solve
from flightval.transcription import Transcription, transcribe

#: The encoding of every MLD formulation's guide (its formulation says which, by default Algorithm 1,
#: :data:`flightval.formulations.PAPER_FORMULATION`): big-M, easy to complete and quick to re-solve.
GUIDE_ENCODING = "big-m"
#: Share of the heuristic's time for the guide's search when the guide is not the MILP itself (the
#: rest carries its commands over and searches the MILP's own neighbourhood).
GUIDE_SHARE = 0.5
#: A guide that is not the MILP takes a pattern as its local optimum once this many neighbours did
#: not improve on it (the ranked neighbourhood improved within 3 and 24 LPs when it did; proving the
#: reference's guide optimum took 64 LPs, 50 s on a loaded machine).
GUIDE_PATIENCE = 30
#: The exact logic's fallback MIP start: the LP optimum scaled by 1 minus this.
LP_START_MARGIN = 1e-3

Log = Callable[[str], None]


@dataclass
class SearchResult:
    """One formulation solved: its transcription, the final solve, the heuristic's record, the timeline.

    ``timeline`` lists (seconds and work units since the budget began,
    objective in deg) as better points of this MILP were found (heuristic,
    then HiGHS; work None within branch and bound, which reports none);
    ``heuristic`` is None where no heuristic ran (an LP, no LP optimum);
    ``points`` are its improving points (z of ``transcription``), best
    last: what another formulation's heuristic may start from
    (:class:`Guide`).
    """

    transcription: Transcription
    solve: SolveResult
    heuristic: dict | None = None
    timeline: list = field(default_factory=list)
    points: list = field(default_factory=list)


@dataclass
class HeuristicOutcome:
    """The heuristic's best point of the MILP (None: none found), its summary, timeline and improving points."""

    best: SolveResult | None
    summary: dict
    timeline: list
    points: list = field(default_factory=list)
    cold_lp_s: float | None = None  # the MILP's first pattern LP, s: what HiGHS's setup on it is estimated by
    cold_lp_work: int | None = None  # and its work units


@dataclass
class Guide:
    """Points found on ``transcription`` (z, best last), for another transcription's heuristic to start from:
    the same problem, perhaps restricted, perhaps another logic or encoding."""

    transcription: Transcription
    points: list


def search(problem: OptimalControlProblem, formulation: str, options: SolverOptions, budget: Budget, *,
           lp_optimum: tuple[np.ndarray, np.ndarray] | None = None, transcription_options: dict | None = None,
           log: Log | None = None, heuristic_share: float | None = None,
           guide: Guide | None = None) -> SearchResult:
    """Transcribe ``formulation`` of ``problem`` and solve it within ``budget`` (see module docstring).

    Parameters
    ----------
    options : SolverOptions
        Backend, encoding (given to :func:`flightval.transcription.transcribe`),
        MIP gap, threads and heuristic share; its time limit is ``budget``'s business.
    budget : Budget
        What every phase draws from, transcription included.
    transcription_options : dict, optional
        Tightening switches of :func:`flightval.transcription.transcribe` (not ``encoding``).
    lp_optimum, log, heuristic_share, guide
        As :func:`solve_transcription` takes them.
    """
    tr = transcribe(problem, formulation, encoding=options.encoding, **(transcription_options or {}))
    if log:
        log(f"{formulation}: {tr.stats['variables']} variables ({tr.stats['binaries']} binary), "
            f"{tr.stats['rows']} rows, built in {budget.elapsed_s():.1f} s")
    return solve_transcription(tr, options, budget, lp_optimum=lp_optimum, log=log, heuristic_share=heuristic_share,
                               guide=guide)


#: A heuristic as :func:`run_heuristic` is called: (tr, lp_optimum, budget, options, log, guide) -> outcome.
HeuristicRunner = Callable[..., "HeuristicOutcome"]


def solve_transcription(tr: Transcription, options: SolverOptions, budget: Budget, *,
                        lp_optimum: tuple[np.ndarray, np.ndarray] | None = None, log: Log | None = None,
                        heuristic_share: float | None = None, guide: Guide | None = None,
                        heuristic_runner: HeuristicRunner | None = None) -> SearchResult:
    """Solve the transcription ``tr`` within ``budget``: the heuristic, then HiGHS from its point (module docstring).

    Parameters
    ----------
    lp_optimum : (states, control), optional
        The ``constraints`` optimum (deviations, SI): the heuristic's start
        and the fallback MIP start. Without it a MILP goes to HiGHS alone.
    log : callable, optional
        Gets one-line progress messages; None is quiet.
    heuristic_share : float, optional
        Share of what is left for the heuristic (default ``options.heuristic_share``).
    guide : Guide, optional
        Points another formulation of the same problem found: the heuristic
        starts from them instead of searching a guide of its own.
    heuristic_runner : callable, optional
        The heuristic to run instead of :func:`run_heuristic`, called as it is
        (a transcription already restricted, say, whose start is not an LP optimum).
    """
    is_mip = bool(tr.integer.any())
    share = options.heuristic_share if heuristic_share is None else heuristic_share
    heuristic, start = None, None
    # every line of one formulation on one clock: HiGHS's own restarts at 0 after the heuristic
    printer = (ProgressPrinter(tr.formulation, clock=budget.elapsed_s, as_asked=tr.problem.as_asked)
               if log and is_mip else None)
    if is_mip and lp_optimum is not None:
        heuristic = (heuristic_runner or run_heuristic)(tr, lp_optimum, budget.phase("heuristic", share=share),
                                                        options, printer.line if printer else None, guide)
        start = mip_start(tr, heuristic.best, lp_optimum)
    solve_started_s = budget.elapsed_s()
    # counted in seconds: HiGHS's presolve and first factorization do not look at the clock; a cold
    # LP of the same matrix is what that setup is measured by (README, "Solving")
    # counted in work, the root node's LP is bounded by no node limit: the same cold LP is its estimate
    setup_s = heuristic.cold_lp_s if heuristic is not None and heuristic.cold_lp_s is not None else 0.0
    setup_work = heuristic.cold_lp_work if heuristic is not None and heuristic.cold_lp_work is not None else 0
    result = solve(tr, options.backend, options, progress=printer, mip_start=start, budget=budget, setup_s=setup_s,
                   setup_work=setup_work)
    return _searched(tr, result, heuristic, solve_started_s, budget)


def _searched(tr: Transcription, result: SolveResult, heuristic: HeuristicOutcome | None, solve_started_s: float,
              budget: Budget) -> SearchResult:
    """The search's answer from HiGHS's ``result`` (which started ``solve_started_s`` into ``budget``) and the
    heuristic's outcome: the better incumbent of the two, one timeline, and the improving points."""
    timeline = list(heuristic.timeline) if heuristic else []
    timeline += [(solve_started_s + t, None, incumbent) for t, incumbent, _ in result.history or []
                 if incumbent is not None]
    points = list(heuristic.points) if heuristic else []
    if heuristic is not None:
        result = keep_heuristic_incumbent(result, heuristic.best)
    if result.has_solution:
        timeline.append((budget.elapsed_s(), budget.work_spent(), result.objective))
        if heuristic is None or heuristic.best is None or result.objective < heuristic.best.objective - 1e-9:
            points.append(result.z)
    return SearchResult(tr, result, heuristic.summary if heuristic else None, timeline, points)


def guide_transcription(tr: Transcription, lp_states: np.ndarray) -> tuple[Transcription, list[str]]:
    """The guide of ``tr``'s heuristic, and the actuators whose saturation is logic in it.

    The guide is the formulation that ``tr``'s names as its guide
    (:attr:`flightval.formulations.Formulation.guide`, by default Algorithm
    1) with big-M (easy to complete, quick to re-solve) on the problem
    restricted to the logic actuators that the LP optimum ``lp_states``
    drives to a limit (:func:`flightval.heuristic.restricted`, the others
    kept ``tr``'s margins inside their limits: a logic's complement modes
    keep its margin from them): a fraction of the full problem's LP, and
    every command it finds is a command of ``tr``. It is ``tr`` itself where
    that is what ``tr`` is.
    """
    guide = find_formulation(tr.formulation).guide
    logic = list(tr.stats["logic_actuators"])
    saturating = saturating_actuators(tr.problem, lp_states)
    keep = saturating if saturating and set(saturating) < set(logic) else logic
    if keep == logic and tr.formulation == guide and tr.stats["encoding"] == GUIDE_ENCODING:
        return tr, logic
    problem = tr.problem if keep == logic else restricted(tr.problem, keep, tr.margins)
    return transcribe(problem, guide, encoding=GUIDE_ENCODING), keep


def run_heuristic(tr: Transcription, lp_optimum: tuple[np.ndarray, np.ndarray], budget: Budget,
                  options: SolverOptions, log: Log | None = None, guide: Guide | None = None) -> HeuristicOutcome:
    """The pattern heuristic for the MILP ``tr`` within ``budget``: a feasible point of ``tr``, not a bound.

    A guide (:func:`guide_transcription`) is searched from the LP's command
    amplified, unless ``guide`` brings points found before; where the guide
    is not ``tr``, its points are carried over, best first, until one gives a
    point of ``tr`` (directly by simulation, or by the LP of its carried or
    simulated pattern), and ``tr``'s own neighbourhood is searched from there.

    Parameters
    ----------
    lp_optimum : (states, control)
        The ``constraints`` optimum: (N+1) x n deviations (SI), and the command, rad per sample.
    log : callable, optional
        Gets the progress lines (the formulation's label and clock are the caller's to add).
    guide : Guide, optional
        Points found before on this problem, best last.
    """
    lp_states, lp_control = lp_optimum
    heuristic_log = (lambda m: log(f"heuristic {m}")) if log else None
    summary = {"guide": None, "guide_logic": None, "guide_best_deg": None, "guide_patterns_tried": 0}
    found = None
    if guide is None:
        guide_tr, summary["guide_logic"] = guide_transcription(tr, lp_states)
        # a guide that is not tr ends at its first local optimum, as soon as it looks like one: tr's own
        # search is what follows. Its improvements are its own problem's, not tr's: one line says where it ended
        own = guide_tr is tr
        found = pattern_search(guide_tr, lp_control, budget.phase("guide", share=1.0 if own else GUIDE_SHARE),
                               options=options, log=heuristic_log if own else None, restarts=own,
                               patience=None if own else GUIDE_PATIENCE)
        summary.update(guide_best_deg=found.best.objective if found.best else None,
                       guide_patterns_tried=len(found.tried))
        if log and not own:
            log(_guide_ended(tr, guide_tr, summary["guide_logic"], found, budget))
        guide = Guide(guide_tr, found.points)
    summary["guide"] = guide.transcription.formulation
    if guide.transcription is tr and found is not None:
        native = found
    else:
        native = pattern_search(tr, None, budget.phase("native search"), options=options, log=heuristic_log,
                                starts=carried_starts(guide, tr), restarts=False)
    every = native.tried + ([] if found is None or found is native else found.tried)
    stalled, cut_off = sum(t.get("stalled", False) for t in every), sum(t["status"] == "cutoff" for t in every)
    summary.update({"time_s": budget.spent_s(), "patterns_tried": len(native.tried), "pattern_lps_stalled": stalled,
                    "pattern_lps_cut_off": cut_off,
                    "best_deg": native.best.objective if native.best else None, "cold_lp_s": native.cold_lp_s})
    return HeuristicOutcome(native.best, summary, list(native.improvements), list(native.points), native.cold_lp_s,
                            native.cold_lp_work)


def _guide_ended(tr: Transcription, guide: Transcription, guide_logic: list[str], found, budget: Budget) -> str:
    """The progress line of a guide that is not ``tr`` (its problem and best), as it ends."""
    restriction = ("" if set(guide_logic) == set(tr.stats["logic_actuators"])
                   else f", logic only on {', '.join(guide_logic)}")
    best = (f"{tr.problem.as_asked(found.best.objective):.3f} on its own problem" if found.best is not None
            else "no point")
    tried = len(found.tried)
    patterns = f"{tried} pattern{'s' * (tried != 1)}, " if tried else ""
    return (f"heuristic's guide ({guide.formulation}, {guide.stats['encoding']}{restriction}): {best} "
            f"({patterns}{budget.work_spent()} work units)")


def carried_starts(guide: Guide, tr: Transcription) -> list[Start]:
    """The guide's points, best first, as starts of ``tr``'s search: command, carried pattern, trajectory."""
    source = guide.transcription
    return [Start(source.unpack(z)[1], carried_pattern(source, z, tr), source.unpack(z)[0])
            for z in reversed(guide.points)]


def mip_start(tr: Transcription, best: SolveResult | None, lp_optimum: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """The point HiGHS starts from: the better of the heuristic's ``best`` and a point made from the LP optimum.

    The LP's own trajectory with every binary zero ("free") is feasible for
    Algorithm 1. The exact logic puts a surface that touches its limit in a
    stop, which blocking may not allow there; the LP's trajectory scaled by
    1 - :data:`LP_START_MARGIN` keeps every surface strictly inside its
    limits (the model is linear from a zero deviation), so every block is "core".
    A heuristic stopped early by its budget can hold a point worse than that
    one (a 2 s horizon on a loaded machine: -0.140 deg against -0.167), and
    the start is what HiGHS ends on when it has no time to improve it.
    """
    X, U = lp_optimum
    scale = 1.0 if tr.logic.complement_fits_within_limits else 1.0 - LP_START_MARGIN
    fallback = tr.mip_start(scale * X, scale * U)
    if best is None:
        return fallback
    fallback_is_better = float(tr.c @ fallback) + tr.offset < best.objective - 1e-9
    return fallback if fallback_is_better and row_violation(tr, fallback) <= POINT_TOLERANCE else best.z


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
