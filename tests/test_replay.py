"""Nonlinear validation: the optimal commands of an optimize run flown in JSBSim, and the standalone scripts.

One optimize run of the reference scenario (MILP time limit 30 s) is made for
the module and replayed once; tests that change a run work on copies of it.
"""

import csv
import hashlib
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import jsbsim
import numpy as np
import pytest

from flightval import cli, plots
from flightval.aircraft import Simulation, load_spec
from flightval.errors import FlightvalError
from flightval.formulations import expand
from flightval.optimize import run_optimize
from flightval.runfolder import newest_run_folder, read_run, read_time_history
from flightval.scenario import Scenario, load_scenario
from flightval.validate import command_profile, fly, validate_run

DEG = math.radians(1.0)
G = 9.80665
#: Agreement of the standalone JSBSim script with flightval's replay: JSBSim's single run_ic leaves
#: the load factors the FCS reads in the first frame one pass stale (measured: 6e-5 deg).
SCRIPT_TOLERANCE_DEG = 1e-3
#: With three run_ic passes, as flightval's own initialization does, only rounding is left (measured: 1e-7 deg).
SCRIPT_TOLERANCE_SETTLED_DEG = 1e-6


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    # counted in work, the same command idle or loaded; the whole budget goes to the heuristic (which finds
    # -45.26 deg with it), none to branch and bound's root, which alone takes about a minute
    scenario = load_scenario().with_overrides(work_limit=20_000, heuristic_share=1.0)
    run_optimize(scenario, ["constraints", "mld"], out=out, progress=False)
    return out


@pytest.fixture(scope="module")
def validation(runs):
    """Both formulations of :func:`runs` flown: every loop over ``results`` below runs over both."""
    validated = validate_run(newest_run_folder(runs))
    assert list(validated.results) == expand(["constraints", "mld"])
    return validated


@pytest.fixture(scope="module")
def mld(validation):
    """The MLD formulation of the run (whichever encoding ``mld`` names)."""
    return next(r for name, r in validation.results.items() if name != "constraints")


def _copy_run(validation, tmp_path) -> Path:
    copy = tmp_path / validation.run.path.name
    shutil.copytree(validation.run.path, copy)
    return copy


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "flightval", *args], capture_output=True, text=True, timeout=600)


def test_constraints_replay_turns_within_10_percent_of_the_linear_prediction(validation):
    lp = validation.results["constraints"]
    assert validation.errors == []
    assert lp.psi_tf_linear_deg < -5.0  # a real left turn, not a trivial one
    assert lp.psi_tf_nonlinear_deg == pytest.approx(lp.psi_tf_linear_deg, rel=0.10)


def test_mld_replay_keeps_the_faulted_aileron_in_its_stops_and_turns_further(validation, mld):
    left = mld.replay.signals["aileron_left_position"]
    assert np.abs(left).max() <= 2 * DEG + 1e-12
    assert np.abs(left).max() > 1.99 * DEG  # it does use the faulted aileron up to its stop
    # the healthy aileron goes beyond the faulted one's stop in JSBSim too
    assert np.abs(mld.replay.signals["aileron_right_position"]).max() > 2.2 * DEG
    assert mld.psi_tf_nonlinear_deg < validation.results["constraints"].psi_tf_nonlinear_deg - 1.0


