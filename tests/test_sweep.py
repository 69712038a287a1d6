"""`flightval sweep` as a user runs it: tiny sweeps on a Dask LocalCluster of loopback workers.

Each sweep runs in a subprocess, as from a shell. A tiny case (1 s horizon,
N = 50, blocks of 10, 5 s MILP limit) takes about 7 s.
"""

import csv
import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from flightval.perturbations import monte_carlo_from_dict
from flightval.runfolder import read_time_history
from flightval.scenario import load_scenario

TINY = """
scenario = "reference"
formulations = {formulations}

[solver]
work_limit = 10000                  # the MLD margins asserted below were found with 8000: the same on any machine
time_limit_s = 60.0                 # the safety cap

[vary]
"actuators.aileron_left.position_limit_deg" = {jams}
"horizon.final_time_s" = [1.0]
"horizon.samples" = [50]
"flight_condition.airspeed_mps" = {airspeeds}
{vary}"""

MONTE_CARLO = """
[monte_carlo]
draws = 3
seed = {seed}
turbulence = "moderate"
wind_north_mps = [-4.0, 4.0]
payload_mass_kg = [0.0, 200.0]
payload_x_m = [-1.0, 1.0]
"""

#: Criteria of the tiny sweep, each passed or failed by construction on its 1 s flights from a trim at 67 m/s.
CRITERIA = """
[criteria]
airspeed_max_mps = 60.0             # fails: every flight starts at 67 m/s
psi_tf_left_min_deg = 0.0           # passes: every optimum turns left
altitude_lost_max_m = 20.0          # passes: 1 s of a turn loses centimetres
"""


def sweep_file(folder, name, jams="[[-1.0, 1.0], [-5.0, 5.0]]", airspeeds="[67.0]", vary="", extra="",
               formulations='["constraints", "mld"]'):
    path = folder / f"{name}.toml"
    path.write_text(TINY.format(jams=jams, airspeeds=airspeeds, vary=vary, formulations=formulations) + extra)
    return path


def sweep(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "flightval", "sweep", *map(str, args)],
                          capture_output=True, text=True, timeout=timeout)


def error_lines(result):
    return [line for line in result.stderr.splitlines() if "error:" in line]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    path, out = sweep_file(folder, "tiny", extra=CRITERIA), folder / "out"
    return path, out, sweep(path, "--workers", 2, "--out", out, "--json")


def test_tiny_sweep_writes_each_case_as_its_run_folder_says(tiny):
    path, out, result = tiny
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["sweep_dir"] == str(out)
    assert data["engine"]["name"] == "dask" and data["engine"]["workers"] == 2
    assert data["engine"]["scheduler_address"].startswith("tcp://127.0.0.1:")
    rows = list(csv.DictReader((out / "cases.csv").open()))
    assert [row["case"] for row in rows] == ["0", "1"]
    for case, row, jam in zip(data["cases"], rows, (1.0, 5.0)):
        assert set(case) >= {"parameters", "psi_tf_deg", "psi_tf_simulated_deg", "psi_tf_nonlinear_deg", "status"}
        assert case["status"] == "done" and row["status"] == "done"
        run_dir = out / row["folder"]
        scenario = load_scenario(run_dir / "scenario.toml")
        assert math.degrees(scenario.actuators["aileron_left"].position_max_rad) == pytest.approx(jam)
        assert (scenario.horizon.samples, scenario.horizon.final_time_s, scenario.solver.threads) == (50, 1.0, 1)
        optimized = json.loads((run_dir / "summary.json").read_text())["formulations"]
        flown = json.loads((run_dir / "validation.json").read_text())["formulations"]
        for name in ("constraints", "mld-paper"):
            assert float(row[f"{name}_psi_tf_deg"]) == pytest.approx(optimized[name]["psi_tf_deg"], rel=1e-8)
            assert case["psi_tf_deg"][name] == optimized[name]["psi_tf_deg"]
            assert case["psi_tf_simulated_deg"][name] == optimized[name]["psi_tf_simulated_deg"]
            assert case["psi_tf_nonlinear_deg"][name] == flown[name]["psi_tf_nonlinear_deg"]
            assert row[f"{name}_status"] == optimized[name]["status"]
            assert (run_dir / f"{name}.csv").is_file() and (run_dir / f"{name}_nonlinear.csv").is_file()
    lp = [case["psi_tf_deg"]["constraints"] for case in data["cases"]]
    assert lp[1] < lp[0] < 0.0  # a wider jam relaxes the LP: a larger turn to the left
    # what the logic buys (measured: -0.0530 against the LP's -0.0432 deg at +-1 deg, -0.16546 deg both at
    # +-5 deg): with the tight jam the left aileron rests on its stop while the right one keeps moving, which
    # the LP may not do; in 1 s the wide jam is not reached, and the MILP finds no turn the LP lacks
    tight, wide = ({name: case["psi_tf_deg"][name] for name in ("constraints", "mld-paper")} for case in data["cases"])
    assert tight["mld-paper"] < tight["constraints"] - 0.005
    assert wide["mld-paper"] == pytest.approx(wide["constraints"], abs=1e-6)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cases"]["computed"] == 2 and summary["cases"]["reused"] == []
    tasks = summary["tasks"]
    assert len({t["worker"] for t in tasks}) == 2  # one case on each worker, side by side
    assert all(0.0 < t["task_time_s"] <= t["wall_time_s"] for t in tasks)
    assert summary["engine"]["version"] == summary["versions"]["distributed"]
    assert "worst_case" not in summary and not (out / "worst_case.csv").exists()  # no [worst_case], no search
    assert (out / "envelope.png").stat().st_size > 10_000 and (out / "sweep.toml").is_file()


