"""The convex hull (Balas, disaggregated) of each disjunction, in matrix form.

For a disjunction over the variables z_C (every variable its disjuncts
involve), each disjunct i gets a copy y_i of z_C with

    z_C = sum_i y_i,   J_i y_i + e0_i d_i <= 0 (== 0 for equalities),
    lower_C d_i <= y_i <= upper_C d_i,

d_i its indicator (affine in binaries). With the binaries integral this is
the disjunction; relaxed, it is the convex hull of the disjuncts within the
box, the tightest a linear relaxation of one disjunction can be
(docs/design.md, "Big-M from bounds, and the hull"). It costs a copy of z_C
per disjunct. With ``hull_dynamics`` each disjunct is first intersected with
the dynamics of its block (a basic step), so each copy is a trajectory of the
model scaled by its indicator.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np
import scipy.sparse as sp

from flightval.actuator_logic import Disjunct, Disjunction
from flightval.errors import FlightvalError
from flightval.transcription.dynamics import states_reaching
from flightval.transcription.encoding import EncodedRows, Encoder, EncodingInput
from flightval.transcription.rows import SparseRows, affine_coefficients


@dataclass
class HullRows(EncodedRows):
    """Rows of a hull encoding over ``[z, y]``, where y are the disaggregated copies it adds.

    ``col_lower``/``col_upper`` bound y; ``copies`` holds, per disjunction,
    (its columns z_C, [(indicator as (columns, values, constant), y indices)]).
    """

    col_lower: np.ndarray = None
    col_upper: np.ndarray = None
    copies: list = None

    def fill_copies(self, z: np.ndarray) -> None:
        """Set the copies in ``z`` (the full [z, y] vector) from z and the binaries: y = z_C for the
        disjunct whose indicator is 1, 0 for the others (a MIP start must give every column)."""
        for involved, per_disjunct in self.copies:
            for (cols, values, constant), y in per_disjunct:
                active = float(values @ z[cols] + constant) > 0.5
                z[y] = z[involved] if active else 0.0

    fill_columns = fill_copies


@dataclass
class _Coefficients:
    """Every disjunct's rows and every indicator in matrix form, with who owns what."""

    J: sp.csr_matrix       # rows of all disjuncts, disjunct after disjunct
    e0: np.ndarray
    first_row: np.ndarray  # slot (disjunct) i owns rows first_row[i]:first_row[i + 1]
    equality: np.ndarray   # whether each row is an equality
    Jd: sp.csr_matrix      # one row per slot: its indicator
    d0: np.ndarray
    slots: list[list[int]]  # per disjunction, its slots

    def rows_of(self, slot: int) -> slice:
        return slice(self.first_row[slot], self.first_row[slot + 1])

    def indicator(self, slot: int) -> tuple[np.ndarray, np.ndarray, float]:
        """The slot's indicator d = a' z + b as (columns, a, b)."""
        span = slice(self.Jd.indptr[slot], self.Jd.indptr[slot + 1])
        return self.Jd.indices[span].copy(), self.Jd.data[span].copy(), float(self.d0[slot])


def _coefficients(disjunctions: list[Disjunction], z: ca.SX) -> _Coefficients:
    expressions, first_row, equality, indicators, slots = [], [0], [], [], []
    for disjunction in disjunctions:
        slots.append([])
        for disjunct, indicator in zip(disjunction.disjuncts, disjunction.indicators):
            expressions += list(disjunct.inequalities) + list(disjunct.equalities)
            equality += [False] * len(disjunct.inequalities) + [True] * len(disjunct.equalities)
            first_row.append(len(expressions))
            slots[-1].append(len(indicators))
            indicators.append(indicator)
    J, e0 = affine_coefficients(ca.vertcat(*expressions), z)
    Jd, d0 = affine_coefficients(ca.vertcat(*indicators), z)
    return _Coefficients(J.tocsr(), e0, np.array(first_row), np.array(equality), Jd.tocsr(), d0, slots)


def _with_basic_step(disjunctions: list[Disjunction], given: EncodingInput) -> list[Disjunction]:
    """Each disjunct with the dynamics rows of its block's samples added as equalities.

    Only the states that reach a logic actuator's prediction within a block
    are needed (not the heading, say, which feeds nothing): fewer copies,
    the same hull.
    """
    block = max(len(d.samples) for d in disjunctions)
    reaching = states_reaching(given.problem, sorted(given.logic_states), block)
    step_rows = [r for r, i in enumerate(given.dynamics_states) if i in reaching]
    stepped = []
    for disjunction in disjunctions:
        step = [e for k in disjunction.samples for e in ca.vertsplit(given.dynamics[step_rows, k])]
        stepped.append(replace(disjunction, disjuncts=[
            Disjunct(d.mode, d.inequalities, list(d.equalities) + step) for d in disjunction.disjuncts]))
    return stepped


