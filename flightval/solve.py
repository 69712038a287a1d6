"""Solving: a transcription handed to HiGHS, through CasADi's interface or through highspy.

Both backends get the same problem. ``casadi`` uses ``conic`` with the
``highs`` plugin (CasADi bundles its own HiGHS and passes no MIP start);
``highspy`` passes the matrices to the HiGHS of the highspy wheel and can
start the MIP from a known feasible point. A time limit is not an error: the
incumbent comes back with its status, dual bound and gap.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass

import numpy as np

from flightval.budget import Budget
from flightval.console import c_stdout_to
from flightval.errors import FlightvalError
from flightval.options import BACKENDS, SolverOptions
from flightval.problem import Transcription

#: Primal and integrality feasibility tolerance given to HiGHS (its defaults are
#: 1e-7 and 1e-6). A near-integral binary times a big M of 30 still moves a
#: row by 3e-6, more than the exact logic's EPSILON, which is why every MIP
#: solution is polished (see polish). Tighter (1e-8) made HiGHS 1.16's MIP
#: presolve declare feasible fixed-command instances infeasible.
FEASIBILITY_TOLERANCE = 1e-7
#: Share of a MILP solve's time kept for its polish (an LP of the same size, solved cold).
POLISH_SHARE = 0.1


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
    history: list = None   # (elapsed s, incumbent, dual bound) as the MIP progressed (highspy)

    def incumbent_at(self, seconds: float) -> float | None:
        """The incumbent objective reached within ``seconds`` (from ``history``)."""
        found = [inc for t, inc, _ in (self.history or []) if t <= seconds and inc is not None]
        return found[-1] if found else None

    def to_dict(self) -> dict:
        return {"backend": self.backend, "status": self.status, "has_solution": self.has_solution,
                "objective": self.objective, "dual_bound": self.dual_bound, "gap": self.gap,
                "solve_time_s": self.solve_time_s, "nodes": self.nodes, "message": self.message,
                "solver_version": self.solver_version}


def _finite_or_none(value) -> float | None:
    return float(value) if value is not None and math.isfinite(value) else None


def relative_gap(primal: float | None, dual: float | None) -> float | None:
    """HiGHS's relative gap |primal - dual| / |primal| (a fraction; None without both values)."""
    if primal is None or dual is None:
        return None
    return abs(primal - dual) / max(abs(primal), 1e-12)


class ProgressPrinter:
    """Prints elapsed time, incumbent, bound and gap at most every ``every_s`` seconds (to stderr)."""

    def __init__(self, label: str, every_s: float = 2.0, stream=None):
        self.label, self.every_s = label, every_s
        self.stream = stream if stream is not None else sys.stderr
        self.last = -math.inf

    def __call__(self, elapsed_s: float, incumbent: float | None, bound: float | None, force: bool = False):
        if not force and elapsed_s - self.last < self.every_s:
            return
        self.last = elapsed_s
        inc = f"{incumbent:9.3f}" if incumbent is not None else "     none"
        bnd = f"{bound:9.3f}" if bound is not None else "     none"
        gap = relative_gap(incumbent, bound)
        gap_text = f"{100 * gap:7.2f} %" if gap is not None else "      - "
        print(f"  [{self.label}] {elapsed_s:7.1f} s  incumbent {inc}  bound {bnd}  gap {gap_text}",
              file=self.stream, flush=True)


def solve(tr: Transcription, backend: str, options: SolverOptions, *, progress: ProgressPrinter | None = None,
          mip_start: np.ndarray | None = None, budget: Budget | None = None) -> SolveResult:
    """Solve ``tr`` with ``backend`` ("highspy" or "casadi"); a MILP's solution is then polished.

    The whole call, polish included, stays within its time: HiGHS gets
    1 - :data:`POLISH_SHARE` of it for a MILP, the polish what is left.

    Parameters
    ----------
    options : SolverOptions
        Time limit (s, unless ``budget`` is given), relative MIP gap, threads.
    progress : ProgressPrinter, optional
        Called during a MIP with elapsed time, incumbent and dual bound.
    mip_start : array, optional
        A feasible z to start from (highspy only; CasADi passes none).
    budget : Budget, optional
        The time this call may spend, drawn as "branch and bound" and
        "polish" (by default, ``options.time_limit_s`` from now).
    """
    if backend not in BACKENDS:
        raise FlightvalError(f"unknown solver backend '{backend}' (known: {', '.join(BACKENDS)})")
    budget = budget if budget is not None else Budget(options.time_limit_s)
    is_mip = bool(tr.integer.any())
    limit_s = budget.grant("branch and bound" if is_mip else "lp", share=1.0 - POLISH_SHARE if is_mip else 1.0)
    run_options = dataclasses.replace(options, time_limit_s=limit_s)
    if backend == "highspy":
        result = _solve_highspy(tr, run_options, progress, mip_start)
    else:
        result = _solve_casadi(tr, run_options, progress)
    if not (is_mip and result.has_solution):
        return result
    return polish(tr, backend, dataclasses.replace(options, time_limit_s=budget.grant("polish")), result)


