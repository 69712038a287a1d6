"""Solving: a transcription handed to HiGHS, through CasADi's interface or through highspy.

Both backends get the same problem, the same HiGHS options
(:func:`highs_options`) and the same MIP start. ``highspy`` passes the
matrices to the HiGHS of the highspy wheel and the start with
``setSolution``. ``casadi`` uses ``conic`` with the ``highs`` plugin (CasADi
bundles its own HiGHS, 1.13 in CasADi 3.8): the plugin passes every key of
its ``highs`` dict to HiGHS as an option and ignores ``x0``, so the start
goes in through HiGHS's own option ``read_solution_file``, a file in HiGHS's
raw solution format (:func:`write_highs_start`), and the progress comes back
through ``log_file`` (:func:`parse_highs_log`). A time limit is not an
error: the incumbent comes back with its status, dual bound and gap.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightval import interrupt
from flightval.budget import MINIMUM_SOLVE_S, MINIMUM_SOLVE_WORK, Allowance, Budget
from flightval.console import c_output_to
from flightval.errors import FlightvalError
from flightval.options import BACKENDS, HIGHS_CHOOSES, INTERIOR_POINT, SolverOptions
from flightval.transcription import Transcription

#: Primal and integrality feasibility tolerance given to HiGHS (its defaults are
#: 1e-7 and 1e-6). A near-integral binary times a big M of 30 still moves a
#: row by 3e-6, a third of the exact logic's margin on positions (MARGINS), which
#: is why every MIP solution is polished (see polish). Tighter (1e-8) made HiGHS 1.16's MIP
#: presolve declare feasible fixed-command instances infeasible.
FEASIBILITY_TOLERANCE = 1e-7
#: Share of a MILP solve's time (or work) kept for its polish (an LP of the same size, solved cold).
POLISH_SHARE = 0.1
#: Work units a branch-and-bound node is granted for. Counted in work, branch and bound is stopped
#: by HiGHS's own node limit (``mip_max_nodes``), the one limit of its tree search that stops it the
#: same way on every machine: its MIP callback reports no LP iterations, and it calls back at
#: moments that depend on its log's clock. A node of the reference's 2 s horizon took about 1600 LP
#: iterations, most in strong branching (39 nodes, 61324 iterations); each run is charged the LP
#: iterations HiGHS reports. The root node, before the first branching, is bounded by no node
#: limit: README, "Same inputs, same answer".
BRANCH_AND_BOUND_NODE_WORK = 2000
#: Work units one MIP callback of HiGHS's root node is granted for. Counted in work, branch and bound's root
#: node (presolve, root LP, cut rounds, restarts), which no node limit bounds, is stopped at its callback number
#: ``allowance // ROOT_CALLBACK_WORK``: HiGHS calls back in its root between cut rounds and heuristics, at
#: points its algorithm sets, not its clock, so the same root stops at the same point on any machine, with
#: the same bound (README, "Same inputs, same answer"). Its callbacks report no LP iterations (HiGHS 1.16);
#: the solve is charged those HiGHS reports at its end. CasADi's HiGHS calls nothing back: its root stays
#: bounded by the clock.
ROOT_CALLBACK_WORK = 500
#: Work units of one interior-point iteration: a factorization, where a simplex iteration is an
#: update. On the reference's pattern LP a cold interior-point solve with crossover took 1.3 s of CPU
#: for about 30 iterations, the dual simplex 2.0 s for about 6000 (solve.FixedBinaryLP): one
#: interior-point iteration is worth about 100 simplex ones.
IPM_ITERATION_WORK = 100
#: A point that holds every row and bound of its MILP to this is taken as a MIP start as it is
#: (HiGHS's primal feasibility tolerance, :data:`FEASIBILITY_TOLERANCE`); else its binaries are
#: completed by the LP with them fixed, as HiGHS would (:func:`completed_start`).
START_TOLERANCE = 1e-7


@dataclass
class SolveResult:
    """Outcome of one solve. ``objective`` and ``dual_bound`` are in the transcription's units (deg)."""

    backend: str
    status: str            # "optimal", "time_limit", "infeasible", "unbounded", "error"
    has_solution: bool
    z: np.ndarray | None
    objective: float | None
    dual_bound: float | None
    gap: float | None      # relative, as a fraction; None for an LP
    solve_time_s: float
    nodes: int | None
    message: str
    solver_version: str
    history: list = None   # (elapsed s, incumbent, dual bound) as the MIP progressed
    start_objective: float | None = None  # what the MIP start HiGHS was given is worth (None: none, or none completes)
    work: int = 0          # work units this solve spent (flightval.budget.WORK_UNIT)

    def incumbent_at(self, seconds: float) -> float | None:
        """The incumbent objective reached within ``seconds`` (from ``history``)."""
        found = [inc for t, inc, _ in (self.history or []) if t <= seconds and inc is not None]
        return found[-1] if found else None

    def to_dict(self) -> dict:
        return {"backend": self.backend, "status": self.status, "has_solution": self.has_solution,
                "objective": self.objective, "dual_bound": self.dual_bound, "gap": self.gap,
                "solve_time_s": self.solve_time_s, "nodes": self.nodes, "message": self.message,
                "solver_version": self.solver_version, "start_objective": self.start_objective,
                "work": self.work}


