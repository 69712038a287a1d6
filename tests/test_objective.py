"""The objective asked for is the objective reported (issue 21, item 1): its state, unit and sense everywhere.

Each case optimizes a 1 s horizon of the reference scenario without terminal
conditions, every formulation in one run, and flies it in JSBSim.
"""

import csv
import io
import json
import math
from pathlib import Path

import numpy as np
import pytest

from flightval import cli, plots
from flightval.aircraft import RigidBodyState
from flightval.objective import OBJECTIVE_STATES, SENSES, Objective
from flightval.runfolder import read_time_history
from flightval.scenario import load_scenario
from flightval.solve import ProgressPrinter
from flightval.trim import TrimPoint

#: The figures as drawn, for the test of the figures themselves (the others replace them).
OPTIMIZE_FIGURES = plots.optimize_figures
#: Enough for every MILP's heuristic and a little branch and bound, in a second or so each.
WORK_LIMIT = "4000"


@pytest.fixture(autouse=True)
def no_figures(monkeypatch):
    """No figures drawn: they are not the point here, and drawing them takes most of a case's time."""
    for name in ("optimize_figures", "validation_figures"):
        monkeypatch.setattr(plots, name, lambda *args, **kwargs: {})


def last_row(path: Path, column: str) -> float:
    """The value of ``column`` in the last row of the CSV at ``path``, in the CSV's unit."""
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return float(rows[-1][column])


def close(first: float, second: float) -> bool:
    return math.isclose(first, second, rel_tol=1e-9, abs_tol=1e-9)


@pytest.mark.parametrize("sense", SENSES)
@pytest.mark.parametrize("state", OBJECTIVE_STATES)
def test_the_objective_asked_for_is_reported_in_its_unit_and_sense(objective_scenario, tmp_path, capsys, state, sense):
    objective = Objective(sense, state)
    path = objective_scenario(tmp_path, state, sense)
    status = cli.main(["optimize", "--scenario", str(path), "--formulation", "all",
                       "--work-limit", WORK_LIMIT, "--out", str(tmp_path / "runs"), "--quiet"])
    table = capsys.readouterr().out
    assert status == 0, table
    assert f"{sense} {state}(tf)" in table and f" {objective.label} " in table.splitlines()[1]
    (run,) = (tmp_path / "runs").iterdir()
    formulations = json.loads((run / "summary.json").read_text())["formulations"]
    flown = json.loads((run / "validation.json").read_text())["formulations"]
    column = f"{state}_{objective.unit}"
    if state == "beta":  # a MILP's bound from branch and bound, not only the LP's, has its sign checked
        assert formulations["mld-exact"]["dual_bound"] is not None
    for name, entry in formulations.items():
        value, bound = entry["objective_value"], entry["dual_bound"]
        assert (entry["objective_state"], entry["objective_sense"], entry["objective_unit"]) == \
            (state, sense, objective.unit), name
        assert close(value, last_row(run / f"{name}.csv", column)), name
        assert close(entry["objective_simulated"], last_row(run / f"{name}.csv", f"{state}_simulated_{objective.unit}"))
        # the solver minimizes sign * value: what it says, read in the sense asked, is the value
        assert math.isclose(objective.sign * entry["objective_deg"], value, rel_tol=1e-6, abs_tol=1e-6), name
        if bound is not None:
            assert objective.sign * (value - bound) >= -1e-6 * max(1.0, abs(value)), (name, value, bound)
        assert entry["gap"] is None or entry["gap"] >= 0.0
        nonlinear = read_time_history(run / f"{name}_nonlinear.csv")
        assert close(flown[name]["objective_nonlinear"], nonlinear[state][-1] * objective.factor), name
        assert close(flown[name]["objective_linear"], value), name
        if state == "psi":  # the heading keys keep their meaning, whatever the sense
            assert entry["psi_tf_deg"] == pytest.approx(value, abs=1e-9)


