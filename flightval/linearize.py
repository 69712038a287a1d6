"""Linearization: the closed loop (airframe, inner loops, actuators) around a trim.

The model is computed from JSBSim itself by central finite differences of its
own state derivatives: rigid-body states through JSBSim's initial conditions,
FCS states through the properties the aircraft's manifest names. No
aerodynamic derivative, gain or actuator parameter is typed into Python, so
an edited aircraft or FCS gives a new model.

State set (SI): airspeed, alpha, q, theta, altitude (longitudinal); beta, p,
r, phi, psi (lateral-directional); then every FCS state (integrators, then
each surface's position and rate). Inputs: every FCS command of the
aircraft's manifest (for the twin turboprop: roll angle, lateral and normal
load factor). Thrust is held at the trim throttle, the engines at steady
state. The lateral subsystem's FCS states are the manifest's ``[lateral]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg

from flightval import interrupt
from flightval.aircraft import (
    AircraftSpec,
    RigidBodyState,
    SavedState,
    Simulation,
    command_signal,
    position_state,
    rate_state,
    surface_of_state,
)
from flightval.errors import FlightvalError
from flightval.trim import TrimPoint, apply_trim

LONGITUDINAL_STATES = ("airspeed", "alpha", "q", "theta", "altitude")
LATERAL_STATES = ("beta", "p", "r", "phi", "psi")
RIGID_BODY_STATES = LONGITUDINAL_STATES + LATERAL_STATES
RIGID_BODY_UNITS = {"airspeed": "m/s", "alpha": "rad", "q": "rad/s", "theta": "rad", "altitude": "m",
                    "beta": "rad", "p": "rad/s", "r": "rad/s", "phi": "rad", "psi": "rad"}

#: Central-difference step per kind of variable, in its own unit. Chosen where
#: truncation and rounding errors are both far below 1e-6 of each row's largest
#: entry; `linearize(..., step_scale=0.5)` shows the model does not move.
PERTURBATION = {"m/s": 1e-4, "m": 1e-2, "rad": 1e-6, "rad/s": 1e-6, "g": 1e-6}
#: Entries below this fraction of their matrix's largest are rounding noise and set to zero.
NOISE_FLOOR = 1e-10


@dataclass(frozen=True)
class Signal:
    """A named scalar of a model with its unit."""

    name: str
    unit: str


def discrete_matrices(A: np.ndarray, B: np.ndarray, dt_s: float, method: str) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) of x' = A x + B u sampled at ``dt_s`` seconds, the input held over each sample.

    ``method`` is ``"euler"`` (A_d = I + dt A, B_d = dt B, the paper's) or
    ``"zoh"`` (zero-order hold, exact for the linear dynamics: the matrix exponential).
    """
    if not (dt_s > 0 and math.isfinite(dt_s)):
        raise FlightvalError(f"sample time must be positive, got {dt_s} s")
    n, m = B.shape
    if method == "euler":
        return np.eye(n) + dt_s * A, dt_s * B
    if method == "zoh":
        block = np.zeros((n + m, n + m))
        block[:n, :n], block[:n, n:] = A, B
        phi = scipy.linalg.expm(block * dt_s)
        return phi[:n, :n], phi[:n, n:]
    raise FlightvalError(f"unknown discretization '{method}' (use 'euler' or 'zoh')")


