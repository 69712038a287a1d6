"""Properties of the exact discrete actuator rule, for any limits and prediction (hypothesis).

docs/design.md, "The exact discrete actuator rule": (1) p~ <= p_lb and v~ <= 0
rests on the lower stop, (2) otherwise p~ >= p_ub and v~ >= 0 on the upper
one, (3) otherwise both predictions are clipped. That text is the oracle
here; :func:`exact_successor` and the regions of :mod:`flightval.logics.exact`
(what the MILP states, with the margin δ) are checked against it. The
predictions are drawn on the switching surfaces too (p~ at a stop, v~ zero or
at a rate limit), where neighbouring regions meet.
"""

import itertools

from hypothesis import given, settings
from hypothesis import strategies as st

from flightval.actuator_logic import Limits, Margins, exact_successor
from flightval.logics.exact import EXACT, GROUPS, MARGINS, STOP_MODES, exact_mode_successor, exact_regions

MOVING = ("core", "rising", "falling")
#: Algorithm 1's names, which the rule's third return value uses.
RULE_MODE_NAMES = (*STOP_MODES, "free", "lower_rate", "upper_rate")

limits = st.builds(
    lambda lower, width, rate_min, rate_max: Limits(lower, lower + width, rate_min, rate_max),
    st.floats(-0.6, 0.5), st.floats(1e-3, 0.8), st.floats(-3.0, -1e-3), st.floats(1e-3, 3.0))


@st.composite
def predictions(draw):
    """(p~ rad, v~ rad/s, limits): anywhere, or exactly on a switching surface, or a hair either side of it."""
    bounds = draw(limits)
    near = st.sampled_from((-1e-9, 0.0, 1e-9))
    p = draw(st.floats(-2.0, 2.0) | st.sampled_from((bounds.position_min, bounds.position_max)).flatmap(
        lambda surface: near.map(lambda hair: surface + hair)))
    v = draw(st.floats(-6.0, 6.0) | st.sampled_from((0.0, bounds.rate_min, bounds.rate_max)).flatmap(
        lambda surface: near.map(lambda hair: surface + hair)))
    return p, v, bounds


def documented_rule(p, v, bounds):
    """The rule as docs/design.md writes it: (p+, v+, which case)."""
    if p <= bounds.position_min and v <= 0.0:
        return bounds.position_min, 0.0, "lower_stop"
    if p >= bounds.position_max and v >= 0.0:
        return bounds.position_max, 0.0, "upper_stop"
    return (min(max(p, bounds.position_min), bounds.position_max),
            min(max(v, bounds.rate_min), bounds.rate_max), "moving")


def holding(p, v, bounds, margins=Margins()):
    """Per group, the modes whose region (with ``margins``) holds (p~, v~)."""
    return {group: {mode for mode, inequalities in regions if all(e <= 0.0 for e in inequalities)}
            for (group, _), regions in zip(GROUPS, exact_regions(p, v, bounds, margins))}


def stop_cases(modes):
    """Which of the rule's three cases the stop group's regions say hold: a moving mode is case 3."""
    return {mode if mode in ("lower_stop", "upper_stop") else "moving" for mode in modes["stop"]}


@given(predictions())
def test_the_successor_is_the_documented_rule_and_within_the_limits(case):
    p, v, bounds = case
    p_next, v_next, mode = exact_successor(p, v, bounds)
    expected_p, expected_v, which = documented_rule(p, v, bounds)
    assert (p_next, v_next) == (expected_p, expected_v)
    assert bounds.position_min <= p_next <= bounds.position_max
    assert bounds.rate_min <= v_next <= bounds.rate_max
    assert mode in RULE_MODE_NAMES
    assert (mode in STOP_MODES) == (which != "moving")


@given(predictions())
def test_exactly_one_case_of_the_rule_holds_off_its_surfaces_and_its_first_one_on_them(case):
    """The regions without margin cover every prediction, the two stops never meet, and off the switching
    surfaces exactly one of the rule's cases holds; on them the rule takes the first (a stop before moving)."""
    p, v, bounds = case
    cases = stop_cases(holding(p, v, bounds))
    assert cases and not {"lower_stop", "upper_stop"} <= cases
    on_a_surface = p in (bounds.position_min, bounds.position_max) or v == 0.0
    assert on_a_surface or len(cases) == 1
    assert documented_rule(p, v, bounds)[2] in cases


@given(predictions())
def test_each_clip_case_that_holds_gives_the_clipped_prediction(case):
    """Where two cases of a clip meet (at a limit) they agree, so q and w are determined everywhere."""
    p, v, bounds = case
    modes = holding(p, v, bounds)
    assert modes["position_clip"] - {"unused"} and modes["rate_clip"] - {"unused"}
    clipped_p, clipped_v = (min(max(p, bounds.position_min), bounds.position_max),
                            min(max(v, bounds.rate_min), bounds.rate_max))
    for position_case, rate_case in itertools.product(modes["position_clip"] - {"unused"},
                                                      modes["rate_clip"] - {"unused"}):
        moving = {"position_clip": position_case, "rate_clip": rate_case, "stop": "core"}
        assert exact_mode_successor(moving, p, v, bounds) == (clipped_p, clipped_v)


@given(predictions(), st.sampled_from(((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))))
def test_with_the_margins_no_prediction_gets_a_second_successor(case, resting):
    """The MILP's regions (shrunk by δ, a resting surface's own stop condition exempt) lie inside the rule's,
    meet no other case of the rule, admit a choice of modes wherever the prediction is more than δ from every
    switching surface (nearer, none may: exception (a) of docs/design.md), and every choice they admit gives
    the rule's successor."""
    p, v, bounds = case
    margins = MARGINS.at_rest(*resting)
    shrunk, plain = holding(p, v, bounds, margins), holding(p, v, bounds)
    assert all(shrunk[group] <= plain[group] for group in plain)
    assert len(stop_cases(shrunk)) <= 1
    expected = documented_rule(p, v, bounds)[:2]
    allowed = [modes for modes in (dict(zip(shrunk, choice)) for choice in itertools.product(*shrunk.values()))
               if all(modes[group] != mode or modes[other] in others for (group, mode), (other, others)
                      in EXACT.only_with)]
    far = (min(abs(p - bounds.position_min), abs(p - bounds.position_max)) > margins.position
           and min(abs(v), abs(v - bounds.rate_min), abs(v - bounds.rate_max)) > margins.rate)
    assert allowed or not far
    assert all(exact_mode_successor(modes, p, v, bounds) == expected for modes in allowed), allowed


@given(limits, st.floats(0.0, 1.0), st.floats(0.0, 1.0))
@settings(max_examples=200)
def test_inside_the_limits_the_successor_is_the_unsaturated_prediction(bounds, along_p, along_v):
    """Strictly between the stops, or on one with the rate not pushing into it, the rule changes nothing."""
    # min(): the sum can round past the upper limit
    p = min(bounds.position_min + along_p * (bounds.position_max - bounds.position_min), bounds.position_max)
    v = min(bounds.rate_min + along_v * (bounds.rate_max - bounds.rate_min), bounds.rate_max)
    p_next, v_next, mode = exact_successor(p, v, bounds)
    pushing_into_a_stop = (p == bounds.position_min and v < 0.0) or (p == bounds.position_max and v > 0.0)
    resting_on_a_stop = (p == bounds.position_min and v <= 0.0) or (p == bounds.position_max and v >= 0.0)
    assert (p_next, v_next) == ((p, 0.0) if pushing_into_a_stop else (p, v))
    assert mode in (STOP_MODES if resting_on_a_stop else ("free",))