def test_a_rerun_reads_every_case_back_and_computes_none(tiny):
    path, out, first = tiny
    marks = {p: p.stat().st_mtime_ns for p in out.glob("cases/*/*") if p.is_file()}
    assert len([p for p in marks if p.name == "case.json"]) == 2
    again = sweep(path, "--workers", 1, "--out", out, "--json")
    assert again.returncode == 0, again.stderr
    assert {p: p.stat().st_mtime_ns for p in out.glob("cases/*/*") if p.is_file()} == marks
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cases"]["computed"] == 0 and summary["cases"]["reused"] == [0, 1]
    assert summary["tasks"] == []
    assert json.loads(again.stdout)["cases"] == json.loads(first.stdout)["cases"]
    # nothing to compute: no cluster is started (and waited for)
    assert summary["engine"]["cluster"] == "none: nothing left to compute" and summary["engine"]["workers"] == 0
    assert "nothing left to compute: no cluster started" in again.stderr and "to compute on" not in again.stderr


def test_another_sweep_in_the_same_folder_is_refused(tiny, tmp_path):
    path, out, _ = tiny
    other = sweep_file(tmp_path, "tiny", jams="[[-2.0, 2.0]]")
    result = sweep(other, "--out", out)
    assert result.returncode == 1
    assert len(error_lines(result)) == 1 and "holds another sweep" in error_lines(result)[0]


def test_a_failing_case_is_retried_once_reported_and_the_other_case_finishes(tmp_path):
    path = sweep_file(tmp_path, "failing", jams="[[-2.0, 2.0]]", airspeeds="[67.0, 20.0]",
                      formulations='["constraints"]')
    out = tmp_path / "out"
    result = sweep(path, "--out", out)
    assert result.returncode == 1
    (line,) = error_lines(result)
    assert "1 of 2 cases failed: case 1 (airspeed_mps=20.0): cannot trim" in line
    summary = json.loads((out / "summary.json").read_text())
    assert [f["case"] for f in summary["cases"]["failed"]] == [1]
    assert {t["case"]: t["attempts"] for t in summary["tasks"]} == {0: 1, 1: 2}
    rows = list(csv.DictReader((out / "cases.csv").open()))
    assert [row["status"] for row in rows] == ["done", "failed"] and "cannot trim" in rows[1]["error"]
    assert [p.parent.name for p in out.glob("cases/*/case.json")] == [rows[0]["folder"].split("/")[1]]


@pytest.mark.parametrize("vary, says", [
    ('"flight_condition.airspeed_mps" = [67.0, 60.0, -5.0]',
     "case 2: flight_condition.airspeed_mps must be positive, got -5.0"),
    ('"actuators.aileron_lft.position_limit_deg" = [[-1.0, 1.0]]',
     "vary.\"actuators.aileron_lft.position_limit_deg\" is not a scenario key: no 'aileron_lft' in actuators"),
    ('"actuators.rudder.rate_limit_deg_s" = [[-40.0, 40.0], [10.0, 40.0]]',
     "case 1: actuators.rudder.rate_limit_deg_s: the range [10.0, 40.0] must contain 0"),
])
def test_a_bad_case_is_one_line_before_anything_runs(tmp_path, vary, says):
    path = tmp_path / "bad.toml"
    path.write_text(f'scenario = "reference"\n[vary]\n{vary}\n')
    result = sweep(path, "--out", tmp_path / "out", timeout=60)
    assert result.returncode == 1
    assert result.stderr.strip().splitlines() == error_lines(result)
    (line,) = error_lines(result)
    assert f"sweep {path}" in line and says in line
    assert not (tmp_path / "out").exists()


