"""Bounds: the state columns' own bounds, and the derived bounds an encoding's M and boxes come from.

docs/design.md, "Big-M from bounds, and the hull": every M is the maximum of
its row over the box of all variables, so every variable in a logic row needs
finite bounds. Actuator states, the command, binaries and clips have them as
column bounds; the other states get theirs from the dynamics, per sample
model, by :func:`state_bounds`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from flightval.problem import OptimalControlProblem


def state_columns(problem: OptimalControlProblem) -> tuple[np.ndarray, np.ndarray]:
    """Column bounds of the states, each n x (N+1) (state, sample): x_0 fixed, actuator states in
    their physical boxes at k >= 1, terminal states fixed, every other state free (deviations, SI)."""
    model, N = problem.model, problem.samples
    lower, upper = np.full((len(model.states), N + 1), -np.inf), np.full((len(model.states), N + 1), np.inf)
    lower[:, 0] = upper[:, 0] = problem.initial_vector()
    for a in problem.simulated_actuators():
        lower[a.position_index, 1:], upper[a.position_index, 1:] = a.limits.position_min, a.limits.position_max
        lower[a.rate_index, 1:], upper[a.rate_index, 1:] = a.limits.rate_min, a.limits.rate_max
    for state, value in problem.terminal.items():
        lower[model.state_index(state), N] = upper[model.state_index(state), N] = value
    return lower, upper


def state_bounds(problem: OptimalControlProblem, per_sample: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of every state at every sample, valid for every admissible trajectory.

    Actuator states lie in their physical boxes. Every other state follows
    the linear dynamics (the problem's model at each sample, LTI or not)
    driven by the actuator states and the control, both in boxes, from the
    initial state; its bound at sample k is the exact optimum of the LP
    "max (min) x_k over the dynamics", which for boxed inputs is the impulse
    response's absolute sum weighted by the input radii. With ``per_sample``
    False every sample k >= 1 gets the envelope over the horizon (the
    paper's one bound per state).

    Returns lower and upper, each (N+1) x n (deviations, SI).
    """
    N = problem.samples
    act = [i for a in problem.simulated_actuators() for i in (a.position_index, a.rate_index)]
    free = [i for i in range(len(problem.model.states)) if i not in act]
    box_lo = np.array([lim for a in problem.actuators for lim in (a.limits.position_min, a.limits.rate_min)])
    box_hi = np.array([lim for a in problem.actuators for lim in (a.limits.position_max, a.limits.rate_max)])
    u_lo, u_hi = problem.control_bounds
    x0 = problem.initial_vector()
    # the inputs w of the free states: actuator states and control, each in its box;
    # at k = 0 the actuator states are known exactly, only the control is free
    later = (np.concatenate([(box_lo + box_hi) / 2, [(u_lo + u_hi) / 2]]),
             np.concatenate([(box_hi - box_lo) / 2, [(u_hi - u_lo) / 2]]))
    first = (np.concatenate([x0[act], [(u_lo + u_hi) / 2]]), np.concatenate([np.zeros(len(act)), [(u_hi - u_lo) / 2]]))
    center, radius = _free_state_envelope(problem, free, act, x0[free], first, later)
    lower, upper = np.tile(x0, (N + 1, 1)), np.tile(x0, (N + 1, 1))
    lower[1:, act], upper[1:, act] = box_lo, box_hi
    lower[1:, free], upper[1:, free] = center - radius, center + radius
    if not per_sample:
        lower[1:, free] = lower[1:, free].min(axis=0)
        upper[1:, free] = upper[1:, free].max(axis=0)
    return lower, upper


def _free_state_envelope(problem: OptimalControlProblem, free: list[int], act: list[int], x0_free: np.ndarray,
                         first: tuple[np.ndarray, np.ndarray], later: tuple[np.ndarray, np.ndarray]):
    """Center and radius (N x free states) of x_f at k = 1..N, where x_f+ = F_k x_f + G_k w_k + h_k.

    ``first`` and ``later`` are the (center, radius) of w_0 and of every
    later w_k. The radius at k is sum_j |Phi(k, j+1) G_j| radius_j. An LTI
    model's Phi(k, j+1) G_j = F^(k-1-j) G depends on k - j only, so one
    running sum carries it (O(N)); a time-varying one keeps the transfer of
    every earlier input (O(N^2)).
    """
    ju = problem.model.input_index(problem.control)
    u_fixed = problem.input_sequence(np.zeros(problem.samples))[0]
    time_varying = problem.time_varying is not None
    center, centers, radii = x0_free.copy(), [], []
    transfer_first = transfers_later = None  # of w_0, and (time-varying) of w_1..w_(k-1), to x_k
    running = np.zeros(len(free))            # (LTI) sum over w_1..w_(k-1) of |transfer| @ radius
    for j in range(problem.samples):
        if j == 0 or time_varying:
            A, B, c = problem.sample_model(j)
            F, G = A[np.ix_(free, free)], np.hstack([A[np.ix_(free, act)], B[free][:, [ju]]])
            h = B[free] @ u_fixed + c[free]
        center = F @ center + G @ (first[0] if j == 0 else later[0]) + h
        if j == 0:
            transfer_first, transfers_later = G, np.zeros((0, *G.shape))
        else:
            transfer_first = F @ transfer_first
            if time_varying:
                transfers_later = np.concatenate([F @ transfers_later, G[None]])
        radius = np.abs(transfer_first) @ first[1]
        if time_varying:
            radius = radius + (np.abs(transfers_later) @ later[1]).sum(axis=0)
        else:
            radius = radius + running
            running = running + np.abs(transfer_first) @ later[1]
        centers.append(center)
        radii.append(radius)
    return np.array(centers), np.array(radii)


def encoding_box(lower: np.ndarray, upper: np.ndarray, x_index: np.ndarray, problem: OptimalControlProblem,
                 per_sample: bool) -> tuple[np.ndarray, np.ndarray]:
    """The box of every variable an encoding needs: the column bounds ``lower``/``upper``, each state
    without a finite one bounded by :func:`state_bounds` (``x_index`` (N+1) x n its columns)."""
    lo, hi = state_bounds(problem, per_sample=per_sample)
    box_lower, box_upper = lower.copy(), upper.copy()
    unbounded = ~np.isfinite(box_lower[x_index]) | ~np.isfinite(box_upper[x_index])
    box_lower[x_index[unbounded]] = lo[unbounded]
    box_upper[x_index[unbounded]] = hi[unbounded]
    return box_lower, box_upper