def test_optimize_json_has_the_objective_beside_the_heading(objective_scenario, tmp_path, capsys):
    status = cli.main(["optimize", "--scenario", str(objective_scenario(tmp_path, "phi", "maximize")), "--formulation",
                       "constraints", "--out", str(tmp_path / "runs"), "--quiet", "--json"])
    printed = json.loads(capsys.readouterr().out)
    assert status == 0, printed["errors"]
    lp = printed["constraints"]
    assert (lp["objective_state"], lp["objective_sense"], lp["objective_unit"]) == ("phi", "maximize", "deg")
    # an LP's bound is its optimum, in the sense asked; the solver's own (minimized) bound is its negative
    assert lp["objective_value"] > 0.0 and lp["dual_bound"] == pytest.approx(lp["objective_value"], abs=1e-6)
    assert lp["dual_bound_deg"] == pytest.approx(-lp["dual_bound"], abs=1e-12)
    assert lp["objective_nonlinear"] == pytest.approx(lp["objective_value"], abs=0.5)
    assert lp["psi_tf_deg"] is not None and lp["psi_tf_nonlinear_deg"] is not None


def test_an_objective_on_a_longitudinal_state_is_refused_when_the_scenario_is_read(objective_scenario, tmp_path,
                                                                                    capsys):
    path = objective_scenario(tmp_path, "altitude", "maximize")
    status = cli.main(["optimize", "--scenario", str(path), "--out", str(tmp_path / "runs")])
    out, err = capsys.readouterr()
    assert status == 1 and out == ""
    (line,) = err.strip().splitlines()
    assert str(path) in line and "objective.state" in line and "altitude" in line
    assert '"beta", "p", "r", "phi" or "psi"' in line
    assert not (tmp_path / "runs").exists()


def test_progress_lines_print_the_objective_as_asked(objective_scenario, tmp_path, capsys):
    """Maximize phi(tf): the heuristic's improvements and branch and bound's incumbent and bound are printed as
    phi(tf) in deg (positive, rising), not as the minimized -phi(tf)."""
    status = cli.main(["optimize", "--scenario", str(objective_scenario(tmp_path, "phi", "maximize")), "--formulation",
                       "mld-paper", "--work-limit", WORK_LIMIT, "--out", str(tmp_path / "runs"), "--no-validate"])
    out, err = capsys.readouterr()
    assert status == 0, err
    found = [float(line.split(" heuristic ")[1].split()[0]) for line in err.splitlines()
             if line.lstrip().startswith("[mld-paper]") and " heuristic " in line]
    (run,) = (tmp_path / "runs").iterdir()
    value = json.loads((run / "summary.json").read_text())["formulations"]["mld-paper"]["objective_value"]
    assert found and found == sorted(found) and 0.0 < found[-1] <= value + 1e-9, (found, value)
    stream = io.StringIO()
    ProgressPrinter("mld-paper", stream=stream, as_asked=Objective("maximize", "phi").as_asked)(5.0, -30.0, -31.0)
    assert stream.getvalue().split()[3:7] == ["incumbent", "30.000", "bound", "31.000"]


def test_the_attitude_figure_draws_and_names_the_objective(objective_scenario, tmp_path):
    """A p(tf) objective: its state gets a panel of its own (the attitude has none), named with the sense."""
    scenario = load_scenario(objective_scenario(tmp_path, "p", "maximize"))
    time = np.linspace(0.0, 1.0, 51)
    history = {"time": time, "roll_angle_cmd": 0.1 * time, "aileron_left_position": 0.0 * time,
               "aileron_left_rate": 0.0 * time, **{state: 0.01 * time for state in OBJECTIVE_STATES}}
    trim = TrimPoint(aircraft="twin_turboprop", altitude_m=2500.0, airspeed_mps=67.0, alpha_rad=0.0, theta_rad=0.0,
                     throttle=0.5, elevator_rad=0.0, fcs_states={}, commands={}, residuals={}, mass_kg=5000.0,
                     jsbsim_dt_s=0.001, rigid_body=RigidBodyState(2500.0, 67.0, 0.0, 0.0, psi_rad=0.004))
    figure = OPTIMIZE_FIGURES({"constraints": history}, scenario, trim)["attitude"]
    labels = [ax.get_ylabel() for ax in figure.axes]
    assert labels == ["heading change Ψ (deg)", "roll angle Φ (deg)", "sideslip β (deg)",
                      "roll rate p (deg/s)\nmaximized at tf", "roll command Φc (deg)"]
    assert figure.axes[3].get_lines()[0].get_ydata()[-1] == pytest.approx(math.degrees(0.01))
    # the heading is drawn as its change from the trim's
    assert figure.axes[0].get_lines()[0].get_ydata()[-1] == pytest.approx(math.degrees(0.01 - 0.004))
    assert figure.get_suptitle().endswith(", 2500 m, 67 m/s; objective: maximize p(tf)")