def test_a_banked_turn_at_constant_nz_descends_and_turns_slower_than_the_linear_law(validation):
    """Why JSBSim turns less than the linear model in a steep turn (measured on a 45 deg bank).

    The linear model's heading follows g phi / V0. In JSBSim the normal loop
    holds nz near its trim value of about 1 g, so the lift stays near the
    weight: its horizontal part turns the aircraft at g sin(phi) / V, and the
    vertical deficit W (1 - cos phi) makes it descend and speed up, which
    lowers the turn rate further.
    """
    run = validation.run
    scenario = run.scenario
    t = np.arange(scenario.horizon.samples) * scenario.dt_s
    command = np.where(t < 0.7 * scenario.horizon.final_time_s, -45 * DEG, 0.0)  # bank left, then roll out
    replay = fly(Simulation(load_spec(scenario.aircraft)), run.trim, scenario, command)
    assert replay.diverged is None
    s = replay.signals
    v0, h0 = run.trim.airspeed_mps, run.trim.altitude_m
    assert np.abs(s["phi"]).max() > 40 * DEG

    def heading_deg(rate):
        return math.degrees(np.trapezoid(rate, s["time"]))

    actual = math.degrees(replay.heading_change_rad[-1])
    linear_law = heading_deg(G * s["phi"] / v0)
    constant_nz = heading_deg(G * np.sin(s["phi"]) / s["airspeed"])
    assert linear_law < actual - 2.0  # the linear law turns further, by degrees
    assert abs(constant_nz - actual) < 0.25 * abs(linear_law - actual)
    assert s["altitude"][-1] - h0 < -30.0 and s["airspeed"].max() > 1.05 * v0
    assert 0.9 < s["nz"].min() and s["nz"].max() < 1.15  # nz near 1 g, far from the level turn's 1.41 g


def test_nonlinear_files_beside_the_linear_results(validation):
    folder = validation.run.path
    summary = json.loads((folder / "validation.json").read_text())
    samples = validation.run.scenario.horizon.samples
    for name, result in validation.results.items():
        with (folder / f"{name}_nonlinear.csv").open() as f:
            rows = list(csv.DictReader(f))
        assert len(rows) == samples + 1
        header = list(rows[0])
        assert header[:3] == ["time_s", "roll_angle_cmd_deg", "psi_deg"]
        for column in ("phi_deg", "beta_deg", "altitude_m", "airspeed_mps", "ny_g", "nz_g", "p_deg_s"):
            assert column in header
        for surface in ("aileron_left", "aileron_right", "rudder", "elevator"):
            assert {f"{surface}_position_deg", f"{surface}_rate_deg_s"} <= set(header)
        entry = summary["formulations"][name]
        assert float(rows[-1]["psi_deg"]) == pytest.approx(entry["psi_tf_nonlinear_deg"], abs=1e-6)
        assert entry["psi_tf_linear_deg"] == pytest.approx(result.psi_tf_linear_deg)
        # the command flown is the optimizer's, in degrees, held over each sample
        linear = read_time_history(folder / f"{name}.csv")
        assert [float(r["roll_angle_cmd_deg"]) for r in rows] == pytest.approx(
            np.degrees(linear["roll_angle_cmd"]), abs=1e-6)
    for stem in ("validation_attitude", "validation_actuators", "validation_flight"):
        for suffix in (".png", ".pdf"):
            assert (folder / f"{stem}{suffix}").stat().st_size > 10_000


def test_the_validation_figures_say_their_flight_keep_legends_off_the_traces_and_show_what_the_model_misses(
        validation):
    run = validation.run
    flown = {name: r.replay.history for name, r in validation.results.items()}
    figures = plots.validation_figures({name: r.linear for name, r in validation.results.items()}, flown,
                                       run.scenario, run.trim)
    for figure in figures.values():
        # the scenario and flight condition (the reference at 2500 m, 67 m/s) head every figure
        assert figure.get_suptitle().startswith("reference: twin_turboprop, 2500 m, 67 m/s")
        # one legend, the figure's, under the panels: none inside an axes, where it covered a trace
        assert len(figure.legends) == 1 and all(ax.get_legend() is None for ax in figure.axes)
    # altitude, airspeed and nz as JSBSim flew them: what explains the loss between predicted and flown
    altitude, airspeed, nz = figures["flight"].axes
    for name in flown:
        csv_rows = list(csv.DictReader((run.path / f"{name}_nonlinear.csv").open()))
        for ax, column in ((altitude, "altitude_m"), (airspeed, "airspeed_mps"), (nz, "nz_g")):
            (line,) = [line for line in ax.get_lines() if line.get_label().startswith(plots.entry_label(name))]
            assert line.get_ydata()[-1] == pytest.approx(float(csv_rows[-1][column]), rel=1e-9)
    assert altitude.get_ylabel() == "altitude (m)" and nz.get_ylabel() == "normal load factor nz (g)"