def _finite_or_none(value) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


def relative_gap(primal: float | None, dual: float | None) -> float | None:
    """HiGHS's relative gap |primal - dual| / |primal| (a fraction; None without both values)."""
    if primal is None or dual is None:
        return None
    return abs(primal - dual) / max(abs(primal), 1e-12)


class ProgressPrinter:
    """One formulation's progress lines on stderr, each led by the seconds on ``clock``.

    HiGHS's incumbent, bound and gap come at most every ``every_s`` seconds;
    :meth:`line` prints any other (the heuristic's, a phase starting).
    ``clock`` is the formulation's (its budget's ``elapsed_s``): HiGHS's
    own running time restarts at 0 after the heuristic. Without one, the
    time HiGHS reports is printed. ``as_asked`` turns the minimized
    incumbent and bound into the objective as the scenario asked it.
    """

    def __init__(self, label: str, every_s: float = 2.0, stream=None, clock=None,
                 as_asked=lambda minimized: minimized):
        self.label, self.every_s, self.clock, self.as_asked = label, every_s, clock, as_asked
        self.stream = stream if stream is not None else sys.stderr
        self.last = -math.inf

    def __call__(self, elapsed_s: float, incumbent: float | None, bound: float | None):
        now_s = self.clock() if self.clock is not None else elapsed_s
        if now_s - self.last < self.every_s:
            return
        self.last = now_s
        inc = f"{self.as_asked(incumbent):9.3f}" if incumbent is not None else "     none"
        bnd = f"{self.as_asked(bound):9.3f}" if bound is not None else "     none"
        gap = relative_gap(incumbent, bound)
        gap_text = f"{100 * gap:7.2f} %" if gap is not None else "      - "
        self._print(now_s, f"incumbent {inc}  bound {bnd}  gap {gap_text}")

    def line(self, text: str) -> None:
        """Print ``text`` now, led by the formulation's label and clock."""
        self._print(self.clock() if self.clock is not None else 0.0, text)

    def _print(self, now_s: float, text: str) -> None:
        print(f"  [{self.label}] {now_s:7.1f} s  {text}", file=self.stream, flush=True)


def highs_options(options: SolverOptions, *, mip_start: bool = False, extra: dict | None = None) -> dict:
    """The HiGHS options of one solve, by HiGHS's names; both backends pass the same ones.

    Parameters
    ----------
    options : SolverOptions
        Time limit (s), relative MIP gap and threads.
    mip_start : bool
        Whether the MIP starts from a given point. Then HiGHS's feasibility
        jump is off: its first primal heuristic runs before the root LP
        without looking at the clock (2.0 s of a 3 s limit on the
        reference's mld-exact, README "Solving"), to find what the start
        already is.
    extra : dict, optional
        Further HiGHS options by name, passed as they are (they win).

    Returns
    -------
    dict
        Option name -> value (bool, int, float or str).
    """
    values = {"time_limit": float(options.time_limit_s), "mip_rel_gap": float(options.mip_gap),
              "threads": int(options.threads), "primal_feasibility_tolerance": FEASIBILITY_TOLERANCE,
              "mip_feasibility_tolerance": FEASIBILITY_TOLERANCE}
    if mip_start:
        values["mip_heuristic_run_feasibility_jump"] = False
    values.update(extra or {})
    return values


def lp_method_options(options: SolverOptions) -> dict:
    """The HiGHS option that solves an LP by ``options.lp_method`` (none when HiGHS chooses)."""
    return {} if options.lp_method == HIGHS_CHOOSES else {"solver": options.lp_method}


