"""The worst-case search: the 1-cosine gust flown through JSBSim's wind, and differential evolution on Dask."""

import csv
import json
import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from flightval.aircraft import Simulation, load_spec
from flightval.errors import FlightvalError
from flightval.perturbations import RANGES, Gust, Perturbation, monte_carlo_from_dict, perturb
from flightval.runfolder import read_time_history
from flightval.scenario import Scenario, load_scenario
from flightval.tasks import pack
from flightval.trim import TrimPoint
from flightval.validate import fly
from flightval.worst_case import SearchSpace, conditions, search, worst_case_from_dict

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


# --- the search ------------------------------------------------------------------

#: A 1 s case of the reference (N = 50), three draws in moderate turbulence, and a small search over their wind
#: and payload and a vertical and lateral gust: 7 dimensions, a population of 14, 3 populations (42 flights).
SWEEP = """
scenario = "{scenario}"
formulations = ["constraints"]

[solver]
work_limit = 10000
time_limit_s = 60.0

[vary]
"actuators.aileron_left.position_limit_deg" = [[-2.0, 2.0]]
"horizon.final_time_s" = [1.0]
"horizon.samples" = [50]

[monte_carlo]
draws = 3
seed = 11
turbulence = "moderate"
wind_north_mps = [-4.0, 4.0]
payload_mass_kg = [0.0, 200.0]
payload_x_m = [-1.0, 1.0]

[worst_case]
seed = 3
popsize = 2
generations = 2
gust_vertical_mps = [-5.0, 5.0]
gust_lateral_mps = [0.0, 3.0]
gust_length_m = [20.0, 100.0]
gust_start_s = [0.0, 0.5]
"""


def sweep(*args):
    return subprocess.run([sys.executable, "-m", "flightval", "sweep", *map(str, args)], capture_output=True,
                          text=True, timeout=600)


@pytest.fixture(scope="module")
def searched(tmp_path_factory):
    """The sweep run twice into two folders: (folders, the runs' --json)."""
    folder = tmp_path_factory.mktemp("worst")
    path = folder / "worst.toml"
    path.write_text(SWEEP.format(scenario="reference"))
    runs = []
    for k in range(2):
        result = sweep(path, "--workers", 2, "--out", folder / f"out{k}")
        assert result.returncode == 0, result.stderr
        runs.append(result)
    # the first folder again, every case and search read back: what --json prints of them
    again = sweep(path, "--workers", 2, "--out", folder / "out0", "--json")
    assert again.returncode == 0, again.stderr
    runs.append(again)
    return [folder / "out0", folder / "out1"], runs


def test_sweep_json_holds_every_worst_case_as_summary_json_does(searched):
    (out, _), (_, _, again) = searched
    assert json.loads(again.stdout)["worst_case"] == json.loads((out / "summary.json").read_text())["worst_case"]


def test_the_search_is_no_better_than_the_worst_draw_it_started_from(searched):
    (out, _), (run, _, _) = searched
    (result,) = json.loads((out / "summary.json").read_text())["worst_case"]
    draws = [float(row["objective_nonlinear"]) for row in csv.DictReader((out / "draws.csv").open())]
    assert len(draws) == 3 and result["errors"] == []
    # psi(tf) minimized: the worst flight turns least to the left, the largest psi(tf)
    assert result["worst_draw"]["value"] == max(draws)
    assert result["value"] >= result["worst_draw"]["value"]
    assert result["flights"] == {"draws": 3, "search": 42, "worst_case": 1, "total": 46}
    assert (result["population"], result["generations"], result["seeded_draws"]) == (14, 2, 3)
    assert result["dimensions"] == ["wind_north_mps", "payload_mass_kg", "payload_x_m", *GUST_DIMENSIONS]
    # the wind of the worst draw's turbulence, which every flight of the search flies
    (worst_draw,) = [row for row in csv.DictReader((out / "draws.csv").open())
                     if float(row["objective_nonlinear"]) == max(draws)]
    assert result["jsbsim_seed"] == int(worst_draw["jsbsim_seed"]) and result["turbulence"] == "moderate"
    assert "Worst case, case 0, constraints: psi(tf) " in run.stdout
    lines = run.stdout.splitlines()
    (at,) = [k for k, line in enumerate(lines) if line.startswith("  Worst case")]
    assert lines[at + 1].strip().startswith("wind N ") and "gust up " in lines[at + 1]


