"""Actuator logic: the shared vocabulary of saturation as disjunctions, and the hybrid simulator.

Per actuator and sample k the discrete model predicts, without saturation,
position p~ = a_p' x_k + b_p' u_k and rate v~ = a_v' x_k + b_v' u_k. A
:class:`Logic` decides the successor (p+, v+). It states that decision as
*disjunctions* (exactly one disjunct holds, each a set of linear
constraints); turning a disjunction into mixed-integer rows is a separate,
swappable step, an encoder of :mod:`flightval.transcription.encoders`
(docs/design.md, "Big-M from bounds, and the hull").

The logics themselves are data, one module each in :mod:`flightval.logics`:
the paper's Algorithm 1 (``ALGORITHM1``, ill posed: docs/design.md, "Why
Algorithm 1 is ill posed") and the exact rule (``EXACT``). Their names stay
importable from here. :func:`exact_successor` is the rule with exactly one
successor for every state and input, which defines what the discrete
actuator does (docs/design.md, "The exact discrete actuator rule"): the
exact logic's regions (:func:`flightval.logics.exact.exact_regions`)
evaluated with no margin, the same definition the MILP states with the
margin δ (:class:`Margins`; docs/design.md, "The margin δ").
:func:`simulate` applies it along a trajectory.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Callable

import numpy as np

from flightval.errors import FlightvalError


@dataclass(frozen=True)
class Limits:
    """Position (rad) and rate (rad/s) limits of one actuator, in the model's deviation variables."""

    position_min: float
    position_max: float
    rate_min: float
    rate_max: float


@dataclass(frozen=True)
class Margins:
    """How far inside its region a logic keeps each prediction (docs/design.md, "The margin δ").

    ``position`` (rad) applies to every condition on p~ a perturbation of the
    command can move, ``rate`` (rad/s) to every condition on v~. ``resting``
    is (lower, upper), numbers or expressions in [0, 1]: 1 where p~ is pinned
    exactly on that stop (the surface rests on it and the position row is
    p + c v), which exempts that stop's own condition on p~ from the margin.
    ``Margins()`` is the exact rule itself.
    """

    position: float = 0.0
    rate: float = 0.0
    resting: tuple = (0.0, 0.0)

    def stop_position(self) -> tuple:
        """The margins on the lower stop's p~ <= p_lb and the upper stop's p~ >= p_ub (rad)."""
        return tuple(self.position * (1 - r) for r in self.resting)

    def at_rest(self, lower, upper) -> Margins:
        """These margins with ``resting`` = (lower, upper)."""
        return Margins(self.position, self.rate, (lower, upper))


@dataclass
class Disjunct:
    """One alternative: every ``inequalities`` expression <= 0 and every ``equalities`` expression == 0."""

    mode: str
    inequalities: list
    equalities: list


@dataclass
class Disjunction:
    """Exactly one of ``disjuncts`` holds; ``indicators[i]`` (affine in binaries) is 1 for the one that does.

    ``samples`` are the samples it holds over (one block), for encoders that
    add the block's dynamics to every disjunct.
    """

    name: str
    disjuncts: list[Disjunct]
    indicators: list
    samples: range | None = None


@dataclass(frozen=True)
class Clip:
    """An auxiliary variable of a logic: the predicted position or rate clipped to its limits.

    ``of`` is ``"position"`` (q = clip(p~, p_lb, p_ub)) or ``"rate"`` (w = clip(v~, v_lb, v_ub)).
    """

    name: str
    of: str

    def bounds(self, limits: Limits) -> tuple[float, float]:
        """The clip range, rad or rad/s."""
        if self.of == "position":
            return limits.position_min, limits.position_max
        return limits.rate_min, limits.rate_max

    def state_index(self, actuator: SimulatedActuator) -> int:
        """The state whose prediction is clipped."""
        return actuator.position_index if self.of == "position" else actuator.rate_index

    def value(self, p_pred: float, v_pred: float, limits: Limits) -> float:
        """The clipped prediction at (p~, v~)."""
        lo, hi = self.bounds(limits)
        return min(max(p_pred if self.of == "position" else v_pred, lo), hi)


