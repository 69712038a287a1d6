"""Primal heuristic for the MLD MILP: mode patterns from simulation, each completed by an LP.

With most binaries fixed, the MILP is a small MILP (an LP when all are). A
command sequence simulated through the exact discrete actuator rule says
which mode every logic actuator is in at every sample; a block whose samples
all share one mode keeps it, and every block with one mode per group gives a
point of the MILP at once (:func:`point_from_command`). The sub-problem with
that pattern fixed then finds the best command with it, whose own simulation
gives the next pattern. Candidates start from the LP optimum of the
``constraints`` formulation, amplified, since a stronger command is what lets
the healthy actuators work while the faulted one sits at its stop, or from
commands found before (another formulation's, the restricted problem's).
When simulation has no new pattern to offer, the best pattern's neighbours
are tried (a mode change moved by one block, one block in another mode),
most promising first by the reduced costs of the pattern's LP, until none
improves: a local optimum.

:func:`restricted` states the restricted problem the search may start on:
logic only on the actuators that saturate in the LP optimum
(:func:`saturating_actuators`), every other one kept within its limits. Its
LPs are a fraction of the full problem's, and its commands are commands of
the full problem.

The result is a feasible point of the MILP (a MIP start), not a bound.
"""

from __future__ import annotations

import collections
import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from flightval.actuator_logic import Limits, Logic, Margins
from flightval.budget import Budget
from flightval.formulations import CONSTRAINT_SATURATION, LOGIC_SATURATION
from flightval.options import SolverOptions
from flightval.problem import OptimalControlProblem
from flightval.solve import BRANCH_AND_BOUND_NODE_WORK, FixedBinaryLP, SolveResult, row_violation, solve
from flightval.transcription import Transcription

#: Amplifications of the LP's command tried as starting points, in this order (README, "Solving":
#: the stronger commands start nearer the stops the optimum rests on).
AMPLIFICATIONS = (5.0, 3.0, 10.0, 2.0, 1.5, 1.0)
#: Time limit of one pattern's LP, s, counted in seconds; counted in work, the least cap of a warm one.
PATTERN_TIME_LIMIT_S = 10.0
#: Counted in work, a warm pattern LP's clock cap is this many times what the cold one took (at least
#: PATTERN_TIME_LIMIT_S): it scales with the machine's speed at the time. A fixed 10 s cap cut, at a
#: load average of 6 on 2 cores, warm LPs of 500 to 1350 iterations that ended by themselves in 3 to
#: 14 s without it, and made the reference's answer with 20000 units -45.118 or -45.243 deg instead of
#: -45.259. No cap at all let an LP on which HiGHS's dual simplex lost its way run to the whole
#: budget's clock (below). On the envelope's +-4 deg case at 60 m/s, idle, the slowest warm LP that
#: ended by itself took 7.1 cold LPs (3000 iterations in 8.0 s): 30 leaves a load that rises fourfold
#: after the cold LP room before the cap mistakes such an LP for a stalled one.
WARM_CAP_COLD_LPS = 30.0
#: A warm pattern LP its cap stops (it did fewer than its iterations in WARM_CAP_COLD_LPS cold LPs' time)
#: or that HiGHS ends without a verdict ("Unknown") has stalled: its dual simplex lost its way, as on
#: the envelope's +-4 deg case at 60 m/s, where such an LP did 2031 iterations in its 12 s cap and 32
#: more in the next 288 s when given 300 s. It is charged its whole allowance (the iterations before the
#: cap depend on the clock) and solved again by interior point, from no basis, with the work this many
#: times the cold LP's (itself an interior point solve): an answer the clock does not decide. A rate
#: against the cold LP's decided that instead before, and a cap at ten cold LPs is itself such a rate,
#: so the two disagreed on LPs near both (the same case, idle: one LP at 221 iterations/s against a
#: threshold of 174, counted as the clock's; the other at 168, just below it).
STALLED_RESOLVE_COLD_LPS = 2.0
#: Simplex iterations a warm pattern LP may take. On the reference the moves that improved took 150
#: to 1100 and a cold solve about 6300; a time cap instead (the cold solve's time) cut off, on a
#: loaded machine, the very LPs that improved.
WARM_ITERATION_LIMIT = 3000
#: Time limit of a pattern's sub-MILP (some blocks left to the solver), s, counted in seconds; counted
#: in work, its work (flightval.budget.WORK_UNIT): a few nodes of branch and bound.
SUB_MILP_TIME_LIMIT_S = 2.0
SUB_MILP_WORK = 5 * BRANCH_AND_BOUND_NODE_WORK
#: What a point must better the best by to improve on it, in the MILP's objective units.
IMPROVEMENT_TOLERANCE = 1e-9
#: A warm pattern LP is cut off (flightval.solve.FixedBinaryLP.solve) once HiGHS proves its optimum above
#: the best by more than this many times the best's magnitude (at least 1): it could not improve on it.
#: An infeasible pattern on which HiGHS's dual simplex runs away passes it: its dual objective climbs
#: over hundreds of iterations made 30 times slower by unbounded-ray checks, which only the clock
#: stopped (LOST_RATE_FACTOR); the 8 such LPs saved from the reference's 2 s horizon, re-run from their
#: bases, all stop at it (238 to 1330 iterations). Not every one in a search does: there 1 to 3 of that
#: horizon's LPs still ran into the cap with the bound given (README, "Same inputs, same answer").
#: Near the best, a cutoff would stop most worse patterns early, but the search learns less from an LP
#: cut off (no basis kept, no reduced costs) and went elsewhere: -45.2428 deg against -45.2593 on the
#: reference.
RUNAWAY_CUTOFF = 100.0
#: A point built from a simulation must hold every row of the MILP to this (the solver's units).
POINT_TOLERANCE = 1e-9
#: A position or rate within this of its limit counts as at the limit (rad, rad/s).
AT_LIMIT = 1e-6
#: How blocks whose mode changes inside them are tried, in order: the complement mode (an LP,
#: quick to refute), then the mode valid at most of the block's samples (an LP). Leaving them to
#: the solver (a sub-MILP) took 7 to 10 s per pattern on the reference and rarely ended better.
MIXED = ("complement", "majority")
Pattern = dict  # actuator -> group -> mode per block (None: left to the solver)


