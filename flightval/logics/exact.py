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
    RULE_MARGINS,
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
)

#: The margin δ of the exact rule (:data:`flightval.actuator_logic.RULE_MARGINS`): what this logic's MILP keeps.
MARGINS = RULE_MARGINS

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
#: The rule's names (Algorithm 1's modes) as this logic's modes, one per group: how another logic's point
#: carries over.
RULE_MODES_AS_EXACT = {
    "free": {"position_clip": "inside", "rate_clip": "mid", "stop": "core"},
    "lower_rate": {"position_clip": "inside", "rate_clip": "low", "stop": "falling"},
    "upper_rate": {"position_clip": "inside", "rate_clip": "high", "stop": "rising"},
    "lower_position": {"position_clip": "unused", "rate_clip": "unused", "stop": "lower_stop"},
    "upper_position": {"position_clip": "unused", "rate_clip": "unused", "stop": "upper_stop"},
}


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
