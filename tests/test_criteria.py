"""Clearance criteria: reading the [criteria] table, each criterion on a flight whose values are known, and the
order-statistics statements on Monte Carlo draws (Wilks's numbers, the binomial formula)."""

import math
from dataclasses import replace

import numpy as np
import pytest

from flightval.criteria import QUANTITIES, Criterion, criteria_from_table, criteria_to_table, evaluate
from flightval.errors import FlightvalError
from flightval.order_statistics import ToleranceBound, confidence_of, draws_needed, order_for
from flightval.perturbations import monte_carlo_from_dict
from flightval.scenario import Scenario, load_scenario
from flightval.toml_table import Invalid

#: Every quantity bounded once, with limits an engineer might write for the reference aircraft.
TABLE = {"phi_tf_abs_max_deg": 5.0, "p_tf_abs_max_deg_s": 3.0, "r_tf_abs_max_deg_s": 2.0,
         "psi_tf_left_min_deg": 30.0, "psi_tf_right_max_deg": 1.0, "phi_abs_max_deg": 60.0,
         "beta_abs_max_deg": 4.0, "altitude_lost_max_m": 50.0, "airspeed_min_mps": 60.0,
         "airspeed_max_mps": 75.0, "nz_min_g": 0.5, "nz_max_g": 2.0}


@pytest.fixture
def trim_at_heading(reference_trim):
    """The reference trim turned to a heading of 100 deg: a heading change is measured from there."""
    return replace(reference_trim, rigid_body=replace(reference_trim.rigid_body, psi_rad=math.radians(100.0)))


def flight(trim):
    """Three samples of a flight from ``trim`` (SI), each quantity's extreme known by hand."""
    return {"psi": np.radians(np.array([100.0, 90.0, 65.0])),  # 35 deg to the left at tf
            "phi": np.radians(np.array([0.0, -50.0, 4.0])),
            "p": np.radians(np.array([0.0, -20.0, 3.5])),
            "r": np.radians(np.array([0.0, -8.0, -1.0])),
            "beta": np.radians(np.array([0.0, -4.5, 1.0])),
            "altitude": trim.altitude_m + np.array([0.0, -20.0, -12.0]),
            "airspeed": np.array([67.0, 61.0, 76.0]),
            "nz": np.array([1.0, 1.4, 0.8])}


def test_every_criterion_is_its_flown_extreme_against_its_limit(trim_at_heading):
    criteria = criteria_from_table(TABLE)
    results = evaluate(criteria, flight(trim_at_heading), trim_at_heading)
    # (value in the criterion's unit, margin): a max bound's margin is limit - value, a min bound's value - limit
    expected = {"phi_tf_abs_max": (4.0, 1.0), "p_tf_abs_max": (3.5, -0.5), "r_tf_abs_max": (1.0, 1.0),
                "psi_tf_left_min": (35.0, 5.0), "psi_tf_right_max": (-35.0, 36.0), "phi_abs_max": (50.0, 10.0),
                "beta_abs_max": (4.5, -0.5), "altitude_lost_max": (20.0, 30.0), "airspeed_min": (61.0, 1.0),
                "airspeed_max": (76.0, -1.0), "nz_min": (0.8, 0.3), "nz_max": (1.4, 0.6)}
    assert list(results) == list(expected)
    for name, (value, margin) in expected.items():
        result = results[name]
        assert result.value == pytest.approx(value, abs=1e-12), name
        assert result.margin == pytest.approx(margin, abs=1e-12), name
        assert result.passed == (margin >= 0.0), name
    assert results["phi_tf_abs_max"].value_si == pytest.approx(math.radians(4.0), abs=1e-15)
    assert [name for name, r in results.items() if not r.passed] == ["p_tf_abs_max", "beta_abs_max", "airspeed_max"]


def test_a_margin_of_zero_passes_and_the_heading_is_the_change_from_the_trim(trim_at_heading):
    signals = flight(trim_at_heading)
    (exactly,) = criteria_from_table({"nz_max_g": 1.4})
    assert evaluate([exactly], signals, trim_at_heading)["nz_max"].passed
    # the same flight from a trim at 65 deg has turned 0 deg at tf (and 35 deg right of where it once pointed)
    at_65 = replace(trim_at_heading, rigid_body=replace(trim_at_heading.rigid_body, psi_rad=math.radians(65.0)))
    left = criteria_from_table({"psi_tf_left_min_deg": 30.0})
    assert evaluate(left, signals, at_65)["psi_tf_left_min"].value == pytest.approx(0.0, abs=1e-12)
    assert evaluate(left, signals, at_65)["psi_tf_left_min"].margin == pytest.approx(-30.0, abs=1e-12)