GUST_DIMENSIONS = ["gust_vertical_mps", "gust_lateral_mps", "gust_length_m", "gust_start_s"]


def test_the_worst_parameters_flown_again_give_the_reported_value_to_the_last_digit(searched, spec):
    (out, _), _ = searched
    (result,) = json.loads((out / "summary.json").read_text())["worst_case"]
    case_dir = out / "cases" / os.listdir(out / "cases")[0]
    record = json.loads((case_dir / "case.json").read_text())
    scenario, trim = Scenario.from_dict(record["scenario"]), TrimPoint.from_dict(record["trim"])
    perturbation, gust = conditions(result["parameters"], trim, result["turbulence"], result["jsbsim_seed"])
    sim = Simulation(spec)
    start, _ = perturb(sim, trim, perturbation)
    replay = fly(sim, start, scenario, np.radians(record["commands_deg"]["constraints"]), disturbance=gust)
    assert replay.diverged is None
    assert scenario.objective.final_value(replay.signals) == result["value"]
    # its files: the time history at full precision, the figure
    history = read_time_history(case_dir / "worst_case-constraints" / "constraints_worst_case.csv")
    for name in ("nz", "airspeed", "wind_down"):  # SI in the file: the very floats
        np.testing.assert_array_equal(history[name], replay.signals[name], err_msg=name)
    for name in ("psi", "phi"):  # degrees in the file: read back to radians within an ulp
        np.testing.assert_allclose(history[name], replay.signals[name], rtol=4e-16, atol=0, err_msg=name)
    assert (case_dir / "worst_case-constraints" / "worst_case_flight.png").stat().st_size > 20_000
    assert result["display"]["wind_north_kt"] == pytest.approx(result["parameters"]["wind_north_mps"] * 1.943844)
    assert result["display"]["gust_duration_s"] == pytest.approx(result["parameters"]["gust_length_m"] / 67.0)


def test_the_same_seed_gives_the_same_worst_case(searched):
    folders, _ = searched
    first, second = (list(csv.DictReader((out / "worst_case.csv").open())) for out in folders)
    for row in (*first, *second):
        row.pop("wall_time_s")
    assert first == second and len(first) == 1


def test_a_rerun_reads_the_worst_case_back(searched):
    (out, _), (first, _, _) = searched
    path = out.parent / "worst.toml"
    again = sweep(path, "--out", out)
    assert again.returncode == 0, again.stderr
    assert "nothing left to compute: no cluster started" in again.stderr
    assert again.stdout.splitlines()[-5:] == first.stdout.splitlines()[-5:]


MC = {"draws": 3, "seed": 1, "wind_north_mps": [-4.0, 4.0]}


@pytest.mark.parametrize("table, says", [
    ({"popsize": 2}, "worst_case.seed must be an integer of at least 0, got None"),
    ({"seed": 1, "generations": -1}, "worst_case.generations must be an integer of at least 0"),
    ({"seed": 1, "quantity": "phi_abs_max"}, 'worst_case.quantity must be "objective" or a criterion of the '
                                             "scenario's [criteria] (it has none), got 'phi_abs_max'"),
    ({"seed": 1, "wind_east_mps": [-3.0, 3.0]}, "worst_case.wind_east_mps: the search's wind and payload ranges "
                                                "are [monte_carlo]'s"),
    ({"seed": 1, "gust_vertical_mps": [1.0, 5.0], "gust_length_m": [20.0, 90.0], "gust_start_s": [0.0, 1.0]},
     "worst_case.gust_vertical_mps must be [0, A], [-A, 0] or [-A, A], got [1.0, 5.0]"),
    ({"seed": 1, "gust_vertical_mps": [-5.0, 5.0], "gust_start_s": [0.0, 1.0]},
     "a gust needs gust_start_s and one of gust_length_m or gust_duration_s"),
    ({"seed": 1, "gust_start_s": [0.0, 1.0]}, "worst_case.gust_start_s without a gust amplitude"),
    ({"seed": 1, "gust": 3.0}, "unknown key 'worst_case.gust'"),
])
def test_bad_worst_case_tables_are_one_line(table, says):
    with pytest.raises(FlightvalError, match=re.escape(says)) as error:
        worst_case_from_dict(table, monte_carlo_from_dict(MC, "sweep s.toml"), (), "sweep s.toml")
    assert "\n" not in str(error.value) and str(error.value).startswith("sweep s.toml: ")