@dataclass
class HeuristicResult:
    """Best pattern found: its LP solution (a feasible z of the MILP), and a log of what was tried."""

    best: SolveResult | None
    block_modes: dict[str, list[str]] | None
    tried: list[dict]
    time_s: float
    improvements: list = dataclasses.field(default_factory=list)  # (s, work, objective) since the budget began
    commands: list = dataclasses.field(default_factory=list)      # the improving commands, best last
    points: list = dataclasses.field(default_factory=list)        # the improving points (z), best last
    cold_lp_s: float | None = None  # how long the first (cold) pattern LP took, s; None if none ran
    cold_lp_work: int | None = None  # and its work units


def simulated_block_modes(tr: Transcription, control: np.ndarray, mixed: str = "free",
                          within_margins: bool = False) -> Pattern:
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


def point_from_command(tr: Transcription, control: np.ndarray) -> SolveResult | None:
    """The point of ``tr`` that ``control`` is under the exact rule, if ``tr`` has it; else None.

    The simulation gives the trajectory and its modes the binaries (every
    block must keep one mode per group); see :func:`point_from_states`.
    """
    modes = simulated_block_modes(tr, control, "free")
    if any(m is None for groups in modes.values() for per_block in groups.values() for m in per_block):
        return None
    return point_from_states(tr, tr.problem.simulate(control)[0], control, modes)


def point_from_states(tr: Transcription, states: np.ndarray, control: np.ndarray,
                      pattern: Pattern) -> SolveResult | None:
    """The point of ``tr`` with this trajectory ((N+1) x n), command and pattern, if it holds every row
    of ``tr`` to :data:`POINT_TOLERANCE` (terminal conditions, the margin δ, blocking); else None.
    No solver runs."""
    z = tr.mip_start(states, np.asarray(control, dtype=float), pattern)
    if row_violation(tr, z) > POINT_TOLERANCE:
        return None
    return SolveResult("simulation", "feasible", True, z, float(tr.c @ z) + tr.offset, None, None, 0.0, None,
                       "a trajectory and its modes", "none")


@dataclass(frozen=True, eq=False)
class Start:
    """Where a pattern search may start: a command (rad per sample), and perhaps a pattern of the MILP
    with the trajectory ((N+1) x n, deviations) that goes with it (a point carried over from another
    transcription, :func:`carried_pattern`)."""

    control: np.ndarray
    pattern: Pattern | None = None
    states: np.ndarray | None = None


