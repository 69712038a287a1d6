"""The optimal control problem, stated once; its transcription lives in :mod:`flightval.transcription`.

:class:`OptimalControlProblem` is the statement (rockit's style): a discrete
linear model, horizon, one free control with its bounds, fixed inputs,
terminal conditions, a Mayer objective and the saturating actuators. It knows
nothing of solvers. The model is the same at every sample (LTI), or, with
``time_varying``, one (A_k, B_k, c_k) per sample (LTV, e.g. a linearization
along a trajectory of the nonlinear aircraft).

:func:`flightval.transcription.transcribe` (a layer above: this module imports
nothing from it) turns it into a mixed-integer linear program in matrix form
for one formulation (:mod:`flightval.formulations`):

- ``constraints``: actuator positions and rates bounded as state
  constraints at every sample (the textbook OCP, an LP);
- ``mld-paper``: actuators with ``saturation = "mld"`` follow the paper's
  Algorithm 1 (four binaries per actuator, held over blocks of samples),
  physical bounds on every actuator state (docs/design.md, "Actuator
  saturation as logic");
- ``mld-exact``: the same actuators follow the exact discrete actuator rule,
  which has one successor for every state (docs/design.md, "The exact
  discrete actuator rule").

The logic's disjunctions become rows by an encoding: big-M, every M from
bounds, or the convex hull of each block's disjunction (docs/design.md,
"Big-M from bounds, and the hull"). All variables are deviations from the
trim, in SI units; the objective is scaled to degrees so that solver logs
read in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightval.actuator_logic import Limits, Logic, SimulatedActuator, simulate
from flightval.errors import FlightvalError
from flightval.linearize import LinearModel
from flightval.objective import Objective


@dataclass(frozen=True)
class ActuatorSpec:
    """A saturating actuator of the problem: its states, limits (deviations) and saturation model."""

    name: str
    position_state: str
    rate_state: str
    limits: Limits
    saturation: str  # "mld" (logic) or "constraints" (must never saturate)


@dataclass(frozen=True, eq=False)
class TimeVaryingModel:
    """x_{k+1} = A[k] x_k + B[k] u_k + c[k], k = 0..N-1 (deviations, SI), on the states and inputs of an LTI model.

    ``A`` is (N, n, n), ``B`` (N, n, m), ``c`` (N, n): e.g. the nonlinear
    aircraft linearized along a trajectory, c_k the part of f(x_k, u_k) the
    linear terms miss.
    """

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray

    @classmethod
    def repeated(cls, model: LinearModel, samples: int) -> TimeVaryingModel:
        """``model`` (discrete) at each of ``samples`` samples, with c = 0."""
        n = len(model.states)
        return cls(np.repeat(model.A[None], samples, axis=0), np.repeat(model.B[None], samples, axis=0),
                   np.zeros((samples, n)))

    def check(self, model: LinearModel, samples: int) -> None:
        """Raise FlightvalError unless the shapes fit ``model`` (n states, m inputs) over ``samples`` samples."""
        n, m = len(model.states), len(model.inputs)
        for name, value, shape in (("A", self.A, (samples, n, n)), ("B", self.B, (samples, n, m)),
                                   ("c", self.c, (samples, n))):
            if np.shape(value) != shape:
                raise FlightvalError(f"time-varying model: {name} has shape {np.shape(value)}, expected {shape} "
                                     f"({samples} samples, {n} states, {m} inputs)")
            if not np.all(np.isfinite(value)):
                raise FlightvalError(f"time-varying model: {name} has a non-finite entry")


@dataclass(frozen=True)
class OptimalControlProblem:
    """min (or max) of one state at the final sample over a command sequence (deviations, SI).

    ``model`` is discrete (``model.dt_s`` set); ``control`` names its one free
    input, bounded by ``control_bounds``; ``fixed_inputs`` holds the others.
    ``terminal`` maps state names to their final values. The initial state is
    the trim (zero deviation), an equilibrium, unless ``initial_state`` says
    otherwise. ``time_varying``, when given, replaces ``model``'s matrices by
    one model per sample (``model`` still names the states and inputs and
    gives dt); None is the LTI problem. ``command_rate_limit_rad_s``, when
    given, bounds the free command's change per sample by it times dt, from
    the trim's command (zero deviation) before the first sample
    (docs/design.md, "The command rate limit"); None is no limit, the paper's problem.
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
    time_varying: TimeVaryingModel | None = None
    command_rate_limit_rad_s: float | None = None

    def __post_init__(self):
        if self.model.dt_s is None:
            raise FlightvalError("the optimal control problem needs a discrete model")
        if self.samples % self.block_samples:
            raise FlightvalError(f"samples ({self.samples}) must be a multiple of the block length "
                                 f"({self.block_samples})")
        if self.time_varying is not None:
            self.time_varying.check(self.model, self.samples)
        rate = self.command_rate_limit_rad_s
        if rate is not None and not (np.isfinite(rate) and rate > 0.0):
            raise FlightvalError(f"the command rate limit must be a positive number of rad/s, got {rate}")

    @property
    def objective(self) -> Objective:
        return Objective(self.objective_sense, self.objective_state)

    def as_asked(self, minimized: float | None) -> float | None:
        """A value or bound the solver minimized as the objective's state in the sense asked, its unit
        (:meth:`Objective.as_asked` from the trim's value)."""
        return self.objective.as_asked(minimized, self.trim_offsets.get(self.objective_state, 0.0))

    def initial_vector(self) -> np.ndarray:
        """The initial state x_0 (deviations)."""
        x0 = np.zeros(len(self.model.states))
        for name, value in self.initial_state.items():
            x0[self.model.state_index(name)] = value
        return x0

    @property
    def dt_s(self) -> float:
        return float(self.model.dt_s)

    @property
    def blocks(self) -> int:
        return self.samples // self.block_samples

    def sample_model(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A_k, B_k, c_k) of x_{k+1} = A_k x_k + B_k u_k + c_k, for k = 0..N-1."""
        if not 0 <= k < self.samples:
            raise FlightvalError(f"sample {k} is outside the horizon (0..{self.samples - 1})")
        if self.time_varying is None:
            return self.model.A, self.model.B, np.zeros(len(self.model.states))
        return self.time_varying.A[k], self.time_varying.B[k], self.time_varying.c[k]

    def sample_models(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every sample's (A_k, B_k, c_k), stacked: (N, n, n), (N, n, m), (N, n) (read-only views when LTI)."""
        if self.time_varying is not None:
            return self.time_varying.A, self.time_varying.B, self.time_varying.c
        N, n = self.samples, len(self.model.states)
        return (np.broadcast_to(self.model.A, (N, n, n)), np.broadcast_to(self.model.B, (N, *self.model.B.shape)),
                np.zeros((N, n)))

    def dynamics(self) -> dict:
        """The model as the transcription's builders take it: ``{"lti": model}`` or ``{"ltv": time_varying}``."""
        return {"lti": self.model} if self.time_varying is None else {"ltv": self.time_varying}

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

    def admissible_command(self, command: np.ndarray) -> np.ndarray:
        """``command`` (N, rad) clipped to the control bounds and, with a command rate limit, slewed from
        the trim's command towards each sample's value by at most the limit times dt per sample."""
        lower, upper = self.control_bounds
        clipped = np.clip(np.asarray(command, dtype=float), lower, upper)
        if self.command_rate_limit_rad_s is None:
            return clipped
        step, held = self.command_rate_limit_rad_s * self.dt_s, 0.0
        limited = np.empty_like(clipped)
        for k, target in enumerate(clipped):
            # from inside the bounds towards a value inside them: stays inside
            held = limited[k] = min(max(target, held - step), held + step)
        return limited

    def simulate(self, control: np.ndarray, modes: dict | None = None, logic: Logic | None = None,
                 x0: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, list[str]]]:
        """The hybrid simulation of ``control`` (N, rad) on this problem's model, LTI or per sample.

        Every actuator follows the exact rule, or with ``modes`` the logic
        actuators among them follow ``logic`` in those modes (see
        :func:`flightval.actuator_logic.simulate`). ``x0`` defaults to the
        initial state. Returns the states (N+1 x n) and the exact rule's modes.
        """
        actuators = self.simulated_actuators()
        if modes is not None:
            actuators = [a for a in actuators if a.name in modes]
        A, B, c = self.sample_models()
        return simulate(A, B, self.initial_vector() if x0 is None else x0, self.input_sequence(control), actuators,
                        modes, logic, offset=c)
