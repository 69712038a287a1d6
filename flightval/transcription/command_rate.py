"""The command rate limit: rows |u_k - u_(k-1)| <= rate dt, in every formulation.

docs/design.md, "The command rate limit": a scenario may bound how fast the
free command changes from one sample to the next
(``[controls.<command>] rate_limit_deg_s``), so that an autopilot can follow
it. The command held before the horizon is the trim's (zero deviation), so
the first sample may move at most rate dt away from it, as the replay starts
from the trim.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca

from flightval.transcription.rows import Rows

if TYPE_CHECKING:
    from flightval.problem import OptimalControlProblem


def add_command_rate_rows(rows: Rows, problem: OptimalControlProblem, U: ca.SX) -> int:
    """Rows -rate dt <= u_k - u_(k-1) <= rate dt for k = 0..N-1, u_(-1) = 0 (the trim's command).

    ``U`` is the free command, 1 x N (rad). Adds nothing without a rate
    limit (``problem.command_rate_limit_rad_s`` None); returns how many rows
    were added.
    """
    rate = problem.command_rate_limit_rad_s
    if rate is None:
        return 0
    step = rate * problem.dt_s
    previous = ca.horzcat(ca.SX.zeros(1, 1), U[:, :-1])
    rows.add("command_rate", U - previous, -step, step)
    return U.numel()