def solve(tr: Transcription, backend: str, options: SolverOptions, *, progress: ProgressPrinter | None = None,
          mip_start: np.ndarray | None = None, budget: Budget | None = None,
          highs: dict | None = None, setup_s: float = 0.0, setup_work: int = 0) -> SolveResult:
    """Solve ``tr`` with ``backend`` ("highspy" or "casadi"); a MILP's solution is then polished.

    The whole call, polish included, stays within its allowance: HiGHS gets
    1 - :data:`POLISH_SHARE` of it for a MILP, the polish what is left. A
    MILP that ends no better than its ``mip_start`` returns that point as
    given (it needs no polish). A budget counted in work bounds the LPs by
    their iterations and branch and bound by its nodes
    (:data:`BRANCH_AND_BOUND_NODE_WORK`), the clock being a cap; the work
    spent is charged to the budget.

    Parameters
    ----------
    options : SolverOptions
        Time limit (s) and work limit (work units, None: counted in
        seconds), unless ``budget`` is given; relative MIP gap, threads.
    progress : ProgressPrinter, optional
        Called during a MIP with elapsed time, incumbent and dual bound
        (highspy; CasADi's HiGHS prints its own log instead).
    mip_start : array, optional
        A z to start a MILP from (both backends; ignored for an LP). Its
        binaries are completed first (:func:`completed_start`), and what
        that gives is ``start_objective``.
    budget : Budget, optional
        What this call may spend, drawn as "branch and bound" and
        "polish" (by default, the options' limits from now).
    highs : dict, optional
        Further HiGHS options by name (:func:`highs_options`).
    setup_s : float
        Counted in seconds only: the caller's estimate of how long HiGHS runs on ``tr`` before it first
        looks at its clock (presolve, the first factorization), s. A MILP with a ``mip_start`` and less
        time than that returns the start without branch and bound; a solution is not polished in less.
    setup_work : int
        Counted in work only: the caller's estimate of the work of HiGHS's root LP on ``tr`` (which no
        node limit bounds), work units. A MILP with a ``mip_start`` and less work than that (or than
        :data:`BRANCH_AND_BOUND_NODE_WORK`) returns the start without branch and bound.
    """
    if backend not in BACKENDS:
        raise FlightvalError(f"unknown solver backend '{backend}' (known: {', '.join(BACKENDS)})")
    budget = budget if budget is not None else Budget(options.time_limit_s, work_limit=options.work_limit)
    if interrupt.requested():  # Ctrl-C: start nothing (HiGHS's presolve would not call back to be stopped)
        return SolveResult(backend, "interrupted", False, None, None, None, None, 0.0, None,
                           "not started: interrupted", "")
    is_mip = bool(tr.integer.any())
    start, start_objective, start_work = _completed_mip_start(tr, mip_start if is_mip else None, options)
    phase = "branch and bound" if is_mip else "lp"
    allowance = budget.grant(phase, share=1.0 - POLISH_SHARE if is_mip else 1.0)
    too_little, status = _too_little(allowance, setup_s, is_mip, setup_work)
    if start is not None and too_little:
        budget.charge(start_work, stopped_by=_stopped_by(status), phase=f"{phase} (not started)")
        return dataclasses.replace(start_result(tr, backend, start, f"no branch and bound: {too_little}", status),
                                   start_objective=start_objective, work=start_work)
    result = _run_backend(tr, backend, options, allowance, start, highs, progress)
    result = dataclasses.replace(result, start_objective=start_objective, work=result.work + start_work)
    # a branch and bound stopped before its first node is stopped in its root node, which no node limit bounds
    budget.charge(result.work, stopped_by=_stopped_by(result.status),
                  phase=f"{phase} root" if is_mip and result.nodes == 0 else phase)
    if not (is_mip and result.has_solution) or result.status == "interrupted":
        return result
    return _finished_mip(tr, backend, options, result, start, budget, setup_s, highs)


def _completed_mip_start(tr: Transcription, mip_start: np.ndarray | None,
                         options: SolverOptions) -> tuple[np.ndarray | None, float | None, int]:
    """The MIP start HiGHS gets (:func:`completed_start`) as (z, its objective, the work of completing it);
    (None, None, work) where no point has its binaries, (None, None, 0) without a ``mip_start``."""
    if mip_start is None:
        return None, None, 0
    completed = completed_start(tr, mip_start, options)
    if not completed.has_solution:
        return None, None, completed.work
    return completed.z, completed.objective, completed.work


def _run_backend(tr: Transcription, backend: str, options: SolverOptions, allowance: Allowance,
                 start: np.ndarray | None, highs: dict | None, progress: ProgressPrinter | None) -> SolveResult:
    """HiGHS through ``backend`` on ``tr`` within ``allowance``, from the MIP start ``start`` (None: none),
    with the further HiGHS options ``highs``; an LP by ``options.lp_method``."""
    is_mip = bool(tr.integer.any())
    extra = {**_work_options(allowance, is_mip, backend), **({} if is_mip else lp_method_options(options)),
             **(highs or {})}
    values = highs_options(dataclasses.replace(options, time_limit_s=allowance.seconds), mip_start=start is not None,
                           extra=extra)
    if progress is not None and is_mip:
        progress.line(_branch_and_bound_line(start is not None, allowance))
    if backend == "casadi":
        return _solve_casadi(tr, values, progress, start)
    return _solve_highspy(tr, values, progress, start, root_callbacks=_root_callbacks(allowance) if is_mip else None)


def _finished_mip(tr: Transcription, backend: str, options: SolverOptions, result: SolveResult,
                  start: np.ndarray | None, budget: Budget, setup_s: float, highs: dict | None) -> SolveResult:
    """A MILP's solution ``result``: its MIP start ``start`` where it ended no better than that, else
    polished (:func:`polish`) within what ``budget`` has left, the polish's work charged to it."""
    if start is not None:
        start_objective = result.start_objective
        if result.objective >= start_objective - _NO_BETTER * max(1.0, abs(start_objective)):
            return dataclasses.replace(result, z=np.asarray(start, dtype=float), objective=start_objective,
                                       gap=relative_gap(start_objective, result.dual_bound),
                                       message=result.message + "; ended on the MIP start")
    allowance = budget.grant("polish")
    too_little, _ = _too_little(allowance, setup_s, is_mip=False)
    if too_little:
        return dataclasses.replace(result, message=result.message + f"; not polished: {too_little}")
    polished = polish(tr, backend, dataclasses.replace(options, time_limit_s=allowance.seconds), result, highs=highs,
                      work=allowance.work)
    budget.charge(polished.work - result.work, stopped_by=None)
    return polished