def polish(tr: Transcription, backend: str, options: SolverOptions, result: SolveResult) -> SolveResult:
    """The MIP solution ``result`` re-solved as an LP with its binaries fixed to their rounded values.

    A MIP solver accepts binaries within its integrality tolerance of 0 or 1,
    and a big-M row then moves by M times that: enough to cross the exact
    logic's separation (HiGHS returns the binaries rounded, the continuous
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

    Returns
    -------
    SolveResult
        ``result`` with the LP's point and objective (and the gap to its
        dual bound), or ``result`` itself where rounding gave a worse
        pattern or the LP did not finish.
    """
    fixed = tr.fixed_binaries(np.round(result.z[tr.integer]))
    lp = _solve_highspy(fixed, options, None, None) if backend == "highspy" else _solve_casadi(fixed, options, None)
    if lp.status != "optimal" or lp.objective > result.objective + 1e-3 * max(1.0, abs(result.objective)):
        # rounding moved it to another, worse pattern (not a tolerance-sized difference): keep the MIP point
        return result
    gap = relative_gap(lp.objective, result.dual_bound) if result.gap is not None else None
    return dataclasses.replace(result, z=lp.z, objective=lp.objective, gap=gap,
                               solve_time_s=result.solve_time_s + lp.solve_time_s,
                               message=result.message + "; polished with the binaries fixed")


_HIGHS_STATUS = {
    "Optimal": "optimal", "Time limit reached": "time_limit", "Infeasible": "infeasible",
    "Primal infeasible or unbounded": "infeasible", "Unbounded": "unbounded",
    "Iteration limit reached": "iteration_limit", "Interrupted by user": "interrupted",
}


def run_highs(h) -> None:
    """``h.run()`` on a freshly started HiGHS scheduler.

    HiGHS starts one task scheduler per process, at the first run, with that
    run's thread count, and refuses any other count later (``run()`` returns
    an error, status "Not Set"). Restarting it before every run costs about
    0.1 ms (measured on the faulted toy, 1 and 2 threads) and leaves no state
    to keep here; a model's warm basis lives in ``h``, not in the scheduler.
    """
    import highspy

    highspy.Highs.resetGlobalScheduler(True)
    h.run()


def highs_model(tr: Transcription, options: SolverOptions, integer: bool):
    """A highspy.Highs holding ``tr`` (as an LP when ``integer`` is False), quiet, with our tolerances.

    Run it with :func:`run_highs`, which lets each run have its own thread count.
    """
    import highspy

    with c_stdout_to("stderr"):  # the constructor prints HiGHS's banner on stdout
        h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("time_limit", float(options.time_limit_s))
    h.setOptionValue("mip_rel_gap", float(options.mip_gap))
    h.setOptionValue("threads", int(options.threads))
    h.setOptionValue("primal_feasibility_tolerance", FEASIBILITY_TOLERANCE)
    h.setOptionValue("mip_feasibility_tolerance", FEASIBILITY_TOLERANCE)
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
    return h


class FixedBinaryLP:
    """The LP of a MILP with every binary fixed, re-solved warm for one binary assignment after another.

    A pattern search changes a few binaries between solves; HiGHS's dual
    simplex then starts from the last basis instead of from scratch (the
    reference LP takes about 6000 iterations cold).
    """

    def __init__(self, tr: Transcription, options: SolverOptions):
        self.columns = np.flatnonzero(tr.integer)
        self.highs = highs_model(tr, options, integer=False)

    def solve(self, binaries: np.ndarray, time_limit_s: float) -> SolveResult:
        """Optimum with the binaries (in column order of ``tr.integer``) fixed to ``binaries``."""
        h = self.highs
        # HiGHS holds its time limit against the run time summed over every run of this model
        h.setOptionValue("time_limit", h.getRunTime() + float(time_limit_s))
        values = np.asarray(binaries, dtype=float)
        h.changeColsBounds(len(self.columns), self.columns, values, values)
        started = time.perf_counter()
        run_highs(h)
        elapsed = time.perf_counter() - started
        status_text = h.modelStatusToString(h.getModelStatus())
        status = _HIGHS_STATUS.get(status_text, "error")
        has_solution = status == "optimal"
        z = np.array(h.getSolution().col_value) if has_solution else None
        objective = float(h.getInfo().objective_function_value) if has_solution else None
        if status == "infeasible":
            # a later, feasible assignment must not start from this one's infeasibility certificate
            h.clearSolver()
        return SolveResult("highspy", status, has_solution, z, objective, objective, None, elapsed, None,
                           status_text, f"HiGHS {h.version()}")


