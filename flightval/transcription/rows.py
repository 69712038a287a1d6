"""Rows of the transcription: symbolic rows with their bounds in lockstep, and their matrix form.

:class:`Rows` collects lower <= g(z) <= upper as CasADi expressions (CasADi's
g, lbg, ubg); :func:`affine_coefficients` turns affine expressions into a
sparse matrix and an offset. :class:`SparseRows` collects rows already in
matrix form (triplets), for encoders that build theirs directly.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sp


def affine_coefficients(expressions: ca.SX, z: ca.SX) -> tuple[sp.csr_matrix, np.ndarray]:
    """Sparse J and offset e0 with ``expressions == J z + e0`` (the expressions must be affine in z)."""
    jac = ca.jacobian(expressions, z)
    f = ca.Function("affine", [z], [jac, expressions])
    J_dm, e0_dm = f(np.zeros(z.numel()))
    J = sp.csc_matrix(J_dm.sparse()) if hasattr(J_dm, "sparse") else sp.csc_matrix(np.array(J_dm))
    return sp.csr_matrix(J), np.array(e0_dm).ravel()


class Rows:
    """Rows ``lower <= g(z) <= upper``, each added with its bounds; ``counts`` per name of a kind of row."""

    def __init__(self):
        self._g, self._lower, self._upper = [], [], []
        self.counts: dict[str, int] = {}

    def add(self, name: str, g: ca.SX, lower=-np.inf, upper=0.0) -> None:
        """Rows ``lower <= g <= upper`` (``g`` any shape, stacked column by column; bounds scalars or per row)."""
        g = ca.vec(g)
        self._g.append(g)
        self._lower.append(np.broadcast_to(np.asarray(lower, dtype=float), g.numel()))
        self._upper.append(np.broadcast_to(np.asarray(upper, dtype=float), g.numel()))
        self.counts[name] = self.counts.get(name, 0) + g.numel()

    def matrix(self, z: ca.SX) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
        """(A, row_lower, row_upper) with ``row_lower <= A z <= row_upper`` the rows added."""
        A, g0 = affine_coefficients(ca.vertcat(*self._g), z)
        return A, np.concatenate(self._lower) - g0, np.concatenate(self._upper) - g0


class SparseRows:
    """Rows in matrix form, added as triplets with local row numbers; the matrix at the end."""

    def __init__(self):
        self._rows, self._cols, self._vals, self._lower, self._upper = [], [], [], [], []
        self.count = 0

    def add(self, local_rows, cols, vals, lower: np.ndarray, upper: np.ndarray) -> None:
        """``len(lower)`` new rows; entry i is ``vals[i]`` at (new row ``local_rows[i]``, column ``cols[i]``)."""
        self._rows.append(np.asarray(local_rows) + self.count)
        self._cols.append(np.asarray(cols))
        self._vals.append(np.asarray(vals, dtype=float))
        self._lower.append(lower)
        self._upper.append(upper)
        self.count += len(lower)

    def matrix(self, columns: int) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray]:
        """(A, row_lower, row_upper), A with ``columns`` columns."""
        if not self.count:
            return sp.csr_matrix((0, columns)), np.zeros(0), np.zeros(0)
        A = sp.csr_matrix((np.concatenate(self._vals), (np.concatenate(self._rows), np.concatenate(self._cols))),
                          shape=(self.count, columns))
        return A, np.concatenate(self._lower), np.concatenate(self._upper)
