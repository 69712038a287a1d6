"""The optimize stage: scenario -> trim -> lateral model -> each formulation solved -> run folder.

For every formulation it records the optimizer's prediction, what the hybrid
simulator (the exact discrete actuator rule) gives for the same command,
and, for Algorithm 1, the samples where the optimizer's successor is not the
one the exact rule gives.

The LP gets its own time limit (``solver.lp_time_limit_s``), the MILPs the
scenario's ``solver.time_limit_s``. A formulation without a solution is one
line in ``errors`` saying why, fit to the case: proven infeasible (with which
terminal conditions and limits take part, :mod:`flightval.infeasibility`),
no answer within its limit, or none from HiGHS at all. Ctrl-C
(:mod:`flightval.interrupt`) stops the formulation being solved, keeps its
incumbent and everything finished, lists the formulations never started as
"not run", and writes summary.json marked interrupted.
"""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightval import interrupt, refine, runfolder
from flightval.budget import Budget
from flightval.formulations import LP_FORMULATION, expand, formulation
from flightval.infeasibility import ANALYSIS_TIME_LIMIT_S, diagnose
from flightval.linearize import LinearModel
from flightval.objective import Objective
from flightval.options import SolverOptions
from flightval.pipeline import ProblemSetup, build_problem
from flightval.problem import OptimalControlProblem
from flightval.results import FormulationResult
from flightval.scenario import Scenario
from flightval.search import Guide, search
from flightval.solution_checks import replay_checks
from flightval.solve import SolveResult, solve
from flightval.trim import TrimPoint

#: The status of a formulation asked for but never started (Ctrl-C came first).
NOT_RUN = "not run"


def not_run_summary(name: str, objective: Objective) -> dict:
    """The summary of a formulation that was never started: :meth:`FormulationResult.summary`'s keys, no values."""
    return {"formulation": name, "psi_tf_deg": None, "psi_tf_simulated_deg": None, "status": NOT_RUN,
            "solve_time_s": 0.0, "gap": None, "limit_hit": None, "clock_stops": {}, "work": 0, "work_limit": None,
            "objective_deg": None, "dual_bound_deg": None, "solver": None,
            "size": None, "actuator_models": None, "checks": {}, "heuristic": None,
            **objective.summary_keys(), "objective_value": None, "objective_simulated": None, "dual_bound": None}


@dataclass
class OptimizeRun:
    """The optimize stage's outcome; ``not_run`` lists the formulations Ctrl-C kept from starting.

    ``interrupted`` names the formulation being solved when Ctrl-C came
    (None: no Ctrl-C during the solves); ``interrupted_run`` says whether
    that cost anything (a formulation stopped or not run: summary.json is
    marked interrupted).
    """

    scenario: Scenario
    trim: TrimPoint
    model: LinearModel
    problem: OptimalControlProblem
    results: dict[str, FormulationResult]
    run_dir: Path
    errors: list[str] = field(default_factory=list)
    #: formulation -> its refinement on the nonlinear aircraft (flightval.refine.Refinement), with [refine]
    refinements: dict = field(default_factory=dict)
    not_run: list[str] = field(default_factory=list)
    interrupted: str | None = None
    #: formulations solved whose refinement Ctrl-C kept from starting
    not_refined: list[str] = field(default_factory=list)

    @property
    def interrupted_run(self) -> bool:
        return (bool(self.not_run) or any(r.solve.status == "interrupted" for r in self.results.values())
                or any(r.interrupted for r in self.refinements.values()) or bool(self.not_refined))

    def summaries(self) -> dict[str, dict]:
        """Every formulation asked for, in order: its :meth:`FormulationResult.summary` or :func:`not_run_summary`."""
        found = {name: r.summary() for name, r in self.results.items()}
        return {**found, **{name: not_run_summary(name, self.scenario.objective) for name in self.not_run}}


def _log(message: str) -> None:
    """A progress line on stderr; none after Ctrl-C, when the command prints its one line."""
    if not interrupt.requested():
        print(message, file=sys.stderr, flush=True)


