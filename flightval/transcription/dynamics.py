"""The dynamics x_{k+1} = A_k x_k + B_k u_k + c_k: predictions, their rows, and what reaches what.

One function takes the model either way: ``lti=`` a discrete
:class:`flightval.linearize.LinearModel` (the same A, B at every sample, c
= 0) or ``ltv=`` a :class:`flightval.problem.TimeVaryingModel` (A (N,n,n),
B (N,n,m), c (N,n)); :meth:`flightval.problem.OptimalControlProblem.dynamics`
gives the problem's as that keyword.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from flightval.errors import FlightvalError
from flightval.transcription.rows import Rows

if TYPE_CHECKING:
    from flightval.linearize import LinearModel
    from flightval.problem import OptimalControlProblem, TimeVaryingModel


def predictions(X: ca.SX, U: ca.SX, control_index: int, fixed_inputs: np.ndarray, *,
                lti: LinearModel | None = None, ltv: TimeVaryingModel | None = None) -> ca.SX:
    """The unsaturated predictions A_k x_k + B_k u_k + c_k, k = 0..N-1, as an n x N expression.

    Parameters
    ----------
    X : casadi.SX
        States, n x (N+1).
    U : casadi.SX
        The free control, 1 x N; it is input ``control_index``.
    fixed_inputs : ndarray
        Every input's fixed value (m), the control's entry 0.
    lti, ltv
        The model, exactly one of them (see the module docstring).
    """
    if (lti is None) == (ltv is None):
        raise FlightvalError("predictions: give the model as exactly one of lti= or ltv=")
    N = U.numel()
    if lti is not None:
        return (ca.DM(lti.A) @ X[:, :N] + ca.DM(lti.B[:, [control_index]]) @ U
                + ca.repmat(ca.DM(lti.B @ fixed_inputs), 1, N))
    return ca.horzcat(*[ca.DM(ltv.A[k]) @ X[:, k] + ca.DM(ltv.B[k][:, [control_index]]) @ U[:, k]
                        + ca.DM(ltv.B[k] @ fixed_inputs + ltv.c[k]) for k in range(N)])


def add_dynamics_rows(rows: Rows, X: ca.SX, predicted: ca.SX, states: list[int]) -> ca.SX:
    """Rows x_{k+1} = prediction_k for ``states`` (those no logic owns); returns them, len(states) x N."""
    dynamics = X[states, 1:] - predicted[states, :]
    rows.add("dynamics", dynamics, 0.0, 0.0)
    return dynamics


def numeric_predictions(problem: OptimalControlProblem, X: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    """A_k x_k + B_k u_k + c_k for a trajectory X ((N+1) x n) and inputs (N x m): N x n."""
    A, B, c = problem.sample_models()
    return np.einsum("kij,kj->ki", A, X[:-1]) + np.einsum("kij,kj->ki", B, inputs) + c


def states_reaching(problem: OptimalControlProblem, targets: list[int], steps: int) -> set[int]:
    """States whose value reaches a ``targets`` state within ``steps`` steps of the dynamics (any sample's)."""
    pattern = np.abs(problem.sample_models()[0]).max(axis=0)
    reached = set(targets)
    for _ in range(steps):
        reached |= set(np.flatnonzero(pattern[sorted(reached)].sum(axis=0) > 0).tolist())
    return reached
