"""The exact discrete actuator rule as a logic: three groups of regions per actuator and sample.

docs/design.md, "The exact discrete actuator rule": every state has exactly
one successor. The regions are one definition,
:func:`flightval.actuator_logic.exact_regions`, as inequalities in (p~, v~),
the limits and a margin (:class:`flightval.actuator_logic.Margins`). The
simulator evaluates them without margin
(:func:`flightval.actuator_logic.exact_successor`); this logic's MILP states
them with the margin :data:`MARGINS` (:func:`exact_disjunctions`), so that
every solution lies that far inside the region whose successor it uses
(docs/design.md, "The margin δ"). The auxiliary variables q and w are the
clipped predictions.
"""

from __future__ import annotations

from flightval.actuator_logic import (
    RULE_ORDER,
    STOP_NAMES,
    Clip,
    Disjunct,
    Limits,
    Logic,
    Margins,
    ModeSequences,
    exact_mode_successor,
    exact_regions,
    rule_mode_name,
    rule_modes,
)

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
#: Where a trajectory lies within the margins of several modes, the order in which to move it into one
#: (flightval.heuristic): the rule's, a stop before moving and a clip's own case before its limits (a rate
#: exactly at its limit is the rule's "mid"; the limit's mode would ask for more rate than the limit),
#: after a clip's unused case, which asks for nothing.
NEAR_SURFACE_ORDER = (("position_clip", ("unused",) + RULE_ORDER["position_clip"]),
                      ("rate_clip", ("unused",) + RULE_ORDER["rate_clip"]),
                      ("stop", RULE_ORDER["stop"]))
#: The rule's modes (Algorithm 1's names) in which a surface is held on a stop.
STOP_MODES = tuple(STOP_NAMES.values())
_MOVING = ("core", "rising", "falling")
#: The rule's names (Algorithm 1's modes) as this logic's modes, one per group: how another logic's point
#: carries over.
RULE_MODES_AS_EXACT = {
    "free": {"position_clip": "inside", "rate_clip": "mid", "stop": "core"},
    "lower_rate": {"position_clip": "inside", "rate_clip": "low", "stop": "falling"},
    "upper_rate": {"position_clip": "inside", "rate_clip": "high", "stop": "rising"},
    "lower_position": {"position_clip": "unused", "rate_clip": "unused", "stop": "lower_stop"},
    "upper_position": {"position_clip": "unused", "rate_clip": "unused", "stop": "upper_stop"},
}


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


def from_rule_modes(names: list[str]) -> dict[str, list[str]]:
    """The rule's mode names per block (:data:`flightval.actuator_logic.RULE_MODES`) as this logic's modes
    per group and block.

    A surface leaving a stop starts from p~ on the limit, where ``core`` (δ
    inside) does not hold: the first moving block after a lower stop is
    ``rising``, after an upper stop ``falling``.
    """
    pattern = {group: [RULE_MODES_AS_EXACT[name][group] for name in names] for group, _ in GROUPS}
    leaving = {"lower_stop": "rising", "upper_stop": "falling"}
    stops = pattern["stop"]
    pattern["stop"] = [leaving.get(stops[b - 1], m) if b and m == "core" else m for b, m in enumerate(stops)]
    return pattern


EXACT = Logic(
    "exact",
    GROUPS,
    aux=(_POSITION_CLIP, _RATE_CLIP),
    disjunctions=_disjunctions,
    successor=exact_mode_successor,
    rule_mode=rule_mode_name,
    from_rule_modes=from_rule_modes,
    # a clip case that takes part in no successor: only in a stop (docs/design.md, "Unused clip cases")
    only_with=((("position_clip", "unused"), ("stop", ("lower_stop", "upper_stop"))),
               (("rate_clip", "unused"), ("stop", ("lower_stop", "upper_stop")))),
    margins=MARGINS,
    rest_modes=(("stop", "lower_stop"), ("stop", "upper_stop")),
    near_surface_order=NEAR_SURFACE_ORDER,
    # with one bound per state, HiGHS 1.16 was seen to declare a feasible fixed-command instance infeasible
    per_sample_bounds=True,
    # after a stop the surface stays or moves away from it; a rate clip takes no part in a stop
    mode_sequences=ModeSequences(stop=("stop", "lower_stop", "upper_stop"), after_lower=("rising",),
                                 after_upper=("falling",), slewing=("rate_clip", ("low", "high")),
                                 slewing_allowed_in=("lower_stop", "upper_stop")))