def neighbour_moves(pattern: Pattern, mode_names: dict[str, tuple[str, ...]]) -> list[tuple[str, str, int, str]]:
    """Moves one step from ``pattern``, as (actuator, group, block, new mode): first those that move one
    mode change by one block, then those that give one block another mode of its group (``mode_names[group]``).

    Where a group's mode changes between blocks b and b+1, block b takes the
    later mode or block b+1 the earlier one: the switching instants of a
    bang-bang-like command are what the simulated patterns get roughly right
    and the LP cannot move.
    """
    moves = []
    for name, groups in pattern.items():
        for group, modes in groups.items():
            for b in range(len(modes) - 1):
                if modes[b] == modes[b + 1] or modes[b] is None or modes[b + 1] is None:
                    continue
                moves += [(name, group, b, modes[b + 1]), (name, group, b + 1, modes[b])]
    for name, groups in pattern.items():
        for group, modes in groups.items():
            for b, current in enumerate(modes):
                moves += [(name, group, b, mode) for mode in mode_names[group]
                          if current is not None and mode != current]
    return moves


def moved(pattern: Pattern, move: tuple[str, str, int, str], logic: Logic | None = None) -> Pattern:
    """A copy of ``pattern`` with one block's mode changed by ``move`` (actuator, group, block, mode), and
    with ``logic`` the block's other groups linked to it (:func:`linked_modes`)."""
    name, group, block, mode = move
    result = {n: {g: list(m) for g, m in gs.items()} for n, gs in pattern.items()}
    result[name][group][block] = mode
    if logic is not None and logic.only_with:
        modes = linked_modes(logic, {g: per_block[block] for g, per_block in result[name].items()}, group)
        for g, m in modes.items():
            result[name][g][block] = m
    return result


def linked_modes(logic: Logic, modes: dict[str, str | None], changed: str) -> dict[str, str | None]:
    """One block's ``modes`` (one per group) after group ``changed`` took its mode, the others made to fit.

    A mode that ``logic.only_with`` allows only with some modes of another
    group imposes nothing (the exact logic's ``unused`` clip case, in a
    stop): the block takes it wherever it may, and leaves it for the
    group's complement where it may not. With the margins a stop and an
    unclipped position exclude each other (p~ >= p_ub + δ against p~ <=
    p_ub), so a move into a stop that kept the clip cases could never hold.
    """
    modes = dict(modes)
    names = dict(logic.groups)
    for (group, mode), (other, allowed) in logic.only_with:
        if group == changed or modes[other] is None:
            continue
        if modes[other] in allowed:
            modes[group] = mode
        elif modes[group] == mode:
            modes[group] = names[group][0]
    return modes


def neighbours(pattern: Pattern, mode_names: dict[str, tuple[str, ...]], logic: Logic | None = None) -> list[Pattern]:
    """The patterns of :func:`neighbour_moves`, in its order (linked by ``logic``, see :func:`moved`)."""
    return [moved(pattern, move, logic) for move in neighbour_moves(pattern, mode_names)]


def move_estimates(tr: Transcription, pattern: Pattern, moves: list, reduced_costs: np.ndarray) -> np.ndarray:
    """First-order change of the objective by each of ``moves`` from ``pattern``, from the binaries'
    ``reduced_costs`` in the pattern's LP (order of ``tr.integer``): each binary the move (with the
    groups :func:`moved` links to it) sets to 1 and each it clears (a complement mode has none).

    The LP's optimum is convex in each fixed binary, so for a move that
    changes one binary the estimate is a lower bound of the change (an
    optimistic estimate; degenerate LPs have kinks where it is strict).
    """
    position = np.full(len(tr.c), -1)
    position[np.flatnonzero(tr.integer)] = np.arange(int(tr.integer.sum()))
    names = dict(tr.logic.groups)

    def cost(name, group, block, mode):
        j = names[group].index(mode)
        return 0.0 if j == 0 else float(reduced_costs[position[tr.d_index[name][group][block, j - 1]]])

    def change(move):
        name, _, block, _ = move
        after = moved(pattern, move, tr.logic)[name]
        return sum(cost(name, g, block, after[g][block]) - cost(name, g, block, pattern[name][g][block])
                   for g in after if after[g][block] != pattern[name][g][block])

    return np.array([change(move) for move in moves])


