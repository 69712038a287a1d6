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

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.sparse as sp

from flightval.actuator_logic import (Disjunction, Limits, SimulatedActuator, affine_coefficients,
                                      algorithm1_disjuncts, encode_big_m)
from flightval.errors import FlightvalError
from flightval.linearize import LinearModel
from flightval.trim import TrimPoint

FORMULATIONS = ("constraints", "mld-paper")
#: Binary modes of Algorithm 1 per actuator and block (``free`` is none of them).
BINARY_MODES = ("lower_rate", "upper_rate", "lower_position", "upper_position")
RAD_TO_DEG = 180.0 / math.pi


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


def trim_value(trim: TrimPoint, name: str) -> float:
    """Value at the trim of a model state or input named ``name`` (SI)."""
    rigid = {"airspeed": trim.airspeed_mps, "alpha": trim.alpha_rad, "q": 0.0, "theta": trim.theta_rad,
             "altitude": trim.altitude_m, "beta": 0.0, "p": 0.0, "r": 0.0, "phi": 0.0,
             "psi": trim.rigid_body.psi_rad}
    if name in rigid:
        return rigid[name]
    if name in trim.fcs_states:
        return trim.fcs_states[name]
    if name in trim.commands:
        return trim.commands[name]
    raise FlightvalError(f"no trim value for '{name}'")


def problem_from_scenario(scenario, lateral: LinearModel, trim: TrimPoint) -> OptimalControlProblem:
    """The scenario's problem on the continuous ``lateral`` model, discretized as the scenario says.

    Actuators of the scenario that are not in the model (the elevator, for
    the lateral problem) are left out here; their limits act in the replay.
    """
    model = lateral.discretize(scenario.dt_s, scenario.horizon.discretization)
    offsets = {}

    def deviation(name: str, value: float) -> float:
        offsets[name] = trim_value(trim, name)
        return value - offsets[name]

    (control_name, limits), = scenario.controls.items()
    fixed = {"lateral_load_factor": scenario.fixed_commands.lateral_load_factor_g}
    nz = scenario.fixed_commands.normal_load_factor_g
    fixed["normal_load_factor"] = trim.commands["normal_load_factor"] if nz is None else nz
    fixed_dev = {name: deviation(name, value) for name, value in fixed.items() if name in model.input_names}
    actuators = []
    for name, lim in scenario.actuators.items():
        if f"{name}_position" not in model.state_names:
            continue
        p0 = trim_value(trim, f"{name}_position")
        actuators.append(ActuatorSpec(
            name, f"{name}_position", f"{name}_rate",
            Limits(lim.position_min_rad - p0, lim.position_max_rad - p0, lim.rate_min_rad_s, lim.rate_max_rad_s),
            lim.saturation))
        if not (lim.position_min_rad < p0 < lim.position_max_rad):
            raise FlightvalError(f"scenario: actuators.{name}: the trim position {math.degrees(p0):.2f} deg "
                                 "is outside the position limits")
    for state in scenario.terminal:
        model.state_index(state)
    return OptimalControlProblem(
        model=model, samples=scenario.horizon.samples, block_samples=scenario.horizon.binary_block_samples,
        control=control_name,
        control_bounds=(deviation(control_name, limits.min_rad), limits.max_rad - offsets[control_name]),
        fixed_inputs=fixed_dev,
        terminal={state: deviation(state, value) for state, value in scenario.terminal.items()},
        objective_state=scenario.objective.state, objective_sense=scenario.objective.sense,
        actuators=tuple(actuators), trim_offsets=offsets)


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
    # at k = 0 the actuators sit at the trim exactly; only the control is free
    w0_center = np.concatenate([np.zeros(len(act)), [(u_lo + u_hi) / 2]])
    w0_radius = np.concatenate([np.zeros(len(act)), [(u_hi - u_lo) / 2]])
    lower, upper = np.zeros((N + 1, n)), np.zeros((N + 1, n))
    lower[1:, act], upper[1:, act] = box_lo, box_hi
    center = np.zeros(len(free))
    radius_tail = np.zeros(len(free))  # sum over m <= k-2 of |A_ff^m G| w_radius
    power = G.copy()                  # A_ff^(k-1) G
    powers = [G.copy()]
    for k in range(1, N + 1):
        # x_k = A_ff^(k-1) G w_0 + sum_{m=0}^{k-2} A_ff^m G w_(k-1-m) + constants
        center = A_ff @ center + (G @ (w0_center if k == 1 else w_center)) + constant
        radius = np.abs(powers[k - 1]) @ w0_radius + radius_tail
        lower[k, free], upper[k, free] = center - radius, center + radius
        radius_tail = radius_tail + np.abs(powers[k - 1]) @ w_radius
        power = A_ff @ power
        powers.append(power)
    if not per_sample:
        lower[1:, free] = lower[1:, free].min(axis=0)
        upper[1:, free] = upper[1:, free].max(axis=0)
    return lower, upper


