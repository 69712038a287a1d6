"""Primal heuristic for the MLD MILP: mode patterns from simulation, each completed by an LP.

With most binaries fixed, the MILP is a small MILP (an LP when all are). A
command sequence simulated through the exact discrete actuator rule says
which mode every logic actuator is in at every sample; a block whose samples
all share one mode keeps it, the binaries of any other block are left to
the solver. The sub-problem then finds the best command with that pattern,
whose own simulation gives the next pattern. Candidates start from the LP optimum of the ``constraints``
formulation, amplified, since a stronger command is what lets the healthy
actuators work while the faulted one sits at its stop.

The result is a feasible point of the MILP (a MIP start), not a bound.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from flightval.actuator_logic import simulate
from flightval.problem import Transcription
from flightval.solve import SolverOptions, SolveResult, solve

#: Amplifications of the LP's command tried as starting points.
AMPLIFICATIONS = (1.0, 1.5, 2.0, 3.0, 5.0, 10.0)
#: Time limit of one pattern's sub-problem, s.
PATTERN_TIME_LIMIT_S = 10.0


@dataclass
class HeuristicResult:
    """Best pattern found: its LP solution (a feasible z of the MILP), and a log of what was tried."""

    best: SolveResult | None
    block_modes: dict[str, list[str]] | None
    tried: list[dict]
    time_s: float
    improvements: list = dataclasses.field(default_factory=list)  # (elapsed s, objective)
    commands: list = dataclasses.field(default_factory=list)      # the improving commands, best last


def simulated_block_modes(tr: Transcription, control: np.ndarray,
                          mixed: str = "free") -> dict[str, dict[str, list[str | None]]]:
    """Modes per logic actuator, group and block under which ``control`` does what the exact rule does.

    A block gets, per group, a mode valid at every one of its samples, the
    saturated ones first: at a limit both "free" and "stop" can hold, and the
    stop is what frees the command to grow. Where none is (the mode changes inside
    the block, which blocking forbids), ``mixed`` decides: ``"complement"``
    takes the group's first mode (Algorithm 1's ``free``, which has no
    condition at all), ``"free"`` leaves the block's binaries to the solver.
    """
    p, L = tr.problem, tr.problem.block_samples
    model = p.model
    X, _ = _exact_trajectory(tr, control)
    pred = X[:-1] @ model.A.T + p.input_sequence(control) @ model.B.T
    result = {}
    for a in p.simulated_actuators():
        if a.name not in tr.d_index:
            continue
        valid = [tr.logic.valid_modes(pred[k, a.position_index], pred[k, a.rate_index], a.limits)
                 for k in range(p.samples)]
        result[a.name] = {}
        for group, mode_names in tr.logic.groups:
            blocks = []
            for b in range(p.blocks):
                samples = valid[b * L:(b + 1) * L]
                common = [m for m in reversed(mode_names) if all(m in v[group] for v in samples)]
                blocks.append(common[0] if common else mode_names[0] if mixed == "complement" else None)
            result[a.name][group] = blocks
    return result


def _exact_trajectory(tr: Transcription, control: np.ndarray):
    p = tr.problem
    return simulate(p.model.A, p.model.B, p.initial_vector(), p.input_sequence(control), p.simulated_actuators())


def pattern_search(tr: Transcription, lp_control: np.ndarray, *, time_budget_s: float = 30.0,
                   options: SolverOptions | None = None, log=None) -> HeuristicResult:
    """Search mode patterns from simulations of amplified LP commands; see module docstring.

    Parameters
    ----------
    tr : Transcription
        An MLD transcription (with binaries).
    lp_control : array
        The free control of the ``constraints`` optimum, one value per sample.
    time_budget_s : float
        Stop starting new LPs after this many seconds.
    log : callable, optional
        Called with a one-line message per improvement.
    """
    options = options or SolverOptions(time_limit_s=max(time_budget_s, 1.0))
    lo, hi = tr.problem.control_bounds
    start = time.perf_counter()
    best: SolveResult | None = None
    best_modes = None
    tried, seen, improvements, commands = [], set(), [], []
    queue = [np.clip(s * lp_control, lo, hi) for s in AMPLIFICATIONS]
    while queue and time.perf_counter() - start < time_budget_s:
        control = queue.pop(0)
        for mixed in ("complement", "free"):
            pattern = simulated_block_modes(tr, control, mixed)
            key = tuple(tuple(modes) for groups in pattern.values() for modes in groups.values())
            if key in seen:
                continue
            seen.add(key)
            remaining = time_budget_s - (time.perf_counter() - start)
            # one sub-problem may not eat the budget: the next pattern may be better
            limit = max(min(remaining, PATTERN_TIME_LIMIT_S), 1.0)
            result = solve(tr.fixed_modes(pattern), "highspy", dataclasses.replace(options, time_limit_s=limit))
            free_blocks = sum(m is None for groups in pattern.values() for modes in groups.values() for m in modes)
            tried.append({"status": result.status, "objective": result.objective, "time_s": result.solve_time_s,
                          "free_blocks": free_blocks})
            if not result.has_solution:
                continue
            if best is None or result.objective < best.objective - 1e-9:
                best, best_modes = result, pattern
                improvements.append((time.perf_counter() - start, result.objective))
                commands.append(tr.unpack(result.z)[1])
                if log:
                    log(f"pattern {len(tried)}: {result.objective:.3f} (after {time.perf_counter() - start:.1f} s)")
                # the improved command's own modes are the next pattern to try
                queue.insert(0, tr.unpack(result.z)[1])
            break
    return HeuristicResult(best, best_modes, tried, time.perf_counter() - start, improvements, commands)


def project_to(tr: Transcription, control: np.ndarray, options: SolverOptions,
               time_limit_s: float = PATTERN_TIME_LIMIT_S) -> SolveResult:
    """Best point of ``tr`` whose modes are those ``control`` takes under the exact rule, block by block.

    Used to carry a command found on another logic (Algorithm 1's, whose
    ``free`` mode has no condition and makes patterns easy to complete) over
    to the exact logic. Blocks with no common mode take the complement mode
    first (an LP, quick to refute), then are left to the solver.
    """
    started = time.perf_counter()
    result = None
    for mixed in ("complement", "free"):
        remaining = max(time_limit_s - (time.perf_counter() - started), 1.0)
        result = solve(tr.fixed_modes(simulated_block_modes(tr, control, mixed)), "highspy",
                       dataclasses.replace(options, time_limit_s=remaining))
        if result.has_solution:
            break
    return result
