"""Trim of the reference condition, in JSBSim, and the flight that follows it."""

import math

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
