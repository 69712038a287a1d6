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
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightval.actuator_logic import exact_successor, simulate
from flightval.errors import FlightvalError
from flightval.formulations import expand
from flightval.heuristic import PATTERN_TIME_LIMIT_S, pattern_search, project_to, solution_block_modes
from flightval.linearize import LinearModel
from flightval.options import SolverOptions
from flightval.pipeline import build_problem
from flightval.problem import OptimalControlProblem, Transcription, transcribe
from flightval.scenario import Scenario
from flightval.solve import ProgressPrinter, SolveResult, solve
from flightval.trim import TrimPoint

#: Share of the MILP's time limit given to the pattern heuristic before HiGHS starts.
HEURISTIC_SHARE = 0.5
#: The exact logic's fallback MIP start: the LP optimum scaled by 1 minus this.
LP_START_MARGIN = 1e-3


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


def _replay_checks(problem: OptimalControlProblem, result: FormulationResult) -> dict:
    """Replay the command through the discrete model: with the optimizer's modes and with the exact rule."""
    model = problem.model
    U = problem.input_sequence(result.control)
    x0 = problem.initial_vector()
    actuators = problem.simulated_actuators()
    exact, exact_modes = simulate(model.A, model.B, x0, U, actuators)
    result.simulated_states = exact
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
    return checks