def solve_formulation(problem: OptimalControlProblem, name: str, options: SolverOptions, *,
                      lp_result: FormulationResult | None = None, progress: bool = True,
                      transcription_options: dict | None = None, budget: Budget | None = None,
                      guide: Guide | None = None) -> FormulationResult:
    """Transcribe, solve and check one formulation within its time limit (:func:`flightval.search.search`).

    Parameters
    ----------
    options : SolverOptions
        Backend, encoding, MIP gap, threads, and the time limits (s) that
        count from the transcription to the polished answer: ``lp_time_limit_s``
        for the LP, ``time_limit_s`` for a MILP.
    lp_result : FormulationResult, optional
        The ``constraints`` optimum, which starts a MILP's heuristic (highspy).
    progress : bool
        Progress lines on stderr.
    transcription_options : dict, optional
        Tightening switches of :func:`flightval.transcription.transcribe` (the encoding is ``options``').
    budget : Budget, optional
        The time to draw from instead of the formulation's time limit from now.
    guide : Guide, optional
        Points another MLD formulation of this problem found, for the heuristic to start from.

    Returns
    -------
    FormulationResult
        ``timeline`` lists (seconds since the start, incumbent in deg) as better commands were found.
    """
    is_milp = formulation(name).is_milp
    if budget is None:
        # an LP is solved to its optimum, the same on any machine: only a MILP's search draws from a work limit
        budget = (Budget(options.time_limit_s, work_limit=options.work_limit) if is_milp
                  else Budget(options.lp_time_limit_s))
    lp = None if lp_result is None or lp_result.control is None else (lp_result.states, lp_result.control)
    log = _log if progress else None
    found = search(problem, name, options, budget, lp_optimum=lp, transcription_options=transcription_options,
                   log=log, guide=guide)
    if not is_milp and found.solve.status == "error":
        found = dataclasses.replace(found, solve=_by_interior_point(found, options, budget))
    time_s = np.arange(problem.samples + 1) * problem.dt_s
    result = FormulationResult(name, found.transcription, found.solve, time_s, heuristic=found.heuristic,
                               timeline=found.timeline, guide=Guide(found.transcription, found.points))
    if found.solve.has_solution:
        result.states, result.control, result.modes = found.transcription.unpack(found.solve.z)
        result.simulated_states, result.checks = replay_checks(problem, result)
    result.total_time_s = budget.elapsed_s()
    result.limit_hit, result.clock_stops = budget.limit_hit, budget.clock_stops
    result.work, result.work_limit = budget.work_spent(), budget.work_limit
    if log:
        log(_outcome(result, is_milp, budget))
    return result


def _by_interior_point(found, options: SolverOptions, budget: Budget) -> SolveResult:
    """The LP HiGHS's dual simplex ended without a verdict ("Solve error"), solved again by its interior point method.

    On an infeasible LP of this badly scaled kind (coefficients from 3e-8 to
    60, states without bounds) the dual simplex can lose its way; the
    interior point method gives the verdict in seconds (README, "When
    something goes wrong"). Its result keeps both messages.
    """
    first = found.solve
    again = solve(found.transcription, "highspy", options.with_interior_point(), budget=budget)
    return dataclasses.replace(again, message=f"{first.message} by dual simplex, then {again.message} by interior "
                                              "point", solve_time_s=first.solve_time_s + again.solve_time_s)


def _outcome(result: FormulationResult, is_milp: bool, budget: Budget) -> str:
    """The progress line that ends a formulation: status, objective (and bound and gap), time and work
    against their limits, and which limit stopped it."""
    s, unit = result.solve, result.objective.displayed_unit
    text = f"{result.name}: {s.status}"
    text += f", objective {result.as_asked(s.objective):.3f} {unit}" if s.has_solution else ", no solution"
    if is_milp:
        bound = f"{result.as_asked(s.dual_bound):.3f} {unit}" if s.dual_bound is not None else "none"
        text += f", bound {bound}, gap " + (f"{100 * s.gap:.2f} %" if s.gap is not None else "-")
    text += f", after {result.total_time_s:.1f} s of its {budget.limit_s:g} s"
    if budget.in_work:
        text += f", {result.work} of {budget.work_limit} work units"
    if result.limit_hit == "time":
        text += "; stopped by the clock: not reproducible" + ("" if budget.in_work else " (no work limit)")
    return text