def test_an_unknown_aircraft_given_on_the_command_line_is_one_line_before_anything_runs(tmp_path):
    result = sweep("example", "--aircraft", "my_plane", "--out", tmp_path / "out", timeout=60)
    assert result.returncode == 1
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("flightval sweep: error: unknown aircraft 'my_plane'") and "Traceback" not in line
    assert not (tmp_path / "out").exists()


def test_ctrl_c_keeps_the_finished_case_and_a_rerun_resumes(tmp_path):
    # case 0 is done in a few seconds; case 1, given 3 s for its MILP, is still running at Ctrl-C
    path = sweep_file(tmp_path, "interrupted", jams="[[-2.0, 2.0]]", vary='"solver.time_limit_s" = [1.0, 3.0]\n')
    out = tmp_path / "out"
    # a terminal's Ctrl-C reaches the whole process group: the client and its workers
    process = subprocess.Popen([sys.executable, "-m", "flightval", "sweep", str(path), "--workers", "1",
                                "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    deadline = time.monotonic() + 120
    while not list(out.glob("cases/*/case.json")) and time.monotonic() < deadline:
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    deadline = time.monotonic() + 20
    with pytest.raises(ProcessLookupError):  # the client closed its cluster: no worker is left behind
        while time.monotonic() < deadline:
            os.killpg(process.pid, 0)
            time.sleep(0.2)
    assert stderr.strip().splitlines()[-1] == (f"flightval sweep: interrupted: 1 of 2 cases are done and kept in "
                                               f"{out}; rerun the same command to resume")
    done = {p: p.stat().st_mtime_ns for p in out.glob("cases/*/case.json")}
    resumed = sweep(path, "--workers", 1, "--out", out)
    assert resumed.returncode == 0, resumed.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cases"]["reused"] == [0] and summary["cases"]["computed"] == 1
    assert all(p.stat().st_mtime_ns == mtime for p, mtime in done.items())
    assert len(list(out.glob("cases/*/case.json"))) == 2


def test_monte_carlo_draws_are_reproducible_and_their_percentiles_are_the_draws(tmp_path):
    path = sweep_file(tmp_path, "mc", jams="[[-2.0, 2.0]]", extra=MONTE_CARLO.format(seed=11),
                      formulations='["constraints"]')
    out = tmp_path / "out"
    flown = []
    for _ in range(2):
        result = sweep(path, "--workers", 1, "--out", out)
        assert result.returncode == 0, result.stderr
        flown.append((out / "draws.csv").read_text())
        # without its Monte Carlo file the case is read back and its draws are flown again
        (mc_file,) = out.glob("cases/*/monte_carlo.json")
        mc_file.unlink()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["cases"]["reused"] == [0] and [t["kind"] for t in summary["tasks"]] == ["draw"] * 3
    first, second = flown
    assert first == second
    rows = list(csv.DictReader(first.splitlines()))
    assert [int(row["draw"]) for row in rows] == [0, 1, 2]
    mc = monte_carlo_from_dict({"draws": 3, "seed": 11, "turbulence": "moderate", "wind_north_mps": [-4.0, 4.0],
                                "payload_mass_kg": [0.0, 200.0], "payload_x_m": [-1.0, 1.0]}, "test")
    for k, row in enumerate(rows):
        expected = mc.draw(0, k)
        assert int(row["jsbsim_seed"]) == expected.jsbsim_seed
        assert float(row["payload_mass_kg"]) == pytest.approx(expected.payload_mass_kg, rel=1e-8)
    psi = np.array([float(row["psi_tf_nonlinear_deg"]) for row in rows])
    assert len(set(psi)) == 3  # each draw its own turbulence
    (spread,) = csv.DictReader((out / "draws_percentiles.csv").open())
    for p in (5, 50, 95):
        assert float(spread[f"psi_tf_p{p}_deg"]) == pytest.approx(np.percentile(psi, p), rel=1e-8)
    assert (out / "monte_carlo.png").is_file()


def test_an_existing_scheduler_runs_the_cases(tmp_path):
    import dask
    from distributed import LocalCluster

    path = sweep_file(tmp_path, "remote", jams="[[-2.0, 2.0]]", formulations='["constraints"]')
    # Dask's scratch space in the test's folder: the system's temporary folder is to be left as it was
    with dask.config.set({"temporary-directory": str(tmp_path)}), \
            LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                         dashboard_address=None) as cluster:
        result = sweep(path, "--scheduler", cluster.scheduler_address, "--out", tmp_path / "out", "--json")
        refused = sweep(path, "--scheduler", cluster.scheduler_address, "--workers", 2, timeout=60)
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["engine"]["scheduler_address"] == cluster.scheduler_address
    assert data["engine"]["cluster"] == "existing scheduler" and data["engine"]["workers"] == 1
    assert data["cases"][0]["status"] == "done"
    assert refused.returncode == 1 and "give one of the two" in error_lines(refused)[0]


def figures_of_a_rerun(path, out, monkeypatch):
    """Rerun a finished sweep in this process (nothing to compute) and return its figures by name, unwritten."""
    from flightval import cli, sweep

    drawn = {}
    monkeypatch.setattr(sweep, "write_figures", lambda folder, stage, figures: drawn.update(figures) or [])
    assert cli.main(["sweep", str(path), "--out", str(out)]) == 0
    return drawn


@pytest.fixture(scope="module")
def phi_sweep(tmp_path_factory, objective_scenario):
    """Maximize phi(tf), no terminal condition, one LP case with three Monte Carlo draws: (sweep file, folder,
    the run's --json)."""
    folder = tmp_path_factory.mktemp("phi")
    scenario = objective_scenario(folder, "phi", "maximize")
    path, out = folder / "phi-sweep.toml", folder / "out"
    # 25 % of flights with 80 % confidence: P(Bin(3, 0.75) >= 2) = 0.84, so the 2nd worst of the 3 draws bounds it
    path.write_text(f'scenario = "{scenario.name}"\nformulations = ["constraints"]\n\n[solver]\ntime_limit_s = 5.0\n\n'
                    '[vary]\n"flight_condition.airspeed_mps" = [67.0]\n' + MONTE_CARLO.format(seed=5)
                    + "coverage = 0.25\nconfidence = 0.8\n\n[criteria]\nphi_tf_abs_max_deg = 90.0\n")
    result = sweep(path, "--workers", 1, "--out", out, "--json")
    assert result.returncode == 0, result.stderr
    return path, out, json.loads(result.stdout)


def test_a_sweep_reports_the_objective_asked_for(phi_sweep, monkeypatch, capsys):
    """cases.csv, --json, the table and the figures' axes say phi(tf) in deg as the case's run folder holds it,
    the heading columns beside it; cases.csv's numbers read back as the very floats the run folder holds."""
    path, out, data = phi_sweep
    (case,) = data["cases"]
    (row,) = list(csv.DictReader((out / "cases.csv").open()))
    run_dir = out / row["folder"]
    optimized = json.loads((run_dir / "summary.json").read_text())["formulations"]["constraints"]
    flown = json.loads((run_dir / "validation.json").read_text())["formulations"]["constraints"]
    asked = {"objective_state": "phi", "objective_sense": "maximize", "objective_unit": "deg"}
    for key, value in {**asked, "objective_value": optimized["objective_value"],
                       "objective_nonlinear": flown["objective_nonlinear"]}.items():
        assert case[key] == {"constraints": value}, key
        assert row[f"constraints_{key}"] == (value if isinstance(value, str) else repr(value)), key
        assert isinstance(value, str) or float(row[f"constraints_{key}"]) == value, key
    assert float(row["constraints_psi_tf_deg"]) == optimized["psi_tf_deg"]
    assert optimized["objective_value"] > 0.0
    # read back (nothing to compute): the table and the figures of the same sweep, drawn here
    drawn = figures_of_a_rerun(path, out, monkeypatch)
    table = capsys.readouterr().out.splitlines()
    assert table[0].endswith("; phi(tf) deg, predicted / flown in JSBSim")
    assert table[2].split()[:4] == ["0", f"{optimized['objective_value']:.2f}", "/",
                                    f"{flown['objective_nonlinear']:.2f}"]
    assert drawn["envelope"].axes[0].get_ylabel() == "phi(tf) (deg), maximized"
    assert drawn["monte_carlo"].axes[0].get_ylabel() == "phi(tf) (deg), maximized, flown in JSBSim"
    # each figure names the sweep, its scenario, aircraft and flight condition (the one airspeed is not "varied")
    base = load_scenario(run_dir / "scenario.toml")
    caption = (f"phi-sweep: scenario {base.name}, {base.aircraft}, {base.flight_condition.altitude_m:g} m, "
               f"67 m/s\nvaried: nothing")
    assert [drawn[name].get_suptitle() for name in ("envelope", "monte_carlo")] == [caption, caption]
    (spread,) = [line for line in table if "Monte Carlo case 0" in line]
    assert "phi(tf) p5 " in spread and spread.endswith(" deg") and "psi" not in spread


def test_the_envelope_legend_tells_predicted_from_flown_by_line_style(phi_sweep, monkeypatch):
    path, out, _ = phi_sweep
    drawn = figures_of_a_rerun(path, out, monkeypatch)
    formulations, styles = drawn["envelope"].legends
    assert [text.get_text() for text in formulations.get_texts()] == ["constraints"]
    assert [handle.get_linestyle() for handle in formulations.legend_handles] == ["None"]  # marker and colour only
    assert [text.get_text() for text in styles.get_texts()] == ["predicted by the optimizer", "flown in JSBSim"]
    assert [handle.get_linestyle() for handle in styles.legend_handles] == ["-", "--"]
    lines = drawn["envelope"].axes[0].get_lines()
    assert [line.get_linestyle() for line in lines] == ["-", "--"]  # the traces drawn as their entries say


def test_monte_carlo_reports_the_objective_asked_for(phi_sweep):
    """A maximized phi(tf): draws.csv has each flight's objective, the percentiles (CSV, summary.json) are those
    of the draws' own phi(tf), read back as the floats computed, and differ from the heading's."""
    _, out, _ = phi_sweep
    rows = list(csv.DictReader((out / "draws.csv").open()))
    assert len(rows) == 3
    (mc_file,) = out.glob("cases/*/monte_carlo.json")
    flights = [draw["flights"]["constraints"] for draw in json.loads(mc_file.read_text())["draws"]]
    for row, flight in zip(rows, flights, strict=True):
        assert (row["objective_state"], row["objective_sense"], row["objective_unit"]) == ("phi", "maximize", "deg")
        assert row["status"] == "ok" and float(row["objective_nonlinear"]) == flight["objective_nonlinear"]
        assert float(row["objective_nonlinear"]) == float(row["phi_tf_nonlinear_deg"])  # phi flown, in deg
    phi = np.array([float(row["objective_nonlinear"]) for row in rows])
    psi = np.array([float(row["psi_tf_nonlinear_deg"]) for row in rows])
    assert len(set(phi)) == 3
    (spread,) = csv.DictReader((out / "draws_percentiles.csv").open())
    (summary,) = json.loads((out / "summary.json").read_text())["monte_carlo"]
    assert (summary["objective_state"], summary["objective_sense"]) == ("phi", "maximize")
    for p in (5, 25, 50, 75, 95):
        assert float(spread[f"objective_p{p}"]) == summary[f"objective_p{p}"] == float(np.percentile(phi, p))
        assert summary[f"psi_tf_p{p}_deg"] == float(np.percentile(psi, p)) != summary[f"objective_p{p}"]


def flown_history(path):
    """A flight's CSV as columns of floats."""
    rows = list(csv.DictReader(path.open()))
    return {key: np.array([float(row[key]) for row in rows]) for key in rows[0]}


def test_each_criterion_of_a_case_is_its_own_flight_against_the_limit(tiny):
    """cases.csv's margins are the limits against the extremes of each flight's CSV; summary.json's worst is the
    least of them, where it was flown; the pass/fail map is written."""
    _, out, result = tiny
    assert result.returncode == 0, result.stderr
    margins = {}
    for row in csv.DictReader((out / "cases.csv").open()):
        trim = json.loads((out / row["folder"] / "trim.json").read_text())
        trim_psi_deg = math.degrees(trim["rigid_body"]["psi_rad"])
        for name in ("constraints", "mld-paper"):
            flown = flown_history(out / row["folder"] / f"{name}_nonlinear.csv")
            expected = {"airspeed_max_margin_mps": 60.0 - flown["airspeed_mps"].max(),
                        "psi_tf_left_min_margin_deg": -(flown["psi_deg"][-1] - trim_psi_deg) - 0.0,
                        "altitude_lost_max_margin_m": 20.0 - (trim["altitude_m"] - flown["altitude_m"].min())}
            for column, margin in expected.items():
                assert float(row[f"{name}_{column}"]) == pytest.approx(margin, rel=1e-9, abs=1e-9), column
                margins.setdefault(column, []).append((margin, int(row["case"]), name))
            assert float(row[f"{name}_airspeed_max_value_mps"]) == pytest.approx(flown["airspeed_mps"].max(), rel=1e-12)
            passed = [row[f"{name}_{key}_passed"] for key in ("airspeed_max", "psi_tf_left_min", "altitude_lost_max")]
            assert passed == ["False", "True", "True"] and row[f"{name}_criteria_passed"] == "False"
    summary = {entry["name"]: entry for entry in json.loads((out / "summary.json").read_text())["criteria"]}
    assert list(summary) == ["airspeed_max", "psi_tf_left_min", "altitude_lost_max"]
    assert [(summary[n]["passed"], summary[n]["flights"]) for n in summary] == [(0, 4), (4, 4), (4, 4)]
    worst, case, name = min(margins["airspeed_max_margin_mps"])
    assert summary["airspeed_max"]["worst"]["margin"] == pytest.approx(worst, rel=1e-9)
    assert (summary["airspeed_max"]["worst"]["case"], summary["airspeed_max"]["worst"]["formulation"],
            summary["airspeed_max"]["worst"]["draw"]) == (case, name, None)
    assert (out / "criteria_map.png").stat().st_size > 10_000


def test_the_pass_fail_map_marks_each_case_and_its_nearest_criterion(tiny, monkeypatch):
    path, out, _ = tiny
    drawn = figures_of_a_rerun(path, out, monkeypatch)["criteria_map"]
    rows = list(csv.DictReader((out / "cases.csv").open()))
    assert [ax.get_title() for ax in drawn.axes] == ["constraints", "mld-paper"]
    for ax, name in zip(drawn.axes, ("constraints", "mld-paper")):
        markers = [(line.get_xdata()[0], line.get_marker(), line.get_color()) for line in ax.get_lines()]
        assert markers == [(1.0, "X", "tab:red"), (5.0, "X", "tab:red")]  # at the jams' half widths: both fail
        # the airspeed fails by 7 m/s, the most of the three relative to its limit
        texts = [text.get_text() for text in ax.texts]
        assert texts == [f"airspeed_max\n{float(row[f'{name}_airspeed_max_margin_mps']):+.3g} m/s" for row in rows]


def test_the_statement_is_the_order_statistic_it_names(phi_sweep):
    """25 % of flights with 80 % confidence from 3 draws: the 2nd worst draw, for the maximized phi(tf) the 2nd
    smallest, for |phi(tf)| <= 90 deg the 2nd largest; in draws_percentiles.csv, summary.json and words."""
    _, out, _ = phi_sweep
    phi = sorted(float(row["objective_nonlinear"]) for row in csv.DictReader((out / "draws.csv").open()))
    (row,) = csv.DictReader((out / "draws_percentiles.csv").open())
    (summary,) = json.loads((out / "summary.json").read_text())["monte_carlo"]
    assert (row["statement_order"], row["statement_coverage"], row["statement_confidence"]) == ("2", "0.25", "0.8")
    assert float(row["objective_bound"]) == summary["objective_bound"] == phi[1]
    assert row["objective_statement"] == (f"25 % of flights reach phi(tf) >= {phi[1]:.4g} deg with 80 % confidence "
                                          "(the 2nd worst of 3 draws)")
    magnitudes = sorted(abs(v) for v in phi)
    assert float(row["phi_tf_abs_max_bound_deg"]) == pytest.approx(magnitudes[1], rel=1e-12)
    assert float(row["phi_tf_abs_max_bound_margin_deg"]) == pytest.approx(90.0 - magnitudes[1], rel=1e-12)
    assert row["phi_tf_abs_max_passed_draws"] == "3"
    assert row["phi_tf_abs_max_statement"].startswith(f"25 % of flights keep |phi(tf)| <= {magnitudes[1]:.4g} deg")


def test_the_monte_carlo_whiskers_are_the_percentiles_and_every_draw_is_drawn(phi_sweep, monkeypatch):
    path, out, _ = phi_sweep
    ax = figures_of_a_rerun(path, out, monkeypatch)["monte_carlo"].axes[0]
    (row,) = csv.DictReader((out / "draws_percentiles.csv").open())
    p5, p25, p75, p95 = (float(row[f"objective_p{p}"]) for p in (5, 25, 75, 95))
    ys = [list(line.get_ydata()) for line in ax.get_lines()]
    assert [p25, p5] in ys and [p75, p95] in ys  # the whiskers, from the box to the interpolated 5 and 95 %
    draws = [float(r["objective_nonlinear"]) for r in csv.DictReader((out / "draws.csv").open())]
    assert draws in ys  # a dot per draw
    assert min(draws) < p5 < p25  # with 3 draws the interpolated 5 % point lies above the lowest draw


#: The refinement test's short scenario (3 s, healthy ailerons, refined on JSBSim): the shortest on which a refined
#: command flies better than the open loop within two iterations.
REFINE_SHORT = os.path.join(os.path.dirname(__file__), "scenarios", "refine_short.toml")

REFINED = f"""
scenario = "{REFINE_SHORT}"
formulations = ["constraints", "mld"]

[vary]
"flight_condition.airspeed_mps" = [67.0]
"terminal_tolerance.phi_deg" = [2.0]   # Algorithm 1's first step ends 1.4 deg banked (measured): kept within 2 deg

[refine]
iterations = 2
work_limit = 16000                     # 8000 per iteration, as the scenario's own [refine]

[criteria]
altitude_lost_max_m = 30.0
""" + MONTE_CARLO.replace("draws = 3", "draws = 2").format(seed=3)


@pytest.fixture(scope="module")
def refined_sweep(tmp_path_factory):
    """One case of the short scenario refined in two iterations, two Monte Carlo draws: (sweep file, folder,
    the run's --json)."""
    folder = tmp_path_factory.mktemp("refined")
    path, out = folder / "refined.toml", folder / "out"
    path.write_text(REFINED)
    result = sweep(path, "--workers", 1, "--out", out, "--json", timeout=600)
    assert result.returncode == 0, result.stderr
    return path, out, json.loads(result.stdout)


def test_a_sweeps_refine_table_refines_each_case_as_its_run_folder_records(refined_sweep):
    _, out, data = refined_sweep
    (row,) = list(csv.DictReader((out / "cases.csv").open()))
    (case,) = data["cases"]
    run_dir = out / row["folder"]
    scenario = load_scenario(run_dir / "scenario.toml")
    assert (scenario.refine.iterations, scenario.refine.work_limit) == (2, 16000)
    formulations = json.loads((run_dir / "summary.json").read_text())["formulations"]
    flown = json.loads((run_dir / "validation.json").read_text())["formulations"]
    for name in ("constraints", "mld-paper"):
        refine = formulations[name]["refine"]
        for key in ("psi_tf_refined_deg", "psi_tf_refined_nonlinear_deg", "objective_refined",
                    "objective_refined_nonlinear", "refine_iterations"):
            assert float(row[f"{name}_{key}"]) == refine[key], key
            assert case[key][name] == refine[key], key
        assert row[f"{name}_refine_stopped_by"] == case["refine_stopped_by"][name] == refine["refine_stopped_by"]
    # Algorithm 1's refined command is kept: its own entry, flown as JSBSim flew it in the refinement
    refine = formulations["mld-paper"]["refine"]
    assert refine["kept_iteration"] >= 1 and "mld-paper-refined" in formulations
    assert refine["psi_tf_refined_nonlinear_deg"] < float(row["mld-paper_psi_tf_nonlinear_deg"])
    assert case["psi_tf_nonlinear_deg"]["mld-paper-refined"] == flown["mld-paper-refined"]["psi_tf_nonlinear_deg"]
    assert flown["mld-paper-refined"]["psi_tf_nonlinear_deg"] == pytest.approx(refine["psi_tf_refined_nonlinear_deg"],
                                                                               abs=1e-9)
    # the refined command's nominal flight is judged by the criteria in cases.csv, as the validation flew it
    refined_flight = read_time_history(run_dir / "mld-paper-refined_nonlinear.csv")
    lost = json.loads((run_dir / "trim.json").read_text())["altitude_m"] - refined_flight["altitude"].min()
    assert float(row["mld-paper-refined_altitude_lost_max_value_m"]) == pytest.approx(lost, abs=1e-9)
    assert float(row["mld-paper-refined_altitude_lost_max_margin_m"]) == pytest.approx(30.0 - lost, abs=1e-9)
    assert float(row["mld-paper-refined_psi_tf_nonlinear_deg"]) == flown["mld-paper-refined"]["psi_tf_nonlinear_deg"]


def test_the_monte_carlo_draws_fly_the_refined_command_too(refined_sweep):
    _, out, data = refined_sweep
    rows = list(csv.DictReader((out / "draws.csv").open()))
    psi = {(int(row["draw"]), row["formulation"]): float(row["psi_tf_nonlinear_deg"]) for row in rows}
    assert {name for _, name in psi} >= {"constraints", "mld-paper", "mld-paper-refined"}
    for draw in (0, 1):  # the same conditions, another command: another turn
        assert psi[draw, "mld-paper-refined"] != psi[draw, "mld-paper"]
    spread = {row["formulation"]: row for row in csv.DictReader((out / "draws_percentiles.csv").open())}
    refined = [psi[draw, "mld-paper-refined"] for draw in (0, 1)]
    assert float(spread["mld-paper-refined"]["psi_tf_p50_deg"]) == pytest.approx(np.median(refined), rel=1e-12)
    assert spread["mld-paper-refined"]["objective_statement"]
    assert all(row["altitude_lost_max_passed"] in ("True", "False") for row in rows)  # each flight judged
    nominal = data["cases"][0]["psi_tf_nonlinear_deg"]  # each formulation's and each refined command's flight
    assert "mld-paper-refined" in nominal and set(nominal) == {name for _, name in psi}
    (criterion,) = json.loads((out / "summary.json").read_text())["criteria"]
    assert criterion["flights"] == len(psi) + len(nominal)


def test_the_envelope_shows_each_refined_flight(refined_sweep, monkeypatch):
    path, out, _ = refined_sweep
    (row,) = list(csv.DictReader((out / "cases.csv").open()))
    ax = figures_of_a_rerun(path, out, monkeypatch)["envelope"].axes[0]
    lines = {line.get_label(): line for line in ax.get_lines() if line.get_linestyle() == "--"}
    for name in ("constraints", "mld-paper"):
        refined = lines[f"{name}-refined"]
        assert list(refined.get_ydata()) == [float(row[f"{name}_objective_refined_nonlinear"])]
        assert refined.get_color() != lines[name].get_color()  # darker, as every figure draws a refined command


def test_a_bad_refine_table_is_one_line_naming_the_sweep_file(tmp_path):
    from flightval.errors import FlightvalError
    from flightval.sweep import load_sweep

    path = tmp_path / "bad-refine.toml"
    path.write_text('scenario = "reference"\n[refine]\nwork_limit = 16000\n')
    with pytest.raises(FlightvalError, match="missing key 'refine.iterations'") as raised:
        load_sweep(path)
    assert str(raised.value).startswith(f"sweep {path}: ")
    path.write_text('scenario = "reference"\n[refine]\niterations = 2\n')
    assert load_sweep(path).to_dict()["refine"] == {"iterations": 2}


def test_every_shipped_sweep_reads_and_the_clearance_example_asks_every_question():
    """Each sweep in flightval/sweeps/ reads, expands into cases whose scenarios are valid, and the clearance
    example holds [refine], [criteria], [monte_carlo] and [worst_case] at once (README, "Sweep")."""
    from flightval.sweep import SHIPPED_SWEEP_DIR, expand_cases, load_sweep

    names = sorted(path.stem for path in SHIPPED_SWEEP_DIR.glob("*.toml"))
    assert {"example", "jam-envelope", "turbulence", "clearance-example"} <= set(names)
    for name in names:
        cases = expand_cases(load_sweep(name))
        assert cases and all(case.scenario.name for case in cases), name
    clearance = load_sweep("clearance-example")
    (case,) = expand_cases(clearance)
    assert clearance.refine == {"iterations": 2, "work_limit": 16000}
    assert clearance.worst_case.popsize == 2 and clearance.monte_carlo.draws == 4
    assert case.scenario.refine.iterations == 2 and len(case.scenario.criteria) == 5
    assert case.scenario.horizon.samples == 150


def test_a_sweep_that_varies_nothing_judges_its_flights_and_draws_no_map(tmp_path):
    # the shipped turbulence sweep's shape: one case, the base scenario, criteria (it crashed drawing the map)
    path = tmp_path / "nothing.toml"
    path.write_text(f'scenario = "{REFINE_SHORT}"\nformulations = ["constraints"]\n\n[vary]\n' + CRITERIA)
    result = sweep(path, "--workers", 1, "--out", tmp_path / "out")
    assert result.returncode == 0, result.stderr
    (row,) = list(csv.DictReader((tmp_path / "out" / "cases.csv").open()))
    assert row["constraints_airspeed_max_passed"] == "False" and row["constraints_criteria_passed"] == "False"
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert not any(name.startswith("criteria_map") for name in summary["figures"])
    assert [c["key"] for c in summary["criteria"]] == ["airspeed_max_mps", "psi_tf_left_min_deg", "altitude_lost_max_m"]