def solve_formulation(problem: OptimalControlProblem, name: str, backend: str, options: SolverOptions,
                      lp_result: FormulationResult | None = None, progress: bool = True,
                      transcription_options: dict | None = None) -> FormulationResult:
    """Transcribe, solve and check one formulation. MILPs start from the heuristic's incumbent (highspy).

    ``transcription_options`` go to :func:`flightval.problem.transcribe`
    (tightening switches); ``timeline`` of the result lists (seconds since
    the start of this call, incumbent) as better commands were found.
    """
    started = time.perf_counter()
    tr = transcribe(problem, name, **(transcription_options or {}))
    if progress:
        _log(f"{name}: {tr.stats['variables']} variables ({tr.stats['binaries']} binary), "
             f"{tr.stats['rows']} rows, built in {time.perf_counter() - started:.1f} s")
    time_s = np.arange(problem.samples + 1) * problem.dt_s
    mip_start, heuristic, timeline, best = None, None, [], None
    remaining = options.time_limit_s
    if tr.integer.any() and backend == "highspy" and lp_result is not None and lp_result.control is not None:
        budget = HEURISTIC_SHARE * options.time_limit_s
        heuristic_started = time.perf_counter()
        log = (lambda m: _log(f"  [{name}] heuristic {m}")) if progress else None
        # Algorithm 1's patterns are the easy ones to complete, and its big-M LP the quickest to
        # re-solve: the guide of every encoding; the exact logic takes its commands over
        algorithm1 = tr.logic.name == "algorithm1"
        plain = algorithm1 and tr.stats["encoding"] == "big-m"
        guide = tr if plain else transcribe(problem, "mld-paper")
        # the exact logic keeps half the budget (at least 20 s) to carry the guide's command over
        guide_budget = budget if algorithm1 else budget / 2
        found = pattern_search(guide, lp_result.control, time_budget_s=guide_budget, options=options, log=log)
        best = found.best
        if best is not None and algorithm1 and not plain:
            # the same logic, another encoding: the point maps over with its modes
            X, U, _ = guide.unpack(best.z)
            best = dataclasses.replace(best, z=tr.mip_start(X, U, solution_block_modes(guide, best.z)))
        if best is not None and not algorithm1:
            # carry the guide's commands over, best first, until one has an exact counterpart
            best = None
            carry_until = heuristic_started + max(budget, guide_budget + 20.0)
            for control in reversed(found.commands):
                left = carry_until - time.perf_counter()
                if left <= 1.0:
                    break
                carried = project_to(tr, control, options, time_limit_s=min(left, 2 * PATTERN_TIME_LIMIT_S))
                if carried.has_solution:
                    best = carried
                    break
            if log:
                log(f"carried over to {name}: {best.objective:.3f}" if best else f"could not be carried over to {name}")
            left = carry_until - time.perf_counter()
            if best is not None and left > 1.0:
                # improve the carried point in the exact logic's own modes
                native = pattern_search(tr, tr.unpack(best.z)[1], time_budget_s=left, options=options, log=log,
                                        amplifications=(1.0,))
                if native.best is not None and native.best.objective < best.objective - 1e-9:
                    best = native.best
        # the guide's improvements are points of this problem only when the guide is this problem
        timeline = [(heuristic_started - started + t, obj) for t, obj in found.improvements] if algorithm1 else []
        if best is not None:
            timeline.append((time.perf_counter() - started, best.objective))
        heuristic = {"time_s": time.perf_counter() - heuristic_started, "patterns_tried": len(found.tried),
                     "best_deg": best.objective if best else None,
                     "guide": guide.formulation, "guide_best_deg": found.best.objective if found.best else None}
        if best is not None:
            mip_start = best.z
        elif tr.logic.name == "algorithm1":
            # the LP's own trajectory with every binary zero ("free") is feasible for Algorithm 1
            mip_start = tr.mip_start(lp_result.states, lp_result.control)
        else:
            # the exact logic puts a surface that touches its limit in a stop, which blocking may not
            # allow there; the LP's command scaled by 1 - 1e-3 keeps every surface strictly inside
            # its limits (the model is linear from a zero deviation), so every block is "core"
            scale = 1.0 - LP_START_MARGIN
            mip_start = tr.mip_start(scale * lp_result.states, scale * lp_result.control)
        remaining = max(options.time_limit_s - (time.perf_counter() - started), 1.0)
    run_options = dataclasses.replace(options, time_limit_s=remaining)
    printer = ProgressPrinter(name) if progress and tr.integer.any() else None
    solver_started = time.perf_counter() - started
    result_solve = solve(tr, backend, run_options, progress=printer,
                         mip_start=mip_start if backend == "highspy" else None)
    if heuristic is not None and best is not None and (
            not result_solve.has_solution or best.objective < result_solve.objective - 1e-9):
        # HiGHS may drop a MIP start it finds a hair infeasible, or end on a worse incumbent:
        # the heuristic's point is a solution of this same problem, with its binaries fixed
        gap = abs(best.objective - result_solve.dual_bound) / max(abs(best.objective), 1e-12) \
            if result_solve.dual_bound is not None else None
        result_solve = dataclasses.replace(result_solve, has_solution=True, z=best.z, objective=best.objective,
                                           gap=gap, message=result_solve.message + "; heuristic's incumbent")
    timeline += [(solver_started + t, inc) for t, inc, _ in (result_solve.history or []) if inc is not None]
    if result_solve.has_solution:
        timeline.append((time.perf_counter() - started, result_solve.objective))
    result = FormulationResult(name, tr, result_solve, time_s, heuristic=heuristic, timeline=timeline)
    if result_solve.has_solution:
        result.states, result.control, result.modes = tr.unpack(result_solve.z)
        result.checks = _replay_checks(problem, result)
    result.total_time_s = time.perf_counter() - started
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
    runfolder.write_optimize_inputs(run_dir, scenario, point, model, problem, setup.linearization.spec.directory)
    if progress:
        _log(f"run folder {run_dir}")
    run = OptimizeRun(scenario, point, model, problem, {}, run_dir)
    lp = None
    if "constraints" not in order:
        # the MILP starts from the LP's optimum, so it is solved even when not asked for
        lp = solve_formulation(problem, "constraints", "highspy", options, progress=False)
    histories = {}
    for name in order:
        result = solve_formulation(problem, name, scenario.solver.backend, options, lp_result=lp,
                                   progress=progress,
                                   transcription_options={"encoding": scenario.solver.encoding})
        if name == "constraints":
            lp = result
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
