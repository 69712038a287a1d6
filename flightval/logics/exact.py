"""The exact discrete actuator rule as a logic: three disjunctions per actuator and sample.

docs/design.md, "The exact discrete actuator rule": every state has exactly
one successor, the one :func:`flightval.actuator_logic.exact_successor`
computes; the auxiliary variables q and w are the clipped predictions.
"""

from __future__ import annotations

from flightval.actuator_logic import Clip, Disjunct, Limits, Logic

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
    Arguments are numbers or CasADi expressions (rad, rad/s).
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


def exact_mode_successor(modes: dict[str, str], p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float]:
    """(p+ rad, v+ rad/s) in ``modes`` (one per group: position_clip, rate_clip, stop)."""
    if modes["stop"] == "lower_stop":
        return limits.position_min, 0.0
    if modes["stop"] == "upper_stop":
        return limits.position_max, 0.0
    q = {"inside": p_pred, "below": limits.position_min, "above": limits.position_max}[modes["position_clip"]]
    w = {"mid": v_pred, "low": limits.rate_min, "high": limits.rate_max}[modes["rate_clip"]]
    return q, w


_POSITION_CLIP, _RATE_CLIP = Clip("position_clip", "position"), Clip("rate_clip", "rate")


def _disjunctions(p_pred, v_pred, p_next, v_next, aux: dict, limits: Limits) -> list[list[Disjunct]]:
    """The three groups, with q and w from ``aux``: the :class:`Logic` signature."""
    return list(exact_disjunctions(p_pred, v_pred, p_next, v_next, aux[_POSITION_CLIP.name],
                                   aux[_RATE_CLIP.name], limits))


EXACT = Logic(
    "exact",
    (("position_clip", ("inside", "below", "above", "unused")),
     ("rate_clip", ("mid", "low", "high", "unused")),
     ("stop", ("core", "rising", "falling", "lower_stop", "upper_stop"))),
    aux=(_POSITION_CLIP, _RATE_CLIP),
    disjunctions=_disjunctions,
    successor=exact_mode_successor,
    # a clip case that takes part in no successor: only in a stop (docs/design.md, "Unused clip cases")
    only_with=((("position_clip", "unused"), ("stop", ("lower_stop", "upper_stop"))),
               (("rate_clip", "unused"), ("stop", ("lower_stop", "upper_stop")))),
    # with one bound per state, HiGHS 1.16 was seen to declare a feasible fixed-command instance infeasible
    per_sample_bounds=True)
