"""A logic's part of the transcription: its variables, its per-block disjunctions and its linking rows.

For each actuator whose saturation is logic, the :class:`Logic` gives per
sample one disjunction per group (docs/design.md, "Actuator saturation as
logic"). Blocking holds one mode over each block of samples, so the
disjunction of a group and block collects each mode's rows at every sample of
the block, under one set of binaries: at most one set per group and block
(the complement mode has none), and the ``only_with`` links between groups.

Every region is stated with the margin δ (:class:`Margins`), except a
stop's own condition on p~ where the surface rests on that stop and p~ is
pinned there exactly (docs/design.md, "The margin δ"): at a sample inside a
block held in that stop, at the first sample of a block whose previous
block holds it (an indicator, the previous block's binary), and at sample 0
when the initial state rests on it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from flightval.actuator_logic import Disjunct, Disjunction, Logic, Margins, SimulatedActuator
from flightval.formulations import LOGIC_SATURATION
from flightval.transcription.dynamics import numeric_predictions
from flightval.transcription.layout import Block, Layout
from flightval.transcription.rows import Rows
from flightval.transcription.tighten import euler_step

if TYPE_CHECKING:
    from flightval.problem import OptimalControlProblem


def logic_actuators(problem: OptimalControlProblem, logic: Logic | None) -> list[SimulatedActuator]:
    """The actuators ``logic`` governs: those whose saturation is logic (:data:`LOGIC_SATURATION`; none
    without a logic)."""
    saturation = {a.name: a.saturation for a in problem.actuators}
    return [a for a in problem.simulated_actuators() if logic is not None and saturation[a.name] == LOGIC_SATURATION]


@dataclass
class LogicVariables:
    """Per logic actuator: its binaries per group (blocks x modes with a binary) and its auxiliaries (1 x N)."""

    logic: Logic | None
    actuators: list[SimulatedActuator]
    binaries: dict[str, dict[str, Block]]
    aux: dict[str, dict[str, Block]]

    @property
    def d_index(self) -> dict:
        return {name: {group: block.index for group, block in groups.items()} for name, groups in self.binaries.items()}

    @property
    def aux_index(self) -> dict:
        return {name: {aux: block.index[0] for aux, block in per.items()} for name, per in self.aux.items()}

    @property
    def owned_states(self) -> set[int]:
        """The states whose successor the logic decides (no linear row of their own)."""
        return {i for a in self.actuators for i in (a.position_index, a.rate_index)}


def allocate_logic(layout: Layout, logic: Logic | None, actuators: list[SimulatedActuator],
                   problem: OptimalControlProblem) -> LogicVariables:
    """Columns of the logic's binaries ([0, 1], integer) and auxiliaries (clip ranges), actuator by actuator."""
    binaries, aux = {}, {}
    for a in actuators:
        binaries[a.name] = {group: layout.add(f"d_{a.name}_{group}", (problem.blocks, len(modes) - 1), 0.0, 1.0,
                                              integer=True) for group, modes in logic.groups}
        aux[a.name] = {clip.name: layout.add(f"{clip.name}_{a.name}", (1, problem.samples), *clip.bounds(a.limits))
                       for clip in logic.aux}
    return LogicVariables(logic, actuators, binaries, aux)


def rests_exactly(problem: OptimalControlProblem, actuator: SimulatedActuator) -> bool:
    """Whether a surface resting on a stop predicts exactly that stop at every sample: its position row is
    p + c_k v with nothing else in it (forward Euler), bit for bit, so p~ = p_lb + c_k 0 = p_lb."""
    return euler_step(problem, actuator, tolerance=0.0) is not None