def _key(pattern) -> tuple:
    return tuple(tuple(modes) for groups in pattern.values() for modes in groups.values())


def solution_block_modes(tr: Transcription, z: np.ndarray) -> Pattern:
    """The modes a MILP point ``z`` takes, per logic actuator, group and block."""
    _, _, modes = tr.unpack(z)
    L = tr.problem.block_samples
    return {name: {group: per_sample[::L] for group, per_sample in groups.items()} for name, groups in modes.items()}


class _PatternSearch:
    """One search's state: the best point, its modes and LP reduced costs, every pattern tried, the commands."""

    def __init__(self, tr: Transcription, budget: Budget, options: SolverOptions, log, warm_lps: bool = True):
        self.tr, self.budget, self.options, self.log = tr, budget, options, log
        self.fixed_lp = FixedBinaryLP(tr, options, warm=warm_lps)
        self.best: SolveResult | None = None
        self.best_modes = self.best_reduced_costs = None
        self.tried, self.seen, self.improvements, self.commands, self.points = [], set(), [], [], []
        self.cold_lp_s = self.cold_lp_work = None
        self.logged = None  # the last value logged, as printed

    def offer(self, result: SolveResult, modes: Pattern, reduced_costs: np.ndarray | None = None,
              found_by: str = "") -> bool:
        """Keep ``result`` (a point with ``modes``, ``found_by`` what, for the log) if it beats the best;
        returns whether it did.

        The same pattern's LP at least as good as the best replaces it
        without counting as an improvement: it brings the reduced costs.
        """
        if not result.has_solution:
            return False
        same = self.best_modes is not None and _key(modes) == _key(self.best_modes)
        if self.best is not None and result.objective >= self.best.objective - IMPROVEMENT_TOLERANCE:
            if same and reduced_costs is not None and result.objective <= self.best.objective + IMPROVEMENT_TOLERANCE:
                self.best, self.best_reduced_costs = result, reduced_costs
            return False
        self.best, self.best_modes, self.best_reduced_costs = result, modes, reduced_costs
        self.improvements.append((self.budget.elapsed_s(), self.budget.work_spent(), result.objective))
        self.commands.append(self.tr.unpack(result.z)[1])
        self.points.append(result.z)
        value = f"{self.tr.problem.as_asked(result.objective):.3f}" if self.log else None
        # an improvement the printed digits do not show would read as a line repeating the last
        if self.log and value != self.logged:
            self.logged = value
            self.log(f"{value} ({found_by or f'pattern {len(self.tried)}'}, {self.budget.work_spent()} work units)")
        return True

    def evaluate(self, pattern: Pattern) -> tuple[SolveResult, bool]:
        """The pattern's sub-problem, and whether it improved on the best."""
        tr = self.tr
        self.seen.add(_key(pattern))
        fixed = tr.fixed_modes(pattern)
        free_blocks = sum(m is None for groups in pattern.values() for modes in groups.values() for m in modes)
        # one sub-problem may not eat the budget: the next pattern may be better. Counted in work, its work
        # bounds it, and a warm LP's clock cap scales with the machine's speed (_pattern_cap_s)
        stalled = False
        if free_blocks:
            result = solve(fixed, "highspy", self.options,
                           budget=self.budget.phase("pattern", at_most_s=self._pattern_cap_s(SUB_MILP_TIME_LIMIT_S),
                                                    at_most_work=SUB_MILP_WORK))
        else:
            # a warm solve is cut off by its simplex iterations, which do not depend on the machine's load
            binaries = fixed.col_lower[tr.integer]
            cold = self.cold_lp_s is None
            allowance = self.budget.grant("pattern", at_most_s=self._pattern_cap_s(PATTERN_TIME_LIMIT_S),
                                          at_most_work=None if cold else WARM_ITERATION_LIMIT)
            # HiGHS stops at the iteration it proves the optimum far above the best (RUNAWAY_CUTOFF), the same
            # iteration idle or loaded: what ends an infeasible pattern on which its dual simplex runs away
            cutoff = None if self.best is None else (self.best.objective
                                                     + RUNAWAY_CUTOFF * max(1.0, abs(self.best.objective)))
            result = self.fixed_lp.solve(binaries, allowance.seconds, allowance.work, cutoff)
            # not stalled but stopped: the whole budget's clock ran out. Counted in seconds, where a 10 s cap
            # cuts legitimate LPs on a loaded machine, a stall is the clock's decision too. Every LP solved
            # cold has no basis to stall from: its cap is the clock's
            stalled = (self.fixed_lp.warm and not cold and result.status in ("time_limit", "error")
                       and self.budget.left_s() > 0)
            clock_decided = result.status == "time_limit" and not (stalled and self.budget.in_work)
            self.budget.charge(allowance.work if stalled else result.work, phase="pattern",
                               stopped_by="time" if clock_decided else None)
            if cold:
                self.cold_lp_s, self.cold_lp_work = result.solve_time_s, result.work
            elif stalled and not self.budget.exhausted:
                again = self.budget.grant("pattern: interior point",
                                          at_most_s=self._pattern_cap_s(PATTERN_TIME_LIMIT_S),
                                          at_most_work=int(STALLED_RESOLVE_COLD_LPS * max(self.cold_lp_work, 1)))
                result = self.fixed_lp.solve(binaries, again.seconds, again.work, interior_point=True)
                self.budget.charge(result.work, stopped_by="time" if result.status == "time_limit" else None,
                                   phase="pattern: interior point")
        # "stalled": a warm LP whose dual simplex lost its way, then solved by interior point (its status)
        self.tried.append({"status": result.status, "stalled": stalled, "objective": result.objective,
                           "time_s": result.solve_time_s,
                           "free_blocks": free_blocks, "iterations": None if free_blocks else self.fixed_lp.iterations})
        if not result.has_solution:
            return result, False
        # the modes the sub-problem chose for blocks it was left free are the ones to move from
        modes = solution_block_modes(tr, result.z) if free_blocks else pattern
        return result, self.offer(result, modes, None if free_blocks else self.fixed_lp.reduced_costs)

    def _pattern_cap_s(self, in_seconds_s: float) -> float:
        """The clock cap of the next pattern's solve, s: counted in seconds ``in_seconds_s``; counted in work,
        none for the cold LP, then :data:`WARM_CAP_COLD_LPS` cold LPs, at least :data:`PATTERN_TIME_LIMIT_S`
        (a stalled LP is bounded by nothing else; a sub-MILP's root node is stopped at its callback number,
        :data:`flightval.solve.ROOT_CALLBACK_WORK`, and the cap is only its safety)."""
        if not self.budget.in_work:
            return in_seconds_s
        return math.inf if self.cold_lp_s is None else max(PATTERN_TIME_LIMIT_S, WARM_CAP_COLD_LPS * self.cold_lp_s)

    def started(self, start: Start) -> bool:
        """Try ``start``'s point (its trajectory and pattern, or its command's simulation), then its
        pattern's LP, then the patterns its command takes (mixed blocks as :data:`MIXED` says), until
        one is feasible; returns whether the best improved."""
        improved = self.as_it_stands(start)
        candidates = [lambda: start.pattern] if start.pattern is not None else []
        # read within the margins too: a command from another logic (Algorithm 1's, on the stops to the last
        # bit) or a boundary the LP sat on lies within them, and its pattern's LP can move it inside
        candidates += [lambda mixed=mixed: simulated_block_modes(self.tr, start.control, mixed, within_margins=True)
                       for mixed in MIXED]
        for candidate in candidates:
            if self.budget.exhausted:
                break
            tried = candidate()
            if _key(tried) in self.seen:
                continue
            result, better = self.evaluate(tried)
            improved |= better
            # else that choice for the mixed blocks is refuted (a cut-off LP too: far worse than the best, or a
            # runaway on an infeasible pattern): try the next
            if result.has_solution:
                break
        return improved

    def as_it_stands(self, start: Start) -> bool:
        """Offer ``start``'s point as it stands (its trajectory and pattern, or its command's simulation),
        no solver run; returns whether the best improved."""
        direct = (point_from_command(self.tr, start.control) if start.states is None
                  else point_from_states(self.tr, start.states, start.control, start.pattern))
        found_by = "a simulated command as it stands" if start.states is None else "a carried point as it stands"
        return direct is not None and self.offer(direct, solution_block_modes(self.tr, direct.z), found_by=found_by)

    def run(self, starts: list[Start], restarts: bool, patience: int | None) -> None:
        """Search from ``starts`` in turn (see :func:`pattern_search`) until a local optimum with no start
        left to restart from (or none wanted), or the budget is exhausted."""
        chain = []  # the next start, the last improved command's while they improve
        while not self.budget.exhausted:
            if chain:
                if self.started(chain.pop()):
                    chain.append(Start(self.commands[-1]))
            elif self.best_modes is not None and self.neighbourhood(patience):
                # intensify: every local optimum is searched first. A neighbour's command is not simulated
                # again: its LP's pattern is the one to move from (on the reference, simulating each took
                # two LPs of far-off patterns and ended at -45.28 deg in 25 s against -45.29 without)
                continue
            elif starts and (restarts or self.best is None):
                chain.append(starts.pop(0))
            else:
                break  # a local optimum, and no start left (or none wanted)
        # out of time or stopped by Ctrl-C before any start was tried: one that is a point as it stands
        # costs no solve (a point carried over from the guide, say), so it is kept rather than lost
        for start in starts if self.best is None else []:
            if self.as_it_stands(start):
                break

    def neighbourhood(self, patience: int | None = None) -> bool:
        """Try the best pattern's neighbours, most promising first, until one improves on it.

        Once a block's move was cut off (its iteration or time limit), the
        block's other modes are not tried in this round: on the reference
        the first-order estimates ranked all four of a terminal block's
        rudder modes first, and each took its whole iteration limit. An
        infeasible move costs little and says nothing of the block's other
        modes (fault-logic-only: of the last block's four, the third paid).
        """
        moves = neighbour_moves(self.best_modes, dict(self.tr.logic.groups))
        if self.best_reduced_costs is not None:
            order = np.argsort(move_estimates(self.tr, self.best_modes, moves, self.best_reduced_costs),
                               kind="stable")
            moves = [moves[i] for i in order]
        failed, tried = set(), 0
        for move in moves:
            if self.budget.exhausted or (patience is not None and tried >= patience):
                return False
            pattern = moved(self.best_modes, move, self.tr.logic)
            if move[:3] in failed or _key(pattern) in self.seen:
                continue
            result, improved = self.evaluate(pattern)
            tried += 1
            if improved:
                return True
            if result.status in ("iteration_limit", "time_limit"):
                failed.add(move[:3])
        return False