def test_without_monte_carlo_the_table_gives_the_box_and_with_nothing_to_vary_it_is_refused():
    table = {"seed": 1, "payload_mass_kg": [0.0, 100.0], "wind_east_mps": [2.0, 2.0]}
    worst_case = worst_case_from_dict(table, None, (), "s")
    space = SearchSpace(worst_case.bounds(None))
    assert space.dimensions == ("payload_mass_kg",)
    assert space.values([0.25]) == {"wind_north_mps": 0.0, "wind_east_mps": 2.0, "payload_mass_kg": 25.0,
                                    "payload_x_m": 0.0, "payload_y_m": 0.0, "payload_z_m": 0.0}
    with pytest.raises(FlightvalError, match="nothing to search"):
        worst_case_from_dict({"seed": 1, "wind_east_mps": [2.0, 2.0]}, None, (), "s")


@pytest.mark.parametrize("amplitude", [[0.0, 4.0], [-4.0, 0.0], [-4.0, 4.0]])
def test_a_draw_is_a_point_of_the_search_with_no_gust(amplitude):
    mc = monte_carlo_from_dict({**MC, "payload_mass_kg": [0.0, 200.0]}, "s")
    worst_case = worst_case_from_dict({"seed": 1, "gust_vertical_mps": amplitude, "gust_duration_s": [0.5, 2.0],
                                       "gust_start_s": [1.0, 1.0]}, mc, (), "s")
    space = SearchSpace(worst_case.bounds(mc))
    assert space.dimensions == ("wind_north_mps", "payload_mass_kg", "gust_vertical_mps", "gust_duration_s")
    _, units = mc.unit_coordinates(0, 2)
    values = space.values(space.draw_point(dict(zip(RANGES, units))))
    drawn = mc.draw(0, 2).to_dict()
    assert {name: values[name] for name in RANGES} == {name: drawn[name] for name in RANGES}
    assert values["gust_vertical_mps"] == 0.0 and values["gust_start_s"] == 1.0


def test_a_criterions_margin_is_searched_least(searched, tmp_path):
    """quantity = a criterion: the search minimizes its margin, on a LocalCluster of this process."""
    import dask
    from distributed import Client, LocalCluster

    (out, _), _ = searched
    case_dir = out / "cases" / os.listdir(out / "cases")[0]
    record = json.loads((case_dir / "case.json").read_text())
    scenario = {**record["scenario"], "criteria": {"nz_max_g": 1.3}}
    mc = monte_carlo_from_dict(MC | {"draws": 3, "seed": 11, "turbulence": "moderate",
                                     "payload_mass_kg": [0.0, 200.0], "payload_x_m": [-1.0, 1.0]}, "test")
    worst_case = worst_case_from_dict({"seed": 3, "popsize": 1, "generations": 1, "quantity": "nz_max",
                                       "gust_vertical_mps": [0.0, 6.0], "gust_duration_s": [0.2, 1.0],
                                       "gust_start_s": [0.0, 0.5]}, mc, ("nz_max",), "test")
    aircraft_dir = load_spec("twin_turboprop").directory
    flight = {"scenario": scenario, "trim": record["trim"], "command_deg": record["commands_deg"]["constraints"],
              "aircraft": {f"{aircraft_dir.name}/{name}": data for name, data in pack(aircraft_dir).items()},
              "label": "test"}
    draws = json.loads((case_dir / "monte_carlo.json").read_text())["draws"]
    lines = []
    with dask.config.set({"temporary-directory": str(tmp_path)}), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None) as cluster, Client(cluster) as client:
        result, flown = search(client, worst_case, mc, 0, "constraints", flight, draws, lines.append)
    assert (result["quantity"], result["unit"], result["errors"]) == ("nz_max", "g", [])
    assert result["value"] == max(flown["signals"]["nz"]) and result["margin"] == 1.3 - result["value"]
    assert result["margin"] <= result["worst_draw"]["margin"]
    assert result["passed"] is (result["margin"] >= 0.0)
    # a gust of up to 6 m/s pushes nz above what the draws' turbulence gives
    assert result["parameters"]["gust_vertical_mps"] > 0.0 and result["margin"] < result["worst_draw"]["margin"]
    assert len(lines) == 2 and result["flights"]["search"] == 12  # 6 dimensions, 2 populations