@dataclass(frozen=True)
class Logic:
    """A way of stating an actuator's saturation as disjunctions (the encoding comes later).

    ``groups`` names each disjunction and its modes; a group's first mode is
    the complement of the others (no binary of its own). ``aux`` are the
    auxiliary variables per sample. ``disjunctions(p_pred, v_pred, p_next,
    v_next, aux, limits, margins)`` gives one list of disjuncts per group, in
    the order of ``groups`` and of each group's modes (``aux`` maps each
    auxiliary's name to its variable; ``margins`` are :class:`Margins`, which
    a logic that is not exact ignores); ``successor(modes, p_pred, v_pred,
    limits)`` gives (p+, v+) with ``modes`` one mode per group, and
    ``rule_mode(modes)`` names them as the exact rule does (Algorithm 1's
    mode names). ``rest_modes`` are the (group, mode) of the lower and the
    upper stop, whose own condition on p~ a resting surface meets exactly;
    empty for a logic without margins. ``near_surface_order`` gives per
    group the order in which to prefer modes that a trajectory lies within
    the margins of (the rule's choice where its regions meet); empty: the
    saturated ones first. ``per_sample_bounds`` asks for
    per-sample state bounds in the encoding by default.
    """

    name: str
    groups: tuple[tuple[str, tuple[str, ...]], ...]
    aux: tuple[Clip, ...]
    disjunctions: Callable[..., list[list[Disjunct]]]
    successor: Callable[[dict, float, float, Limits], tuple[float, float]]
    rule_mode: Callable[[dict], str]
    #: ((group, mode), (other group, its modes)): the mode may be taken only with one of those
    only_with: tuple = ()
    rest_modes: tuple = ()
    near_surface_order: tuple = ()
    per_sample_bounds: bool = False
    #: Whether every trajectory within the limits is one of the logic's with each group in its complement
    #: mode (Algorithm 1's ``free`` holds anywhere; the exact rule's ``core`` only a margin inside).
    complement_fits_within_limits: bool = False

    def valid_modes(self, p_pred: float, v_pred: float, limits: Limits, tolerance: float = 1e-9,
                    margins: Margins = Margins()) -> dict[str, list[str]]:
        """Per group, the modes whose conditions hold at (p~, v~) with ``margins`` (none: the exact rule's
        regions) and whose successor is the exact rule's."""
        p_exact, v_exact, _ = exact_successor(p_pred, v_pred, limits)
        aux = {clip.name: clip.value(p_pred, v_pred, limits) for clip in self.aux}
        valid = {}
        for (group, _), disjuncts in zip(self.groups, self.disjunctions(p_pred, v_pred, p_exact, v_exact, aux,
                                                                        limits, margins)):
            valid[group] = [d.mode for d in disjuncts if all(float(e) <= tolerance for e in d.inequalities)
                            and all(abs(float(e)) <= 1e-9 for e in d.equalities)]
        for (group, mode), (other, allowed) in self.only_with:
            if mode in valid[group] and not set(valid[other]) & set(allowed):
                valid[group].remove(mode)
        return valid


# --- the discrete actuator ---------------------------------------------------

def exact_successor(p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float, str]:
    """The exact discrete actuator rule (docs/design.md, "The exact discrete actuator rule").

    One successor for every prediction (p~ rad, v~ rad/s): the exact
    logic's regions without margin, a stop before moving
    (:func:`flightval.logics.exact.exact_rule`). Returns (p+, v+, mode), the
    mode named as in Algorithm 1.
    """
    # imported here: the logic's module imports this one's vocabulary
    from flightval.logics.exact import exact_rule
    return exact_rule(p_pred, v_pred, limits)


@dataclass(frozen=True)
class SimulatedActuator:
    """Where an actuator sits in the state vector, and its limits."""

    name: str
    position_index: int
    rate_index: int
    limits: Limits


def _per_sample(array: np.ndarray | None, samples: int, ndim: int, what: str) -> np.ndarray | None:
    """``array`` as one entry per sample: repeated when it has ``ndim`` dimensions, as given when one more."""
    if array is None:
        return None
    array = np.asarray(array, dtype=float)
    if array.ndim == ndim:
        return np.broadcast_to(array, (samples, *array.shape))
    if array.ndim != ndim + 1 or array.shape[0] != samples:
        raise FlightvalError(f"simulate: {what} must have {ndim} dimensions (one model) or {ndim + 1} with "
                             f"{samples} samples first (one per sample), got shape {array.shape}")
    return array


def simulate(A: np.ndarray, B: np.ndarray, x0: np.ndarray, inputs: np.ndarray,
             actuators: list[SimulatedActuator], modes: dict | None = None, logic: Logic | None = None,
             offset: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, list[str]]]:
    """Simulate x_{k+1} = A_k x_k + B_k u_k (+ c_k) with saturating actuators.

    Each actuator's (p+, v+) replaces the linear prediction: by the exact rule
    when ``modes`` is None (the hybrid simulator), else by ``logic``'s
    successor in the given modes (``modes[actuator][group][k]``), a replay of
    a MILP's mode sequence.

    Parameters
    ----------
    A, B : ndarray
        One model, (n, n) and (n, m), or one per sample, (N, n, n) and (N, n, m).
    x0 : ndarray
        Initial state (n).
    inputs : ndarray
        Inputs per sample (N x m).
    offset : ndarray, optional
        Affine term c: one (n) or one per sample (N x n); zero when None.

    Returns the states (N+1 x n) and the exact rule's mode of every actuator at every sample.
    """
    N = inputs.shape[0]
    A_k, B_k, c_k = _per_sample(A, N, 2, "A"), _per_sample(B, N, 2, "B"), _per_sample(offset, N, 1, "offset")
    X = np.empty((N + 1, len(x0)))
    X[0] = x0
    taken = {a.name: [] for a in actuators}
    for k in range(N):
        x = A_k[k] @ X[k] + B_k[k] @ inputs[k]
        if c_k is not None:
            x = x + c_k[k]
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


#: Names that moved to a logic's own module (flightval.logics), still importable from here.
_MOVED = {"MODES": "algorithm1", "ALGORITHM1": "algorithm1", "algorithm1_disjuncts": "algorithm1",
          "mode_successor": "algorithm1", "mode_condition_violation": "algorithm1",
          "MARGINS": "exact", "EXACT": "exact", "exact_disjunctions": "exact", "exact_regions": "exact"}


def __getattr__(name: str):
    # imported on first use: the logics' modules import this one for the vocabulary above
    if name in _MOVED:
        return getattr(importlib.import_module(f"flightval.logics.{_MOVED[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