def pattern_search(tr: Transcription, lp_control: np.ndarray | None, budget: Budget, *,
                   options: SolverOptions | None = None, log=None,
                   amplifications: tuple[float, ...] = AMPLIFICATIONS,
                   starts: list[Start] | None = None, restarts: bool = True,
                   patience: int | None = None, warm_lps: bool = True) -> HeuristicResult:
    """Search mode patterns from simulations of commands; see module docstring.

    From each start, the improved command's own simulated pattern is tried
    next; when those run out, the best pattern's neighbours
    (:func:`neighbour_moves`, ranked by :func:`move_estimates`) are tried
    while one improves it, each improvement's pattern again first. Patterns
    with every binary fixed are LPs, re-solved warm unless ``warm_lps`` is
    False (:class:`flightval.solve.FixedBinaryLP`).

    Parameters
    ----------
    tr : Transcription
        An MLD transcription (with binaries).
    lp_control : array or None
        The free control of the ``constraints`` optimum, one value per sample
        (or any command to start from), rad; None with ``starts``.
    budget : Budget
        Every sub-problem's time limit is drawn from it; no sub-problem
        starts once it is exhausted.
    options : SolverOptions, optional
        Threads and MIP gap of the sub-problems.
    amplifications : tuple of float
        Scalings of ``lp_control`` whose simulated patterns start the search.
    starts : list of Start, optional
        Where to start instead, in the order given.
    restarts : bool
        After a local optimum, go on from the next start (True), or end
        there (False: the starts are alternatives, tried until one gives a point).
    patience : int, optional
        Take a pattern as a local optimum once this many of its neighbours
        (most promising first) did not improve on it; None tries them all.
    warm_lps : bool
        Re-solve each pattern's LP warm from the last basis by dual simplex
        (True), or solve every one cold by interior point
        (:class:`flightval.solve.FixedBinaryLP`'s ``warm``), where the warm
        dual simplex stalls; either way within the same work per LP.
    log : callable, optional
        Called with a one-line message per improvement its printed value shows: the value, what found
        it, the work spent (the caller's clock leads the line).

    Returns
    -------
    HeuristicResult
        The best point (None if no pattern was feasible); improvement times
        are seconds since ``budget`` began.
    """
    started = budget.elapsed_s()
    search = _PatternSearch(tr, budget, options or SolverOptions(), log, warm_lps)
    # within the bounds and any command rate limit: the rows every pattern's sub-problem inherits
    if starts is None:
        starts = [Start(tr.problem.admissible_command(s * lp_control)) for s in amplifications]
    search.run(list(starts), restarts, patience)
    return HeuristicResult(search.best, search.best_modes, search.tried, budget.elapsed_s() - started,
                           search.improvements, search.commands, search.points, search.cold_lp_s,
                           search.cold_lp_work)


