"""Actuator logic: saturation written as disjunctions, their big-M encoding, and the hybrid simulator.

Per actuator and sample k the discrete model predicts, without saturation,
position p~ = a_p' x_k + b_p' u_k and rate v~ = a_v' x_k + b_v' u_k. The
logic decides the successor (p+, v+). It is stated here as a *disjunction*
(exactly one disjunct holds, each a set of linear constraints); turning a
disjunction into mixed-integer rows is a separate, swappable step: big-M
(:func:`encode_big_m`, every M computed from variable bounds, never guessed)
or the convex hull (:func:`encode_hull`, disaggregated copies in boxes scaled
by the indicator).

``MODES`` names the disjuncts of the paper's Algorithm 1:

========================  ============================  =========================
mode                      condition                     successor
========================  ============================  =========================
free                      (none)                        p+ = p~, v+ = v~
lower_rate                v~ <= v_lb                    v+ = v_lb, p+ = p~
upper_rate                v~ >= v_ub                    v+ = v_ub, p+ = p~
lower_position            p~ <= p_lb and v~ <= 0        p+ = p_lb, v+ = 0
upper_position            p~ >= p_ub and v~ >= 0        p+ = p_ub, v+ = 0
========================  ============================  =========================

Algorithm 1 is not well posed (DESIGN.md): some states admit two of these
successors, some none. :func:`exact_successor` is the rule with exactly one
successor for every state and input, which defines what the discrete
actuator does.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from flightval.errors import FlightvalError

MODES = ("free", "lower_rate", "upper_rate", "lower_position", "upper_position")
#: Transformations of a disjunction into mixed-integer rows (encode_big_m, encode_hull).
ENCODINGS = ("big-m", "hull")


@dataclass(frozen=True)
class Limits:
    """Position (rad) and rate (rad/s) limits of one actuator, in the model's deviation variables."""

    position_min: float
    position_max: float
    rate_min: float
    rate_max: float


@dataclass
class Disjunct:
    """One alternative: every ``inequalities`` expression <= 0 and every ``equalities`` expression == 0."""

    mode: str
    inequalities: list
    equalities: list


@dataclass
class Disjunction:
    """Exactly one of ``disjuncts`` holds; ``indicators[i]`` (affine in binaries) is 1 for the one that does."""

    name: str
    disjuncts: list[Disjunct]
    indicators: list


def algorithm1_disjuncts(p_pred, v_pred, p_next, v_next, limits: Limits) -> list[Disjunct]:
    """The paper's Algorithm 1 for one actuator and sample, in the order of ``MODES``."""
    return [
        Disjunct("free", [], [p_next - p_pred, v_next - v_pred]),
        Disjunct("lower_rate", [v_pred - limits.rate_min], [v_next - limits.rate_min, p_next - p_pred]),
        Disjunct("upper_rate", [limits.rate_max - v_pred], [v_next - limits.rate_max, p_next - p_pred]),
        Disjunct("lower_position", [p_pred - limits.position_min, v_pred],
                 [p_next - limits.position_min, v_next]),
        Disjunct("upper_position", [limits.position_max - p_pred, -v_pred],
                 [p_next - limits.position_max, v_next]),
    ]


#: Separation at the exact rule's strict inequalities (rad, rad/s): a point within
#: EPSILON of a strict boundary belongs to no region (a dead end 1e-6 thick),
#: which keeps every region closed, so a MILP can state it, and keeps the
#: regions apart, so no state has two successors. It must stand well above the
#: solver's feasibility tolerances (flightval.solve.FEASIBILITY_TOLERANCE,
#: times the largest M for a relaxed binary), or the solver steps across it:
#: a surface resting on its stop predicts p~ = p_ub exactly.
EPSILON = 1e-6


