"""The optimize stage: scenario -> trim -> lateral model -> each formulation solved -> run folder.

For every formulation it records the optimizer's prediction, what the hybrid
simulator (the exact discrete actuator rule) gives for the same command,
and, for Algorithm 1, the samples where the optimizer's successor is not the
one the exact rule gives.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightval.actuator_logic import exact_successor, simulate
from flightval.budget import Budget
from flightval.errors import FlightvalError
from flightval.formulations import expand
from flightval.linearize import LinearModel
from flightval.options import SolverOptions
from flightval.pipeline import build_problem
from flightval.problem import OptimalControlProblem, Transcription
from flightval.scenario import Scenario
from flightval.search import Guide, search
from flightval.solve import SolveResult
from flightval.trim import TrimPoint


@dataclass
class FormulationResult:
    """One formulation's solve and what its command does."""

    name: str
    transcription: Transcription
    solve: SolveResult
    time_s: np.ndarray
    states: np.ndarray | None = None          # (N+1) x n, deviations (SI)
    control: np.ndarray | None = None         # N, deviation (rad)
    modes: dict | None = None
    simulated_states: np.ndarray | None = None
    checks: dict = field(default_factory=dict)
    heuristic: dict | None = None
    total_time_s: float = 0.0
    timeline: list = field(default_factory=list)
    guide: Guide | None = None  # its points, for another formulation's heuristic

    def value(self, state: str, simulated: bool = False) -> np.ndarray:
        X = self.simulated_states if simulated else self.states
        return X[:, self.transcription.problem.model.state_index(state)]

    @property
    def psi_tf_deg(self) -> float | None:
        return None if self.states is None else math.degrees(self.value("psi")[-1])

    @property
    def psi_tf_simulated_deg(self) -> float | None:
        return None if self.simulated_states is None else math.degrees(self.value("psi", True)[-1])

    def actuator_models(self) -> dict[str, str]:
        """How each actuator's saturation was modelled: "logic" or "constraints" (must never saturate).

        An MLD result with any "constraints" actuator solved a restricted
        problem: its command is feasible for the full one, its bound is not.
        """
        logic = set(self.transcription.stats.get("logic_actuators", []))
        return {a.name: "logic" if a.name in logic else "constraints" for a in self.transcription.problem.actuators}

    def summary(self) -> dict:
        return {"formulation": self.name, "psi_tf_deg": self.psi_tf_deg,
                "psi_tf_simulated_deg": self.psi_tf_simulated_deg, "status": self.solve.status,
                "solve_time_s": self.total_time_s, "gap": self.solve.gap,
                "objective_deg": self.solve.objective, "dual_bound_deg": self.solve.dual_bound,
                "solver": self.solve.to_dict(), "size": self.transcription.stats,
                "actuator_models": self.actuator_models(),
                "checks": self.checks, "heuristic": self.heuristic}


@dataclass
class OptimizeRun:
    scenario: Scenario
    trim: TrimPoint
    model: LinearModel
    problem: OptimalControlProblem
    results: dict[str, FormulationResult]
    run_dir: Path
    errors: list[str] = field(default_factory=list)


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _replay_checks(problem: OptimalControlProblem, result: FormulationResult) -> tuple[np.ndarray, dict]:
    """The command of ``result`` replayed through the discrete model, with the exact rule and with its modes.

    Returns the states by the exact rule (N+1 x n, deviations, SI) and the
    checks: Ψ(tf) by the exact rule, how far the optimizer's own modes
    replayed stray from its trajectory, the samples where its successor is
    not the exact rule's, every actuator's ranges and the terminal errors.
    """
    model = problem.model
    U = problem.input_sequence(result.control)
    x0 = problem.initial_vector()
    actuators = problem.simulated_actuators()
    exact, _ = simulate(model.A, model.B, x0, U, actuators)
    checks = {"psi_tf_simulated_deg": math.degrees(exact[-1, model.state_index("psi")])}
    if result.modes is not None:
        logic = [a for a in actuators if a.name in result.modes]
        # the optimizer's own modes, replayed: reproduces its trajectory if the encoding is right
        replay, _ = simulate(model.A, model.B, x0, U, logic, modes=result.modes,
                             logic=result.transcription.logic)
        checks["mode_replay_max_deviation"] = float(np.max(np.abs(replay - result.states)))
        per_actuator = {}
        pred = result.states[:-1] @ model.A.T + U @ model.B.T
        for a in logic:
            count = 0
            for k in range(problem.samples):
                p_exact, v_exact, _ = exact_successor(pred[k, a.position_index], pred[k, a.rate_index], a.limits)
                p_opt, v_opt = result.states[k + 1, a.position_index], result.states[k + 1, a.rate_index]
                count += max(abs(p_exact - p_opt), abs(v_exact - v_opt)) > 1e-6
            per_actuator[a.name] = int(count)
        checks["samples_where_successor_differs_from_exact_rule"] = per_actuator
    for a in actuators:
        pos = result.states[1:, a.position_index]
        rate = result.states[1:, a.rate_index]
        checks[f"{a.name}_position_range_deg"] = [math.degrees(pos.min()), math.degrees(pos.max())]
        checks[f"{a.name}_rate_range_deg_s"] = [math.degrees(rate.min()), math.degrees(rate.max())]
    terminal = {s: float(result.states[-1, model.state_index(s)] - v) for s, v in problem.terminal.items()}
    checks["terminal_error"] = terminal
    return exact, checks