@dataclass(frozen=True)
class LinearModel:
    """x' = A x + B u, y = C x + D u (continuous, ``dt_s`` None) or x+ = A x + B u (discrete).

    Variables are deviations from the trim; names and units ride with the
    matrices. ``discretization`` says how a discrete model was made.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    trim: TrimPoint | None = None
    dt_s: float | None = None
    discretization: str | None = None
    notes: dict = field(default_factory=dict, compare=False)

    @property
    def state_names(self) -> list[str]:
        return [s.name for s in self.states]

    @property
    def input_names(self) -> list[str]:
        return [s.name for s in self.inputs]

    @property
    def output_names(self) -> list[str]:
        return [s.name for s in self.outputs]

    def state_index(self, name: str) -> int:
        """Position of state ``name``."""
        try:
            return self.state_names.index(name)
        except ValueError:
            raise FlightvalError(f"the model has no state '{name}' "
                                 f"(states: {', '.join(self.state_names)})") from None

    def input_index(self, name: str) -> int:
        """Position of input ``name``."""
        try:
            return self.input_names.index(name)
        except ValueError:
            raise FlightvalError(f"the model has no input '{name}' "
                                 f"(inputs: {', '.join(self.input_names)})") from None

    def subsystem(self, state_names: list[str] | tuple[str, ...]) -> LinearModel:
        """The model restricted to ``state_names`` (in that order); other states are dropped.

        Outputs that depend on a dropped state are dropped too. The size of
        the neglected coupling, the largest |A| entry from a dropped state
        into a kept one relative to the largest kept entry, is in
        ``notes['neglected_coupling']``.
        """
        keep = [self.state_index(n) for n in state_names]
        drop = [i for i in range(len(self.states)) if i not in keep]
        A = self.A[np.ix_(keep, keep)]
        coupling = self.A[np.ix_(keep, drop)] if drop else np.zeros((len(keep), 0))
        scale = np.max(np.abs(A)) if A.size else 1.0
        row_ok = [j for j in range(self.C.shape[0])
                  if not drop or np.all(self.C[j, drop] == 0.0)]
        notes = dict(self.notes)
        notes["neglected_coupling"] = float(np.max(np.abs(coupling)) / scale) if coupling.size else 0.0
        if coupling.size:
            i, j = np.unravel_index(np.argmax(np.abs(coupling)), coupling.shape)
            notes["neglected_coupling_entry"] = [self.states[keep[i]].name, self.states[drop[j]].name,
                                                 float(coupling[i, j])]
        return replace(self, A=A, B=self.B[keep, :], C=self.C[np.ix_(row_ok, keep)], D=self.D[row_ok, :],
                       states=tuple(self.states[i] for i in keep),
                       outputs=tuple(self.outputs[j] for j in row_ok), notes=notes)

    def discretize(self, dt_s: float, method: str) -> LinearModel:
        """Sample the continuous model at ``dt_s`` seconds.

        Parameters
        ----------
        dt_s : float
            Sample time, s.
        method : {"euler", "zoh"}
            ``euler``: forward Euler, A_d = I + dt A, B_d = dt B (the paper's).
            ``zoh``: zero-order hold, exact for the linear dynamics with the
            input held over each sample (matrix exponential).
        """
        if self.dt_s is not None:
            raise FlightvalError("the model is already discrete")
        Ad, Bd = discrete_matrices(self.A, self.B, dt_s, method)
        return replace(self, A=Ad, B=Bd, dt_s=float(dt_s), discretization=method)

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A (continuous: 1/s)."""
        return np.linalg.eigvals(self.A)


def _rigid_body_from_vector(values: dict[str, float]) -> RigidBodyState:
    V, alpha, beta = values["airspeed"], values["alpha"], values["beta"]
    return RigidBodyState(
        altitude_m=values["altitude"],
        u_mps=V * math.cos(alpha) * math.cos(beta), v_mps=V * math.sin(beta),
        w_mps=V * math.sin(alpha) * math.cos(beta),
        p_rad_s=values["p"], q_rad_s=values["q"], r_rad_s=values["r"],
        phi_rad=values["phi"], theta_rad=values["theta"], psi_rad=values["psi"])


class _ClosedLoop:
    """f(x, u) and g(x, u) of the closed loop, evaluated by JSBSim at zero time step."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        spec = sim.spec
        self.fcs = spec.fcs_states
        self.states = tuple(Signal(n, RIGID_BODY_UNITS[n]) for n in RIGID_BODY_STATES) + tuple(
            Signal(s.name, s.unit) for s in self.fcs)
        names = [s.name for s in self.states]
        repeated = sorted({name for name in names if names.count(name) > 1})
        if repeated:
            raise FlightvalError(f"{spec.manifest}: FCS state '{repeated[0]}' has the name of a rigid-body state "
                                 f"({', '.join(RIGID_BODY_STATES)}); rename it")
        self.inputs = tuple(Signal(c.name, c.unit) for c in spec.commands.values())
        surface_outputs = tuple(Signal(s.name, s.unit) for surface in spec.surfaces.values() for s in surface.states)
        # the command each actuator receives: with it the actuator's own
        # parameters can be read back from A (see actuator_parameters)
        self.commanded = {command_signal(name): surface.prop("cmd-rad") for name, surface in spec.surfaces.items()}
        surface_outputs += tuple(Signal(name, "rad") for name in self.commanded)
        self.outputs = (tuple(Signal(n, RIGID_BODY_UNITS[n]) for n in
                              ("beta", "phi", "psi", "p", "r", "airspeed", "altitude"))
                        + (Signal("ny", "g"), Signal("nz", "g")) + surface_outputs)

    def evaluate(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sim = self.sim
        values = dict(zip((s.name for s in self.states), x))
        for signal, value in zip(self.inputs, u):
            sim.set_command(signal.name, value)
        sim.set_rigid_body(_rigid_body_from_vector(values))
        sim.set_fcs_states({s.name: values[s.name] for s in self.fcs})
        sim.evaluate()
        d = sim.rigid_body_derivatives()
        V, alpha, beta = values["airspeed"], values["alpha"], values["beta"]
        u_b, v_b, w_b = V * math.cos(alpha) * math.cos(beta), V * math.sin(beta), V * math.sin(alpha) * math.cos(beta)
        V_dot = (u_b * d["u_dot"] + v_b * d["v_dot"] + w_b * d["w_dot"]) / V
        alpha_dot = (u_b * d["w_dot"] - w_b * d["u_dot"]) / (u_b**2 + w_b**2)
        beta_dot = (d["v_dot"] * V - v_b * V_dot) / (V * math.hypot(u_b, w_b))
        rigid = {"airspeed": V_dot, "alpha": alpha_dot, "q": d["q_dot"], "theta": d["theta_dot"],
                 "altitude": d["h_dot"], "beta": beta_dot, "p": d["p_dot"], "r": d["r_dot"],
                 "phi": d["phi_dot"], "psi": d["psi_dot"]}
        fcs = sim.fcs_derivatives()
        xdot = np.array([rigid[n] for n in RIGID_BODY_STATES] + [fcs[s.name] for s in self.fcs])
        ny, nz = sim.load_factors_g()
        y_values = dict(values, ny=ny, nz=nz)
        y_values.update({name: sim.get(prop) for name, prop in self.commanded.items()})
        y = np.array([y_values[s.name] for s in self.outputs])
        return xdot, y


def trim_vectors(trim: TrimPoint, closed_loop: _ClosedLoop) -> tuple[np.ndarray, np.ndarray]:
    x0 = np.array([trim.value(s.name) for s in closed_loop.states])
    u0 = np.array([trim.value(s.name) for s in closed_loop.inputs])
    return x0, u0


def _steps(signals: tuple[Signal, ...], step_scale: float) -> np.ndarray:
    return np.array([PERTURBATION[s.unit] * step_scale for s in signals])


def _central_differences(loop: _ClosedLoop, x0: np.ndarray, u0: np.ndarray, step_scale: float):
    """f(x0, u0) and the Jacobians A, B, C, D there by central differences; with the steps used (x, u)."""
    f0, y0 = loop.evaluate(x0, u0)
    n, m, p = len(x0), len(u0), len(y0)
    A, C = np.empty((n, n)), np.empty((p, n))
    B, D = np.empty((n, m)), np.empty((p, m))
    x_steps, u_steps = _steps(loop.states, step_scale), _steps(loop.inputs, step_scale)
    for j, h in enumerate(x_steps):
        e = np.zeros(n)
        e[j] = h
        (fp, yp), (fm, ym) = loop.evaluate(x0 + e, u0), loop.evaluate(x0 - e, u0)
        A[:, j], C[:, j] = (fp - fm) / (2 * h), (yp - ym) / (2 * h)
    for j, h in enumerate(u_steps):
        e = np.zeros(m)
        e[j] = h
        (fp, yp), (fm, ym) = loop.evaluate(x0, u0 + e), loop.evaluate(x0, u0 - e)
        B[:, j], D[:, j] = (fp - fm) / (2 * h), (yp - ym) / (2 * h)
    return f0, A, B, C, D, (x_steps, u_steps)


def _zero_noise(matrices: dict[str, np.ndarray]) -> dict[str, float]:
    """Set entries below NOISE_FLOOR times their matrix's largest to zero, in place; the floors used.

    Entries that are structurally zero come out as rounding noise (about
    1e-15 / step); left in, they reach the optimizer as 1e-25 coefficients.
    """
    floors = {}
    for name, matrix in matrices.items():
        floor = NOISE_FLOOR * np.abs(matrix).max()
        matrix[np.abs(matrix) < floor] = 0.0
        floors[name] = float(floor)
    return floors


def linearize(sim: Simulation, trim: TrimPoint, step_scale: float = 1.0) -> LinearModel:
    """Linearize the closed loop of ``sim``'s aircraft around ``trim``.

    Parameters
    ----------
    sim : Simulation
        A loaded JSBSim instance of the trimmed aircraft; left at the trim.
    trim : TrimPoint
        The operating point; engines are settled at its throttle.
    step_scale : float
        Multiplies every finite-difference step (see ``PERTURBATION``).

    Returns
    -------
    LinearModel
        Continuous-time model in deviations from the trim; ``notes`` holds
        the perturbation steps and the trim's derivative residual.
    """
    apply_trim(sim, trim)
    loop = _ClosedLoop(sim)
    x0, u0 = trim_vectors(trim, loop)
    f0, A, B, C, D, (x_steps, u_steps) = _central_differences(loop, x0, u0, step_scale)
    apply_trim(sim, trim)
    noise_floor = _zero_noise({"A": A, "B": B, "C": C, "D": D})
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise FlightvalError("linearization produced non-finite derivatives; check the trim and the FCS")
    notes = {"state_steps": dict(zip((s.name for s in loop.states), x_steps.tolist())),
             "input_steps": dict(zip((s.name for s in loop.inputs), u_steps.tolist())),
             "trim_derivative_residual": float(np.max(np.abs(f0))), "zeroed_below": noise_floor}
    return LinearModel(A=A, B=B, C=C, D=D, states=loop.states, inputs=loop.inputs, outputs=loop.outputs,
                       trim=trim, notes=notes)


#: Actuator limits while differencing along a trajectory (rad, rad/s): far beyond any state, so
#: the derivatives are the unsaturated servo's and a surface resting on its stop can be perturbed.
UNLIMITED = 1e6


@contextmanager
def unlimited_surfaces(sim: Simulation):
    """Every surface of ``sim`` without position and rate limits inside the block; after it, its limits back,
    and the initial position it had (restoring a state moves it, and the next trim would start there)."""
    saved = {name: sim.surface_limits(name) for name in sim.spec.surfaces}
    position = sim.initial_position()
    try:
        for name in saved:
            sim.set_surface_limits(name, position_min_rad=-UNLIMITED, position_max_rad=UNLIMITED,
                                   rate_min_rad_s=-UNLIMITED, rate_max_rad_s=UNLIMITED)
        yield
    finally:
        for limits in saved.values():
            for prop, value in limits.items():
                sim.set(prop, value)
        sim.set_initial_position(*position)


@dataclass(frozen=True)
class TrajectoryLinearization:
    """The closed loop linearized at every sample of a flown trajectory: continuous, absolute values (SI).

    ``x`` (N+1 x n) holds the flown states (``psi`` unwrapped), ``u`` (N x m)
    the inputs held over each sample; ``A`` (N x n x n) and ``B`` (N x n x m)
    are the Jacobians at (x_k, u_k) with every actuator unlimited, ``f``
    (N x n) the derivative there (the unsaturated servo's for the
    actuators). States and inputs are those of :func:`linearize`.
    """

    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    x: np.ndarray
    u: np.ndarray
    A: np.ndarray
    B: np.ndarray
    f: np.ndarray

    @property
    def state_names(self) -> list[str]:
        return [s.name for s in self.states]


def state_vector(loop_states: tuple[Signal, ...], saved: SavedState) -> np.ndarray:
    """A saved JSBSim state as the model's state vector (absolute, SI; airspeed, alpha, beta from u, v, w)."""
    body = saved.rigid_body
    airspeed = math.sqrt(body.u_mps**2 + body.v_mps**2 + body.w_mps**2)
    rigid = {"airspeed": airspeed, "alpha": math.atan2(body.w_mps, body.u_mps),
             "beta": math.asin(body.v_mps / airspeed), "q": body.q_rad_s, "theta": body.theta_rad,
             "altitude": body.altitude_m, "p": body.p_rad_s, "r": body.r_rad_s, "phi": body.phi_rad,
             "psi": body.psi_rad}
    return np.array([rigid[s.name] if s.name in rigid else saved.fcs_states[s.name] for s in loop_states])


def linearize_along(sim: Simulation, flown: Sequence[SavedState], step_scale: float = 1.0) -> TrajectoryLinearization:
    """Linearize the closed loop at every sample of a flight, each sample's JSBSim state restored.

    Parameters
    ----------
    sim : Simulation
        A loaded JSBSim instance of the aircraft flown; its actuator limits
        are lifted while differencing (:func:`unlimited_surfaces`) and put
        back afterwards, and it is left at the last sample.
    flown : sequence of SavedState
        The states at samples 0..N (:meth:`flightval.aircraft.Simulation.save_state`
        after each sample); the commands saved at the end of a sample are
        the ones held over it.
    step_scale : float
        Multiplies every finite-difference step (see ``PERTURBATION``).

    Returns
    -------
    TrajectoryLinearization
        A_k, B_k and f at (x_k, u_k), k = 0..N-1.

    Raises
    ------
    flightval.interrupt.Interrupted
        Ctrl-C, checked before each sample.
    """
    if len(flown) < 2:
        raise FlightvalError("a trajectory to linearize along needs at least two samples")
    loop = _ClosedLoop(sim)
    x = np.array([state_vector(loop.states, saved) for saved in flown])
    psi = [s.name for s in loop.states].index("psi")
    x[:, psi] = np.unwrap(x[:, psi])
    u = np.array([[saved.commands[signal.name] for signal in loop.inputs] for saved in flown[1:]])
    N = len(u)
    A, B, f = np.empty((N, len(loop.states), len(loop.states))), np.empty((N, len(loop.states), len(u[0]))), \
        np.empty((N, len(loop.states)))
    with unlimited_surfaces(sim):
        for k in range(N):
            interrupt.check(f"while linearizing along the flight (sample {k} of {N})")
            sim.restore_state(flown[k])  # what differencing leaves alone: position, engines, fuel
            f[k], A[k], B[k], *_ = _central_differences(loop, x[k], u[k], step_scale)
            _zero_noise({"A": A[k], "B": B[k]})
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise FlightvalError("linearization along the trajectory produced non-finite derivatives")
    return TrajectoryLinearization(loop.states, loop.inputs, x, u, A, B, f)


def lateral_state_names(spec: AircraftSpec) -> list[str]:
    """The paper's lateral-directional subsystem: lateral rigid body, lateral controller, lateral actuators.

    The controller's integrators and the surfaces are the manifest's
    ``[lateral]`` ones, in its order; each surface contributes its position
    and rate.
    """
    names = list(LATERAL_STATES) + list(spec.lateral_integrators)
    for surface in spec.lateral_surfaces:
        names += [s.name for s in spec.surfaces[surface].states]
    return names


#: A state is named among those a mode lives in when its participation share is at least this.
MODE_STATE_SHARE = 0.1
#: A mode whose eigenvalue's real part exceeds this (1/s) grows: it is flagged unstable. The heading
#: mode's eigenvalue is zero to round-off.
UNSTABLE_REAL_1_S = 1e-6


@dataclass(frozen=True)
class Mode:
    """One eigenvalue of a continuous model and what it is.

    ``states`` are the states it lives in, (name, participation share),
    largest first, each at least :data:`MODE_STATE_SHARE` (the shares of all
    states sum to 1).
    """

    eigenvalue: complex  # 1/s
    label: str
    states: tuple[tuple[str, float], ...]

    @property
    def unstable(self) -> bool:
        """Whether the mode grows (real part above :data:`UNSTABLE_REAL_1_S`)."""
        return self.eigenvalue.real > UNSTABLE_REAL_1_S


def classify_modes(model: LinearModel) -> list[Mode]:
    """Each eigenvalue of a continuous model with the mode it belongs to, where it can be told.

    The mode is read off the participation factors |v_ki w_ik| (right and left
    eigenvectors), which do not depend on the states' units: the kind of
    state that participates most names the mode, and the states that share
    most in it are listed with it. Sorted from the least stable.
    """
    values, right = np.linalg.eig(model.A)
    left = np.linalg.inv(right)
    participation = np.abs(right * left.T)
    names = model.state_names
    result = []
    for i, lam in enumerate(values):
        share = participation[:, i] / participation[:, i].sum()
        groups: dict[str, float] = {}
        for name, s in zip(names, share):
            groups[_state_group(name)] = groups.get(_state_group(name), 0.0) + s
        group = max(groups, key=groups.get)
        label = _mode_label(group, complex(lam), names, share)
        mixed = groups[group] < 0.6
        states = tuple((names[k], float(share[k])) for k in np.argsort(-share) if share[k] >= MODE_STATE_SHARE)
        result.append(Mode(complex(lam), label + (" (coupled)" if mixed else ""), states))
    return sorted(result, key=lambda mode: (-mode.eigenvalue.real, abs(mode.eigenvalue.imag)))


def _state_group(name: str) -> str:
    if name in LONGITUDINAL_STATES:
        return "longitudinal"
    if name in LATERAL_STATES:
        return "lateral"
    surface = surface_of_state(name)
    return "controller" if surface is None else surface + " actuator"


def _mode_label(group: str, lam: complex, names: list[str], share: np.ndarray) -> str:
    top = names[int(np.argmax(share))]
    oscillatory = abs(lam.imag) > 1e-9
    if group.endswith("actuator"):
        return group.replace("_", " ")
    if group == "controller":
        return f"controller ({top.replace('_', ' ')})"
    if group == "longitudinal":
        if oscillatory:
            fast = share[names.index("alpha")] + share[names.index("q")]
            slow = share[names.index("airspeed")] + share[names.index("theta")]
            return "short period" if fast > slow else "phugoid"
        return "altitude" if top == "altitude" else f"longitudinal ({top})"
    if oscillatory:
        return "Dutch roll"
    if top == "psi" and abs(lam) < 1e-6:
        return "heading"
    return "roll" if abs(lam.real) > 1.0 else "spiral"


def actuator_parameters(model: LinearModel, surface: str) -> tuple[float, float]:
    """Natural frequency (rad/s) and damping ratio of ``surface``'s actuator, read from the model.

    The actuator's rows are rate_dot = wn^2 (cmd - position) - 2 zeta wn rate,
    where cmd is itself a function of the state (the controller); with the
    command as a model output, wn^2 = A[rate, position] / (C[cmd, position] - 1)
    and 2 zeta wn = wn^2 C[cmd, rate] - A[rate, rate].
    """
    pos, rate = model.state_index(position_state(surface)), model.state_index(rate_state(surface))
    cmd = model.output_names.index(command_signal(surface))
    wn2 = model.A[rate, pos] / (model.C[cmd, pos] - 1.0)
    two_zeta_wn = wn2 * model.C[cmd, rate] - model.A[rate, rate]
    wn = math.sqrt(wn2)
    return wn, two_zeta_wn / (2.0 * wn)
