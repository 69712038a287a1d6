"""Monte Carlo replay conditions in JSBSim: seeded turbulence, a steady wind, a payload."""

import math
import re
import shutil

import numpy as np
import pytest

from flightval.aircraft import Simulation, load_spec
from flightval.errors import FlightvalError
from flightval.perturbations import RANGES, Perturbation, from_unit, monte_carlo_from_dict, payload_index, perturb
from flightval.scenario import load_scenario
from flightval.validate import fly

#: A left bank of 30 deg held for 5 s, then wings level: a turn flown open loop.
COMMAND_RAD = np.radians(np.r_[np.full(250, -30.0), np.zeros(250)])


def still_air(**changes) -> Perturbation:
    values = {"jsbsim_seed": 1, "turbulence": "none", "wind_north_mps": 0.0, "wind_east_mps": 0.0,
              "payload_mass_kg": 0.0, "payload_offset_m": (0.0, 0.0, 0.0)}
    return Perturbation(**{**values, **changes})


def flown(spec, trim, perturbation):
    sim = Simulation(spec)
    start, mass = perturb(sim, trim, perturbation)
    return fly(sim, start, load_scenario(), COMMAND_RAD), sim, mass


def test_turbulence_is_seeded_same_seed_same_flight_other_seed_another(spec, reference_trim):
    mc = monte_carlo_from_dict({"draws": 2, "seed": 7, "turbulence": "moderate"}, "test")
    first, again, other = (flown(spec, reference_trim, mc.draw(0, k))[0] for k in (0, 0, 1))
    calm = flown(spec, reference_trim, still_air())[0]
    assert first.diverged is None and other.diverged is None
    for name in ("psi", "phi", "beta", "altitude", "airspeed"):
        np.testing.assert_array_equal(first.signals[name], again.signals[name])
    assert np.max(np.abs(first.signals["phi"] - other.signals["phi"])) > math.radians(0.1)
    # moderate turbulence moves the aircraft: its bank differs from still air by more than a tenth of a degree
    assert np.max(np.abs(first.signals["phi"] - calm.signals["phi"])) > math.radians(0.1)
    assert mc.draw(0, 0) != mc.draw(1, 0) != mc.draw(0, 1)


def test_a_steady_wind_moves_the_air_mass_not_the_aircraft_relative_to_it(spec, reference_trim):
    calm, _, _ = flown(spec, reference_trim, still_air())
    windy, sim, _ = flown(spec, reference_trim, still_air(wind_north_mps=-3.0, wind_east_mps=6.0))
    wind = [sim.get(f"atmosphere/wind-{axis}-fps") * 0.3048 for axis in ("north", "east", "down")]
    assert wind == pytest.approx([-3.0, 6.0, 0.0], abs=1e-9)
    # trimmed relative to the air: the start has the trim's airspeed and every later sample that of still air
    assert windy.signals["airspeed"][0] == pytest.approx(reference_trim.airspeed_mps, abs=1e-9)
    assert np.max(np.abs(windy.signals["airspeed"] - calm.signals["airspeed"])) < 0.05
    # heading and bank are those of still air, up to the Earth-rotation terms of the changed ground speed
    for name in ("psi", "phi", "beta"):
        assert np.max(np.abs(windy.signals[name] - calm.signals[name])) < math.radians(0.05), name
    assert abs(windy.heading_change_rad[-1] - calm.heading_change_rad[-1]) > 0.0


def test_a_payload_adds_its_mass_and_moves_the_cg_by_m_d_over_total(spec, reference_trim):
    _, _, base = flown(spec, reference_trim, still_air())
    assert base["mass_kg"] == pytest.approx(reference_trim.mass_kg, rel=1e-12)
    offset_m = (1.2, -0.4, 0.1)
    _, sim, loaded = flown(spec, reference_trim, still_air(payload_mass_kg=250.0, payload_offset_m=offset_m))
    total = reference_trim.mass_kg + 250.0
    assert loaded["mass_kg"] == pytest.approx(total, rel=1e-9)
    for axis, d in zip("xyz", offset_m):
        assert loaded[f"cg_{axis}_m"] - base[f"cg_{axis}_m"] == pytest.approx(250.0 * d / total, abs=1e-6)


def test_the_zero_weight_payload_leaves_the_aircraft_as_it_was(spec, reference_trim):
    sim = Simulation(spec)
    perturb(sim, reference_trim, still_air())
    assert sim.get("inertia/pointmass-weight-lbs[0]") == 0.0
    assert sim.mass_kg() == pytest.approx(reference_trim.mass_kg, rel=1e-12)


