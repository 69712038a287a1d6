"""Valid inequalities: rows that cut nothing feasible but tighten the relaxation.

docs/design.md, "Big-M from bounds, and the hull": when an actuator's
position row is p~ = p + c_k v (forward Euler, c_k = dt), every mode of both
logics moves the position by at most the predicted step, so
|p(k+1) - p(k)| <= c_k max|v| holds on every trajectory, while a relaxed
binary lets p+ jump anywhere.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from flightval.actuator_logic import SimulatedActuator
from flightval.transcription.rows import Rows

if TYPE_CHECKING:
    from flightval.problem import OptimalControlProblem

#: How far a position row may be from p + c v and still count as that form.
_FORM_TOLERANCE = 1e-12


def euler_step(problem: OptimalControlProblem, actuator: SimulatedActuator,
               tolerance: float = _FORM_TOLERANCE) -> np.ndarray | None:
    """c_k (N) such that the position row is p + c_k v at every sample (every other entry within
    ``tolerance``), or None if it is not of that form."""
    A, B, c = problem.sample_models()
    p, v = actuator.position_index, actuator.rate_index
    step = A[:, p, v]
    rest = A[:, p, :].copy()
    rest[:, p] -= 1.0
    rest[:, v] -= step
    if (np.any(np.abs(rest) > tolerance) or np.any(np.abs(B[:, p, :]) > tolerance)
            or np.any(np.abs(c[:, p]) > tolerance) or np.any(step <= 0)):
        return None  # not p + c v (zero-order hold, or an offset): the step bound does not follow
    return step


def add_position_step_rows(rows: Rows, problem: OptimalControlProblem, actuators: list[SimulatedActuator],
                           X: ca.SX) -> int:
    """Rows p(k+1) - p(k) - c_k v_max <= 0 and p(k) - p(k+1) + c_k v_min <= 0 for each actuator where they
    follow (see :func:`euler_step`); returns how many were added."""
    added = 0
    for a in actuators:
        c = euler_step(problem, a)
        if c is None:
            continue
        step = X[a.position_index, 1:] - X[a.position_index, :-1]
        rows.add("valid_inequality", step - ca.DM(c * a.limits.rate_max).T)
        rows.add("valid_inequality", -step + ca.DM(c * a.limits.rate_min).T)
        added += 2 * step.numel()
    return added
