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

import collections
import dataclasses
import itertools
from dataclasses import dataclass

import numpy as np

from flightval.budget import Budget
from flightval.options import SolverOptions
from flightval.problem import Transcription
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
    improvements: list = dataclasses.field(default_factory=list)  # (s since the budget began, objective)
    commands: list = dataclasses.field(default_factory=list)      # the improving commands, best last


def simulated_block_modes(tr: Transcription, control: np.ndarray, mixed: str = "free",
                          within_margins: bool = False) -> dict[str, dict[str, list[str | None]]]:
    """Modes per logic actuator, group and block under which ``control`` does what the exact rule does.

    A block gets, per group, a mode valid at every one of its samples (with
    the transcription's margins), the saturated ones first: at a limit both
    "free" and "stop" can hold, and the stop is what frees the command to
    grow. ``within_margins``: failing that, a mode the trajectory is within
    the margins of at every sample, which the sub-problem can move it into
    (a stop held at v~ = 0 exactly, pushed into the stop by a margin). Where
    none is (the mode changes inside the block, which blocking forbids),
    ``mixed`` decides: ``"complement"`` takes the group's first mode
    (Algorithm 1's ``free``, which has no condition at all), ``"majority"``
    the mode valid at the most samples of the block, which moves the mode
    change to the block's edge, ``"free"`` leaves the block's binaries to the solver.
    """
    p, L = tr.problem, tr.problem.block_samples
    X, _ = p.simulate(control)
    result = {}
    for a in p.simulated_actuators():
        if a.name not in tr.d_index:
            continue
        # the modes the trajectory is in with the margins, then those the sub-problem can move it into
        tiers = [tr.valid_modes_along(a, X, control, reachable) for reachable in (False, True)[:1 + within_margins]]
        result[a.name] = {group: [] for group, _ in tr.logic.groups}
        for b in range(p.blocks):
            chosen = _block_modes(tr.logic, [valid[b * L:(b + 1) * L] for valid in tiers], mixed)
            for group, _ in tr.logic.groups:
                result[a.name][group].append(chosen[group])
    return result


def _block_modes(logic, tiers: list[list[dict]], mixed: str) -> dict[str, str | None]:
    """One block's mode per group (see :func:`simulated_block_modes`) from each tier's valid modes per sample.

    The modes of all groups are chosen together, from one tier: a mode read
    with the margins and one read within them may exclude each other (a
    position clip ``above`` p_ub with a stop held within δ of it). Within
    the margins ties go as ``logic.near_surface_order`` says.
    """
    saturated_first = {group: tuple(reversed(names)) for group, names in logic.groups}
    orders = [saturated_first, dict(logic.near_surface_order) or saturated_first]
    for valid, order in zip(tiers, orders):
        modes, samples = _joint_modes(logic, valid, order)
        if samples == len(valid):
            return modes
    if mixed == "majority" and samples:
        return modes
    return {group: _common_mode(tiers, group, saturated_first[group]) or (names[0] if mixed == "complement" else None)
            for group, names in logic.groups}


def _common_mode(tiers: list[list[dict]], group: str, preferred: tuple[str, ...]) -> str | None:
    """The mode of ``group`` valid at every sample of a block, first in ``preferred``, from the first tier
    with one."""
    for valid in tiers:
        common = [m for m in preferred if all(m in v[group] for v in valid)]
        if common:
            return common[0]
    return None


def _joint_modes(logic, valid: list[dict], preferred: dict[str, tuple[str, ...]]) -> tuple[dict, int]:
    """The modes, one per group and linked as ``logic.only_with`` says, valid together at the most samples
    of a block (``valid``: each sample's valid modes per group), and at how many. Among equals, the first
    in ``preferred`` (per group, the modes best first), group by group. All None and 0 where no sample
    has such modes."""
    names = [group for group, _ in logic.groups]
    position = {group: i for i, group in enumerate(names)}
    counts = collections.Counter(
        choice for v in valid for choice in itertools.product(*(v[group] for group in names))
        if all(choice[position[g]] != m or choice[position[o]] in allowed for (g, m), (o, allowed) in logic.only_with))
    if not counts:
        return dict.fromkeys(names), 0
    best = max(counts, key=lambda c: (counts[c], [-preferred[g].index(m) for g, m in zip(names, c)]))
    return dict(zip(names, best)), counts[best]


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