def exact_disjunctions(p_pred, v_pred, p_next, v_next, q, w, limits: Limits, eps: float = EPSILON):
    """The exact discrete actuator rule as three disjunctions: (position clip, rate clip, stop).

    ``q`` and ``w`` are auxiliary variables, q = clip(p~, p_lb, p_ub) and
    w = clip(v~, v_lb, v_ub):

    position_clip: inside  p_lb <= p~ <= p_ub      q = p~
                   below   p~ <= p_lb              q = p_lb
                   above   p~ >= p_ub              q = p_ub
    rate_clip:     mid     v_lb <= v~ <= v_ub      w = v~
                   low     v~ <= v_lb              w = v_lb
                   high    v~ >= v_ub              w = v_ub
    stop:          core        p_lb+eps <= p~ <= p_ub-eps   p+ = q,    v+ = w
                   rising      v~ >= eps, p~ <= p_ub-eps    p+ = q,    v+ = w
                   falling     v~ <= -eps, p~ >= p_lb+eps   p+ = q,    v+ = w
                   lower_stop  p~ <= p_lb, v~ <= 0          p+ = p_lb, v+ = 0
                   upper_stop  p~ >= p_ub, v~ >= 0          p+ = p_ub, v+ = 0

    core, rising and falling together are the rule's "else" branch (not in a
    stop) up to eps; where they overlap they share their successor, and where
    clip cases touch they agree, so every state has one successor, and the
    stops lie eps away from every other region. ``rising`` is what lets a
    surface leave its lower stop (p~ = p_lb, v~ > 0) and slew for a whole
    block of samples in one mode. Each group's complement mode comes first.
    """
    lo, hi, vlo, vhi = limits.position_min, limits.position_max, limits.rate_min, limits.rate_max
    position_clip = [
        Disjunct("inside", [lo - p_pred, p_pred - hi], [q - p_pred]),
        Disjunct("below", [p_pred - lo], [q - lo]),
        Disjunct("above", [hi - p_pred], [q - hi]),
        Disjunct("unused", [], []),
    ]
    rate_clip = [
        Disjunct("mid", [vlo - v_pred, v_pred - vhi], [w - v_pred]),
        Disjunct("low", [v_pred - vlo], [w - vlo]),
        Disjunct("high", [vhi - v_pred], [w - vhi]),
        Disjunct("unused", [], []),
    ]
    moving = [p_next - q, v_next - w]
    stop = [
        Disjunct("core", [lo + eps - p_pred, p_pred - (hi - eps)], moving),
        Disjunct("rising", [eps - v_pred, p_pred - (hi - eps)], moving),
        Disjunct("falling", [v_pred + eps, lo + eps - p_pred], moving),
        Disjunct("lower_stop", [p_pred - lo, v_pred], [p_next - lo, v_next]),
        Disjunct("upper_stop", [hi - p_pred, -v_pred], [p_next - hi, v_next]),
    ]
    return position_clip, rate_clip, stop


def _holds(inequalities, tolerance: float) -> bool:
    return all(float(e) <= tolerance for e in inequalities)


@dataclass(frozen=True)
class Logic:
    """A way of stating an actuator's saturation as disjunctions (the encoding comes later).

    ``groups`` names each disjunction and its modes; a group's first mode is
    the complement of the others (no binary of its own). ``aux`` names the
    auxiliary variables per sample (``position_clip`` q, ``rate_clip`` w).
    """

    name: str
    groups: tuple[tuple[str, tuple[str, ...]], ...]
    aux: tuple[str, ...]
    #: ((group, mode), (other group, its modes)): the mode may be taken only with one of those
    only_with: tuple = ()

    def disjunctions(self, p_pred, v_pred, p_next, v_next, aux: dict, limits: Limits) -> list[list[Disjunct]]:
        """One list of disjuncts per group, in the order of ``groups``."""
        if self.name == "algorithm1":
            return [algorithm1_disjuncts(p_pred, v_pred, p_next, v_next, limits)]
        return list(exact_disjunctions(p_pred, v_pred, p_next, v_next, aux["position_clip"], aux["rate_clip"],
                                       limits))

    def valid_modes(self, p_pred: float, v_pred: float, limits: Limits, tolerance: float = 1e-9) -> dict[str, list[str]]:
        """Per group, the modes whose conditions hold at (p~, v~) and whose successor is the exact rule's."""
        p_exact, v_exact, _ = exact_successor(p_pred, v_pred, limits)
        aux = {"position_clip": min(max(p_pred, limits.position_min), limits.position_max),
               "rate_clip": min(max(v_pred, limits.rate_min), limits.rate_max)}
        valid = {}
        for (group, _), disjuncts in zip(self.groups, self.disjunctions(p_pred, v_pred, p_exact, v_exact, aux,
                                                                        limits)):
            valid[group] = [d.mode for d in disjuncts if _holds(d.inequalities, tolerance)
                            and all(abs(float(e)) <= 1e-9 for e in d.equalities)]
        for (group, mode), (other, allowed) in self.only_with:
            if mode in valid[group] and not set(valid[other]) & set(allowed):
                valid[group].remove(mode)
        return valid

    def successor(self, modes: dict[str, str], p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float]:
        """(p+, v+) in the given modes."""
        if self.name == "algorithm1":
            return mode_successor(modes["mode"], p_pred, v_pred, limits)
        if modes["stop"] == "lower_stop":
            return limits.position_min, 0.0
        if modes["stop"] == "upper_stop":
            return limits.position_max, 0.0
        q = {"inside": p_pred, "below": limits.position_min, "above": limits.position_max}[modes["position_clip"]]
        w = {"mid": v_pred, "low": limits.rate_min, "high": limits.rate_max}[modes["rate_clip"]]
        return q, w


