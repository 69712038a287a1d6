"""The worst-case search: the 1-cosine gust flown through JSBSim's wind, and differential evolution on Dask."""

import math

import numpy as np
import pytest

from flightval.aircraft import Simulation
from flightval.perturbations import Gust, Perturbation, perturb
from flightval.scenario import load_scenario
from flightval.validate import fly

#: 2 s of wings-level flight at the reference's 0.02 s samples: the gust tests' horizon.
GUST_SCENARIO = load_scenario().with_overrides(final_time_s=2.0, samples=100)
STILL_AIR = Perturbation(jsbsim_seed=1, turbulence="none", wind_north_mps=0.0, wind_east_mps=0.0,
                         payload_mass_kg=0.0, payload_offset_m=(0.0, 0.0, 0.0))


def wings_level(spec, trim, **disturbance):
    """The trim's roll command held for :data:`GUST_SCENARIO`, flown in still air (and ``disturbance``)."""
    sim = Simulation(spec)
    start, _ = perturb(sim, trim, STILL_AIR)
    command = np.full(GUST_SCENARIO.horizon.samples, trim.rigid_body.phi_rad)
    return fly(sim, start, GUST_SCENARIO, command, **disturbance)


def test_a_vertical_gust_raises_alpha_by_about_w_over_v_and_the_load_factor_above_1_g(spec, reference_trim):
    calm = wings_level(spec, reference_trim)
    # short (0.2 s, 13 m): the aircraft has little time to heave with it, which would take some alpha back
    gust = Gust(vertical_mps=3.0, lateral_mps=0.0, duration_s=0.2, start_s=0.5,
                heading_rad=reference_trim.rigid_body.psi_rad)
    gusty = wings_level(spec, reference_trim, disturbance=gust)
    assert gusty.diverged is None
    raised = gusty.signals["alpha"] - calm.signals["alpha"]
    kinematic = math.atan(3.0 / reference_trim.airspeed_mps)  # 2.57 deg
    peak = int(np.argmax(raised))
    assert 0.85 * kinematic < raised[peak] <= kinematic  # measured 0.91 of it
    assert gusty.signals["time"][peak] == pytest.approx(0.6, abs=0.05)  # the gust's middle
    assert calm.signals["nz"].max() < 1.0 < 1.2 < gusty.signals["nz"].max()  # measured 1.35 g
    before = gusty.signals["time"] <= 0.5
    np.testing.assert_array_equal(gusty.signals["alpha"][before], calm.signals["alpha"][before])


def test_the_wind_jsbsim_flies_follows_the_1_cosine_shape_and_is_zero_outside_the_gust(spec, reference_trim):
    heading = reference_trim.rigid_body.psi_rad
    gust = Gust(vertical_mps=4.0, lateral_mps=-2.0, duration_s=0.6, start_s=0.3, heading_rad=heading)
    flown = wings_level(spec, reference_trim, disturbance=gust)
    time, dt = flown.signals["time"], GUST_SCENARIO.dt_s
    # row k + 1 holds the wind of the sample flown from row k, which the gust gave at that sample's middle
    middle = time[1:] - dt / 2
    shape = 0.5 * (1.0 - np.cos(2.0 * np.pi * (middle - 0.3) / 0.6)) * ((middle >= 0.3) & (middle <= 0.9))
    assert shape.max() == pytest.approx(1.0, abs=3e-3) and np.count_nonzero(shape) == 30  # no middle on 0.6 s
    expected = {"wind_north": 2.0 * math.sin(heading) * shape, "wind_east": -2.0 * math.cos(heading) * shape,
                "wind_down": -4.0 * shape}
    # JSBSim's still air holds a wind of 1e-13 m/s, from its initial conditions
    for name, values in expected.items():
        np.testing.assert_allclose(flown.signals[name][1:], values, rtol=0, atol=1e-12, err_msg=name)
        assert abs(flown.signals[name][0]) < 1e-12
    outside = (middle < 0.3) | (middle > 0.9)
    assert outside.sum() == 70
    assert all(np.abs(flown.signals[name][1:][outside]).max() < 1e-12 for name in expected)


def test_a_flight_without_a_disturbance_is_the_flight_it_was(spec, reference_trim):
    """The hook sets nothing when there is no disturbance, and a gust of zero amplitude changes no bit of a
    flight: the worst-case search's seeded draws fly as the draws did."""
    calm = wings_level(spec, reference_trim)
    assert not {"wind_north", "wind_east", "wind_down"} & set(calm.signals)
    nothing = wings_level(spec, reference_trim, disturbance=Gust(0.0, 0.0, 0.6, 0.3, 1.0))
    assert set(nothing.signals) - set(calm.signals) == {"wind_north", "wind_east", "wind_down"}
    for name, values in calm.signals.items():
        np.testing.assert_array_equal(nothing.signals[name], values, err_msg=name)