def resting_indicators(variables: LogicVariables, actuator: SimulatedActuator,
                       problem: OptimalControlProblem) -> list[tuple]:
    """Per sample, (lower, upper): 1 (or the indicator that is 1) where p~ is pinned on that stop whenever
    the stop's mode holds at the sample; see the module docstring. All 0 where p~ is never pinned."""
    logic, L, N = variables.logic, problem.block_samples, problem.samples
    if not logic.rest_modes or not rests_exactly(problem, actuator):
        return [(0.0, 0.0)] * N
    x0, lim = problem.initial_vector(), actuator.limits
    at_rest = x0[actuator.rate_index] == 0.0
    first = tuple(float(at_rest and x0[actuator.position_index] == stop)
                  for stop in (lim.position_min, lim.position_max))
    names = dict(logic.groups)
    previous = [[variables.binaries[actuator.name][group].symbol[b - 1, names[group].index(mode) - 1]
                 for group, mode in logic.rest_modes] for b in range(1, problem.blocks)]
    # inside a block the previous sample holds the block's mode: in that stop, resting
    return [(1.0, 1.0) if k % L else first if k == 0 else tuple(previous[k // L - 1]) for k in range(N)]


def trajectory_margins(problem: OptimalControlProblem, actuator: SimulatedActuator, X: np.ndarray,
                       margins: Margins, reachable: bool = False) -> list[Margins]:
    """``margins`` at each sample of a trajectory X ((N+1) x n, deviations): resting where the surface
    sits exactly on a stop at rest and its position row pins p~ there (:func:`rests_exactly`).

    ``reachable``: only the margins a small change of the command cannot make up, those on a prediction
    no command reaches (:func:`command_reaches`) and on a resting surface's pinned p~. With them the modes
    valid on X are those a sub-problem can move X into (a stop held at v~ = 0 exactly, say), not only
    those X is in.
    """
    pinned, lim = rests_exactly(problem, actuator), actuator.limits
    p, v = X[:-1, actuator.position_index], X[:-1, actuator.rate_index]
    reached = command_reaches(problem)[:, [actuator.position_index, actuator.rate_index]]
    found = []
    for k in range(len(p)):
        resting = tuple(float(pinned and v[k] == 0.0 and p[k] == stop) for stop in (lim.position_min, lim.position_max))
        if reachable:
            found.append(Margins(0.0 if reached[k, 0] and not any(resting) else margins.position,
                                 0.0 if reached[k, 1] else margins.rate, resting))
        else:
            found.append(margins.at_rest(*resting))
    return found


def command_reaches(problem: OptimalControlProblem) -> np.ndarray:
    """(N, n) bool: whether the prediction of each state at each sample can depend on the free command, by
    the sparsity of the sample models (the command at that sample, or an earlier one through the states;
    a saturation can only cut such a path). At sample 0 only the command's own column reaches."""
    A, B, _ = problem.sample_models()
    column = B[:, :, problem.model.input_index(problem.control)] != 0.0
    reaches, state = np.zeros((problem.samples, A.shape[1]), dtype=bool), np.zeros(A.shape[1], dtype=bool)
    for k in range(problem.samples):
        reaches[k] = column[k] | (np.abs(A[k][:, state]).sum(axis=1) > 0.0)
        state = reaches[k]  # x_(k+1) is the prediction, or a saturation of it
    return reaches


def valid_modes_along(problem: OptimalControlProblem, logic: Logic, margins: Margins, actuator: SimulatedActuator,
                      X: np.ndarray, control: np.ndarray, reachable: bool = False) -> list[dict[str, list[str]]]:
    """Per sample, ``logic``'s modes valid for ``actuator`` on the trajectory ``X`` ((N+1) x n, the exact
    rule's under ``control``, N rad) with ``margins`` (resting where X rests; ``reachable``: see
    :func:`trajectory_margins`)."""
    predicted = numeric_predictions(problem, X, problem.input_sequence(control))
    at = trajectory_margins(problem, actuator, X, margins, reachable)
    return [logic.valid_modes(predicted[k, actuator.position_index], predicted[k, actuator.rate_index],
                              actuator.limits, margins=at[k]) for k in range(problem.samples)]


def block_disjunctions(variables: LogicVariables, X: ca.SX, predicted: ca.SX,
                       problem: OptimalControlProblem, margins: Margins) -> list[Disjunction]:
    """One disjunction per logic actuator, group and block: each mode's rows at every sample of the block,
    with ``margins`` (resting where :func:`resting_indicators` says)."""
    logic, L = variables.logic, problem.block_samples
    disjunctions = []
    for a in variables.actuators:
        resting = resting_indicators(variables, a, problem)
        per_sample = [logic.disjunctions(predicted[a.position_index, k], predicted[a.rate_index, k],
                                         X[a.position_index, k + 1], X[a.rate_index, k + 1],
                                         {name: block.symbol[k] for name, block in variables.aux[a.name].items()},
                                         a.limits, margins.at_rest(*resting[k])) for k in range(problem.samples)]
        for g, (group, _) in enumerate(logic.groups):
            d = variables.binaries[a.name][group].symbol
            for b in range(problem.blocks):
                samples = range(b * L, (b + 1) * L)
                disjuncts = [Disjunct(first.mode,
                                      [e for k in samples for e in per_sample[k][g][i].inequalities],
                                      [e for k in samples for e in per_sample[k][g][i].equalities])
                             for i, first in enumerate(per_sample[b * L][g])]
                indicators = [1 - ca.sum2(d[b, :])] + [d[b, j] for j in range(d.size2())]
                disjunctions.append(Disjunction(f"{a.name}.{group}[block {b}]", disjuncts, indicators, samples))
    return disjunctions


def add_logic_rows(rows: Rows, variables: LogicVariables) -> None:
    """Per actuator and block: at most one binary per group, and each ``only_with`` link.

    A mode linked by ``only_with`` may be taken only with one of the other
    group's listed modes; complement modes have no binary of their own, so
    neither side may be one.
    """
    logic = variables.logic
    names = dict(logic.groups)
    for a in variables.actuators:
        d = {group: block.symbol for group, block in variables.binaries[a.name].items()}
        for group, _ in logic.groups:
            rows.add("at_most_one", ca.sum2(d[group]), -float("inf"), 1.0)
        for (group, mode), (other, allowed) in logic.only_with:
            row = d[group][:, names[group].index(mode) - 1]
            for m in allowed:
                row = row - d[other][:, names[other].index(m) - 1]
            rows.add("only_with", row, -float("inf"), 0.0)
