"""A logic's part of the transcription: its variables, its per-block disjunctions and its linking rows.

For each actuator whose saturation is logic, the :class:`Logic` gives per
sample one disjunction per group (docs/design.md, "Actuator saturation as
logic"). Blocking holds one mode over each block of samples, so the
disjunction of a group and block collects each mode's rows at every sample of
the block, under one set of binaries: at most one set per group and block
(the complement mode has none), and the ``only_with`` links between groups.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca

from flightval.actuator_logic import Disjunct, Disjunction, Logic, SimulatedActuator
from flightval.transcription.layout import Block, Layout
from flightval.transcription.rows import Rows

if TYPE_CHECKING:
    from flightval.problem import OptimalControlProblem


def logic_actuators(problem: OptimalControlProblem, logic: Logic | None) -> list[SimulatedActuator]:
    """The actuators ``logic`` governs: those whose saturation is ``"mld"`` (none without a logic)."""
    saturation = {a.name: a.saturation for a in problem.actuators}
    return [a for a in problem.simulated_actuators() if logic is not None and saturation[a.name] == "mld"]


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


def block_disjunctions(variables: LogicVariables, X: ca.SX, predicted: ca.SX,
                       problem: OptimalControlProblem) -> list[Disjunction]:
    """One disjunction per logic actuator, group and block: each mode's rows at every sample of the block."""
    logic, L = variables.logic, problem.block_samples
    disjunctions = []
    for a in variables.actuators:
        per_sample = [logic.disjunctions(predicted[a.position_index, k], predicted[a.rate_index, k],
                                         X[a.position_index, k + 1], X[a.rate_index, k + 1],
                                         {name: block.symbol[k] for name, block in variables.aux[a.name].items()},
                                         a.limits) for k in range(problem.samples)]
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
