"""Big-M: each disjunct's row e(z) <= 0 with indicator d becomes e(z) - M (1 - d) <= 0, M from bounds.

docs/design.md, "Big-M from bounds, and the hull": M is the maximum of e over
the box of all variables, computed row by row (:func:`interval_max`), the
paper's LP for each M with the box as admissible set: never guessed, never
larger than the box requires.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.sparse as sp

from flightval.actuator_logic import Disjunction
from flightval.errors import FlightvalError
from flightval.transcription.encoding import EncodedRows, Encoder, EncodingInput
from flightval.transcription.rows import affine_coefficients


def interval_max(J: sp.csr_matrix, e0: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """max of each row of J z + e0 over the box lower <= z <= upper (exact: an LP over a box).

    Raises FlightvalError if a row involves a variable with no finite bound
    in the direction that matters.
    """
    positive, negative = J.maximum(0), J.minimum(0)
    with np.errstate(invalid="ignore"):
        upper_use = np.where(np.isfinite(upper), upper, np.inf)
        lower_use = np.where(np.isfinite(lower), lower, -np.inf)
        pos = positive.multiply(upper_use[None, :]).tocsr() if positive.nnz else positive
        neg = negative.multiply(lower_use[None, :]).tocsr() if negative.nnz else negative
    total = np.asarray(pos.sum(axis=1)).ravel() + np.asarray(neg.sum(axis=1)).ravel() + e0
    if not np.all(np.isfinite(total)):
        raise FlightvalError("a big-M row involves a variable without a finite bound; "
                             "bounds of every state in a logic row are needed")
    return total


def _rows_and_indicators(disjunctions: list[Disjunction]) -> tuple[list, list, list[int]]:
    """Every row e <= 0 of every disjunct (an equality as e and -e), the indicators, and each row's indicator."""
    expressions, indicators, owner = [], [], []
    for disjunction in disjunctions:
        for disjunct, indicator in zip(disjunction.disjuncts, disjunction.indicators):
            expressions += list(disjunct.inequalities)
            for e in disjunct.equalities:
                expressions += [e, -e]
            owner += [len(indicators)] * (len(disjunct.inequalities) + 2 * len(disjunct.equalities))
            indicators.append(indicator)
    return expressions, indicators, owner


def encode_big_m(disjunctions: list[Disjunction], given: EncodingInput) -> EncodedRows:
    """Big-M transformation of ``disjunctions`` into rows over the box ``given.lower <= z <= given.upper``.

    For a disjunct with indicator d (affine in the binaries) and row e(z) <=
    0 the row is e(z) - M (1 - d) <= 0 with M = max e over the box, times
    ``given.m_scale``; an equality e = 0 gives e <= 0 and -e <= 0. Rows
    whose M is not positive hold everywhere in the box and are dropped.
    ``stats`` report the rows kept and dropped and the smallest and largest M.
    """
    columns = given.layout.size
    expressions, indicators, owner = _rows_and_indicators(disjunctions)
    if not expressions:
        return EncodedRows(sp.csr_matrix((0, columns)), np.zeros(0), np.zeros(0),
                           {"big_m_rows": 0, "big_m_rows_dropped": 0, "big_m_min": 0.0, "big_m_max": 0.0})
    J, e0 = affine_coefficients(ca.vertcat(*expressions), given.z)
    big_m = np.maximum(interval_max(J, e0, given.lower, given.upper), 0.0) * given.m_scale
    keep = np.flatnonzero(big_m > 0.0)
    M = big_m[keep]
    Jd, d0 = affine_coefficients(ca.vertcat(*indicators), given.z)
    which = np.asarray(owner)[keep]
    # e(z) - M (1 - d(z)) <= 0 with e = J z + e0 and d = Jd z + d0
    A = (J[keep] + sp.diags(M) @ Jd[which]).tocsr()
    A.resize(len(keep), columns)
    stats = {"big_m_rows": int(len(keep)), "big_m_rows_dropped": int(len(expressions) - len(keep)),
             "big_m_min": float(M.min()) if M.size else 0.0, "big_m_max": float(M.max()) if M.size else 0.0}
    return EncodedRows(A, np.full(len(keep), -np.inf), -(e0[keep] - M * (1 - d0[which])), stats)


BIG_M = Encoder("big-m", encode_big_m, per_sample_bounds=False)