@dataclass
class Transcription:
    """A problem in matrix form: min c'z + offset s.t. row_lower <= A z <= row_upper, col bounds, integrality.

    ``z`` stacks the states of every sample (column by column), the control
    of every sample, then the binaries (per logic actuator, block and mode).
    ``casadi`` holds the symbolic form (z, f, g with bounds) for CasADi's
    HiGHS interface.
    """

    formulation: str
    problem: OptimalControlProblem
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
    d_index: dict         # actuator -> (blocks x 4) indices
    casadi: dict
    stats: dict

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, list[str]] | None]:
        """States (N+1 x n), control (N), and for MILPs the mode of each logic actuator per sample."""
        X, U = z[self.x_index], z[self.u_index]
        if not self.d_index:
            return X, U, None
        L = self.problem.block_samples
        modes = {}
        for name, idx in self.d_index.items():
            d = np.round(z[idx]).astype(int)
            per_block = [BINARY_MODES[int(np.argmax(row))] if row.sum() else "free" for row in d]
            modes[name] = [per_block[k // L] for k in range(self.problem.samples)]
        return X, U, modes

    def objective_deg(self, z: np.ndarray) -> float:
        return float(self.c @ z + self.offset)

    def mip_start(self, X: np.ndarray, U: np.ndarray, modes: dict[str, list[str]] | None = None) -> np.ndarray:
        """A full z from a state/control trajectory and (for MILPs) a mode per actuator and block."""
        z = np.zeros(len(self.c))
        z[self.x_index], z[self.u_index] = X, U
        L = self.problem.block_samples
        for name, idx in self.d_index.items():
            block_modes = [modes[name][b * L] if modes else "free" for b in range(self.problem.blocks)]
            for b, mode in enumerate(block_modes):
                if mode != "free":
                    z[idx[b, BINARY_MODES.index(mode)]] = 1.0
        return z


def transcribe(problem: OptimalControlProblem, formulation: str, *, m_scale: float = 1.0,
               per_sample_bounds: bool = False) -> Transcription:
    """Transcribe ``problem`` for ``formulation`` (see module docstring).

    Parameters
    ----------
    m_scale : float
        Multiplies every big-M (validity tests).
    per_sample_bounds : bool
        M from bounds per sample instead of one bound per state over the horizon.
    """
    if formulation not in FORMULATIONS:
        raise FlightvalError(f"unknown formulation '{formulation}' (known: {', '.join(FORMULATIONS)})")
    model, N, L = problem.model, problem.samples, problem.block_samples
    n = len(model.states)
    logic = [a for a in problem.simulated_actuators()
             if formulation != "constraints" and _saturation(problem, a.name) == "mld"]
    X = ca.SX.sym("x", n, N + 1)
    U = ca.SX.sym("u", 1, N)
    D = {a.name: ca.SX.sym(f"d_{a.name}", len(BINARY_MODES), problem.blocks) for a in logic}
    parts = [ca.vec(X), ca.vec(U)] + [ca.vec(D[a.name].T) for a in logic]
    z = ca.vertcat(*parts)
    nz = z.numel()
    x_index = np.arange(n * (N + 1)).reshape(N + 1, n)
    u_index = n * (N + 1) + np.arange(N)
    d_index, start = {}, n * (N + 1) + N
    for a in logic:
        # vec(D.T) is column-major: all blocks of one mode, then the next mode
        d_index[a.name] = start + np.arange(problem.blocks * len(BINARY_MODES)).reshape(
            len(BINARY_MODES), problem.blocks).T
        start += problem.blocks * len(BINARY_MODES)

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
    col_lower[x_index[0]] = col_upper[x_index[0]] = 0.0
    for a in problem.simulated_actuators():
        col_lower[x_index[1:, a.position_index]] = a.limits.position_min
        col_upper[x_index[1:, a.position_index]] = a.limits.position_max
        col_lower[x_index[1:, a.rate_index]] = a.limits.rate_min
        col_upper[x_index[1:, a.rate_index]] = a.limits.rate_max
    col_lower[u_index], col_upper[u_index] = problem.control_bounds
    for state, value in problem.terminal.items():
        i = x_index[N, model.state_index(state)]
        col_lower[i] = col_upper[i] = value
    integer = np.zeros(nz, dtype=bool)
    stats = {"formulation": formulation, "samples": N, "states": n,
             "logic_actuators": [a.name for a in logic]}

    if logic:
        for a in logic:
            idx = d_index[a.name]
            integer[idx.ravel()] = True
            col_lower[idx.ravel()], col_upper[idx.ravel()] = 0.0, 1.0
        lo, hi = state_bounds(problem, per_sample=per_sample_bounds)
        box_lower, box_upper = col_lower.copy(), col_upper.copy()
        unbounded = ~np.isfinite(box_lower[x_index]) | ~np.isfinite(box_upper[x_index])
        box_lower[x_index[unbounded]] = lo[unbounded]
        box_upper[x_index[unbounded]] = hi[unbounded]
        disjunctions = []
        for a in logic:
            for k in range(N):
                d = D[a.name][:, k // L]
                indicators = [1 - ca.sum1(d)] + [d[j] for j in range(len(BINARY_MODES))]
                disjuncts = algorithm1_disjuncts(
                    predicted[a.position_index, k], predicted[a.rate_index, k],
                    X[a.position_index, k + 1], X[a.rate_index, k + 1], a.limits)
                disjunctions.append(Disjunction(f"{a.name}[{k}]", disjuncts, indicators))
            at_most_one = ca.sum1(D[a.name]).T
            g_parts.append(at_most_one)
            lbg.append(np.full(problem.blocks, -np.inf))
            ubg.append(np.ones(problem.blocks))
        encoded = encode_big_m(disjunctions, z, box_lower, box_upper, m_scale=m_scale)
        g_parts.append(encoded.g)
        lbg.append(np.full(encoded.g.numel(), -np.inf))
        ubg.append(np.zeros(encoded.g.numel()))
        stats.update(binaries=int(integer.sum()), big_m_rows=int(encoded.g.numel()),
                     big_m_rows_dropped=encoded.rows_dropped,
                     big_m_min=float(encoded.big_m.min()) if encoded.big_m.size else 0.0,
                     big_m_max=float(encoded.big_m.max()) if encoded.big_m.size else 0.0,
                     bounds="per sample" if per_sample_bounds else "global")
    else:
        stats.update(binaries=0)

    g = ca.vertcat(*g_parts)
    sign = 1.0 if problem.objective_sense == "minimize" else -1.0
    f = sign * RAD_TO_DEG * X[model.state_index(problem.objective_state), N]
    A_mat, g0 = affine_coefficients(g, z)
    c_mat, f0 = affine_coefficients(f, z)
    lbg_all, ubg_all = np.concatenate(lbg), np.concatenate(ubg)
    stats.update(variables=nz, rows=int(g.numel()), nonzeros=int(A_mat.nnz))
    return Transcription(
        formulation=formulation, problem=problem, c=np.asarray(c_mat.todense()).ravel(), offset=float(f0[0]),
        A=A_mat, row_lower=lbg_all - g0, row_upper=ubg_all - g0, col_lower=col_lower, col_upper=col_upper,
        integer=integer, x_index=x_index, u_index=u_index, d_index=d_index,
        casadi={"z": z, "f": f, "g": g, "lbg": lbg_all, "ubg": ubg_all}, stats=stats)


def _saturation(problem: OptimalControlProblem, name: str) -> str:
    return next(a.saturation for a in problem.actuators if a.name == name)