def _branch_and_bound_line(from_start: bool, allowance: Allowance) -> str:
    """What starts now: HiGHS's presolve and root node call nothing back, for minutes on a loaded machine."""
    given = f"{allowance.work} work units" if allowance.work is not None else f"{allowance.seconds:.1f} s"
    return f"branch and bound (HiGHS){' from the MIP start' if from_start else ''}, {given}"


def _too_little(allowance: Allowance, setup_s: float, is_mip: bool, setup_work: int = 0) -> tuple[str | None, str]:
    """Why ``allowance`` is too little to start HiGHS on (None: it is enough), and the status that says
    which limit it is ("work_limit" or "time_limit")."""
    if allowance.work is not None and allowance.seconds >= MINIMUM_SOLVE_S:
        needed = max(BRANCH_AND_BOUND_NODE_WORK, setup_work) if is_mip else MINIMUM_SOLVE_WORK
        enough = allowance.work >= needed
        return (None if enough else f"{allowance.work} work units left, {needed} needed"), "work_limit"
    # counted in seconds, HiGHS would overrun: its presolve and first factorization do not look at the
    # clock; counted in work, the clock's cap is what is short
    needed_s = max(setup_s if allowance.work is None else 0.0, MINIMUM_SOLVE_S)
    if allowance.seconds >= needed_s:
        return None, "time_limit"
    return (f"{allowance.seconds:.1f} s left, HiGHS runs about {needed_s:.1f} s before it looks at its clock",
            "time_limit")