ALGORITHM1 = Logic("algorithm1", (("mode", MODES),), aux=())
EXACT = Logic("exact", (("position_clip", ("inside", "below", "above", "unused")),
                        ("rate_clip", ("mid", "low", "high", "unused")),
                        ("stop", ("core", "rising", "falling", "lower_stop", "upper_stop"))),
              aux=("position_clip", "rate_clip"),
              only_with=((("position_clip", "unused"), ("stop", ("lower_stop", "upper_stop"))),
                         (("rate_clip", "unused"), ("stop", ("lower_stop", "upper_stop")))))


@dataclass
class EncodedRows:
    """Rows ``g <= 0`` of an encoding, with the M of each row (for reporting and tests)."""

    g: ca.SX
    big_m: np.ndarray
    rows_dropped: int


def affine_coefficients(expressions: ca.SX, z: ca.SX) -> tuple[sp.csr_matrix, np.ndarray]:
    """Sparse J and offset e0 with ``expressions == J z + e0`` (the expressions must be affine in z)."""
    jac = ca.jacobian(expressions, z)
    f = ca.Function("affine", [z], [jac, expressions])
    J_dm, e0_dm = f(np.zeros(z.numel()))
    J = sp.csc_matrix(J_dm.sparse()) if hasattr(J_dm, "sparse") else sp.csc_matrix(np.array(J_dm))
    return sp.csr_matrix(J), np.array(e0_dm).ravel()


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


def encode_big_m(disjunctions: list[Disjunction], z: ca.SX, lower: np.ndarray, upper: np.ndarray,
                 m_scale: float = 1.0) -> EncodedRows:
    """Big-M transformation of ``disjunctions`` into rows ``g(z) <= 0``.

    For a disjunct with indicator d and constraint e(z) <= 0 the row is
    e(z) - M (1 - d) <= 0 with M = max e(z) over the variable box
    ``lower <= z <= upper`` (the paper's LP over the admissible set of the
    row's variables; over a box its optimum is the interval bound computed
    here). An equality e = 0 gives the two rows e <= 0 and -e <= 0. Rows
    whose M is not positive hold everywhere in the box and are dropped.

    Parameters
    ----------
    disjunctions : list of Disjunction
    z : casadi.SX
        All decision variables; ``lower``/``upper`` are their bounds.
    m_scale : float
        Multiplies every M (for tests: a valid M stays valid when larger).
    """
    expressions, indicators = [], []
    for disjunction in disjunctions:
        for disjunct, indicator in zip(disjunction.disjuncts, disjunction.indicators):
            for e in disjunct.inequalities:
                expressions.append(e)
                indicators.append(indicator)
            for e in disjunct.equalities:
                expressions += [e, -e]
                indicators += [indicator, indicator]
    if not expressions:
        return EncodedRows(ca.SX(0, 1), np.zeros(0), 0)
    E = ca.vertcat(*expressions)
    J, e0 = affine_coefficients(E, z)
    big_m = np.maximum(interval_max(J, e0, lower, upper), 0.0) * m_scale
    keep = np.flatnonzero(big_m > 0.0)
    indicator_vec = ca.vertcat(*indicators)
    rows = E[keep.tolist()] - ca.DM(big_m[keep]) * (1 - indicator_vec[keep.tolist()])
    return EncodedRows(rows, big_m[keep], len(expressions) - len(keep))


@dataclass
class HullRows:
    """Rows of a hull encoding over ``[z, y]``, where y are the disaggregated copies it adds.

    ``row_lower <= A [z; y] <= row_upper``; ``col_lower``/``col_upper`` bound y.
    """

    A: sp.csr_matrix
    row_lower: np.ndarray
    row_upper: np.ndarray
    col_lower: np.ndarray
    col_upper: np.ndarray
    copies: list  # per disjunction: (columns z_C, [(indicator as (columns, values, constant), y indices)])

    def fill_copies(self, z: np.ndarray) -> None:
        """Set the copies in ``z`` (the full [z, y] vector) from z and the binaries: y = z_C for the
        disjunct whose indicator is 1, 0 for the others (a MIP start must give every column)."""
        for involved, per_disjunct in self.copies:
            for (cols, values, constant), y in per_disjunct:
                active = float(values @ z[cols] + constant) > 0.5
                z[y] = z[involved] if active else 0.0