def _copy_rows(rows: SparseRows, co: _Coefficients, slot: int, indicator: tuple, y: np.ndarray,
               position: np.ndarray) -> None:
    """The disjunct's rows on its copy, J_i y_i + e0_i d_i <= 0 (== 0), with d_i = a' z + b."""
    ind_cols, ind_vals, ind_const = indicator
    mine = co.rows_of(slot)
    sub, e0 = co.J[mine].tocoo(), co.e0[mine]
    r_local = np.concatenate([sub.row, np.repeat(np.arange(len(e0)), len(ind_cols))])
    c_all = np.concatenate([y[position[sub.col]], np.tile(ind_cols, len(e0))])
    v_all = np.concatenate([sub.data, np.outer(e0, ind_vals).ravel()])
    rhs = -e0 * ind_const
    rows.add(r_local, c_all, v_all, np.where(co.equality[mine], rhs, -np.inf), rhs)


def _box_rows(rows: SparseRows, indicator: tuple, y: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """lower d_i <= y_i <= upper d_i, with d_i = a' z + b."""
    (ind_cols, ind_vals, ind_const), width = indicator, len(y)
    for bound, sign in ((hi, 1.0), (lo, -1.0)):
        keep = np.flatnonzero(bound != 0.0)  # a zero bound scales no indicator
        r_local = np.concatenate([np.arange(width), np.repeat(keep, len(ind_cols))])
        c_all = np.concatenate([y, np.tile(ind_cols, len(keep))])
        v_all = np.concatenate([np.full(width, sign), -sign * np.outer(bound[keep], ind_vals).ravel()])
        rows.add(r_local, c_all, v_all, np.full(width, -np.inf), sign * bound * ind_const)


def _sum_rows(rows: SparseRows, involved: np.ndarray, copies: list[np.ndarray]) -> None:
    """z_C = sum of the copies."""
    width = len(involved)
    r_local = np.tile(np.arange(width), 1 + len(copies))
    c_all = np.concatenate([involved] + copies)
    v_all = np.concatenate([np.ones(width)] + [-np.ones(width)] * len(copies))
    rows.add(r_local, c_all, v_all, np.zeros(width), np.zeros(width))


def _involved(co: _Coefficients, slots: list[int], given: EncodingInput, name: str) -> np.ndarray:
    """The columns z_C a disjunction's disjuncts involve; each needs finite bounds and no indicator among them."""
    involved = np.unique(co.J[co.first_row[slots[0]]:co.first_row[slots[-1] + 1]].indices)
    # another disjunction's binaries may appear (the previous block's stop, in the margins): they are copied
    if np.any(co.Jd[slots][:, involved].getnnz()):
        raise FlightvalError(f"hull encoding: disjunction {name} constrains its own indicators")
    if not (np.all(np.isfinite(given.lower[involved])) and np.all(np.isfinite(given.upper[involved]))):
        raise FlightvalError(f"hull encoding: disjunction {name} involves a variable without finite bounds")
    return involved


def encode_hull(disjunctions: list[Disjunction], given: EncodingInput) -> HullRows:
    """Convex-hull transformation of ``disjunctions`` (module docstring) within ``given.lower <= z <= given.upper``.

    Every variable of a disjunct needs finite bounds; the indicators may not
    appear in the disjuncts. The copies are new columns of ``given.layout``.
    """
    if given.hull_dynamics and disjunctions:
        disjunctions = _with_basic_step(disjunctions, given)
    co = _coefficients(disjunctions, given.z)
    n = given.z.numel()
    rows, record, y_lower, y_upper = SparseRows(), [], [], []
    for disjunction, slots in zip(disjunctions, co.slots):
        involved = _involved(co, slots, given, disjunction.name)
        position = np.full(n, -1)
        position[involved] = np.arange(len(involved))
        lo_c, hi_c = given.lower[involved], given.upper[involved]
        bookkeeping = []
        for slot, disjunct in zip(slots, disjunction.disjuncts):
            y_lower.append(np.minimum(lo_c, 0.0))
            y_upper.append(np.maximum(hi_c, 0.0))
            y = given.layout.add_columns(f"hull {disjunction.name} {disjunct.mode}", y_lower[-1], y_upper[-1])
            indicator = co.indicator(slot)
            bookkeeping.append((indicator, y))
            _copy_rows(rows, co, slot, indicator, y, position)
            _box_rows(rows, indicator, y, lo_c, hi_c)
        _sum_rows(rows, involved, [y for _, y in bookkeeping])
        record.append((involved, bookkeeping))
    A, row_lower, row_upper = rows.matrix(given.layout.size)
    y_lower, y_upper = np.concatenate(y_lower), np.concatenate(y_upper)
    stats = {"hull_copies": int(y_lower.size), "hull_rows": int(A.shape[0]), "hull_dynamics": given.hull_dynamics}
    return HullRows(A, row_lower, row_upper, stats, y_lower, y_upper, record)


HULL = Encoder("hull", encode_hull, per_sample_bounds=True)