def test_the_table_reads_back_to_equal_criteria_and_every_quantity_has_a_key():
    criteria = criteria_from_table(TABLE)
    assert criteria_to_table(criteria) == TABLE
    assert criteria_from_table(criteria_to_table(criteria)) == criteria
    assert {c.quantity for c in criteria} == set(QUANTITIES)
    phi = criteria[0]
    assert phi == Criterion("phi_tf_abs_max", "phi_tf_abs", "max", math.radians(5.0), "deg")
    assert (phi.key, phi.limit, phi.words()) == ("phi_tf_abs_max_deg", 5.0, "|phi(tf)| <= 5 deg")
    assert criteria[1].words(2.25) == "|p(tf)| <= 2.25 deg/s"
    assert criteria[8].words() == "the airspeed >= 60 m/s"


@pytest.mark.parametrize("table, says", [
    ({"phi_max_deg": 5.0}, "unknown criterion 'criteria.phi_max_deg': no quantity of that name (known: phi_tf_abs"),
    ({"phi_tf_abs_deg": 5.0}, "criteria.phi_tf_abs_deg: no bound after phi_tf_abs; write phi_tf_abs_max_deg"),
    ({"phi_tf_abs_most_deg": 5.0}, "criteria.phi_tf_abs_most_deg: no bound after phi_tf_abs; write "
                                   "phi_tf_abs_max_deg (at most) or phi_tf_abs_min_deg (at least)"),
    ({"p_tf_abs_max_deg": 5.0}, "criteria.p_tf_abs_max_deg: unit suffix '_deg' for p_tf_abs; write "
                                "p_tf_abs_max_deg_s (p_tf_abs is in deg_s)"),
    ({"airspeed_min": 50.0}, "criteria.airspeed_min: no unit suffix for airspeed; write airspeed_min_mps"),
    ({"nz_max_g": "2"}, 'criteria.nz_max_g must be a number, got a string ("2")'),
    ({"nz_max_g": math.inf}, "criteria.nz_max_g must be a finite number, got inf"),
    ({"beta_abs_max_deg": -1.0}, "criteria.beta_abs_max_deg must not be negative (|beta| never is), got -1.0"),
    ({"nz_max_g": 0.5, "nz_min_g": 1.5}, "criteria: nz_min_g (1.5) is above nz_max_g (0.5): no flight passes both"),
])
def test_a_bad_criterion_is_one_line_naming_its_key(table, says):
    with pytest.raises(Invalid) as error:
        criteria_from_table(table)
    assert str(error.value).startswith(says)
    assert "\n" not in str(error.value)


def test_a_scenario_reads_writes_and_refuses_its_criteria(tmp_path):
    reference = load_scenario()
    assert reference.criteria == ()
    assert "criteria" not in reference.to_dict()  # a scenario without criteria is written as before
    data = {**reference.to_dict(), "criteria": TABLE}
    scenario = Scenario.from_dict(data)
    assert scenario.criteria == criteria_from_table(TABLE)
    path = tmp_path / "with-criteria.toml"
    path.write_text(scenario.to_toml())
    assert "[criteria]\nphi_tf_abs_max_deg = 5.0\n" in path.read_text()
    assert load_scenario(path) == scenario
    with pytest.raises(FlightvalError, match=r"^scenario bad: unknown criterion 'criteria.heading_min_deg'"):
        Scenario.from_dict({**reference.to_dict(), "criteria": {"heading_min_deg": 30.0}}, source="bad")


# --- order statistics ----------------------------------------------------------

