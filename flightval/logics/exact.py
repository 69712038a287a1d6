"""The exact discrete actuator rule as a logic: three groups of regions per actuator and sample.

docs/design.md, "The exact discrete actuator rule": every state has exactly
one successor. :func:`exact_regions` is the one definition of the regions,
as inequalities in (p~, v~), the limits and a margin
(:class:`flightval.actuator_logic.Margins`). The simulator evaluates them
without margin (:func:`exact_rule`, which is
:func:`flightval.actuator_logic.exact_successor`); the MILP states them with
the margin :data:`MARGINS` (:func:`exact_disjunctions`), so that every
solution lies that far inside the region whose successor it uses
(docs/design.md, "The margin δ"). The auxiliary variables q and w are the
clipped predictions.
"""

from __future__ import annotations

from flightval.actuator_logic import Clip, Disjunct, Limits, Logic, Margins
from flightval.errors import FlightvalError

#: The margin δ the MILP keeps from every switching surface a perturbation can move
#: (docs/design.md, "The margin δ"): 1e-5 rad on conditions on p~ and 1e-4 rad/s on
#: conditions on v~. HiGHS's feasibility tolerance (flightval.solve.FEASIBILITY_TOLERANCE
#: = 1e-7) holds in its presolved, scaled problem: for v~, whose rows have coefficients up
#: to 64 (dt wn^2 = 32 on the position), that is up to 6.4e-6 rad/s; with 1e-6 rad on p~
#: HiGHS 1.16 once accepted a point 1e-6 outside a region (then reported "Solve error"
#: after postsolve). Each margin stands well above that, so a point the solver accepts on a
#: region's inner edge is still inside the exact rule's region, and stays below what the
#: optimum notices (README, "The margin δ and what it costs").
MARGINS = Margins(position=1e-5, rate=1e-4)

GROUPS = (("position_clip", ("inside", "below", "above", "unused")),
          ("rate_clip", ("mid", "low", "high", "unused")),
          ("stop", ("core", "rising", "falling", "lower_stop", "upper_stop")))
#: The order in which the rule tries each group's regions. Without margin,
#: neighbouring regions share their boundary: a stop comes before moving (the
#: stops are closed), a clip's unclipped case before its limits (the rule names
#: a rate limited only beyond the limit; both give the same value there).
RULE_ORDER = {"position_clip": ("inside", "below", "above"), "rate_clip": ("mid", "low", "high"),
              "stop": ("lower_stop", "upper_stop", "core", "rising", "falling")}
#: Where a trajectory lies within the margins of several modes, the order in which to move it into one
#: (flightval.heuristic): the rule's, a stop before moving and a clip's own case before its limits (a rate
#: exactly at its limit is the rule's "mid"; the limit's mode would ask for more rate than the limit),
#: after a clip's unused case, which asks for nothing.
NEAR_SURFACE_ORDER = (("position_clip", ("unused",) + RULE_ORDER["position_clip"]),
                      ("rate_clip", ("unused",) + RULE_ORDER["rate_clip"]),
                      ("stop", RULE_ORDER["stop"]))
_STOP_NAMES = {"lower_stop": "lower_position", "upper_stop": "upper_position"}
#: The rule's modes (Algorithm 1's names) in which a surface is held on a stop.
STOP_MODES = tuple(_STOP_NAMES.values())
_MOVING = ("core", "rising", "falling")
_RATE_NAMES = {"low": "lower_rate", "high": "upper_rate"}


def exact_regions(p_pred, v_pred, limits: Limits, margins: Margins = Margins()):
    """Each mode's region as inequalities ``e <= 0``, per group (position_clip, rate_clip, stop).

    Returns three tuples of (mode, inequalities) in the order of
    :data:`GROUPS`. ``margins`` shrink every region by ``margins.position``
    (rad) on its conditions on p~ and ``margins.rate`` (rad/s) on its
    conditions on v~, except the stops' own condition on p~ where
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
    for (group, _), regions in zip(GROUPS, exact_regions(p_pred, v_pred, limits)):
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
    return _STOP_NAMES.get(modes["stop"]) or _RATE_NAMES.get(modes["rate_clip"], "free")


def exact_rule(p_pred: float, v_pred: float, limits: Limits) -> tuple[float, float, str]:
    """The exact discrete actuator rule: (p+ rad, v+ rad/s, mode named as in Algorithm 1) at (p~, v~)."""
    modes = rule_modes(p_pred, v_pred, limits)
    return (*exact_mode_successor(modes, p_pred, v_pred, limits), rule_mode_name(modes))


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

    in_stop = modes["stop"] in _STOP_NAMES
    stop_depth = depth(2, modes["stop"]) if in_stop else max(depth(2, mode) for mode in _MOVING)
    return stop_depth if in_stop else min(stop_depth, depth(1, modes["rate_clip"]))


def exact_disjunctions(p_pred, v_pred, p_next, v_next, q, w, limits: Limits, margins: Margins = MARGINS):
    """The exact rule as three disjunctions (position clip, rate clip, stop): :func:`exact_regions` with
    ``margins``, and each mode's successor as equalities in the auxiliaries ``q`` = clip(p~) and
    ``w`` = clip(v~) and (p+, v+). Each group's complement mode comes first. Arguments are numbers or
    CasADi expressions (rad, rad/s)."""
    lo, hi, vlo, vhi = limits.position_min, limits.position_max, limits.rate_min, limits.rate_max
    moving = [p_next - q, v_next - w]
    successors = {"inside": [q - p_pred], "below": [q - lo], "above": [q - hi], "unused": [],
                  "mid": [w - v_pred], "low": [w - vlo], "high": [w - vhi],
                  "core": moving, "rising": moving, "falling": moving,
                  "lower_stop": [p_next - lo, v_next], "upper_stop": [p_next - hi, v_next]}
    return tuple([Disjunct(mode, list(inequalities), list(successors[mode])) for mode, inequalities in regions]
                 for regions in exact_regions(p_pred, v_pred, limits, margins))


_POSITION_CLIP, _RATE_CLIP = Clip("position_clip", "position"), Clip("rate_clip", "rate")


def _disjunctions(p_pred, v_pred, p_next, v_next, aux: dict, limits: Limits, margins: Margins) -> list[list[Disjunct]]:
    """The three groups, with q and w from ``aux``: the :class:`Logic` signature."""
    return list(exact_disjunctions(p_pred, v_pred, p_next, v_next, aux[_POSITION_CLIP.name],
                                   aux[_RATE_CLIP.name], limits, margins))


EXACT = Logic(
    "exact",
    GROUPS,
    aux=(_POSITION_CLIP, _RATE_CLIP),
    disjunctions=_disjunctions,
    successor=exact_mode_successor,
    rule_mode=rule_mode_name,
    # a clip case that takes part in no successor: only in a stop (docs/design.md, "Unused clip cases")
    only_with=((("position_clip", "unused"), ("stop", ("lower_stop", "upper_stop"))),
               (("rate_clip", "unused"), ("stop", ("lower_stop", "upper_stop")))),
    rest_modes=(("stop", "lower_stop"), ("stop", "upper_stop")),
    near_surface_order=NEAR_SURFACE_ORDER,
    # with one bound per state, HiGHS 1.16 was seen to declare a feasible fixed-command instance infeasible
    per_sample_bounds=True)