def encode_hull(disjunctions: list[Disjunction], z: ca.SX, lower: np.ndarray, upper: np.ndarray) -> HullRows:
    """Convex-hull (Balas, disaggregated) transformation of ``disjunctions``.

    For a disjunction over the variables z_C (every variable its disjuncts
    involve), each disjunct i gets a copy y_i of z_C with

        z_C = sum_i y_i,   J_i y_i + e0_i d_i <= 0 (== 0 for equalities),
        lower_C d_i <= y_i <= upper_C d_i,

    d_i its indicator (affine in binaries). With the binaries integral this is
    the disjunction; relaxed, it is the convex hull of the disjuncts within the
    box ``lower <= z <= upper``, the tightest a linear relaxation of one
    disjunction can be. It costs a copy of z_C per disjunct. Every variable of
    a disjunct needs finite bounds; the indicators may not appear in the
    disjuncts.
    """
    n = z.numel()
    expressions, owner, kinds, indicators = [], [], [], []
    for j, disjunction in enumerate(disjunctions):
        for i, (disjunct, indicator) in enumerate(zip(disjunction.disjuncts, disjunction.indicators)):
            expressions += list(disjunct.inequalities) + list(disjunct.equalities)
            owner += [len(indicators)] * (len(disjunct.inequalities) + len(disjunct.equalities))
            kinds += [0] * len(disjunct.inequalities) + [1] * len(disjunct.equalities)
            indicators.append((j, indicator))
    J, e0 = affine_coefficients(ca.vertcat(*expressions), z)
    Jd, d0 = affine_coefficients(ca.vertcat(*[ind for _, ind in indicators]), z)
    owner, kinds = np.array(owner), np.array(kinds)
    J = J.tocsr()
    rows, cols, vals, row_lo, row_hi = [], [], [], [], []
    y_lower, y_upper = [], []
    row_count, y_count = 0, 0
    record = []

    def add(r, c, v, lo, hi):
        nonlocal row_count
        rows.append(np.asarray(r) + row_count)
        cols.append(np.asarray(c))
        vals.append(np.asarray(v, dtype=float))
        row_lo.append(lo)
        row_hi.append(hi)
        row_count += len(lo)

    by_disjunction: dict[int, list[int]] = {}
    for slot, (j, _) in enumerate(indicators):
        by_disjunction.setdefault(j, []).append(slot)
    for j, slots in by_disjunction.items():
        own_rows = np.flatnonzero(np.isin(owner, slots))
        involved = np.unique(J[own_rows].indices)
        if np.any(Jd[:, involved].getnnz()):
            raise FlightvalError(f"hull encoding: disjunction {disjunctions[j].name} constrains its own indicators")
        if not (np.all(np.isfinite(lower[involved])) and np.all(np.isfinite(upper[involved]))):
            raise FlightvalError(f"hull encoding: disjunction {disjunctions[j].name} involves a variable "
                                 "without finite bounds")
        position = np.full(n, -1)
        position[involved] = np.arange(len(involved))
        width = len(involved)
        lo_c, hi_c = lower[involved], upper[involved]
        bookkeeping = []
        for slot in slots:
            y = n + y_count + np.arange(width)
            y_count += width
            y_lower.append(np.minimum(lo_c, 0.0))
            y_upper.append(np.maximum(hi_c, 0.0))
            ind = Jd[slot]
            ind_cols, ind_vals, ind_const = ind.indices, ind.data, d0[slot]
            bookkeeping.append(((ind_cols.copy(), ind_vals.copy(), float(ind_const)), y))
            # J_i y_i + e0_i (a' z + b) <= 0 (== 0)
            mine = np.flatnonzero(owner == slot)
            sub = J[mine].tocoo()
            r_local = np.concatenate([sub.row, np.repeat(np.arange(len(mine)), len(ind_cols))])
            c_all = np.concatenate([y[position[sub.col]], np.tile(ind_cols, len(mine))])
            v_all = np.concatenate([sub.data, np.outer(e0[mine], ind_vals).ravel()])
            rhs = -e0[mine] * ind_const
            add(r_local, c_all, v_all, np.where(kinds[mine] == 1, rhs, -np.inf), rhs)
            # lower d <= y <= upper d, with d = a' z + b
            for bound, sign in ((hi_c, 1.0), (lo_c, -1.0)):
                keep = np.flatnonzero(bound != 0.0)  # a zero bound scales no indicator
                r_local = np.concatenate([np.arange(width), np.repeat(keep, len(ind_cols))])
                c_all = np.concatenate([y, np.tile(ind_cols, len(keep))])
                v_all = np.concatenate([np.full(width, sign), -sign * np.outer(bound[keep], ind_vals).ravel()])
                add(r_local, c_all, v_all, np.full(width, -np.inf), sign * bound * ind_const)
        # z_C = sum of the copies
        copies = [y for _, y in bookkeeping]
        r_local = np.tile(np.arange(width), 1 + len(copies))
        c_all = np.concatenate([involved] + copies)
        v_all = np.concatenate([np.ones(width)] + [-np.ones(width)] * len(copies))
        add(r_local, c_all, v_all, np.zeros(width), np.zeros(width))
        record.append((involved, bookkeeping))
    A = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(row_count, n + y_count))
    return HullRows(A, np.concatenate(row_lo), np.concatenate(row_hi),
                    np.concatenate(y_lower), np.concatenate(y_upper), record)