def solve_formulation(problem: OptimalControlProblem, name: str, options: SolverOptions, *,
                      lp_result: FormulationResult | None = None, progress: bool = True,
                      transcription_options: dict | None = None, budget: Budget | None = None,
                      guide: Guide | None = None) -> FormulationResult:
    """Transcribe, solve and check one formulation within its time limit (:func:`flightval.search.search`).

    Parameters
    ----------
    options : SolverOptions
        Backend, encoding, MIP gap, threads, and the time limit (s) that
        counts from the transcription to the polished answer.
    lp_result : FormulationResult, optional
        The ``constraints`` optimum, which starts a MILP's heuristic (highspy).
    progress : bool
        Progress lines on stderr.
    transcription_options : dict, optional
        Tightening switches of :func:`flightval.problem.transcribe` (the encoding is ``options``').
    budget : Budget, optional
        The time to draw from instead of ``options.time_limit_s`` from now.
    guide : Guide, optional
        Points another MLD formulation of this problem found, for the heuristic to start from.

    Returns
    -------
    FormulationResult
        ``timeline`` lists (seconds since the start, incumbent in deg) as better commands were found.
    """
    budget = budget if budget is not None else Budget(options.time_limit_s)
    lp = None if lp_result is None or lp_result.control is None else (lp_result.states, lp_result.control)
    found = search(problem, name, options, budget, lp_optimum=lp, transcription_options=transcription_options,
                   log=_log if progress else None, guide=guide)
    time_s = np.arange(problem.samples + 1) * problem.dt_s
    result = FormulationResult(name, found.transcription, found.solve, time_s, heuristic=found.heuristic,
                               timeline=found.timeline, guide=Guide(found.transcription, found.points))
    if found.solve.has_solution:
        result.states, result.control, result.modes = found.transcription.unpack(found.solve.z)
        result.simulated_states, result.checks = _replay_checks(problem, result)
    result.total_time_s = budget.elapsed_s()
    return result


def _raise_for(result: FormulationResult, options: SolverOptions) -> None:
    s = result.solve
    if s.status == "infeasible":
        raise FlightvalError(f"{result.name}: the problem is infeasible (HiGHS: {s.message}); "
                             "check the terminal conditions, the limits and the horizon")
    if not s.has_solution and s.status == "time_limit":
        raise FlightvalError(f"{result.name}: no feasible command found within the time limit of "
                             f"{options.time_limit_s:g} s; raise --time-limit, or use --solver highspy, "
                             "which starts the MILP from the heuristic's incumbent")
    if not s.has_solution:
        raise FlightvalError(f"{result.name}: the solver stopped without a solution (HiGHS: {s.message})")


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
    """
    from flightval import plots, runfolder

    order = expand(formulations)
    setup = build_problem(scenario, aircraft_dir)
    point, model, problem = setup.trim, setup.model, setup.problem
    options = scenario.solver
    run_dir = runfolder.new_run_dir(out, "optimize")
    runfolder.write_optimize_inputs(run_dir, scenario, point, model, problem)
    if progress:
        _log(f"run folder {run_dir}")
    run = OptimizeRun(scenario, point, model, problem, {}, run_dir)
    lp = None
    if "constraints" not in order:
        # the MILP starts from the LP's optimum, so it is solved even when not asked for
        lp = solve_formulation(problem, "constraints", dataclasses.replace(options, backend="highspy"),
                               progress=False)
    histories, guide = {}, None
    for name in order:
        # a later MLD formulation starts from the points of the one before (mld-exact from mld-paper's)
        result = solve_formulation(problem, name, options, lp_result=lp, progress=progress, guide=guide)
        if name == "constraints":
            lp = result
        elif result.guide is not None and result.guide.points:
            guide = result.guide
        run.results[name] = result
        try:
            _raise_for(result, options)
        except FlightvalError as error:
            run.errors.append(str(error))
            continue
        histories[name] = runfolder.write_formulation(run_dir, name, problem, point, result)
    if histories:
        runfolder.write_figures(run_dir, "optimize", plots.optimize_figures(histories, scenario, point))
    runfolder.write_summary(run_dir, {
        "run_dir": str(run_dir), "versions": runfolder.versions(), "scenario": scenario.to_dict(),
        "trim": point.to_dict(), "formulations": {n: r.summary() for n, r in run.results.items()},
        "errors": run.errors,
        "notes": {"objective": f"{scenario.objective.sense} {scenario.objective.state}(tf); JSBSim heading "
                               "is clockwise positive, so minimizing psi is a turn to the left"}},
        solved=histories)
    return run
