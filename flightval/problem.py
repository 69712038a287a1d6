"""Problem building: the optimal control problem, stated once, transcribed per formulation.

:class:`OptimalControlProblem` is the statement (rockit's style): a discrete
linear model, horizon, one free control with its bounds, fixed inputs,
terminal conditions, a Mayer objective and the saturating actuators. It knows
nothing of solvers. :func:`transcribe` turns it into a mixed-integer linear
program in matrix form for one formulation:

- ``constraints``: actuator positions and rates bounded as state
  constraints at every sample (the textbook OCP, an LP);
- ``mld-paper``: actuators with ``saturation = "mld"`` follow the paper's
  Algorithm 1 (four binaries per actuator, held over blocks of samples),
  big-M encoded (:mod:`flightval.actuator_logic`), physical bounds on every
  actuator state.

All variables are deviations from the trim, in SI units; the objective is
scaled to degrees so that solver logs read in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np
import scipy.sparse as sp

from flightval.actuator_logic import (ENCODINGS, Disjunct, Disjunction, HullRows, Limits, Logic,
                                      SimulatedActuator, affine_coefficients, encode_big_m, encode_hull)
from flightval.errors import FlightvalError
from flightval.formulations import formulation as find_formulation
from flightval.linearize import LinearModel
from flightval.units import RAD_TO_DEG


@dataclass(frozen=True)
class ActuatorSpec:
    """A saturating actuator of the problem: its states, limits (deviations) and saturation model."""

    name: str
    position_state: str
    rate_state: str
    limits: Limits
    saturation: str  # "mld" (logic) or "constraints" (must never saturate)


@dataclass(frozen=True)
class OptimalControlProblem:
    """min (or max) of one state at the final sample over a command sequence (deviations, SI).

    ``model`` is discrete (``model.dt_s`` set); ``control`` names its one free
    input, bounded by ``control_bounds``; ``fixed_inputs`` holds the others.
    ``terminal`` maps state names to their final values. The initial state is
    the trim (zero deviation), an equilibrium.
    """

    model: LinearModel
    samples: int
    block_samples: int
    control: str
    control_bounds: tuple[float, float]
    fixed_inputs: dict[str, float]
    terminal: dict[str, float]
    objective_state: str
    objective_sense: str  # "minimize" or "maximize"
    actuators: tuple[ActuatorSpec, ...]
    trim_offsets: dict[str, float] = field(default_factory=dict)
    initial_state: dict[str, float] = field(default_factory=dict)  # deviations; the trim (zero) otherwise

    def initial_vector(self) -> np.ndarray:
        """The initial state x_0 (deviations)."""
        x0 = np.zeros(len(self.model.states))
        for name, value in self.initial_state.items():
            x0[self.model.state_index(name)] = value
        return x0

    def __post_init__(self):
        if self.model.dt_s is None:
            raise FlightvalError("the optimal control problem needs a discrete model")
        if self.samples % self.block_samples:
            raise FlightvalError(f"samples ({self.samples}) must be a multiple of the block length "
                                 f"({self.block_samples})")

    @property
    def dt_s(self) -> float:
        return float(self.model.dt_s)

    @property
    def blocks(self) -> int:
        return self.samples // self.block_samples

    def simulated_actuators(self) -> list[SimulatedActuator]:
        """Every actuator with its state indices, for :func:`flightval.actuator_logic.simulate`."""
        return [SimulatedActuator(a.name, self.model.state_index(a.position_state),
                                  self.model.state_index(a.rate_state), a.limits) for a in self.actuators]

    def input_sequence(self, control: np.ndarray) -> np.ndarray:
        """All model inputs over the horizon (N x m) for a sequence of the free control."""
        u = np.zeros((self.samples, len(self.model.inputs)))
        for name, value in self.fixed_inputs.items():
            u[:, self.model.input_index(name)] = value
        u[:, self.model.input_index(self.control)] = control
        return u


def state_bounds(problem: OptimalControlProblem, per_sample: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of every state at every sample, valid for every admissible trajectory.

    Actuator states lie in their physical boxes. Every other state follows
    the linear dynamics driven by the actuator states and the control, both
    in boxes, from the trim; its bound at sample k is the exact optimum of
    the LP "max (min) x_k over the dynamics", which for boxed inputs is the
    impulse response's absolute sum weighted by the input radii. With
    ``per_sample`` False every sample gets the envelope over the horizon (the
    paper's one bound per state).

    Returns lower and upper, each (N+1) x n.
    """
    model, N = problem.model, problem.samples
    n = len(model.states)
    act = [i for a in problem.simulated_actuators() for i in (a.position_index, a.rate_index)]
    free = [i for i in range(n) if i not in act]
    box_lo = np.array([lim for a in problem.actuators for lim in (a.limits.position_min, a.limits.rate_min)])
    box_hi = np.array([lim for a in problem.actuators for lim in (a.limits.position_max, a.limits.rate_max)])
    u_lo, u_hi = problem.control_bounds
    ju = model.input_index(problem.control)
    A, B = model.A, model.B
    A_ff, G = A[np.ix_(free, free)], np.hstack([A[np.ix_(free, act)], B[free][:, [ju]]])
    u_fixed = problem.input_sequence(np.zeros(N))[0]
    constant = B[free] @ u_fixed
    w_center = np.concatenate([(box_lo + box_hi) / 2, [(u_lo + u_hi) / 2]])
    w_radius = np.concatenate([(box_hi - box_lo) / 2, [(u_hi - u_lo) / 2]])
    # at k = 0 the state is known exactly; only the control is free
    x0 = problem.initial_vector()
    w0_center = np.concatenate([x0[act], [(u_lo + u_hi) / 2]])
    w0_radius = np.concatenate([np.zeros(len(act)), [(u_hi - u_lo) / 2]])
    lower, upper = np.tile(x0, (N + 1, 1)), np.tile(x0, (N + 1, 1))
    lower[1:, act], upper[1:, act] = box_lo, box_hi
    center = x0[free].copy()
    radius_tail = np.zeros(len(free))  # sum over m <= k-2 of |A_ff^m G| w_radius
    powers = [G]                      # powers[m] = A_ff^m G
    for k in range(1, N + 1):
        # x_k = A_ff^k x_0 + A_ff^(k-1) G w_0 + sum_{m=0}^{k-2} A_ff^m G w_(k-1-m) + constants
        center = A_ff @ center + (G @ (w0_center if k == 1 else w_center)) + constant
        radius = np.abs(powers[k - 1]) @ w0_radius + radius_tail
        lower[k, free], upper[k, free] = center - radius, center + radius
        radius_tail = radius_tail + np.abs(powers[k - 1]) @ w_radius
        powers.append(A_ff @ powers[-1])
    if not per_sample:
        lower[1:, free] = lower[1:, free].min(axis=0)
        upper[1:, free] = upper[1:, free].max(axis=0)
    return lower, upper