def carried_pattern(source: Transcription, z: np.ndarray, tr: Transcription) -> Pattern:
    """The modes of ``source``'s point ``z`` as a pattern of ``tr`` (the same problem, perhaps restricted,
    perhaps another logic).

    An actuator that is logic in both keeps its modes, carried between the
    two logics by their rule's names (:meth:`flightval.actuator_logic.Logic.carried_from`);
    one that is logic only in ``tr`` was kept within its limits in ``source``
    and takes ``tr``'s complement modes (free, not saturated).
    """
    modes = solution_block_modes(source, z)
    pattern = {}
    for name in tr.d_index:
        if name in modes:
            pattern[name] = tr.logic.carried_from(source.logic, modes[name])
        else:
            pattern[name] = {group: [mode_names[0]] * tr.problem.blocks for group, mode_names in tr.logic.groups}
    return pattern


def saturating_actuators(problem: OptimalControlProblem, states: np.ndarray) -> list[str]:
    """The logic actuators (saturation :data:`LOGIC_SATURATION`) that ``states`` drive to a position limit, or, where
    none is, to a rate limit.

    Parameters
    ----------
    states : array
        A trajectory, (N+1) x n (deviations, SI), e.g. the LP optimum's:
        the limits the LP touches are what holds it back. Position limits
        come first because they tell the actuators apart: surfaces driven by
        one command with equal rate limits reach them together (the
        reference's ailerons at the LP's first samples), while a fault is a
        smaller travel.
    """
    logic = {a.name for a in problem.actuators if a.saturation == LOGIC_SATURATION}
    actuators = [a for a in problem.simulated_actuators() if a.name in logic]

    def reaching(index, low, high):
        return [a.name for a in actuators if np.any(states[:, index(a)] <= low(a) + AT_LIMIT)
                or np.any(states[:, index(a)] >= high(a) - AT_LIMIT)]

    return (reaching(lambda a: a.position_index, lambda a: a.limits.position_min, lambda a: a.limits.position_max)
            or reaching(lambda a: a.rate_index, lambda a: a.limits.rate_min, lambda a: a.limits.rate_max))


def restricted(problem: OptimalControlProblem, logic: list[str], margins: Margins = Margins()) -> OptimalControlProblem:
    """``problem`` with saturation as logic only on the actuators ``logic``; every other logic actuator
    kept within its limits shrunk by ``margins`` (rad, rad/s; saturation :data:`CONSTRAINT_SATURATION`).

    Its commands are commands of ``problem``; its bound is no bound for it.
    A point of it with the others in their complement modes (free; the
    exact logic's inside, mid and core) is a point of ``problem``'s MILP at
    once, if ``margins`` are that MILP's (docs/design.md, "The margin δ"):
    the exact logic's complement modes keep δ from the limits, which a
    surface riding its rate limit as a state constraint would not. It costs
    the restricted optimum at most δ.
    """
    def kept_inside(a):
        lim = a.limits
        inside = Limits(lim.position_min + margins.position, lim.position_max - margins.position,
                        lim.rate_min + margins.rate, lim.rate_max - margins.rate)
        return dataclasses.replace(a, saturation=CONSTRAINT_SATURATION, limits=inside)

    actuators = tuple(a if a.name in logic or a.saturation != LOGIC_SATURATION else kept_inside(a)
                      for a in problem.actuators)
    return dataclasses.replace(problem, actuators=actuators)