@pytest.mark.parametrize("coverage, confidence, order, draws", [
    # published one-sided Wilks sample sizes (e.g. Wilks 1941; the nuclear safety tables of Guba, Makai and Pal 2003)
    (0.95, 0.95, 1, 59), (0.95, 0.95, 2, 93), (0.95, 0.95, 3, 124), (0.95, 0.99, 1, 90),
    (0.90, 0.99, 1, 44), (0.95, 0.90, 1, 45), (0.90, 0.90, 1, 22), (0.99, 0.99, 1, 459),
])
def test_the_draws_needed_are_wilks_numbers(coverage, confidence, order, draws):
    assert draws_needed(coverage, confidence, order) == draws
    assert confidence_of(draws, order, coverage) >= confidence > confidence_of(draws - 1, order, coverage)
    assert order_for(draws, coverage, confidence) == order


def test_the_confidence_is_the_binomial_sum_and_for_the_worst_draw_one_minus_p_to_the_n():
    assert confidence_of(59, 1, 0.95) == pytest.approx(1.0 - 0.95**59, rel=1e-12)  # 0.9515
    assert confidence_of(59, 1, 0.95) == pytest.approx(0.95151, abs=1e-5)
    for n, k, p in ((93, 2, 0.95), (124, 3, 0.95), (10, 4, 0.5)):
        beyond = sum(math.comb(n, i) * (1 - p) ** i * p ** (n - i) for i in range(k))
        assert confidence_of(n, k, p) == pytest.approx(1.0 - beyond, rel=1e-10)
    assert draws_needed(0.95, 0.95) == math.ceil(math.log(1 - 0.95) / math.log(0.95))


def test_a_bound_is_the_kth_worst_the_diverged_counted_worst_and_says_so_in_words():
    bound = ToleranceBound.of(93, 0.95, 0.95)
    assert (bound.order, bound.needed) == (2, 59)
    values = [float(v) for v in range(91)] + [None, 200.0]  # one flight diverged: the worst; 200 the 2nd worst
    assert bound.worst(values, larger_is_worse=True) == 200.0
    assert bound.worst(values, larger_is_worse=False) == 0.0  # the smallest is the worst; the diverged one first
    assert bound.words("keep x <= 200") == ("95 % of flights keep x <= 200 with 95 % confidence "
                                            "(the 2nd worst of 93 draws)")
    few = ToleranceBound.of(4, 0.95, 0.95)
    assert (few.order, few.worst([1.0, 2.0, 3.0, 4.0], True)) == (None, None)
    assert few.words("keep x <= 4") == "the statement on 95 % of flights with 95 % confidence needs 59 draws, 4 flown"
    assert ToleranceBound.of(59, 0.95, 0.95).words(None) == ("no statement on 95 % of flights with 95 % confidence: "
                                                            "the worst of 59 draws did not reach tf")


def test_monte_carlo_draws_follow_from_the_statement_asked():
    base = {"seed": 1}
    assert monte_carlo_from_dict({**base, "coverage": 0.95, "confidence": 0.95}, "test").draws == 59
    assert monte_carlo_from_dict({**base, "coverage": 0.95, "confidence": 0.99}, "test").draws == 90
    given = monte_carlo_from_dict({**base, "draws": 4}, "test")
    assert (given.draws, given.bound.order, given.bound.needed) == (4, None, 59)  # 95/95 asked by default
    assert "coverage" not in given.to_dict()  # written as given: an earlier sweep reads back the same
    asked = monte_carlo_from_dict({**base, "draws": 100, "coverage": 0.9}, "test")
    assert (asked.bound.coverage, asked.bound.confidence, asked.bound.order) == (0.9, 0.95, order_for(100, 0.9, 0.95))
    assert monte_carlo_from_dict(asked.to_dict(), "test") == asked


@pytest.mark.parametrize("table, says", [
    ({"seed": 1}, "test: monte_carlo: give draws, or coverage and confidence"),
    ({"seed": 1, "draws": 20, "coverage": 0.95, "confidence": 0.95},
     "test: monte_carlo.draws = 20 is too few for 95 % of flights with 95 % confidence: it needs at least 59"),
    ({"seed": 1, "coverage": 95}, "test: monte_carlo.coverage must be a fraction between 0 and 1 (0.95 for 95 %)"),
    ({"seed": 1, "confidence": 1.0}, "test: monte_carlo.confidence must be a fraction between 0 and 1"),
])
def test_a_bad_statement_is_one_line(table, says):
    with pytest.raises(FlightvalError) as error:
        monte_carlo_from_dict(table, "test")
    assert str(error.value).startswith(says) and "\n" not in str(error.value)
