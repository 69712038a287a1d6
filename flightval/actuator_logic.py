"""Actuator logic: the shared vocabulary of saturation as disjunctions, the exact rule, and the hybrid simulator.

Per actuator and sample k the discrete model predicts, without saturation,
position p~ = a_p' x_k + b_p' u_k and rate v~ = a_v' x_k + b_v' u_k. A
:class:`Logic` decides the successor (p+, v+). It states that decision as
*disjunctions* (exactly one disjunct holds, each a set of linear
constraints); turning a disjunction into mixed-integer rows is a separate,
swappable step, an encoder of :mod:`flightval.transcription.encoders`
(docs/design.md, "Big-M from bounds, and the hull").

The logics themselves are data, one module each in :mod:`flightval.logics`,
which import this one and never the other way: the paper's Algorithm 1 and
the exact rule's logic. What the discrete actuator does is defined here:
:func:`exact_successor` is the rule with exactly one successor for every
state and input (docs/design.md, "The exact discrete actuator rule"), the
regions of :func:`exact_regions` evaluated with no margin, the same
definition the exact logic's MILP states with the margin δ (:class:`Margins`;
docs/design.md, "The margin δ"). :func:`simulate` applies it along a
trajectory.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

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
class ModeSequences:
    """Which of a logic's modes may follow a stop, and which slew at a rate limit, for the mode-sequence
    cuts (:mod:`flightval.transcription.cuts`; docs/design.md, "Cuts on mode sequences").

    ``stop`` is (group, lower stop's mode, upper stop's mode). ``after_lower``
    (``after_upper``) are the modes of that group that may follow a block at
    the lower (upper) stop besides the stop itself, the group's complement
    mode written as None, and ``..._in_one_sample`` those that may follow it
    only in a block of one sample. ``slewing`` is (group, the modes that hold
    the rate at a limit), or None for a logic without rate modes;
    ``slewing_allowed_in`` are the stop modes in which those stay allowed.
    """

    stop: tuple[str, str, str]
    after_lower: tuple = ()
    after_upper: tuple = ()
    after_lower_in_one_sample: tuple = ()
    after_upper_in_one_sample: tuple = ()
    slewing: tuple[str, tuple[str, ...]] | None = None
    slewing_allowed_in: tuple = ()


@dataclass(frozen=True)
class Logic:
    """A way of stating an actuator's saturation as disjunctions (the encoding comes later): everything
    the transcription, the simulator, the heuristic and the run folder need to know of it.

    ``groups`` names each disjunction and its modes; a group's first mode is
    the complement of the others (no binary of its own). ``aux`` are the
    auxiliary variables per sample. ``disjunctions(p_pred, v_pred, p_next,
    v_next, aux, limits, margins)`` gives one list of disjuncts per group, in
    the order of ``groups`` and of each group's modes (``aux`` maps each
    auxiliary's name to its variable; ``margins`` are :class:`Margins`, which
    a logic without margins ignores); ``successor(modes, p_pred, v_pred,
    limits)`` gives (p+, v+) with ``modes`` one mode per group.

    How a point carries to and from another logic: ``rule_mode(modes)``
    names one sample's or block's modes as the exact rule does
    (:data:`RULE_MODES`), and ``from_rule_modes(names)`` turns such names,
    one per block, into this logic's modes per group and block. A pattern of
    one logic is another's through these two.

    ``margins`` are the margin δ the transcription states the regions with
    unless told otherwise (``Margins()``: none). ``rest_modes`` are the
    (group, mode) of the lower and the upper stop, whose own condition on p~
    a resting surface meets exactly; empty for a logic without margins.
    ``near_surface_order`` gives per group the order in which to prefer
    modes that a trajectory lies within the margins of (the rule's choice
    where its regions meet); empty: the saturated ones first.
    ``per_sample_bounds`` asks for per-sample state bounds in the encoding by
    default. ``mode_sequences`` says which cuts on mode sequences hold
    (None: none are known).
    """

    name: str
    groups: tuple[tuple[str, tuple[str, ...]], ...]
    aux: tuple[Clip, ...]
    disjunctions: Callable[..., list[list[Disjunct]]]
    successor: Callable[[dict, float, float, Limits], tuple[float, float]]
    rule_mode: Callable[[dict], str]
    from_rule_modes: Callable[[list[str]], dict[str, list[str]]]
    #: ((group, mode), (other group, its modes)): the mode may be taken only with one of those
    only_with: tuple = ()
    margins: Margins = Margins()
    rest_modes: tuple = ()
    near_surface_order: tuple = ()
    per_sample_bounds: bool = False
    #: Whether every trajectory within the limits is one of the logic's with each group in its complement
    #: mode (Algorithm 1's ``free`` holds anywhere; the exact rule's ``core`` only a margin inside).
    complement_fits_within_limits: bool = False
    mode_sequences: ModeSequences | None = None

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

    def carried_from(self, source: Logic, blocks: dict[str, list[str]]) -> dict[str, list[str]]:
        """``source``'s modes per group and block as this logic's: kept where ``source`` is this logic,
        else through the rule's names (``source.rule_mode``, then :attr:`from_rule_modes`)."""
        if source.name == self.name:
            return {group: list(modes) for group, modes in blocks.items()}
        count = len(next(iter(blocks.values())))
        return self.from_rule_modes([source.rule_mode({group: modes[b] for group, modes in blocks.items()})
                                     for b in range(count)])


