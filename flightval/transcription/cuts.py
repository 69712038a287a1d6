"""Mode-sequence cuts: rows on the binaries of consecutive blocks that every trajectory satisfies.

docs/design.md, "Cuts on mode sequences", has the argument for each. They
need the position row to be p~ = p + c_k v (forward Euler with the servo,
:func:`flightval.transcription.tighten.euler_step`) and a stop to leave the
surface at rest on its limit (v+ = 0). A logic says which modes may follow
its stops and which slew at a rate limit in its
:class:`flightval.actuator_logic.ModeSequences` (``Logic.mode_sequences``;
a logic without one gets no cuts). The shipped logics' cuts:

- *leaving a stop*: after a block at the lower stop the surface is at p_lb
  with v = 0, so the next block's first prediction is p~ = p_lb: the
  surface stays on the stop or rises (Algorithm 1: neither ``lower_rate``
  nor ``upper_position``; exact logic: ``lower_stop`` or ``rising``), and
  mirrored at the upper stop; Algorithm 1's ``lower_rate`` is excluded only
  in blocks of two samples or more (one sample of it on the limit is feasible);
- *travel*: a block slewing at its rate limit moves the surface by at least
  (L - 1) c |v_lim|; where that exceeds the travel, no block can (the
  faulted aileron of the reference: 7.2 deg against 4 deg), except, in the
  exact logic, a block in a stop, whose rate clip takes no part.

The rows are returned in matrix form (:func:`mode_sequence_rows`) and
appended by :func:`with_rows`, outside the transcription's own builders.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp

from flightval.transcription.milp import Transcription
from flightval.transcription.rows import SparseRows
from flightval.transcription.tighten import euler_step


def mode_sequence_rows(tr: Transcription) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray, dict]:
    """The mode-sequence cuts of ``tr`` as rows ``lower <= A z <= upper`` (see the module docstring).

    Returns
    -------
    A, lower, upper
        The rows over every column of ``tr``.
    counts : dict
        How many rows of each kind: ``"leaving_stop"``, ``"travel"``.
    """
    rows, counts = SparseRows(), {"leaving_stop": 0, "travel": 0}
    rules = tr.logic.mode_sequences if tr.logic is not None else None
    if rules is None:
        A, lower, upper = rows.matrix(len(tr.c))
        return A, lower, upper, counts
    groups = dict(tr.logic.groups)
    L = tr.problem.block_samples
    for a in tr.problem.simulated_actuators():
        if a.name not in tr.d_index or euler_step(tr.problem, a) is None:
            continue
        d = tr.d_index[a.name]

        def column(group, mode, block, d=d):  # this actuator's columns, bound now
            return d[group][block, groups[group].index(mode) - 1]

        stop_group, lower_stop, upper_stop = rules.stop
        for stop, allowed, in_one_sample in ((lower_stop, rules.after_lower, rules.after_lower_in_one_sample),
                                             (upper_stop, rules.after_upper, rules.after_upper_in_one_sample)):
            # a rate mode into the stop puts p+ = p~ on the limit once; its next sample would pass it
            allowed = allowed + (in_one_sample if L < 2 else ())
            counts["leaving_stop"] += _leaving_rows(rows, d, groups, column, stop_group, stop, allowed)
        step = euler_step(tr.problem, a)
        lim = a.limits
        travel_exceeded = (L - 1) * step.min() * min(-lim.rate_min, lim.rate_max) > lim.position_max - lim.position_min
        if rules.slewing is not None and travel_exceeded:
            group, slewing = rules.slewing
            for b in range(tr.problem.blocks):
                cols = [column(group, m, b) for m in slewing]
                cols_allowed = [column(stop_group, m, b) for m in rules.slewing_allowed_in]
                rows.add(np.zeros(len(cols) + len(cols_allowed), dtype=int), cols + cols_allowed,
                         [1.0] * len(cols) + [-1.0] * len(cols_allowed), np.array([-np.inf]), np.array([0.0]))
                counts["travel"] += 1
    A, lower, upper = rows.matrix(len(tr.c))
    return A, lower, upper, counts


def _leaving_rows(rows: SparseRows, d: dict, groups: dict, column, stop_group: str, stop: str,
                  allowed: tuple) -> int:
    """d(stop)[b] <= d(stop)[b+1] + sum of d(allowed)[b+1] (None: the group's complement mode, 1 - sum d)."""
    blocks = d[stop_group].shape[0]
    others = [m for m in groups[stop_group][1:] if m != stop and m not in allowed]
    for b in range(blocks - 1):
        if None in allowed:
            # d(stop)[b] + sum of d(others)[b+1] <= 1: the complement or the listed modes follow
            cols = [column(stop_group, stop, b)] + [column(stop_group, m, b + 1) for m in others]
            rows.add(np.zeros(len(cols), dtype=int), cols, np.ones(len(cols)), np.array([-np.inf]), np.array([1.0]))
        else:
            followers = [stop] + list(allowed)
            cols = [column(stop_group, stop, b)] + [column(stop_group, m, b + 1) for m in followers]
            rows.add(np.zeros(len(cols), dtype=int), cols, [1.0] + [-1.0] * len(followers),
                     np.array([-np.inf]), np.array([0.0]))
    return blocks - 1


def with_rows(tr: Transcription, A: sp.csr_matrix, lower: np.ndarray, upper: np.ndarray,
              stats: dict | None = None) -> Transcription:
    """``tr`` with the rows ``lower <= A z <= upper`` appended (and ``stats`` merged into its stats)."""
    return dataclasses.replace(tr, A=sp.vstack([tr.A, A]).tocsr(), row_lower=np.concatenate([tr.row_lower, lower]),
                               row_upper=np.concatenate([tr.row_upper, upper]),
                               stats={**tr.stats, **(stats or {}), "rows": int(tr.A.shape[0] + A.shape[0])})