def test_an_aircraft_without_a_payload_point_mass_is_named(tmp_path):
    shutil.copytree(load_spec("twin_turboprop").directory, tmp_path / "twin_turboprop")
    xml = tmp_path / "twin_turboprop" / "twin_turboprop.xml"
    xml.write_text(xml.read_text().replace('name="payload"', 'name="cargo"'))
    with pytest.raises(FlightvalError, match="no point mass named 'payload' \\(payload_point_mass of "):
        payload_index(load_spec("twin_turboprop", tmp_path))


def test_the_payload_is_the_point_mass_the_manifest_names(tmp_path):
    folder = tmp_path / "twin_turboprop"
    shutil.copytree(load_spec("twin_turboprop").directory, folder)
    xml, manifest = folder / "twin_turboprop.xml", folder / "flightval.toml"
    xml.write_text(xml.read_text().replace('name="payload"', 'name="cargo"'))
    manifest.write_text(manifest.read_text().replace('payload_point_mass = "payload"', 'payload_point_mass = "cargo"'))
    assert payload_index(load_spec("twin_turboprop", tmp_path)) == 0


def test_a_manifest_without_a_payload_key_refuses_a_payload_in_one_line(tmp_path):
    folder = tmp_path / "twin_turboprop"
    shutil.copytree(load_spec("twin_turboprop").directory, folder)
    manifest = folder / "flightval.toml"
    text = manifest.read_text()
    assert text.count('payload_point_mass = "payload"\n') == 1
    manifest.write_text(text.replace('payload_point_mass = "payload"\n', ""))
    spec = load_spec("twin_turboprop", tmp_path)
    assert spec.payload_point_mass is None
    with pytest.raises(FlightvalError) as error:
        payload_index(spec)
    message = str(error.value)
    assert message.startswith(f"{spec.manifest}: no key payload_point_mass, so aircraft 'twin_turboprop' takes no "
                              "payload"), message
    assert "\n" not in message


@pytest.mark.parametrize("table, says", [
    ({"draws": 0, "seed": 1}, "monte_carlo.draws must be an integer of at least 1"),
    ({"draws": 3}, "monte_carlo.seed must be an integer"),
    ({"draws": 3, "seed": 1, "turbulence": "gusty"}, "monte_carlo.turbulence must be one of none, light"),
    ({"draws": 3, "seed": 1, "wind_east_mps": [5.0, -5.0]}, "monte_carlo.wind_east_mps must be [lower, upper]"),
    ({"draws": 3, "seed": 1, "payload_mass_kg": [-50.0, 0.0]}, "payload_mass_kg must not be negative"),
    ({"draws": 3, "seed": 1, "gust_mps": [0.0, 1.0]}, "unknown key 'monte_carlo.gust_mps'"),
])
def test_bad_monte_carlo_tables_are_one_line(table, says):
    with pytest.raises(FlightvalError, match=re.escape(says)) as error:
        monte_carlo_from_dict(table, "sweep s.toml")
    assert "\n" not in str(error.value) and str(error.value).startswith("sweep s.toml: ")


def test_a_draw_is_numpys_uniform_draw_and_the_point_of_its_unit_coordinates():
    """What the worst-case search relies on to seed its population with draws: the unit coordinates of a draw
    give back its values to the last bit, and they are those numpy's own uniform draws from the same stream."""
    ranges = {"wind_north_mps": [-4.0, 4.0], "wind_east_mps": [-3.3, 7.1], "payload_mass_kg": [0.0, 200.0],
              "payload_x_m": [-1.0, 1.0], "payload_y_m": [-0.5, 0.5]}
    mc = monte_carlo_from_dict({"draws": 50, "seed": 11, **ranges}, "test")
    for k in range(50):
        sequence = np.random.SeedSequence(11, spawn_key=(3, k)).spawn(2)[1]
        rng = np.random.default_rng(sequence)
        drawn = [float(rng.uniform(*mc.ranges[name])) for name in RANGES]
        values = mc.draw(3, k).to_dict()
        assert [values[name] for name in RANGES] == drawn
        seed, units = mc.unit_coordinates(3, k)
        assert seed == values["jsbsim_seed"] and np.all((units >= 0.0) & (units < 1.0))
        assert [from_unit(mc.ranges[name], u) for name, u in zip(RANGES, units)] == drawn