# --- the discrete actuator: the exact rule ------------------------------------

#: The exact rule's names of what an actuator does at a sample (Algorithm 1's modes bear the same names).
RULE_MODES = ("free", "lower_rate", "upper_rate", "lower_position", "upper_position")
#: The order in which the rule tries each group's regions (the groups of :func:`exact_regions`). Without
#: margin, neighbouring regions share their boundary: a stop comes before moving (the stops are closed),
#: a clip's unclipped case before its limits (the rule names a rate limited only beyond the limit; both
#: give the same value there).
RULE_ORDER = {"position_clip": ("inside", "below", "above"), "rate_clip": ("mid", "low", "high"),
              "stop": ("lower_stop", "upper_stop", "core", "rising", "falling")}
#: The rule's names of its stop regions and rate clip cases.
STOP_NAMES = {"lower_stop": "lower_position", "upper_stop": "upper_position"}
RATE_NAMES = {"low": "lower_rate", "high": "upper_rate"}
#: The stop group's cases in which the surface moves (not held on a stop).
_MOVING = ("core", "rising", "falling")


#: The margin δ the MILP keeps from every switching surface a perturbation can move
#: (docs/design.md, "The margin δ"): 1e-5 rad on conditions on p~ and 1e-4 rad/s on
#: conditions on v~. HiGHS's feasibility tolerance (flightval.solve.FEASIBILITY_TOLERANCE
#: = 1e-7) holds in its presolved, scaled problem: for v~, whose rows have coefficients up
#: to 64 (dt wn^2 = 32 on the position), that is up to 6.4e-6 rad/s; with 1e-6 rad on p~
#: HiGHS 1.16 once accepted a point 1e-6 outside a region (then reported "Solve error"
#: after postsolve). Each margin stands well above that, so a point the solver accepts on a
#: region's inner edge is still inside the exact rule's region, and stays below what the
#: optimum notices (README, "The margin δ and what it costs").
RULE_MARGINS = Margins(position=1e-5, rate=1e-4)


def exact_regions(p_pred, v_pred, limits: Limits, margins: Margins = Margins()):
    """Each mode's region as inequalities ``e <= 0``, per group (position_clip, rate_clip, stop).

    Returns three tuples of (mode, inequalities) in the order of the
    exact logic's groups (:data:`RULE_ORDER`). ``margins`` shrink every
    region by ``margins.position`` (rad) on its conditions on p~ and
    ``margins.rate`` (rad/s) on its conditions on v~, except the stops' own condition on p~ where
    ``margins.resting`` says p~ is pinned there, and the position clip,
    whose cases give the same q where they meet and which the rule names no
    mode for. Without margins these are the exact rule's regions.
    Arguments are numbers or CasADi expressions.

    position_clip: inside  p_lb <= p~ <= p_ub                q = p~
                   below   p~ <= p_lb                        q = p_lb
                   above   p~ >= p_ub                        q = p_ub
                   unused  (none; only in a stop)
    rate_clip:     mid     v_lb + m_v <= v~ <= v_ub - m_v    w = v~
                   low     v~ <= v_lb - m_v                  w = v_lb
                   high    v~ >= v_ub + m_v                  w = v_ub
                   unused  (none; only in a stop)
    stop:          core        p_lb + m_p <= p~ <= p_ub - m_p     p+ = q,    v+ = w
                   rising      v~ >= m_v, p~ <= p_ub - m_p        p+ = q,    v+ = w
                   falling     v~ <= -m_v, p~ >= p_lb + m_p       p+ = q,    v+ = w
                   lower_stop  p~ <= p_lb - m_lo, v~ <= -m_v      p+ = p_lb, v+ = 0
                   upper_stop  p~ >= p_ub + m_hi, v~ >= m_v       p+ = p_ub, v+ = 0

    (m_lo, m_hi = m_p, or 0 where the surface rests on that stop.) core,
    rising and falling together are the rule's "else" branch (not in a
    stop); they share their successor, so their overlaps are harmless.
    """
    lo, hi, vlo, vhi = limits.position_min, limits.position_max, limits.rate_min, limits.rate_max
    mp, mv = margins.position, margins.rate
    m_lo, m_hi = margins.stop_position()
    p, v = p_pred, v_pred
    position_clip = (("inside", (lo - p, p - hi)), ("below", (p - lo,)), ("above", (hi - p,)), ("unused", ()))
    rate_clip = (("mid", (vlo + mv - v, v - (vhi - mv))), ("low", (v - (vlo - mv),)), ("high", (vhi + mv - v,)),
                 ("unused", ()))
    stop = (("core", (lo + mp - p, p - (hi - mp))),
            ("rising", (mv - v, p - (hi - mp))),
            ("falling", (v + mv, lo + mp - p)),
            ("lower_stop", (p - (lo - m_lo), v + mv)),
            ("upper_stop", (hi + m_hi - p, mv - v)))
    return position_clip, rate_clip, stop


