"""Clearance criteria: reading the [criteria] table, and each criterion on a flight whose values are known."""

import math
from dataclasses import replace

import numpy as np
import pytest

from flightval.criteria import QUANTITIES, Criterion, criteria_from_table, criteria_to_table, evaluate
from flightval.errors import FlightvalError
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
