"""Primal heuristic for the MLD MILP: mode patterns from simulation, each completed by an LP.

With most binaries fixed, the MILP is a small MILP (an LP when all are). A
command sequence simulated through the exact discrete actuator rule says
which mode every logic actuator is in at every sample; a block whose samples
all share one mode keeps it, the binaries of any other block are left to
the solver. The sub-problem then finds the best command with that pattern,
whose own simulation gives the next pattern. Candidates start from the LP optimum of the ``constraints``
formulation, amplified, since a stronger command is what lets the healthy
actuators work while the faulted one sits at its stop. When simulation has
no new pattern to offer, the best pattern's neighbours are tried (a mode
change moved by one block, one block in another mode) until none improves:
a local optimum, where the search stops and leaves the time to the solver.

The result is a feasible point of the MILP (a MIP start), not a bound.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from flightval.actuator_logic import simulate
from flightval.problem import Transcription
from flightval.options import SolverOptions
from flightval.solve import FixedBinaryLP, SolveResult, solve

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


def neighbours(pattern: dict[str, dict[str, list[str | None]]],
               mode_names: dict[str, tuple[str, ...]]) -> list[dict[str, dict[str, list[str | None]]]]:
    """Patterns one step from ``pattern``: first those that move one mode change by one block,
    then those that give one block another mode of its group (``mode_names[group]``).

    Where a group's mode changes between blocks b and b+1, block b takes the
    later mode or block b+1 the earlier one: the switching instants of a
    bang-bang-like command are what the simulated patterns get roughly right
    and the LP cannot move.
    """
    found = []

    def with_mode(name, group, block, mode):
        moved = {n: {g: list(m) for g, m in gs.items()} for n, gs in pattern.items()}
        moved[name][group][block] = mode
        return moved

    for name, groups in pattern.items():
        for group, modes in groups.items():
            for b in range(len(modes) - 1):
                if modes[b] == modes[b + 1] or modes[b] is None or modes[b + 1] is None:
                    continue
                for block, mode in ((b, modes[b + 1]), (b + 1, modes[b])):
                    found.append(with_mode(name, group, block, mode))
    for name, groups in pattern.items():
        for group, modes in groups.items():
            for b, current in enumerate(modes):
                found += [with_mode(name, group, b, mode) for mode in mode_names[group]
                          if current is not None and mode != current]
    return found


def _key(pattern) -> tuple:
    return tuple(tuple(modes) for groups in pattern.values() for modes in groups.values())


def solution_block_modes(tr: Transcription, z: np.ndarray) -> dict[str, dict[str, list[str]]]:
    """The modes a MILP point ``z`` takes, per logic actuator, group and block."""
    _, _, modes = tr.unpack(z)
    L = tr.problem.block_samples
    return {name: {group: per_sample[::L] for group, per_sample in groups.items()} for name, groups in modes.items()}


def pattern_search(tr: Transcription, lp_control: np.ndarray, *, time_budget_s: float = 30.0,
                   options: SolverOptions | None = None, log=None,
                   amplifications: tuple[float, ...] = AMPLIFICATIONS) -> HeuristicResult:
    """Search mode patterns from simulations of amplified LP commands; see module docstring.

    Each improved command's own simulated pattern is tried next; when those
    run out, the best pattern's mode changes are moved block by block
    (:func:`neighbours`) while that improves it. Patterns with every binary
    fixed are LPs, re-solved warm (:class:`flightval.solve.FixedBinaryLP`).

    Parameters
    ----------
    tr : Transcription
        An MLD transcription (with binaries).
    lp_control : array
        The free control of the ``constraints`` optimum, one value per sample
        (or any command to start from).
    time_budget_s : float
        Stop starting new sub-problems after this many seconds.
    amplifications : tuple of float
        Scalings of ``lp_control`` whose simulated patterns start the search.
    log : callable, optional
        Called with a one-line message per improvement.
    """
    options = options or SolverOptions(time_limit_s=max(time_budget_s, 1.0))
    lo, hi = tr.problem.control_bounds
    start = time.perf_counter()
    fixed_lp = FixedBinaryLP(tr, options)
    best: SolveResult | None = None
    best_modes = None
    tried, seen, improvements, commands = [], set(), [], []
    queue = [np.clip(s * lp_control, lo, hi) for s in amplifications]

    def left() -> float:
        return time_budget_s - (time.perf_counter() - start)

    def evaluate(pattern) -> tuple[SolveResult, bool]:
        """The pattern's sub-problem, and whether it improved on the best."""
        nonlocal best, best_modes
        seen.add(_key(pattern))
        # one sub-problem may not eat the budget: the next pattern may be better
        limit = max(min(left(), PATTERN_TIME_LIMIT_S), 1.0)
        fixed = tr.fixed_modes(pattern)
        free_blocks = sum(m is None for groups in pattern.values() for modes in groups.values() for m in modes)
        if free_blocks:
            result = solve(fixed, "highspy", dataclasses.replace(options, time_limit_s=limit))
        else:
            result = fixed_lp.solve(fixed.col_lower[tr.integer], limit)
        tried.append({"status": result.status, "objective": result.objective, "time_s": result.solve_time_s,
                      "free_blocks": free_blocks})
        if not result.has_solution or (best is not None and result.objective >= best.objective - 1e-9):
            return result, False
        # the modes the sub-problem chose for blocks it was left free are the ones to move from
        best, best_modes = result, solution_block_modes(tr, result.z) if free_blocks else pattern
        improvements.append((time.perf_counter() - start, result.objective))
        commands.append(tr.unpack(result.z)[1])
        if log:
            log(f"pattern {len(tried)}: {result.objective:.3f} (after {time.perf_counter() - start:.1f} s)")
        return result, True

    while left() > 0:
        if queue:
            control = queue.pop(0)
            for mixed in ("complement", "free"):
                pattern = simulated_block_modes(tr, control, mixed)
                if _key(pattern) in seen:
                    continue
                result, improved = evaluate(pattern)
                if not result.has_solution:
                    continue  # the complement refuted: leave the mixed blocks to the solver
                if improved:
                    # the improved command's own modes are the next pattern to try
                    queue.insert(0, tr.unpack(result.z)[1])
                break
            continue
        if best_modes is None:
            break
        improved = False
        for pattern in neighbours(best_modes, dict(tr.logic.groups)):
            if left() <= 0:
                break
            if _key(pattern) in seen:
                continue
            result, improved = evaluate(pattern)
            if improved:
                queue.insert(0, tr.unpack(result.z)[1])
                break
        if not improved:
            break  # a local optimum of both neighbourhoods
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