def _with_limits(scenario: Scenario, surface: str, **limits_deg) -> Scenario:
    data = scenario.to_dict()
    data["actuators"][surface].update(limits_deg)
    return Scenario.from_dict(data)


@pytest.mark.parametrize("surface, signal, key", [
    ("aileron_left", "position", "position_limit_deg"),
    ("aileron_right", "rate", "rate_limit_deg_s"),
    ("rudder", "position", "position_limit_deg"),
    ("elevator", "rate", "rate_limit_deg_s"),
])
def test_the_scenarios_limits_reach_the_jsbsim_actuators(validation, mld, surface, signal, key):
    run = validation.run
    reached = np.abs(mld.replay.signals[f"{surface}_{signal}"]).max()
    bound = 0.5 * reached  # half of what the surface reaches with the scenario's own limits
    if signal == "position":  # around the trim deflection, which must stay inside
        assert run.trim.surfaces_rad[surface] == 0.0
    scenario = _with_limits(run.scenario, surface, **{key: [-math.degrees(bound), math.degrees(bound)]})
    command = command_profile(run.time_history(mld.name), run.scenario, run.path / f"{mld.name}.csv")
    changed = fly(Simulation(load_spec(run.scenario.aircraft)), run.trim, scenario, command)
    after = np.abs(changed.signals[f"{surface}_{signal}"]).max()
    assert after <= bound * (1 + 1e-12)
    assert after > 0.95 * bound  # it runs into the new limit


def test_a_fault_in_the_run_folders_scenario_reaches_the_replay(validation, tmp_path):
    copy = _copy_run(validation, tmp_path)
    text = (copy / "scenario.toml").read_text()
    old = "[actuators.aileron_left]\nposition_limit_deg = [-2.0, 2.0]"
    assert old in text
    (copy / "scenario.toml").write_text(text.replace(old, "[actuators.aileron_left]\nposition_limit_deg = [-0.5, 0.5]"))
    first = (copy / "validation.json").read_bytes()
    summary = json.loads(first)
    assert max(map(abs, summary["formulations"]["constraints"]["surfaces"]["aileron_left"]["position_range_deg"])) \
        == pytest.approx(2.0)
    again = validate_run(copy)
    # a second validation goes beside the first, which stays as it was
    assert again.folder == copy / "validation-2" and (copy / "validation.json").read_bytes() == first
    summary = json.loads((again.folder / "validation.json").read_text())
    assert summary == read_run(copy).validation()  # the newest is the one a reader gets
    for entry in summary["formulations"].values():
        left = entry["surfaces"]["aileron_left"]
        assert left["position_limit_deg"] == [-0.5, 0.5]
        assert max(map(abs, left["position_range_deg"])) == pytest.approx(0.5, abs=1e-9)


def _digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def test_a_diverging_replay_stops_with_one_clear_line_and_leaves_readable_files(validation, tmp_path):
    copy = _copy_run(validation, tmp_path)
    # a scenario that lets the command roll the aircraft over (the command is checked against its bounds)
    scenario_text = (copy / "scenario.toml").read_text()
    assert scenario_text.count("limit_deg = [-45.0, 45.0]") == 1
    (copy / "scenario.toml").write_text(scenario_text.replace("limit_deg = [-45.0, 45.0]",
                                                              "limit_deg = [-180.0, 180.0]"))
    source = copy / "constraints.csv"
    with source.open() as f:
        rows = list(csv.reader(f))
    column = rows[0].index("roll_angle_cmd_deg")
    for row in rows[1:]:
        row[column] = "170"  # far beyond anything the aircraft flies: it rolls over
    with source.open("w", newline="") as f:
        csv.writer(f).writerows(rows)

    before = _digest(copy)
    result = _cli("validate", str(copy), "--quiet")
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    folder = copy / "validation-2"  # the run's own validation is kept: this one goes beside it
    assert "constraints" in lines[0] and "left the envelope" in lines[0]
    assert str(folder / "constraints_nonlinear.csv") in lines[0]
    assert "diverged" in result.stdout

    assert _digest(copy) == before  # the optimize run and its first validation are untouched
    partial = read_time_history(folder / "constraints_nonlinear.csv")
    assert 0.0 < partial["time"][-1] < 10.0 and len(partial["time"]) < 501
    assert np.all(np.isfinite(partial["psi"]))
    summary = json.loads((folder / "validation.json").read_text())
    assert summary["formulations"]["constraints"]["status"] == "diverged"
    others = [name for name in summary["formulations"] if name != "constraints"]
    assert others and all(summary["formulations"][n]["status"] == "ok" for n in others)
    assert (folder / "validation_attitude.png").is_file()  # drawn for the replays that did fly


