"""The transcribed problem in matrix form, and how to read a solution of it back."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from flightval.actuator_logic import Logic, Margins, SimulatedActuator
from flightval.transcription.dynamics import numeric_predictions
from flightval.transcription.encoding import EncodedRows
from flightval.transcription.logic import valid_modes_along

if TYPE_CHECKING:
    from flightval.problem import OptimalControlProblem


@dataclass
class Transcription:
    """A problem in matrix form: min c'z + offset s.t. row_lower <= A z <= row_upper, col bounds, integrality.

    ``z`` stacks the states of every sample (column by column), the control
    of every sample, then per logic actuator its binaries (per group, mode and
    block) and its auxiliary variables per sample (the exact logic's clipped
    predicted position q and rate w); the columns an encoding adds (the hull's disaggregated
    copies) follow, and ``hull`` holds that encoding's rows (None when the
    encoding adds no columns). ``margins`` are the logic's margin δ
    (docs/design.md, "The margin δ"; unused by a logic without margins).
    """

    formulation: str
    problem: OptimalControlProblem
    logic: Logic | None
    c: np.ndarray
    offset: float
    A: sp.csr_matrix
    row_lower: np.ndarray
    row_upper: np.ndarray
    col_lower: np.ndarray
    col_upper: np.ndarray
    integer: np.ndarray
    x_index: np.ndarray   # (N+1) x n indices into z
    u_index: np.ndarray   # N indices
    d_index: dict         # actuator -> group -> (blocks x binaries of the group) indices
    aux_index: dict       # actuator -> auxiliary name -> N indices (exact logic: position_clip, rate_clip)
    hull: EncodedRows | None  # the rows of an encoding that added columns (the hull's copies)
    stats: dict
    margins: Margins = Margins()

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict | None]:
        """States (N+1 x n), control (N), and for MILPs each logic actuator's modes per group and sample."""
        X, U = z[self.x_index], z[self.u_index]
        if not self.d_index:
            return X, U, None
        L = self.problem.block_samples
        modes = {}
        for name, groups in self.d_index.items():
            modes[name] = {}
            for group, mode_names in self.logic.groups:
                d = np.round(z[groups[group]]).astype(int)
                per_block = [mode_names[1 + int(np.argmax(row))] if row.sum() else mode_names[0] for row in d]
                modes[name][group] = [per_block[k // L] for k in range(self.problem.samples)]
        return X, U, modes

    def valid_modes_along(self, actuator: SimulatedActuator, X: np.ndarray, control: np.ndarray,
                          reachable: bool = False) -> list[dict[str, list[str]]]:
        """Per sample, the modes of the logic valid for ``actuator`` on the trajectory ``X`` ((N+1) x n, the
        exact rule's under ``control``, N rad) with this transcription's margins: what the rows admit there;
        ``reachable``: what a small change of the command can move X into
        (:func:`flightval.transcription.logic.trajectory_margins`)."""
        return valid_modes_along(self.problem, self.logic, self.margins, actuator, X, control, reachable)

    def fixed_modes(self, block_modes: dict[str, dict[str, list[str]]]) -> Transcription:
        """A copy whose binaries are fixed to ``block_modes`` (actuator -> group -> mode per block).

        A block whose mode is None keeps its binaries free.
        """
        lower, upper = self.col_lower.copy(), self.col_upper.copy()
        for name, groups in self.d_index.items():
            for group, mode_names in self.logic.groups:
                idx = groups[group]
                for b, mode in enumerate(block_modes[name][group]):
                    if mode is None:
                        continue
                    for j, candidate in enumerate(mode_names[1:]):
                        lower[idx[b, j]] = upper[idx[b, j]] = 1.0 if mode == candidate else 0.0
        return replace(self, col_lower=lower, col_upper=upper)

    def fixed_binaries(self, binaries: np.ndarray) -> Transcription:
        """A copy with every binary fixed to ``binaries`` (column order of ``integer``): an LP."""
        lower, upper = self.col_lower.copy(), self.col_upper.copy()
        lower[self.integer] = upper[self.integer] = binaries
        return replace(self, col_lower=lower, col_upper=upper, integer=np.zeros_like(self.integer))

    def mip_start(self, X: np.ndarray, U: np.ndarray, block_modes: dict | None = None) -> np.ndarray:
        """A full z from a trajectory and (for MILPs) the modes per actuator, group and block."""
        z = np.zeros(len(self.c))
        z[self.x_index], z[self.u_index] = X, U
        for name, groups in self.d_index.items():
            for group, mode_names in self.logic.groups:
                idx = groups[group]
                for b in range(self.problem.blocks):
                    mode = block_modes[name][group][b] if block_modes else mode_names[0]
                    if mode not in (None, mode_names[0]):
                        z[idx[b, mode_names.index(mode) - 1]] = 1.0
        if any(self.aux_index.values()):
            predicted = numeric_predictions(self.problem, X, self.problem.input_sequence(U))
            for a in self.problem.simulated_actuators():
                for clip in self.logic.aux if a.name in self.aux_index else ():
                    z[self.aux_index[a.name][clip.name]] = np.clip(predicted[:, clip.state_index(a)],
                                                                   *clip.bounds(a.limits))
        if self.hull is not None:
            self.hull.fill_columns(z)
        return z