class _Diagnosis:
    """Which conditions make the problem infeasible (:func:`flightval.infeasibility.diagnose`), found once if asked."""

    def __init__(self, problem: OptimalControlProblem, scenario: Scenario, progress: bool):
        self.problem, self.scenario, self.progress, self.text = problem, scenario, progress, None

    def __call__(self) -> str:
        if self.text is None:
            if self.progress:
                _log(f"infeasible: relaxing each terminal condition and limit in turn (up to "
                     f"{ANALYSIS_TIME_LIMIT_S:g} s)")
            self.text = diagnose(self.problem, self.scenario, self.scenario.solver).sentence()
        return self.text


def failure(result: FormulationResult, options: SolverOptions, lp: SolveResult | None,
            diagnosis) -> str | None:
    """Why ``result`` has no solution, in one line that fits the case; None if it has one or Ctrl-C stopped it.

    Parameters
    ----------
    options : SolverOptions
        The backend and time limits the formulation ran with.
    lp : SolveResult, optional
        The LP's outcome (which starts a MILP's heuristic).
    diagnosis : callable
        Returns which terminal conditions and limits make the LP infeasible (one clause).
    """
    s, name = result.solve, result.name
    if s.has_solution or s.status == "interrupted":
        return None
    is_milp = formulation(name).is_milp
    if s.status == "infeasible" and not is_milp:
        return (f"{name}: infeasible: no command within the scenario's limits meets its terminal conditions "
                f"(HiGHS: {s.message}); {diagnosis()}")
    if s.status == "infeasible":
        return (f"{name}: infeasible: HiGHS found that no command meets the terminal conditions with the actuators "
                f"saturating as logic (HiGHS: {s.message}); {_what_the_lp_says(result, lp, diagnosis)}")
    if s.status == "time_limit" and not is_milp:
        return (f"{name}: the LP was not solved within its time limit of {options.lp_time_limit_s:g} s; raise "
                "solver.lp_time_limit_s in the scenario")
    if s.status in ("time_limit", "work_limit"):
        return (f"{name}: no feasible command found within {_which_limit(result, options)}, and no "
                f"proof that none exists ({_why_no_start(lp, diagnosis)}); raise "
                + ("--work-limit" if result.limit_hit == "work" else "--time-limit"))
    return (f"{name}: HiGHS ended without a solution and without a verdict on feasibility (HiGHS: {s.message}); "
            "this is numerical trouble in HiGHS, not a property of the problem")


def _which_limit(result: FormulationResult, options: SolverOptions) -> str:
    """The limit that stopped a MILP's search, in words: its work limit, or its time limit (the safety cap)."""
    if result.limit_hit == "work":
        return f"the work limit of {result.work_limit} work units"
    cap = " (the safety cap of its work limit)" if result.work_limit is not None else ""
    return f"the time limit of {options.time_limit_s:g} s{cap}"


def _what_the_lp_says(result: FormulationResult, lp: SolveResult | None, diagnosis) -> str:
    """For a MILP proven infeasible: what the LP, saturation as constraints, says of the same conditions."""
    if lp is not None and lp.status == "infeasible":
        return f"with the limits as constraints (the LP), {diagnosis()}"
    if lp is not None and lp.has_solution:
        return ("yet with the limits as constraints (the LP) it is feasible: the saturation logic over blocks of "
                f"{result.transcription.problem.block_samples} samples excludes every such command")
    return "the LP was not solved either"


def _why_no_start(lp: SolveResult | None, diagnosis) -> str:
    """For a MILP without a command at its time limit (highspy): why the heuristic found none."""
    if lp is not None and lp.status == "infeasible":
        return f"the heuristic could not run: it starts from the LP's optimum, and the LP is infeasible: {diagnosis()}"
    if lp is None or not lp.has_solution:
        return "the heuristic could not run: the LP, whose optimum it starts from, has no solution"
    return "neither the heuristic nor HiGHS found one"


