"""Primal heuristic for the MLD MILP: mode patterns from simulation, each completed by an LP.

With every binary fixed, the MILP is an LP. A command sequence simulated
through the exact discrete actuator rule says which mode every logic
actuator is in at every sample; a block whose samples all share one mode
keeps it, any other block is set ``free`` (no condition, only the physical
bounds, so it never makes the LP infeasible by itself). The LP then finds
the best command with that pattern, whose own simulation gives the next
pattern. Candidates start from the LP optimum of the ``constraints``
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
from flightval.problem import BINARY_MODES, Transcription
from flightval.solve import SolverOptions, SolveResult, solve

#: Amplifications of the LP's command tried as starting points.
AMPLIFICATIONS = (1.0, 1.5, 2.0, 3.0, 5.0, 10.0)


@dataclass
class HeuristicResult:
    """Best pattern found: its LP solution (a feasible z of the MILP), and a log of what was tried."""

    best: SolveResult | None
    block_modes: dict[str, list[str]] | None
    tried: list[dict]
    time_s: float


def block_modes_of(tr: Transcription, modes: dict[str, list[str]]) -> dict[str, list[str]]:
    """Per logic actuator and block: the mode all its samples share, else ``free``."""
    L = tr.problem.block_samples
    result = {}
    for name in tr.d_index:
        per_sample = modes[name]
        blocks = []
        for b in range(tr.problem.blocks):
            chunk = set(per_sample[b * L:(b + 1) * L])
            blocks.append(chunk.pop() if len(chunk) == 1 else "free")
        result[name] = blocks
    return result


def with_fixed_modes(tr: Transcription, block_modes: dict[str, list[str]]) -> Transcription:
    """A copy of ``tr`` whose binaries are fixed to ``block_modes`` (an LP in disguise)."""
    lower, upper = tr.col_lower.copy(), tr.col_upper.copy()
    for name, idx in tr.d_index.items():
        for b, mode in enumerate(block_modes[name]):
            for j, candidate in enumerate(BINARY_MODES):
                lower[idx[b, j]] = upper[idx[b, j]] = 1.0 if mode == candidate else 0.0
    return dataclasses.replace(tr, col_lower=lower, col_upper=upper)


def simulated_modes(tr: Transcription, control: np.ndarray) -> dict[str, list[str]]:
    """Modes the exact actuator rule takes for ``control`` (only the logic actuators)."""
    p = tr.problem
    logic = [a for a in p.simulated_actuators() if a.name in tr.d_index]
    others = [a for a in p.simulated_actuators() if a.name not in tr.d_index]
    _, modes = simulate(p.model.A, p.model.B, np.zeros(len(p.model.states)), p.input_sequence(control),
                        logic + others)
    return {a.name: modes[a.name] for a in logic}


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
    tried, seen = [], set()
    queue = [np.clip(s * lp_control, lo, hi) for s in AMPLIFICATIONS]
    while queue and time.perf_counter() - start < time_budget_s:
        control = queue.pop(0)
        pattern = block_modes_of(tr, simulated_modes(tr, control))
        key = tuple(tuple(v) for v in pattern.values())
        if key in seen:
            continue
        seen.add(key)
        remaining = time_budget_s - (time.perf_counter() - start)
        result = solve(with_fixed_modes(tr, pattern), "highspy",
                       dataclasses.replace(options, time_limit_s=max(remaining, 1.0)))
        tried.append({"status": result.status, "objective": result.objective, "time_s": result.solve_time_s})
        if not result.has_solution or result.status != "optimal":
            continue
        if best is None or result.objective < best.objective - 1e-9:
            best, best_modes = result, pattern
            if log:
                log(f"pattern {len(tried)}: {result.objective:.3f} (after {time.perf_counter() - start:.1f} s)")
            # the improved command's own modes are the next pattern to try
            _, control_next, _ = tr.unpack(result.z)
            queue.insert(0, control_next)
    return HeuristicResult(best, best_modes, tried, time.perf_counter() - start)