def test_a_non_finite_command_is_refused_before_flying(validation, tmp_path):
    copy = _copy_run(validation, tmp_path)
    source = copy / "constraints.csv"
    lines = source.read_text().splitlines()
    fields = lines[5].split(",")
    fields[1] = "nan"
    lines[5] = ",".join(fields)
    source.write_text("\n".join(lines) + "\n")
    with pytest.raises(FlightvalError, match="row 5 is not a finite number"):
        validate_run(copy)


def _fly_script(root: Path, name: str, run_ic_passes: int = 1) -> float:
    """Fly a replay script with JSBSim alone; the heading change at the end, deg."""
    fdm = jsbsim.FGFDMExec(str(root))
    fdm.set_debug_level(0)
    assert fdm.load_script(f"scripts/{name}.xml")
    for _ in range(run_ic_passes):
        fdm.run_ic()
    while fdm.run():
        pass
    assert fdm.get_sim_time() == pytest.approx(10.0, abs=1e-9)
    return math.degrees(math.remainder(fdm["attitude/psi-rad"], 2 * math.pi))


def test_the_jsbsim_script_alone_flies_the_same_heading(validation, tmp_path):
    # the root must work wherever it is: fly a copy, away from the run folder and the repository
    root = tmp_path / "moved-root"
    shutil.copytree(validation.run.path / "jsbsim", root)
    for name, result in validation.results.items():
        profile = read_time_history(root / "scripts" / f"{name}_roll_angle_cmd.csv")
        assert profile["roll_angle_cmd"] == pytest.approx(result.linear["roll_angle_cmd"][:-1], abs=1e-9)
        assert _fly_script(root, name) == pytest.approx(result.psi_tf_nonlinear_deg, abs=SCRIPT_TOLERANCE_DEG)
    name, result = next(iter(validation.results.items()))
    assert _fly_script(root, name, run_ic_passes=3) == pytest.approx(result.psi_tf_nonlinear_deg,
                                                                     abs=SCRIPT_TOLERANCE_SETTLED_DEG)