def _nodes(allowance: Allowance) -> int:
    """The nodes branch and bound may explore within ``allowance`` (counted in work)."""
    return max(allowance.work // BRANCH_AND_BOUND_NODE_WORK, 1)


def _root_callbacks(allowance: Allowance) -> int | None:
    """The MIP callbacks HiGHS's root node may make within ``allowance`` (:data:`ROOT_CALLBACK_WORK`); None
    counted in seconds."""
    return None if allowance.work is None else max(allowance.work // ROOT_CALLBACK_WORK, 1)


class _RootLimit:
    """Stops a MIP at its root node's callback number ``limit`` (None: never): see :data:`ROOT_CALLBACK_WORK`."""

    def __init__(self, limit: int | None):
        self.limit, self.callbacks, self.stopped = limit, 0, False

    def reached(self, nodes: int) -> bool:
        """Whether the MIP, called back having explored ``nodes`` nodes, is to stop here."""
        if self.limit is None or nodes > 0:
            return False
        self.callbacks += 1
        self.stopped = self.callbacks > self.limit
        return self.stopped


#: HiGHS's primal heuristics, off in a branch and bound counted in work: their sub-MIPs ran minutes
#: on the reference without one limit check (152 s of a 200 s run, after 48 s of root rounds), so
#: only the clock could stop them. The pattern heuristic gives the start, and branch and bound is
#: kept for what it does best here, the bound (README, "Same inputs, same answer").
_NO_SUB_MIPS = {"mip_heuristic_effort": 0.0, "mip_heuristic_run_root_reduced_cost": False,
                "mip_heuristic_run_rens": False, "mip_heuristic_run_rins": False}


def _work_options(allowance: Allowance, is_mip: bool, backend: str) -> dict:
    """HiGHS's own limits for a solve counted in work (none counted in seconds): an LP's iterations; a
    branch and bound's nodes (:data:`BRANCH_AND_BOUND_NODE_WORK`), without its sub-MIPs."""
    if allowance.work is None:
        return {}
    if not is_mip:
        return {"simplex_iteration_limit": allowance.work,
                "ipm_iteration_limit": max(allowance.work // IPM_ITERATION_WORK, 1)}
    return {**_NO_SUB_MIPS, "mip_max_nodes": _nodes(allowance)}


def _stopped_by(status: str) -> str | None:
    """Which limit a solve's ``status`` says stopped it: "time", "work" or None."""
    return {"time_limit": "time", "work_limit": "work", "iteration_limit": "work"}.get(status)


def work_done(info) -> int:
    """The work units (:data:`flightval.budget.WORK_UNIT`) of a HiGHS run, from its info (iterations of
    every kind HiGHS counts, an interior-point one as :data:`IPM_ITERATION_WORK`; -1, HiGHS's "not run",
    counts nothing)."""
    return iteration_work(info.simplex_iteration_count, info.ipm_iteration_count, info.crossover_iteration_count)


def iteration_work(simplex: int | None, ipm: int | None, crossover: int | None) -> int:
    """Work units of a run's simplex, interior-point and crossover iterations (None or negative: none)."""
    def count(value):
        return max(int(value or 0), 0)
    return count(simplex) + IPM_ITERATION_WORK * count(ipm) + count(crossover)


def row_violation(tr: Transcription, z: np.ndarray) -> float:
    """How far ``z`` is from satisfying every row and column bound of ``tr`` (0 when it does)."""
    rows = tr.A @ z
    return float(max(np.max(tr.row_lower - rows, initial=0.0), np.max(rows - tr.row_upper, initial=0.0),
                     np.max(tr.col_lower - z, initial=0.0), np.max(z - tr.col_upper, initial=0.0)))


def completed_start(tr: Transcription, z: np.ndarray, options: SolverOptions) -> SolveResult:
    """The MIP start HiGHS gets for ``z``: ``z`` with its binaries rounded, if that holds every row and
    bound of ``tr`` to :data:`START_TOLERANCE`, else the best point with those binaries (their LP).

    This is what HiGHS itself does with a start (1.13 and 1.16 alike); done here, the start, its value
    and whether there is one are known from flightval's own evaluation, the same for both backends,
    not read from a solver's log. ``has_solution`` False: no point has these binaries.
    """
    z = np.asarray(z, dtype=float).copy()
    z[tr.integer] = np.round(z[tr.integer])
    if row_violation(tr, z) <= START_TOLERANCE:
        return SolveResult("flightval", "feasible", True, z, float(tr.c @ z) + tr.offset, None, None, 0.0, None,
                           "the MIP start as given", "none")
    fixed = tr.fixed_binaries(z[tr.integer])
    lp = _solve_highspy(fixed, highs_options(options), None, None)
    if lp.status != "optimal":
        return dataclasses.replace(lp, has_solution=False, z=None, objective=None)
    return lp


def start_result(tr: Transcription, backend: str, z: np.ndarray, message: str,
                 status: str = "time_limit") -> SolveResult:
    """The MIP start ``z`` (a feasible point of ``tr``) as the answer of a solve not run (its limit: ``status``)."""
    value = float(tr.c @ z) + tr.offset
    return SolveResult(backend, status, True, np.asarray(z, dtype=float), value, None, None, 0.0, 0, message,
                       "HiGHS (not run)", [], None)


#: A MIP solution within this relative amount of its start's objective is the start itself.
_NO_BETTER = 1e-9


def polish(tr: Transcription, backend: str, options: SolverOptions, result: SolveResult, *,
           highs: dict | None = None, work: int | None = None) -> SolveResult:
    """The MIP solution ``result`` re-solved as an LP with its binaries fixed to their rounded values.

    A MIP solver accepts binaries within its integrality tolerance of 0 or 1,
    and a big-M row then moves by M times that: a good part of the exact
    logic's margin δ (HiGHS returns the binaries rounded, the continuous
    values as they were). With the binaries exactly integral the active
    disjuncts hold to the LP's feasibility tolerance.

    Parameters
    ----------
    tr : Transcription
        The MILP ``result`` solved.
    backend : str
        Which backend solves the LP.
    options : SolverOptions
        Its time limit (s) bounds the LP; a polish that does not finish keeps the MIP point.
    highs : dict, optional
        Further HiGHS options by name (:func:`highs_options`).
    work : int, optional
        Work units the LP may spend (None: not counted in work).

    Returns
    -------
    SolveResult
        ``result`` with the LP's point and objective (and the gap to its
        dual bound), or ``result`` itself where rounding gave a worse
        pattern or the LP did not finish.
    """
    fixed = tr.fixed_binaries(np.round(result.z[tr.integer]))
    run = _solve_highspy if backend == "highspy" else _solve_casadi
    limits = _work_options(Allowance(options.time_limit_s, work), False, backend)
    lp = run(fixed, highs_options(options, extra={**limits, **(highs or {})}), None, None)
    spent = dataclasses.replace(result, work=result.work + lp.work, solve_time_s=result.solve_time_s + lp.solve_time_s)
    if lp.status != "optimal" or lp.objective > result.objective + 1e-3 * max(1.0, abs(result.objective)):
        # rounding moved it to another, worse pattern (not a tolerance-sized difference): keep the MIP point
        return spent
    gap = relative_gap(lp.objective, result.dual_bound) if result.gap is not None else None
    return dataclasses.replace(spent, z=lp.z, objective=lp.objective, gap=gap,
                               message=result.message + "; polished with the binaries fixed")


_HIGHS_STATUS = {
    "Optimal": "optimal", "Time limit reached": "time_limit", "Infeasible": "infeasible",
    "Primal infeasible or unbounded": "infeasible", "Unbounded": "unbounded",
    "Iteration limit reached": "iteration_limit", "Interrupted by user": "interrupted",
    # a pattern LP's objective_bound (FixedBinaryLP.solve's cutoff): its optimum is proved above it
    "Bound on objective reached": "cutoff",
    # HiGHS's status for its node limit, which only a budget counted in work sets (CasADi's branch and bound)
    "Solution limit reached": "work_limit",
}


def run_highs(h) -> None:
    """``h.run()`` on a freshly started HiGHS scheduler.

    HiGHS starts one task scheduler per process, at the first run, with that
    run's thread count, and refuses any other count later (``run()`` returns
    an error, status "Not Set"). Restarting it before every run costs about
    0.1 ms (measured on the faulted toy, 1 and 2 threads) and leaves no state
    to keep here; a model's warm basis lives in ``h``, not in the scheduler.

    It runs in a thread of its own (:func:`in_worker_thread`).
    """
    import highspy

    def run():
        highspy.Highs.resetGlobalScheduler(True)
        h.run()

    in_worker_thread(run)


def in_worker_thread(call):
    """``call()`` in a thread of its own while this one waits; returns its result, raises what it raised.

    A solver that computes for long without calling back into Python (HiGHS's
    presolve, a MILP's root LP, CasADi's HiGHS) would otherwise keep Python
    from running :mod:`flightval.interrupt`'s handler until it returns: the
    waiting thread runs it at once, so the first Ctrl-C sets the flag the
    solver's next callback reads, and a second ends the process.
    """
    outcome = {}

    def run():
        try:
            outcome["value"] = call()
        except BaseException as error:  # re-raised in the caller's thread
            outcome["error"] = error

    worker = threading.Thread(target=run, name="solver", daemon=True)
    worker.start()
    try:
        worker.join()  # signal handlers run during the wait (POSIX)
    except KeyboardInterrupt:  # Ctrl-C outside the command line's handling: stop the solver, then pass it on
        with interrupt.stopping_solvers():
            worker.join()
        raise
    if "error" in outcome:
        raise outcome["error"]
    return outcome["value"]


def highs_model(tr: Transcription, values: dict, integer: bool):
    """A highspy.Highs holding ``tr`` (as an LP when ``integer`` is False), quiet, with the HiGHS options ``values``.

    ``values`` are HiGHS options by name, as :func:`highs_options` gives
    them. Run it with :func:`run_highs`, which lets each run have its own
    thread count.
    """
    import highspy

    # the first constructor of a process prints HiGHS's banner on stdout, before any option can be set;
    # it prints nothing else, and HiGHS's own log is off (output_flag) and its failures come back as statuses
    with c_output_to("devnull"):
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    for name, value in values.items():
        h.setOptionValue(name, value)
    A = tr.A.tocsc()
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = A.shape[1], A.shape[0]
    lp.col_cost_ = tr.c
    lp.offset_ = tr.offset
    lp.col_lower_, lp.col_upper_ = tr.col_lower, tr.col_upper
    lp.row_lower_, lp.row_upper_ = tr.row_lower, tr.row_upper
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = A.indptr, A.indices, A.data
    if integer:
        lp.integrality_ = [highspy.HighsVarType.kInteger if i else highspy.HighsVarType.kContinuous
                           for i in tr.integer]
    h.passModel(lp)
    interruptible(h)
    return h


def interruptible(h, on_mip=None) -> None:
    """Let Ctrl-C (:mod:`flightval.interrupt`) stop every run of the highspy.Highs ``h``, simplex, IPM or MIP.

    HiGHS asks its interrupt callbacks whether to stop, during simplex and
    interior point iterations and between MIP nodes; a stopped run ends with
    status "interrupted" and keeps its incumbent and bound as they were.
    ``on_mip(data_out)``, if given, also gets every MIP callback's output
    (progress), and stops the run where it returns True.
    """
    import highspy

    kinds = highspy.cb.HighsCallbackType
    mip = kinds.kCallbackMipInterrupt

    def callback(callback_type, message, data_out, data_in, user_data):
        if interrupt.requested():
            data_in.user_interrupt = True  # and no more progress: the command prints one line when it stops
        elif on_mip is not None and callback_type == mip and on_mip(data_out):
            data_in.user_interrupt = True

    h.setCallback(callback, None)
    for kind in (kinds.kCallbackSimplexInterrupt, kinds.kCallbackIpmInterrupt, mip):
        h.startCallback(kind)


class FixedBinaryLP:
    """The LP of a MILP with every binary fixed, re-solved warm for one binary assignment after another.

    A pattern search changes a few binaries between solves; HiGHS's dual
    simplex then starts from the last basis instead of from scratch (the
    reference LP takes about 6000 iterations cold). With ``warm`` False every
    solve is the cold one instead, interior point with crossover from no
    basis: where the warm dual simplex stalls (the time-varying problems of
    refinement, :func:`flightval.refine.solve_in_trust_region`).
    """

    def __init__(self, tr: Transcription, options: SolverOptions, warm: bool = True):
        self.warm = warm
        self.columns = np.flatnonzero(tr.integer)
        # the first solve is cold: interior point with crossover took 1.3 s of CPU against dual
        # simplex's 2.0 s on the reference's pattern LP, and leaves the basis the warm solves start from
        self.highs = highs_model(tr, highs_options(options, extra=lp_method_options(options.with_interior_point())),
                                 integer=False)
        #: The binaries' reduced costs at the last optimal solve (objective units per unit of each
        #: binary, in the order of ``tr.integer``); None before one. A first-order estimate of what
        #: changing a binary would do, which ranks a pattern search's neighbours.
        self.reduced_costs: np.ndarray | None = None
        self._basis = None
        self.iterations = 0  # work units (iterations of every kind) of the last solve

    def solve(self, binaries: np.ndarray, time_limit_s: float, iteration_limit: int | None = None,
              cutoff: float | None = None, interior_point: bool = False) -> SolveResult:
        """Optimum with the binaries (in column order of ``tr.integer``) fixed to ``binaries``.

        ``time_limit_s`` bounds this solve; ``iteration_limit`` (work units:
        simplex iterations, and interior-point ones at :data:`IPM_ITERATION_WORK`
        each) too, if given: unlike time, it does not depend on how loaded the
        machine is. With ``cutoff`` (the objective, offset included), a solve
        whose optimum is proved above it stops there, status "cutoff", no
        solution: HiGHS's dual simplex ends once the exact dual objective of a
        dual feasible basis passes it (``objective_bound``), a lower bound on
        the optimum, so nothing below the cutoff is lost. A solve that reaches
        its optimum first (a warm start already optimal, the cold interior
        point solve) ends optimal above it. With ``interior_point``, this one
        solve is HiGHS's interior point method with crossover, which starts
        from no basis (the cutoff does not apply to it); without a solution
        the warm solves go on from the last optimal basis.
        """
        h = self.highs
        # HiGHS holds its time limit against the run time summed over every run of this model
        h.setOptionValue("time_limit", h.getRunTime() + float(time_limit_s))
        h.setOptionValue("objective_bound", math.inf if cutoff is None else float(cutoff))
        limit = int(iteration_limit) if iteration_limit is not None else 2**31 - 1
        h.setOptionValue("simplex_iteration_limit", limit)
        h.setOptionValue("ipm_iteration_limit", max(limit // IPM_ITERATION_WORK, 1))
        values = np.asarray(binaries, dtype=float)
        h.changeColsBounds(len(self.columns), self.columns, values, values)
        if interior_point:
            h.setOptionValue("solver", INTERIOR_POINT)
        started = time.perf_counter()
        run_highs(h)
        elapsed = time.perf_counter() - started
        ended = _highs_ending(h, incumbent_counts=False)
        self.iterations = work_done(ended.info)
        if ended.has_solution and ended.solution.dual_valid:
            self.reduced_costs = np.array(ended.solution.col_dual)[self.columns]
        if ended.has_solution:
            self._basis = h.getBasis()
        elif self.warm and (interior_point or ended.status != "infeasible") and self._basis is not None:
            # a later assignment starts from the last optimal basis, not from where this one stopped (an
            # interior point run leaves none): only bounds change between solves, so that basis stays dual
            # feasible. The dual simplex's own infeasibility certificate is kept instead (a cold start after
            # each infeasible pattern cost up to 5 s on fault-logic-only): setting a basis makes HiGHS
            # compute its dual edge weights anew, 0.5 to 1.5 s on the reference
            h.setBasis(self._basis)
        # the next solve's method: interior point until a solve found a basis (the cold one), warm dual
        # simplex from it after; not warm, interior point always (the constructor's method too)
        h.setOptionValue("solver", "simplex" if self.warm and self._basis is not None else INTERIOR_POINT)
        return SolveResult("highspy", ended.status, ended.has_solution, ended.z, ended.objective, ended.objective,
                           None, elapsed, None, ended.status_text, f"HiGHS {h.version()}", work=self.iterations)


@dataclass(frozen=True)
class _HighsEnding:
    """How a run of a highspy.Highs ended: HiGHS's status text, flightval's status, HiGHS's info and
    solution, whether there is a solution, and then its point and objective (None without one)."""

    status_text: str
    status: str
    info: object
    solution: object
    has_solution: bool
    z: np.ndarray | None
    objective: float | None


def _highs_ending(h, incumbent_counts: bool) -> _HighsEnding:
    """What the last run of highspy.Highs ``h`` ended with; an optimum is a solution, and with
    ``incumbent_counts`` so is any feasible point it stopped at (a MIP's incumbent at a limit)."""
    status_text = h.modelStatusToString(h.getModelStatus())
    status = _HIGHS_STATUS.get(status_text, "error")
    info, solution = h.getInfo(), h.getSolution()
    has_solution = bool(status == "optimal" or (incumbent_counts and info.primal_solution_status == 2))
    return _HighsEnding(status_text, status, info, solution, has_solution,
                        np.array(solution.col_value) if has_solution else None,
                        float(info.objective_function_value) if has_solution else None)


def parse_highs_log(text: str) -> list:
    """The MIP's progress in a HiGHS log (``log_file``, HiGHS 1.13 or 1.16): what CasADi's HiGHS, which
    calls nothing back, shows of its branch and bound. For display only: nothing is decided by it.

    Returns
    -------
    list
        (run time s, incumbent, dual bound) per line of the branch-and-bound
        table, None where HiGHS shows no finite value.
    """
    history = []
    for line in text.splitlines():
        tokens = line.split()
        if tokens and tokens[0].isalpha() and len(tokens[0]) == 1:
            tokens = tokens[1:]  # the column saying which heuristic found the incumbent
        # Proc. InQueue Leaves Expl.% BestBound BestSol Gap Cuts InLp Confl. LpIters Time
        if len(tokens) != 12 or not tokens[0].isdigit() or not tokens[3].endswith("%") or not tokens[-1].endswith("s"):
            continue
        try:
            bound, incumbent, seconds = float(tokens[4]), float(tokens[5]), float(tokens[-1][:-1])
        except ValueError:
            continue
        entry = (seconds, _finite_or_none(incumbent), _finite_or_none(bound))
        if not history or history[-1][1:] != entry[1:]:
            history.append(entry)
    return history


def write_highs_start(path: Path, z: np.ndarray, tr: Transcription) -> Path:
    """``z`` as a MIP start file HiGHS 1.13 reads through its ``read_solution_file`` option.

    HiGHS's raw solution format, with the lines HiGHS 1.13 needs (1.16's
    ``writeSolution`` adds lines 1.13 refuses). Columns are named as HiGHS
    names a model passed without names (CasADi's): c0, c1, ...
    """
    lines = ["Model status", "Optimal", "", "# Primal solution values", "Feasible",
             f"Objective {float(tr.c @ z) + tr.offset!r}", f"# Columns {len(z)}"]
    lines += [f"c{j} {float(value)!r}" for j, value in enumerate(z)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _solve_highspy(tr: Transcription, values: dict, progress, mip_start, *,
                   root_callbacks: int | None = None) -> SolveResult:
    """``tr`` solved by highspy's HiGHS with the options ``values``; a MIP's root node stopped at its callback
    number ``root_callbacks`` (None: not). A node limit or the root's ends it with status "work_limit"."""
    import highspy

    is_mip = bool(tr.integer.any())
    h = highs_model(tr, values, integer=is_mip)
    if mip_start is not None:
        start = highspy.HighsSolution()
        start.col_value = list(mip_start)
        start.value_valid = True
        h.setSolution(start)
    history, root = [], _RootLimit(root_callbacks)
    if is_mip:
        # HiGHS's MIP calls back far more often with its log on (into nothing here): progress and Ctrl-C
        h.setOptionValue("output_flag", True)
        h.setOptionValue("log_to_console", False)

        def report(data_out):
            primal = _finite_or_none(data_out.mip_primal_bound)
            dual = _finite_or_none(data_out.mip_dual_bound)
            if not history or history[-1][1:] != (primal, dual):
                history.append((data_out.running_time, primal, dual))
            if progress is not None:
                progress(data_out.running_time, primal, dual)
            return root.reached(int(data_out.mip_node_count))

        interruptible(h, on_mip=report)
    start_time = time.perf_counter()
    run_highs(h)
    elapsed = time.perf_counter() - start_time
    ended = _highs_ending(h, incumbent_counts=True)
    if root.stopped and ended.status == "interrupted" and not interrupt.requested():
        ended = dataclasses.replace(ended, status="work_limit")
    info = ended.info
    status_text = ended.status_text
    if ended.status == "work_limit":
        status_text = (f"work limit reached in the root node ({root.limit} callbacks)" if root.stopped
                       else f"work limit reached ({int(info.mip_node_count)} nodes)")
    dual = _finite_or_none(info.mip_dual_bound) if is_mip else ended.objective
    gap = (_finite_or_none(info.mip_gap) if ended.has_solution else None) if is_mip else None
    nodes = int(info.mip_node_count) if is_mip else None
    version = f"HiGHS {h.version()}" if hasattr(h, "version") else "HiGHS (highspy)"
    return SolveResult("highspy", ended.status, ended.has_solution, ended.z, ended.objective, dual, gap, elapsed,
                       nodes, status_text, version, history, work=work_done(info))


def _solve_casadi(tr: Transcription, values: dict, progress, mip_start) -> SolveResult:
    """``tr`` solved by CasADi's HiGHS with the options ``values`` (a node limit ends it with status "work_limit")."""
    import casadi as ca

    is_mip = bool(tr.integer.any())
    A = tr.A.tocsc()
    a_sparsity = ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist())
    n = A.shape[1]
    with interrupt.temporary_folder("flightval-highs-") as folder:
        log_path = folder / "highs.log"
        values = dict(values, output_flag=True, log_to_console=bool(progress is not None and is_mip),
                      log_file=str(log_path))
        if mip_start is not None:
            values["read_solution_file"] = str(write_highs_start(folder / "start.sol", mip_start, tr))
        # the matrix form both backends share; conic is what qpsol builds from a symbolic problem
        solver = ca.conic("ocp", "highs", {"a": a_sparsity, "h": ca.Sparsity(n, n)},
                          {"discrete": tr.integer.tolist(), "error_on_fail": False, "highs": values})
        start_time = time.perf_counter()
        with c_output_to("stderr"):  # CasADi's HiGHS calls nothing back: Ctrl-C stops the run after it
            result = in_worker_thread(lambda: solver(g=tr.c, a=ca.DM(a_sparsity, A.data), lba=tr.row_lower,
                                                     uba=tr.row_upper, lbx=tr.col_lower, ubx=tr.col_upper))
        elapsed = time.perf_counter() - start_time
        history = parse_highs_log(log_path.read_text() if log_path.exists() else "")
    stats = solver.stats()
    status_text = stats.get("return_status", "unknown")
    status = _HIGHS_STATUS.get(status_text, "error")
    nodes = stats.get("mip_node_count")
    has_solution = stats.get("primal_solution_status") == "Feasible"
    z = np.array(result["x"]).ravel() if has_solution else None
    objective = float(result["cost"]) + tr.offset if has_solution else None
    dual = _finite_or_none(stats.get("mip_dual_bound")) if is_mip else objective
    if dual is not None and is_mip:
        dual += tr.offset
    gap = (_finite_or_none(stats.get("mip_gap")) if has_solution else None) if is_mip else None
    history = [(t, None if inc is None else inc + tr.offset, None if bnd is None else bnd + tr.offset)
               for t, inc, bnd in history] if is_mip else []
    work = iteration_work(*(stats.get(f"{kind}_iteration_count") for kind in ("simplex", "ipm", "crossover")))
    return SolveResult("casadi", status, has_solution, z, objective, dual, gap, elapsed,
                       None if nodes is None else int(nodes), status_text, f"HiGHS (CasADi {ca.__version__})",
                       history, work=work)
