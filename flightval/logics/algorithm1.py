"""The paper's Algorithm 1: four binaries per actuator, at most one of them set.

========================  ============================  =========================
mode                      condition                     successor
========================  ============================  =========================
free                      (none)                        p+ = p~, v+ = v~
lower_rate                v~ <= v_lb                    v+ = v_lb, p+ = p~
upper_rate                v~ >= v_ub                    v+ = v_ub, p+ = p~
lower_position            p~ <= p_lb and v~ <= 0        p+ = p_lb, v+ = 0
upper_position            p~ >= p_ub and v~ >= 0        p+ = p_ub, v+ = 0
========================  ============================  =========================

It is not well posed (docs/design.md, "Why Algorithm 1 is ill posed"): some
states admit two of these successors, some none.
"""

from __future__ import annotations

from flightval.actuator_logic import RULE_MODES, Disjunct, Limits, Logic, Margins, ModeSequences

#: Algorithm 1's modes are the exact rule's names.
MODES = RULE_MODES


def algorithm1_disjuncts(p_pred, v_pred, p_next, v_next, limits: Limits) -> list[Disjunct]:
    """The paper's Algorithm 1 for one actuator and sample, in the order of ``MODES``.

    ``p_pred``, ``v_pred`` are the predictions (rad, rad/s), ``p_next``,
    ``v_next`` the successor; numbers or CasADi expressions.
    """
    return [
        Disjunct("free", [], [p_next - p_pred, v_next - v_pred]),
        Disjunct("lower_rate", [v_pred - limits.rate_min], [v_next - limits.rate_min, p_next - p_pred]),
        Disjunct("upper_rate", [limits.rate_max - v_pred], [v_next - limits.rate_max, p_next - p_pred]),
        Disjunct("lower_position", [p_pred - limits.position_min, v_pred],
                 [p_next - limits.position_min, v_next]),
        Disjunct("upper_position", [limits.position_max - p_pred, -v_pred],
                 [p_next - limits.position_max, v_next]),
    ]


def mode_successor(mode: str, p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float]:
    """Successor (p+ rad, v+ rad/s) of Algorithm 1 in ``mode``."""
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


def _disjunctions(p_pred, v_pred, p_next, v_next, aux: dict, limits: Limits, margins: Margins) -> list[list[Disjunct]]:
    """Its one group ``mode`` (no auxiliary variables): the :class:`Logic` signature. The paper's
    conditions are closed and take no margin: Algorithm 1 is not exact by design."""
    return [algorithm1_disjuncts(p_pred, v_pred, p_next, v_next, limits)]


def _successor(modes: dict[str, str], p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float]:
    """(p+, v+) in ``modes['mode']``: the :class:`Logic` signature."""
    return mode_successor(modes["mode"], p_pred, v_pred, limits)


ALGORITHM1 = Logic("algorithm1", (("mode", MODES),), aux=(), disjunctions=_disjunctions, successor=_successor,
                   rule_mode=lambda modes: modes["mode"], from_rule_modes=lambda names: {"mode": list(names)},
                   complement_fits_within_limits=True,
                   # after a stop: free or the rate limit away from it; into the stop's own rate limit only
                   # for one sample (one sample of it on the limit is feasible)
                   mode_sequences=ModeSequences(stop=("mode", "lower_position", "upper_position"),
                                                after_lower=(None, "upper_rate"), after_upper=(None, "lower_rate"),
                                                after_lower_in_one_sample=("lower_rate",),
                                                after_upper_in_one_sample=("upper_rate",),
                                                slewing=("mode", ("lower_rate", "upper_rate"))))