def test_validate_cli_replays_the_newest_run_and_prints_json(validation, tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    shutil.copytree(validation.run.path, runs / "20000101-000000-optimize")
    newest = runs / "20000101-000000-optimize-1"
    shutil.copytree(validation.run.path, newest)
    assert newest_run_folder(runs) == newest
    result = _cli("validate", "--runs-dir", str(runs), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["run_dir"] == str(newest) and data["errors"] == [] and data["interrupted"] is False
    for name in validation.results:
        assert data[name]["psi_tf_linear_deg"] == pytest.approx(validation.results[name].psi_tf_linear_deg)
        assert data[name]["psi_tf_nonlinear_deg"] == pytest.approx(validation.results[name].psi_tf_nonlinear_deg)


@pytest.mark.parametrize("args, says", [
    (("--runs-dir", "{tmp}/empty"), "no optimize run folder in"),
    (("{tmp}/not-a-run",), "no such run folder"),
])
def test_validate_cli_errors_are_one_line(tmp_path, args, says):
    result = _cli("validate", *(a.format(tmp=tmp_path) for a in args))
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0] and "Traceback" not in result.stderr
    assert result.stdout == ""


def test_optimize_ends_with_the_replay_unless_told_not_to(tmp_path):
    result = _cli("optimize", "--formulation", "constraints", "--out", str(tmp_path / "a"), "--quiet")
    assert result.returncode == 0, result.stderr
    header = next(line for line in result.stdout.splitlines() if "formulation" in line)
    assert "nonlinear" in header and "JSBSim" in result.stdout
    (run,) = (tmp_path / "a").iterdir()
    assert (run / "constraints_nonlinear.csv").is_file() and (run / "validation.json").is_file()
    row = next(line for line in result.stdout.splitlines() if line.strip().startswith("constraints"))
    linear, simulated, nonlinear = (float(v) for v in row.split()[1:4])
    assert nonlinear == pytest.approx(linear, rel=0.10)

    result = _cli("optimize", "--formulation", "constraints", "--out", str(tmp_path / "b"), "--quiet", "--json",
                  "--no-validate")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["constraints"]["psi_tf_nonlinear_deg"] is None
    (run,) = (tmp_path / "b").iterdir()
    assert not (run / "constraints_nonlinear.csv").exists() and read_run(run).solved == ("constraints",)


def test_an_optimal_command_on_its_bounds_passes_the_bound_check_and_flies(validation, mld):
    # the MLD command rides on the scenario's +-45 deg: the check must let the bound itself through
    bound = validation.run.scenario.controls["roll_angle"].max_rad
    assert np.abs(mld.linear["roll_angle_cmd"]).max() == bound
    assert mld.summary(validation.run.scenario)["status"] == "ok" and validation.errors == []



def test_the_roll_outs_final_states_flown_are_in_validation_json_and_both_tables(tmp_path, capsys, monkeypatch):
    """Issue 21, item 5: phi, p and r at tf as JSBSim flew them, beside the linear model's, where a user reads them."""
    for name in ("optimize_figures", "validation_figures"):
        monkeypatch.setattr(plots, name, lambda *args, **kwargs: {})
    scenario = tmp_path / "short.toml"
    scenario.write_text(load_scenario().with_overrides(final_time_s=1.0, samples=50, binary_block_samples=5)
                        .to_toml())
    assert cli.main(["optimize", "--scenario", str(scenario), "--work-limit", "4000", "--out", str(tmp_path),
                     "--quiet"]) == 0
    optimize_table = capsys.readouterr().out.splitlines()
    (run,) = tmp_path.glob("*-optimize")
    assert cli.main(["validate", str(run), "--quiet"]) == 0
    validate_table = capsys.readouterr().out.splitlines()
    (again,) = run.glob("validation-*")
    keys = [(state, f"{state}_tf_linear_{unit}", f"{state}_tf_nonlinear_{unit}")
            for state, unit in (("phi", "deg"), ("p", "deg_s"), ("r", "deg_s"))]
    for folder in (run, again):
        flown = json.loads((folder / "validation.json").read_text())["formulations"]
        for name in ("constraints", "mld-paper"):
            nonlinear = read_time_history(folder / f"{name}_nonlinear.csv")
            linear = read_time_history(run / f"{name}.csv")
            for state, linear_key, nonlinear_key in keys:
                assert flown[name][nonlinear_key] == pytest.approx(math.degrees(nonlinear[state][-1]), rel=1e-9,
                                                                   abs=1e-12)
                assert flown[name][linear_key] == pytest.approx(math.degrees(linear[state][-1]), rel=1e-9, abs=1e-12)
    header = optimize_table[1].split()
    assert header[header.index("nonlinear") + 1:][:3] == ["phi(tf)", "p(tf)", "r(tf)"]
    flown = json.loads((run / "validation.json").read_text())["formulations"]
    row = next(line.split() for line in optimize_table if line.split()[:1] == ["mld-paper"])
    assert row[4:7] == [f"{flown['mld-paper'][key]:.3f}" for *_, key in keys]
    header = validate_table[1].split()
    assert header[header.index("difference") + 1:][:6] == ["phi(tf)", "flown", "p(tf)", "flown", "r(tf)", "flown"]
    flown = json.loads((again / "validation.json").read_text())["formulations"]
    row = next(line.split() for line in validate_table if line.split()[:1] == ["mld-paper"])
    assert row[4:10] == [f"{flown['mld-paper'][key]:.3f}" for _, *pair in keys for key in pair]