class _PatternSearch:
    """One search's state: the best point and its modes, every pattern tried, the improving commands."""

    def __init__(self, tr: Transcription, budget: Budget, options: SolverOptions, log):
        self.tr, self.budget, self.options, self.log = tr, budget, options, log
        self.fixed_lp = FixedBinaryLP(tr, options)
        self.best: SolveResult | None = None
        self.best_modes = None
        self.tried, self.seen, self.improvements, self.commands = [], set(), [], []

    def evaluate(self, pattern) -> tuple[SolveResult, bool]:
        """The pattern's sub-problem, and whether it improved on the best."""
        tr = self.tr
        self.seen.add(_key(pattern))
        fixed = tr.fixed_modes(pattern)
        free_blocks = sum(m is None for groups in pattern.values() for modes in groups.values() for m in modes)
        # one sub-problem may not eat the budget: the next pattern may be better
        if free_blocks:
            result = solve(fixed, "highspy", self.options,
                           budget=self.budget.phase("pattern", at_most_s=PATTERN_TIME_LIMIT_S))
        else:
            result = self.fixed_lp.solve(fixed.col_lower[tr.integer],
                                         self.budget.grant("pattern", at_most_s=PATTERN_TIME_LIMIT_S))
        self.tried.append({"status": result.status, "objective": result.objective, "time_s": result.solve_time_s,
                           "free_blocks": free_blocks})
        if not result.has_solution or (self.best is not None and result.objective >= self.best.objective - 1e-9):
            return result, False
        # the modes the sub-problem chose for blocks it was left free are the ones to move from
        self.best, self.best_modes = result, solution_block_modes(tr, result.z) if free_blocks else pattern
        self.improvements.append((self.budget.elapsed_s(), result.objective))
        self.commands.append(tr.unpack(result.z)[1])
        if self.log:
            self.log(f"pattern {len(self.tried)}: {result.objective:.3f} (after {self.budget.elapsed_s():.1f} s)")
        return result, True

    def simulated(self, control: np.ndarray) -> bool:
        """Try the pattern ``control`` takes, mixed blocks in their complement mode, else left free."""
        for mixed in ("complement", "free"):
            pattern = simulated_block_modes(self.tr, control, mixed)
            if _key(pattern) in self.seen:
                continue
            result, improved = self.evaluate(pattern)
            if result.has_solution:  # else the complement is refuted: leave the mixed blocks to the solver
                return improved
        return False

    def neighbourhood(self) -> bool:
        """Try the best pattern's neighbours in order until one improves on it."""
        for pattern in neighbours(self.best_modes, dict(self.tr.logic.groups)):
            if self.budget.exhausted:
                return False
            if _key(pattern) not in self.seen and self.evaluate(pattern)[1]:
                return True
        return False


def pattern_search(tr: Transcription, lp_control: np.ndarray, budget: Budget, *,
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
        (or any command to start from), rad.
    budget : Budget
        Every sub-problem's time limit is drawn from it (at most
        :data:`PATTERN_TIME_LIMIT_S` each); no sub-problem starts once it is exhausted.
    options : SolverOptions, optional
        Threads and MIP gap of the sub-problems.
    amplifications : tuple of float
        Scalings of ``lp_control`` whose simulated patterns start the search.
    log : callable, optional
        Called with a one-line message per improvement.

    Returns
    -------
    HeuristicResult
        The best point (None if no pattern was feasible); improvement times
        are seconds since ``budget`` began.
    """
    started = budget.elapsed_s()
    search = _PatternSearch(tr, budget, options or SolverOptions(), log)
    # within the bounds and any command rate limit: the rows every pattern's sub-problem inherits
    queue = [tr.problem.admissible_command(s * lp_control) for s in amplifications]
    while not budget.exhausted:
        if queue:
            improved = search.simulated(queue.pop(0))
        elif search.best_modes is None or not search.neighbourhood():
            break  # nothing feasible to move from, or a local optimum of both neighbourhoods
        else:
            improved = True
        if improved:
            # the improved command's own modes are the next pattern to try
            queue.insert(0, search.commands[-1])
    return HeuristicResult(search.best, search.best_modes, search.tried, budget.elapsed_s() - started,
                           search.improvements, search.commands)


def project_to(tr: Transcription, control: np.ndarray, budget: Budget,
               options: SolverOptions | None = None) -> SolveResult | None:
    """Best point of ``tr`` whose modes are those ``control`` takes under the exact rule, block by block.

    Used to carry a command found on another logic (Algorithm 1's, whose
    ``free`` mode has no condition and makes patterns easy to complete) over
    to the exact logic. Algorithm 1's optima sit on the ties its closed
    regions share, which the exact logic's margins forbid, so modes are also
    read where the trajectory is within a margin of them; blocks with no
    common mode take the mode most of their samples take first (an LP, quick
    to refute), then are left to the solver; each solve draws from ``budget``.

    Returns
    -------
    SolveResult or None
        The last solve's result (``has_solution`` says whether it carried
        over); None when ``budget`` was exhausted before the first.
    """
    result = None
    for mixed in ("majority", "free"):
        if budget.exhausted:
            break
        result = solve(tr.fixed_modes(simulated_block_modes(tr, control, mixed, within_margins=True)), "highspy",
                       options or SolverOptions(), budget=budget.phase(f"carry-over, {mixed}"))
        if result.has_solution:
            break
    return result