def _solve_highspy(tr: Transcription, options: SolverOptions, progress, mip_start) -> SolveResult:
    import highspy

    is_mip = bool(tr.integer.any())
    h = highs_model(tr, options, integer=is_mip)
    if is_mip and mip_start is not None:
        start = highspy.HighsSolution()
        start.col_value = list(mip_start)
        start.value_valid = True
        h.setSolution(start)
    history = []
    if is_mip:
        def report(callback_type, message, data_out, data_in, user_data):
            primal = _finite_or_none(data_out.mip_primal_bound)
            dual = _finite_or_none(data_out.mip_dual_bound)
            if not history or history[-1][1:] != (primal, dual):
                history.append((data_out.running_time, primal, dual))
            if progress is not None:
                progress(data_out.running_time, primal, dual)

        h.setCallback(report, None)
        h.startCallback(highspy.cb.HighsCallbackType.kCallbackMipInterrupt)
    start_time = time.perf_counter()
    run_highs(h)
    elapsed = time.perf_counter() - start_time
    status_text = h.modelStatusToString(h.getModelStatus())
    status = _HIGHS_STATUS.get(status_text, "error")
    info = h.getInfo()
    solution = h.getSolution()
    has_solution = bool(info.primal_solution_status == 2) or (status == "optimal")
    z = np.array(solution.col_value) if has_solution else None
    objective = float(info.objective_function_value) if has_solution else None
    dual = _finite_or_none(info.mip_dual_bound) if is_mip else objective
    gap = (_finite_or_none(info.mip_gap) if has_solution else None) if is_mip else None
    nodes = int(info.mip_node_count) if is_mip else None
    if progress is not None and is_mip:
        progress(elapsed, objective, dual, force=True)
    version = f"HiGHS {h.version()}" if hasattr(h, "version") else "HiGHS (highspy)"
    return SolveResult("highspy", status, has_solution, z, objective, dual, gap, elapsed, nodes,
                       status_text, version, history)


def _solve_casadi(tr: Transcription, options: SolverOptions, progress) -> SolveResult:
    import casadi as ca

    is_mip = bool(tr.integer.any())
    highs_options = {"time_limit": float(options.time_limit_s), "mip_rel_gap": float(options.mip_gap),
                     "threads": int(options.threads), "primal_feasibility_tolerance": FEASIBILITY_TOLERANCE,
                     "mip_feasibility_tolerance": FEASIBILITY_TOLERANCE,
                     "output_flag": bool(progress is not None and is_mip),
                     "log_to_console": bool(progress is not None and is_mip)}
    A = tr.A.tocsc()
    a_sparsity = ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist())
    n = A.shape[1]
    # the matrix form both backends share; conic is what qpsol builds from a symbolic problem
    solver = ca.conic("ocp", "highs", {"a": a_sparsity, "h": ca.Sparsity(n, n)},
                      {"discrete": tr.integer.tolist(), "error_on_fail": False, "highs": highs_options})
    start_time = time.perf_counter()
    with c_stdout_to("stderr"):
        result = solver(g=tr.c, a=ca.DM(a_sparsity, A.data), lba=tr.row_lower, uba=tr.row_upper,
                        lbx=tr.col_lower, ubx=tr.col_upper)
    elapsed = time.perf_counter() - start_time
    stats = solver.stats()
    status_text = stats.get("return_status", "unknown")
    status = _HIGHS_STATUS.get(status_text, "error")
    has_solution = stats.get("primal_solution_status") == "Feasible"
    z = np.array(result["x"]).ravel() if has_solution else None
    objective = float(result["cost"]) + tr.offset if has_solution else None
    dual = _finite_or_none(stats.get("mip_dual_bound")) if is_mip else objective
    if dual is not None and is_mip:
        dual += tr.offset
    gap = (_finite_or_none(stats.get("mip_gap")) if has_solution else None) if is_mip else None
    return SolveResult("casadi", status, has_solution, z, objective, dual, gap, elapsed, None, status_text,
                       f"HiGHS (CasADi {ca.__version__})")