# --- the discrete actuator ---------------------------------------------------

def exact_successor(p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float, str]:
    """The exact discrete actuator rule of DESIGN.md: one successor for every state and input.

    Returns (p+, v+, mode).
    """
    if p_pred <= limits.position_min and v_pred <= 0.0:
        return limits.position_min, 0.0, "lower_position"
    if p_pred >= limits.position_max and v_pred >= 0.0:
        return limits.position_max, 0.0, "upper_position"
    v_next = min(max(v_pred, limits.rate_min), limits.rate_max)
    p_next = min(max(p_pred, limits.position_min), limits.position_max)
    mode = "lower_rate" if v_pred < limits.rate_min else "upper_rate" if v_pred > limits.rate_max else "free"
    return p_next, v_next, mode


def mode_successor(mode: str, p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float]:
    """Successor (p+, v+) of Algorithm 1 in ``mode``."""
    return {
        "free": (p_pred, v_pred),
        "lower_rate": (p_pred, limits.rate_min),
        "upper_rate": (p_pred, limits.rate_max),
        "lower_position": (limits.position_min, 0.0),
        "upper_position": (limits.position_max, 0.0),
    }[mode]


def mode_condition_violation(mode: str, p_pred: float, v_pred: float, limits: Limits) -> float:
    """How far (p~, v~) is from satisfying ``mode``'s condition in Algorithm 1 (0 when it holds)."""
    if mode == "lower_rate":
        return max(v_pred - limits.rate_min, 0.0)
    if mode == "upper_rate":
        return max(limits.rate_max - v_pred, 0.0)
    if mode == "lower_position":
        return max(p_pred - limits.position_min, v_pred, 0.0)
    if mode == "upper_position":
        return max(limits.position_max - p_pred, -v_pred, 0.0)
    return 0.0


@dataclass(frozen=True)
class SimulatedActuator:
    """Where an actuator sits in the state vector, and its limits."""

    name: str
    position_index: int
    rate_index: int
    limits: Limits


def simulate(A: np.ndarray, B: np.ndarray, x0: np.ndarray, inputs: np.ndarray,
             actuators: list[SimulatedActuator], modes: dict | None = None, logic: Logic | None = None,
             offset: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, list[str]]]:
    """Simulate x+ = A x + B u (+ offset) with saturating actuators.

    Each actuator's (p+, v+) replaces the linear prediction: by the exact rule
    when ``modes`` is None (the hybrid simulator), else by ``logic``'s
    successor in the given modes (``modes[actuator][group][k]``), a replay of
    a MILP's mode sequence.

    Returns the states (N+1 x n) and the exact rule's mode of every actuator at every sample.
    """
    N = inputs.shape[0]
    X = np.empty((N + 1, len(x0)))
    X[0] = x0
    taken = {a.name: [] for a in actuators}
    for k in range(N):
        x = A @ X[k] + B @ inputs[k]
        if offset is not None:
            x = x + offset
        for a in actuators:
            p_pred, v_pred = x[a.position_index], x[a.rate_index]
            p_next, v_next, mode = exact_successor(p_pred, v_pred, a.limits)
            if modes is not None:
                given = {group: per_sample[k] for group, per_sample in modes[a.name].items()}
                p_next, v_next = logic.successor(given, p_pred, v_pred, a.limits)
            x[a.position_index], x[a.rate_index] = p_next, v_next
            taken[a.name].append(mode)
        X[k + 1] = x
    return X, taken