@dataclass
class Transcription:
    """A problem in matrix form: min c'z + offset s.t. row_lower <= A z <= row_upper, col bounds, integrality.

    ``z`` stacks the states of every sample (column by column), the control
    of every sample, then per logic actuator its binaries (per group, mode and
    block) and, for the exact logic, its clipped predicted position q and rate
    w per sample; with the hull encoding, its disaggregated copies follow.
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
    hull: HullRows | None  # the hull encoding's copies (appended after the variables above)
    stats: dict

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
        model = self.problem.model
        inputs = self.problem.input_sequence(U)
        for a in self.problem.simulated_actuators():
            for aux, idx in self.aux_index.get(a.name, {}).items():
                row, lo, hi = _aux_source(a, aux)
                z[idx] = np.clip(X[:-1] @ model.A[row] + inputs @ model.B[row], lo, hi)
        if self.hull is not None:
            self.hull.fill_copies(z)
        return z


def transcribe(problem: OptimalControlProblem, formulation: str, *, m_scale: float = 1.0,
               per_sample_bounds: bool | None = None, valid_inequalities: bool = False,
               encoding: str = "big-m", hull_dynamics: bool = False) -> Transcription:
    """Transcribe ``problem`` for ``formulation`` (see module docstring).

    Parameters
    ----------
    m_scale : float
        Multiplies every big-M (validity tests).
    per_sample_bounds : bool, optional
        M (or hull boxes) from bounds per sample instead of one bound per
        state over the horizon. Default: per sample for mld-exact and for the
        hull, one bound for mld-paper with big-M (the paper's). With one bound, HiGHS 1.16 was seen to declare a
        feasible fixed-command instance of mld-exact infeasible.
    valid_inequalities : bool
        Add |p(k+1) - p(k)| <= c max|v| for each logic actuator whose
        predicted position is p + c v (forward Euler, c = dt): every mode of
        both logics moves the position by at most the predicted step, so the
        rows cut nothing feasible, but they cut the relaxation, in which a
        fractional binary lets p+ jump anywhere.
    encoding : str
        How each disjunction becomes rows: ``"big-m"`` or ``"hull"``
        (:func:`flightval.actuator_logic.encode_hull`). A disjunction is one
        actuator's group over one block of samples (the binaries' unit).
    hull_dynamics : bool
        With the hull: intersect every disjunct with the dynamics of the
        block's samples before taking the hull (a "basic step"), so each
        copy is a trajectory of the model, scaled by its indicator, rather
        than free points that only satisfy the logic rows. Tighter, but its
        LP took about 90 s by interior point on fault-logic-only (README),
        so it is off unless asked for.
    """
    if encoding not in ENCODINGS:
        raise FlightvalError(f"unknown encoding '{encoding}' (known: {', '.join(ENCODINGS)})")
    formulation = find_formulation(formulation).name
    model, N, L = problem.model, problem.samples, problem.block_samples
    n = len(model.states)
    logic_kind = find_formulation(formulation).logic
    if per_sample_bounds is None:
        per_sample_bounds = formulation == "mld-exact" or encoding == "hull"
    logic = [a for a in problem.simulated_actuators()
             if logic_kind is not None and _saturation(problem, a.name) == "mld"]
    X = ca.SX.sym("x", n, N + 1)
    U = ca.SX.sym("u", 1, N)
    parts = [ca.vec(X), ca.vec(U)]
    x_index = np.arange(n * (N + 1)).reshape(N + 1, n)
    u_index = n * (N + 1) + np.arange(N)
    start = n * (N + 1) + N
    D, AUX, d_index, aux_index = {}, {}, {}, {}
    for a in logic:
        D[a.name], d_index[a.name] = {}, {}
        for group, mode_names in logic_kind.groups:
            count = len(mode_names) - 1
            D[a.name][group] = ca.SX.sym(f"d_{a.name}_{group}", count, problem.blocks)
            parts.append(ca.vec(D[a.name][group].T))
            # vec(D.T) is column-major: all blocks of one mode, then the next mode
            d_index[a.name][group] = start + np.arange(problem.blocks * count).reshape(count, problem.blocks).T
            start += problem.blocks * count
        AUX[a.name], aux_index[a.name] = {}, {}
        for aux in logic_kind.aux:
            AUX[a.name][aux] = ca.SX.sym(f"{aux}_{a.name}", 1, N)
            parts.append(ca.vec(AUX[a.name][aux]))
            aux_index[a.name][aux] = start + np.arange(N)
            start += N
    z = ca.vertcat(*parts)
    nz = z.numel()

    ju = model.input_index(problem.control)
    u_fixed = problem.input_sequence(np.zeros(N))[0]
    u_fixed[ju] = 0.0
    B_u = ca.DM(model.B[:, [ju]])
    predicted = ca.DM(model.A) @ X[:, :N] + B_u @ U + ca.repmat(ca.DM(model.B @ u_fixed), 1, N)

    logic_rows = {i for a in logic for i in (a.position_index, a.rate_index)}
    linear_rows = [i for i in range(n) if i not in logic_rows]
    g_parts, lbg, ubg = [], [], []
    dyn = X[linear_rows, 1:] - predicted[linear_rows, :]
    g_parts.append(ca.vec(dyn))
    lbg.append(np.zeros(dyn.numel()))
    ubg.append(np.zeros(dyn.numel()))

    col_lower, col_upper = np.full(nz, -np.inf), np.full(nz, np.inf)
    x0 = problem.initial_vector()
    col_lower[x_index[0]] = col_upper[x_index[0]] = x0
    for a in problem.simulated_actuators():
        col_lower[x_index[1:, a.position_index]] = a.limits.position_min
        col_upper[x_index[1:, a.position_index]] = a.limits.position_max
        col_lower[x_index[1:, a.rate_index]] = a.limits.rate_min
        col_upper[x_index[1:, a.rate_index]] = a.limits.rate_max
        for aux, idx in aux_index.get(a.name, {}).items():
            _, col_lower[idx], col_upper[idx] = _aux_source(a, aux)
    col_lower[u_index], col_upper[u_index] = problem.control_bounds
    for state, value in problem.terminal.items():
        i = x_index[N, model.state_index(state)]
        col_lower[i] = col_upper[i] = value
    integer = np.zeros(nz, dtype=bool)
    stats = {"formulation": formulation, "samples": N, "states": n,
             "logic_actuators": [a.name for a in logic], "logic": logic_kind.name if logic else None}

    if logic:
        for a in logic:
            for idx in d_index[a.name].values():
                integer[idx.ravel()] = True
                col_lower[idx.ravel()], col_upper[idx.ravel()] = 0.0, 1.0
        lo, hi = state_bounds(problem, per_sample=per_sample_bounds)
        box_lower, box_upper = col_lower.copy(), col_upper.copy()
        unbounded = ~np.isfinite(box_lower[x_index]) | ~np.isfinite(box_upper[x_index])
        box_lower[x_index[unbounded]] = lo[unbounded]
        box_upper[x_index[unbounded]] = hi[unbounded]
        disjunctions = []
        # the basic step needs only the states that reach a logic actuator's prediction within a block
        # (not the heading, say, which feeds nothing); fewer copies, same hull
        reaching = _states_reaching(model.A, sorted(logic_rows), L)
        step_rows = [r for r, i in enumerate(linear_rows) if i in reaching]
        for a in logic:
            per_sample = []
            for k in range(N):
                aux = {name: var[k] for name, var in AUX[a.name].items()}
                per_sample.append(logic_kind.disjunctions(
                    predicted[a.position_index, k], predicted[a.rate_index, k],
                    X[a.position_index, k + 1], X[a.rate_index, k + 1], aux, a.limits))
            for g_i, (group, _) in enumerate(logic_kind.groups):
                for b in range(problem.blocks):
                    samples = range(b * L, (b + 1) * L)
                    # one mode over the block: each disjunct holds at every sample of it
                    basic_step = [dyn[step_rows, k] for k in samples] if encoding == "hull" and hull_dynamics else []
                    disjuncts = [Disjunct(first.mode,
                                          [e for k in samples for e in per_sample[k][g_i][i].inequalities],
                                          [e for k in samples for e in per_sample[k][g_i][i].equalities]
                                          + [e for column in basic_step for e in ca.vertsplit(column)])
                                 for i, first in enumerate(per_sample[b * L][g_i])]
                    d = D[a.name][group][:, b]
                    indicators = [1 - ca.sum1(d)] + [d[j] for j in range(d.numel())]
                    disjunctions.append(Disjunction(f"{a.name}.{group}[block {b}]", disjuncts, indicators))
            for group in D[a.name].values():
                g_parts.append(ca.sum1(group).T)  # at most one binary: the complement mode otherwise
                lbg.append(np.full(problem.blocks, -np.inf))
                ubg.append(np.ones(problem.blocks))
            names = dict(logic_kind.groups)
            for (group, mode), (other, allowed) in logic_kind.only_with:
                # complement modes have no binary of their own, so neither side may be one
                row = D[a.name][group][names[group].index(mode) - 1, :]
                for m in allowed:
                    row = row - D[a.name][other][names[other].index(m) - 1, :]
                g_parts.append(row.T)
                lbg.append(np.full(problem.blocks, -np.inf))
                ubg.append(np.zeros(problem.blocks))
        if valid_inequalities:
            rows = _position_step_rows(problem, logic, X)
            g_parts.append(rows)
            lbg.append(np.full(rows.numel(), -np.inf))
            ubg.append(np.zeros(rows.numel()))
            stats["valid_inequality_rows"] = int(rows.numel())
        if encoding == "big-m":
            encoded = encode_big_m(disjunctions, z, box_lower, box_upper, m_scale=m_scale)
            g_parts.append(encoded.g)
            lbg.append(np.full(encoded.g.numel(), -np.inf))
            ubg.append(np.zeros(encoded.g.numel()))
            stats.update(big_m_rows=int(encoded.g.numel()), big_m_rows_dropped=encoded.rows_dropped,
                         big_m_min=float(encoded.big_m.min()) if encoded.big_m.size else 0.0,
                         big_m_max=float(encoded.big_m.max()) if encoded.big_m.size else 0.0)
        else:
            hull = encode_hull(disjunctions, z, box_lower, box_upper)
            stats.update(hull_copies=int(hull.col_lower.size), hull_rows=int(hull.A.shape[0]),
                         hull_dynamics=hull_dynamics)
        stats.update(binaries=int(integer.sum()), encoding=encoding,
                     bounds="per sample" if per_sample_bounds else "global")
    else:
        stats.update(binaries=0)

    g = ca.vertcat(*g_parts)
    sign = 1.0 if problem.objective_sense == "minimize" else -1.0
    f = sign * RAD_TO_DEG * X[model.state_index(problem.objective_state), N]
    A_mat, g0 = affine_coefficients(g, z)
    c_mat, f0 = affine_coefficients(f, z)
    c = np.asarray(c_mat.todense()).ravel()
    row_lower, row_upper = np.concatenate(lbg) - g0, np.concatenate(ubg) - g0
    hull_rows = None
    if logic and encoding == "hull":
        hull_rows = hull
        copies = hull.col_lower.size
        A_mat = sp.vstack([sp.hstack([A_mat, sp.csr_matrix((A_mat.shape[0], copies))]), hull.A]).tocsr()
        row_lower = np.concatenate([row_lower, hull.row_lower])
        row_upper = np.concatenate([row_upper, hull.row_upper])
        c = np.concatenate([c, np.zeros(copies)])
        col_lower = np.concatenate([col_lower, hull.col_lower])
        col_upper = np.concatenate([col_upper, hull.col_upper])
        integer = np.concatenate([integer, np.zeros(copies, dtype=bool)])
    stats.update(variables=int(A_mat.shape[1]), rows=int(A_mat.shape[0]), nonzeros=int(A_mat.nnz))
    return Transcription(
        formulation=formulation, problem=problem, logic=logic_kind if logic else None,
        c=c, offset=float(f0[0]), A=A_mat, row_lower=row_lower, row_upper=row_upper,
        col_lower=col_lower, col_upper=col_upper,
        integer=integer, x_index=x_index, u_index=u_index, d_index=d_index, aux_index=aux_index,
        hull=hull_rows, stats=stats)


def _states_reaching(A: np.ndarray, targets: list[int], steps: int) -> set[int]:
    """States whose value reaches a ``targets`` state within ``steps`` steps of x+ = A x."""
    reached = set(targets)
    for _ in range(steps):
        reached |= set(np.flatnonzero(np.abs(A[sorted(reached)]).sum(axis=0) > 0).tolist())
    return reached


def _position_step_rows(problem: OptimalControlProblem, logic: list[SimulatedActuator], X) -> ca.SX:
    """Rows p(k+1) - p(k) - c v_max <= 0 and p(k) - p(k+1) + c v_min <= 0 where p~ = p + c v."""
    model = problem.model
    rows = []
    for a in logic:
        row, c = model.A[a.position_index].copy(), model.A[a.position_index, a.rate_index]
        row[a.position_index] -= 1.0
        row[a.rate_index] -= c
        if np.any(np.abs(row) > 1e-12) or np.any(np.abs(model.B[a.position_index]) > 1e-12) or c <= 0:
            continue  # not of the form p + c v (zero-order hold): the step bound does not follow
        step = X[a.position_index, 1:] - X[a.position_index, :-1]
        rows += [ca.vec(step - c * a.limits.rate_max), ca.vec(-step + c * a.limits.rate_min)]
    return ca.vertcat(*rows) if rows else ca.SX(0, 1)


def _aux_source(actuator: SimulatedActuator, aux: str) -> tuple[int, float, float]:
    """The state row an auxiliary clips, and its clip bounds."""
    lim = actuator.limits
    if aux == "position_clip":
        return actuator.position_index, lim.position_min, lim.position_max
    return actuator.rate_index, lim.rate_min, lim.rate_max


def _saturation(problem: OptimalControlProblem, name: str) -> str:
    return next(a.saturation for a in problem.actuators if a.name == name)