def run_optimize(scenario: Scenario, formulations: list[str], out: str | None = None,
                 aircraft_dir: str | None = None, progress: bool = True) -> OptimizeRun:
    """Run the optimize stage on ``scenario``; writes a new run folder.

    Parameters
    ----------
    formulations : list of str
        Names, aliases or sets of :mod:`flightval.formulations` (``constraints``
        always runs first when an MLD formulation is asked for: its optimum starts the MILP).
    out : path, optional
        Folder that collects run folders (``runs/`` by default).

    Raises
    ------
    flightval.interrupt.Interrupted
        Ctrl-C during the trim and linearization, before anything was written.
    """
    order = expand(formulations)
    setup = build_problem(scenario, aircraft_dir)
    interrupt.check("during the trim and linearization; nothing was written")
    run_dir = runfolder.new_run_dir(out, "optimize")
    runfolder.write_optimize_inputs(run_dir, scenario, setup.trim, setup.model, setup.problem,
                                    setup.linearization.spec.directory)
    if progress:
        _log(f"run folder {run_dir}")
    run = OptimizeRun(scenario, setup.trim, setup.model, setup.problem, {}, run_dir)
    histories = _solve_all(run, order, progress)
    if histories and not run.interrupted_run:  # after Ctrl-C, only what is needed to read the results back
        from flightval import plots  # matplotlib, only when there is something to draw

        runfolder.write_figures(run_dir, "optimize", plots.optimize_figures(histories, scenario, setup.trim))
    formulations = run.summaries()
    if scenario.refine is not None and histories and not run.interrupted_run:
        formulations, histories = _refine_solved(run, setup, formulations, histories, progress)
    runfolder.write_summary(run_dir, {
        "run_dir": str(run_dir), "versions": runfolder.versions(), "scenario": scenario.to_dict(),
        "trim": setup.trim.to_dict(), "formulations": formulations,
        "errors": run.errors,
        "notes": {"objective": f"{scenario.objective.sense} {scenario.objective.state}(tf); JSBSim heading "
                               "is clockwise positive, so minimizing psi is a turn to the left"}},
        solved=histories, interrupted=run.interrupted if run.interrupted_run else None)
    return run


def _solve_all(run: OptimizeRun, order: list[str], progress: bool) -> dict:
    """Solve the formulations ``order`` names, in order, on ``run``'s problem, each solved one written to the run
    folder; fills ``run``'s results, errors, ``not_run`` and ``interrupted``.

    Returns the time history written for each formulation with a solution (formulation -> history).
    """
    problem, options = run.problem, run.scenario.solver
    lp = None
    if LP_FORMULATION not in order:
        # the MILP starts from the LP's optimum, so it is solved even when not asked for
        lp = solve_formulation(problem, LP_FORMULATION, dataclasses.replace(options, backend="highspy"),
                               progress=progress)
        run.interrupted = LP_FORMULATION if interrupt.requested() else None
    diagnosis = _Diagnosis(problem, run.scenario, progress)
    histories, guide = {}, None
    for name in order:
        if interrupt.requested():
            run.not_run.append(name)
            continue
        # a later MLD formulation starts from the points of the one before (mld-exact from mld-paper's)
        result = solve_formulation(problem, name, options, lp_result=lp, progress=progress, guide=guide)
        run.interrupted = run.interrupted or (name if interrupt.requested() else None)
        lp = result if name == LP_FORMULATION else lp
        if name != LP_FORMULATION and result.guide is not None and result.guide.points:
            guide = result.guide
        run.results[name] = result
        error = failure(result, options, lp.solve if lp else None, diagnosis)
        if error:
            run.errors.append(error)
        elif result.solve.has_solution:
            histories[name] = runfolder.write_formulation(run.run_dir, name, problem, run.trim, result)
    return histories


def _refine_solved(run: OptimizeRun, setup: ProblemSetup, formulations: dict, histories: dict,
                   progress: bool) -> tuple[dict, dict]:
    """Refine every formulation solved (``histories``' keys) on the nonlinear aircraft (:mod:`flightval.refine`);
    fills ``run``'s refinements, ``not_refined`` and ``interrupted``. Returns the summaries and histories with
    the refined commands added (:func:`flightval.refine.with_refined`)."""
    run.refinements = refine.refine_run(setup, {n: run.results[n] for n in histories}, run.run_dir,
                                        _log if progress else None)
    run.not_refined = [name for name in histories if name not in run.refinements]
    stopped = [name for name, r in run.refinements.items() if r.interrupted] + run.not_refined[:1]
    run.interrupted = f"the refinement of {stopped[0]}" if stopped else None
    return refine.with_refined(formulations, list(histories), run.refinements)
