"""Trim of the reference condition, in JSBSim, and the flight that follows it."""

import math
import re
import xml.etree.ElementTree as ElementTree

import numpy as np
import pytest

from flightval.aircraft import Simulation, rate_state
from flightval.errors import FlightvalError
from flightval.trim import TrimPoint, apply_trim, trim


def test_trim_residuals_within_tolerance(reference_trim):
    r = reference_trim.residuals
    assert max(abs(r[k]) for k in ("u_dot", "v_dot", "w_dot")) < 1e-3
    assert max(abs(r[k]) for k in ("p_dot", "q_dot", "r_dot")) < 1e-4


def test_trim_is_level_flight_of_a_dhc6_class_aircraft(reference_trim, spec):
    # lift equals weight within the normal load factor JSBSim measures
    assert 5500 < reference_trim.mass_kg < 5900
    assert reference_trim.theta_rad == pytest.approx(reference_trim.alpha_rad)
    assert 0.0 < math.degrees(reference_trim.alpha_rad) < 10.0
    assert 0.0 < reference_trim.throttle < 1.0
    assert reference_trim.commands["normal_load_factor"] == pytest.approx(
        math.cos(reference_trim.alpha_rad), abs=0.02)
    # every FCS state is at rest: surfaces at their commands, no rate
    assert all(abs(reference_trim.fcs_states[rate_state(s)]) < 1e-12 for s in spec.surfaces)
    assert list(reference_trim.surfaces_rad) == ["aileron_left", "aileron_right", "rudder", "elevator"]
    # the elevator's integrator holds the trim deflection (the manifest's [trim])
    assert reference_trim.fcs_states["normal_integrator"] == reference_trim.elevator_rad
    assert reference_trim.surfaces_rad["elevator"] == reference_trim.elevator_rad
    assert math.degrees(reference_trim.elevator_rad) == pytest.approx(-1.3822, abs=1e-4)  # README's Trim


def test_thirty_seconds_at_trim_commands_hold_the_condition(trimmed_sim, reference_trim):
    sim = trimmed_sim
    frames = round(30.0 / sim.dt_s)
    altitude, airspeed, heading = [], [], []
    for _ in range(frames // 100):
        sim.step(100)
        rb = sim.rigid_body()
        altitude.append(rb.altitude_m)
        airspeed.append(sim.airspeed_mps())
        heading.append(rb.psi_rad)
    assert sim.time_s == pytest.approx(30.0, abs=1e-6)
    assert np.max(np.abs(np.array(altitude) - 2500.0)) < 10.0
    assert np.max(np.abs(np.array(airspeed) - 67.0)) < 0.5
    assert np.max(np.abs(np.degrees(heading))) < 1.0


def test_trim_round_trips_through_its_dict(reference_trim, spec):
    again = TrimPoint.from_dict(reference_trim.to_dict())
    assert again == reference_trim
    sim = Simulation(spec)
    apply_trim(sim, again)
    d = sim.rigid_body_derivatives()
    assert abs(d["u_dot"]) < 1e-3 and abs(d["w_dot"]) < 1e-3 and abs(d["q_dot"]) < 1e-4


def test_trim_follows_the_condition(spec):
    slow = trim(spec, 2500.0, 60.0)
    fast = trim(spec, 2500.0, 75.0)
    # slower flight needs more lift coefficient, hence more alpha
    assert slow.alpha_rad > fast.alpha_rad


@pytest.mark.parametrize("altitude_m, airspeed_mps, message", [
    (2500.0, 20.0, "cannot trim"),
    (2500.0, 150.0, "cannot trim"),
    (-10.0, 67.0, "altitude"),
    (2500.0, -67.0, "airspeed"),
    (float("nan"), 67.0, "altitude"),
])
def test_untrimmable_conditions_raise_a_clear_error(spec, altitude_m, airspeed_mps, message):
    with pytest.raises(FlightvalError, match=message):
        trim(spec, altitude_m, airspeed_mps)


def _contact_points_in(spec) -> list[tuple[float, float]]:
    """(x, z) of every contact point in the model XML, inches in JSBSim's structural frame (x aft, z up)."""
    root = ElementTree.parse(spec.model_file).getroot()
    return [(float(c.find("location/x").text), float(c.find("location/z").text))
            for c in root.iter("contact")]


@pytest.mark.parametrize("altitude_m", [0.0, 1.0, 2.0])
def test_where_the_landing_gear_is_on_the_ground_the_trim_says_so(spec, altitude_m):
    # these altitudes failed with "alpha -10 deg, throttle at its limit ... outside its envelope"
    with pytest.raises(FlightvalError) as error:
        trim(spec, altitude_m, 67.0)
    assert (f"cannot trim twin_turboprop in level flight at {altitude_m:g} m, 67 m/s: the landing gear is on the "
            "ground there (terrain at 0 m above sea level): in level flight at 67 m/s (alpha 2.7") in str(error.value)
    assert "envelope" not in str(error.value)


def test_the_lowest_altitude_with_the_gear_clear_follows_from_the_gear_and_the_attitude(spec):
    with pytest.raises(FlightvalError) as error:
        trim(spec, 0.0, 67.0)
    found = re.search(r"its lowest contact point is ([\d.]+) m below the centre of gravity, so the gear is clear "
                      r"from ([\d.]+) m up$", str(error.value))
    depth_m, lowest_m = float(found[1]), float(found[2])
    sim = Simulation(spec)
    point = trim(spec, lowest_m, 67.0, sim)  # the altitude it gives does trim, in the air
    assert 0.0 < sim.gear_clearance_m() < 0.01
    assert all(sim.get(f"gear/unit[{i}]/WOW") == 0.0 for i in range(int(sim.get("gear/num-units"))))
    # the depth from the model's contact locations and the centre of gravity, at the trim's pitch attitude
    x_cg, z_cg = sim.get("inertia/cg-x-in"), sim.get("inertia/cg-z-in")
    theta = point.theta_rad
    depths_in = [(x - x_cg) * math.sin(theta) + (z_cg - z) * math.cos(theta) for x, z in _contact_points_in(spec)]
    assert max(depths_in) * 0.0254 == pytest.approx(depth_m, abs=1e-3)
    assert lowest_m == pytest.approx(max(depths_in) * 0.0254, abs=0.01)
    with pytest.raises(FlightvalError, match="the landing gear is on the ground there"):
        trim(spec, lowest_m - 0.02, 67.0)