def rule_modes(p_pred: float, v_pred: float, limits: Limits) -> dict[str, str]:
    """The exact rule's case of each group at (p~ rad, v~ rad/s): the first of :data:`RULE_ORDER` whose
    region (no margin) holds it. Raises FlightvalError for a prediction that is not a number."""
    chosen = {}
    for group, regions in zip(RULE_ORDER, exact_regions(p_pred, v_pred, limits)):
        holding = {mode for mode, inequalities in regions if all(e <= 0.0 for e in inequalities)}
        found = [mode for mode in RULE_ORDER[group] if mode in holding]
        if not found:
            raise FlightvalError(f"exact rule: the prediction ({p_pred}, {v_pred}) is not a number")
        chosen[group] = found[0]
    return chosen


def exact_mode_successor(modes: dict[str, str], p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float]:
    """(p+ rad, v+ rad/s) in ``modes`` (one per group: position_clip, rate_clip, stop)."""
    if modes["stop"] == "lower_stop":
        return limits.position_min, 0.0
    if modes["stop"] == "upper_stop":
        return limits.position_max, 0.0
    q = {"inside": p_pred, "below": limits.position_min, "above": limits.position_max}[modes["position_clip"]]
    w = {"mid": v_pred, "low": limits.rate_min, "high": limits.rate_max}[modes["rate_clip"]]
    return q, w


def rule_mode_name(modes: dict[str, str]) -> str:
    """The exact rule's name (Algorithm 1's) for the exact logic's ``modes``: a stop, else the rate clip."""
    return STOP_NAMES.get(modes["stop"]) or RATE_NAMES.get(modes["rate_clip"], "free")


def exact_successor(p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float, str]:
    """The exact discrete actuator rule (docs/design.md, "The exact discrete actuator rule").

    One successor for every prediction (p~ rad, v~ rad/s): the regions of
    :func:`exact_regions` without margin, a stop before moving. Returns
    (p+ rad, v+ rad/s, mode), the mode one of :data:`RULE_MODES`.
    """
    modes = rule_modes(p_pred, v_pred, limits)
    return (*exact_mode_successor(modes, p_pred, v_pred, limits), rule_mode_name(modes))


@dataclass(frozen=True)
class SimulatedActuator:
    """Where an actuator sits in the state vector, and its limits."""

    name: str
    position_index: int
    rate_index: int
    limits: Limits


def depth_in_margins(p_pred: float, v_pred: float, limits: Limits, margins: Margins) -> float:
    """How deep inside the exact rule's region (p~ rad, v~ rad/s) lies, in units of ``margins``.

    The largest s such that the point still lies in its region (the rule's
    stop, else the best of the moving ones, and its rate-clip case unless in
    a stop) shrunk by s times ``margins``: at least 1 for every prediction of
    a solution of the MILP. A condition the margins leave alone (a resting
    surface's pinned p~, the position clip) does not limit it; inf where no
    condition does.
    """
    modes = rule_modes(p_pred, v_pred, limits)
    plain = [dict(regions) for regions in exact_regions(p_pred, v_pred, limits)]
    shrunk = [dict(regions) for regions in exact_regions(p_pred, v_pred, limits, margins)]

    def depth(g: int, mode: str) -> float:
        # each condition is e + s margin <= 0 when shrunk by s margins
        pairs = [(e, shrunk_e - e) for e, shrunk_e in zip(plain[g][mode], shrunk[g][mode])]
        return min((-e / margin for e, margin in pairs if margin > 0.0), default=float("inf"))

    in_stop = modes["stop"] in STOP_NAMES
    stop_depth = depth(2, modes["stop"]) if in_stop else max(depth(2, mode) for mode in _MOVING)
    return stop_depth if in_stop else min(stop_depth, depth(1, modes["rate_clip"]))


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
