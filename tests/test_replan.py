"""Re-planning in flight (flightval/replan.py) on a 3 s scenario: the loop's bookkeeping is exact where
nothing disturbs the aircraft, a wind step is corrected, the run folder is whole, Ctrl-C keeps the flight."""

from __future__ import annotations

import csv
import json
import math
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from flightval import cli
from flightval.errors import FlightvalError
from flightval.optimize import solve_formulation
from flightval.perturbations import WindStep
from flightval.pipeline import build_problem
from flightval.replan import ReplanSettings, replan_flight
from flightval.runfolder import read_time_history
from flightval.scenario import load_scenario

SHORT = Path(__file__).parent / "scenarios" / "refine_short.toml"
#: Two plans a second on a grid of five samples, a small budget each: six plans over the 3 s.
SETTINGS = ReplanSettings(interval_s=0.5, plan_step_s=0.1, work_limit=2000)
#: |Ψ| agreement asked of flights that must be the same, rad (1e-6 deg).
SAME_RAD = math.radians(1e-6)
#: |Ψ(tf)| agreement asked of a plan's prediction and the flight: the predictor restarts JSBSim's integrators at the
#: restored state, the aircraft does not (measured 2.8e-6 deg at tf here), rad.
PREDICTOR_RAD = math.radians(1e-5)


@pytest.fixture(scope="module")
def setup():
    return build_problem(load_scenario(SHORT))


@pytest.fixture(scope="module")
def start_plan(setup):
    """The LP optimum, absolute command per sample (rad)."""
    optimum = solve_formulation(setup.problem, "constraints", setup.scenario.solver, progress=False)
    return optimum.control + setup.trim.value(setup.problem.control)


def _largest_prediction_error(plans) -> float:
    return max(max(map(abs, plan.prediction_error.values())) for plan in plans)


def test_with_nothing_to_correct_and_no_plan_taken_the_aircraft_flies_the_start_plan(setup, start_plan):
    kept = replan_flight(setup, "constraints", start_plan, ReplanSettings(interval_s=0.5, plan_step_s=0.1,
                                                                          work_limit=2000, min_gain=math.inf))
    assert len(kept.plans) == 6 and not any(plan.accepted for plan in kept.plans)
    # every plan solved and flown its candidate in the predictor, and the aircraft flew on untouched
    assert all(plan.candidate_objective is not None for plan in kept.plans)
    flown, open_loop = kept.flight.heading_change_rad, kept.open_loop.heading_change_rad
    assert flown.shape == open_loop.shape == (151,)
    assert np.max(np.abs(flown - open_loop)) <= SAME_RAD
    # the predictor flies what the aircraft flies, up to the restart of JSBSim's integrators at a restored state
    assert _largest_prediction_error(kept.plans) < 1e-5


def test_undisturbed_the_aircraft_flies_the_prediction_of_the_last_plan_taken_and_better_than_open_loop(
        setup, start_plan):
    replanned = replan_flight(setup, "constraints", start_plan, SETTINGS)
    taken = [plan for plan in replanned.plans if plan.accepted]
    assert taken, [plan.reason for plan in replanned.plans]
    last = taken[-1]
    assert abs(replanned.flight.heading_change_rad[-1] - last.predicted.heading_change_rad[-1]) <= PREDICTOR_RAD
    assert last.predicted.time_s[0] == pytest.approx(last.time_s)
    assert _largest_prediction_error(replanned.plans) < 1e-5
    gained = math.degrees(replanned.open_loop.heading_change_rad[-1] - replanned.flight.heading_change_rad[-1])
    assert gained >= SETTINGS.min_gain  # a left turn: smaller psi is better
    assert abs(math.degrees(replanned.flight.signals["phi"][-1])) <= 1.0  # the scenario's terminal tolerance


def test_a_wind_step_mid_flight_is_seen_at_the_next_plan_and_corrected(setup, start_plan):
    # 16 m/s from the east from t = 1 s: flown open loop, the start plan ends 1.27 deg from wings level
    step = WindStep(start_s=1.0, north_mps=0.0, east_mps=-16.0)
    replanned = replan_flight(setup, "constraints", start_plan, SETTINGS, disturbance=step)
    # the wind blows from the sample after t = 1 s on: the plan made at 1 s knew none, the ones before were right
    blown = next(plan for plan in replanned.plans if plan.time_s == 1.0)
    assert max(map(abs, blown.prediction_error.values())) > 1e-3
    assert _largest_prediction_error([plan for plan in replanned.plans if plan.time_s < 1.0]) < 1e-5
    assert any(plan.accepted for plan in replanned.plans if plan.time_s > 1.0)
    flown, open_loop = replanned.flight.signals, replanned.open_loop.signals
    tolerance = math.radians(1.0)  # the scenario's [terminal_tolerance]
    assert abs(open_loop["phi"][-1]) > tolerance >= abs(flown["phi"][-1])
    assert replanned.flight.heading_change_rad[-1] < replanned.open_loop.heading_change_rad[-1]
    assert flown["wind_east"][-1] == pytest.approx(-16.0)


@pytest.mark.parametrize("settings, message", [
    (ReplanSettings(plan_step_s=0.03), "plan_step_s = 0.03 s is not a whole number of the scenario's samples"),
    (ReplanSettings(interval_s=0.25, plan_step_s=0.1), "interval_s = 0.25 s is not a whole number of plan steps"),
    (ReplanSettings(interval_s=0.5, plan_step_s=0.1, block_steps=2), "block_steps = 2 must be a positive divisor"),
    (ReplanSettings(interval_s=-1.0), "interval_s must be a positive number"),
    (ReplanSettings(interval_s=0.8, plan_step_s=0.4), "150 samples is not a whole number of plan steps of 20 samples"),
])
def test_plan_settings_that_do_not_fit_the_scenario_are_refused_in_one_line(settings, message):
    with pytest.raises(FlightvalError, match=re.escape(message)):
        settings.grid(load_scenario(SHORT))


def test_the_command_writes_a_whole_run_folder_that_reads_back(tmp_path, capsys):
    status = cli.main(["replan", "--scenario", str(SHORT), "--formulation", "constraints", "--interval", "1",
                       "--plan-step", "0.1", "--plan-work-limit", "2000", "--out", str(tmp_path), "--json",
                       "--quiet"])
    assert status == 0
    printed = json.loads(capsys.readouterr().out)
    run_dir = Path(printed["run_dir"])
    summary = json.loads((run_dir / "summary.json").read_text())
    assert (summary["complete"], summary["interrupted"], summary["plans_made"]) == (True, False, 3)
    assert [plan["plan"] for plan in summary["plans"]] == [0, 1, 2]
    assert summary["settings"]["work_limit"] == 2000 and summary["versions"]["flightval"]
    flown = read_time_history(run_dir / "flown.csv")
    trim_psi = json.loads((run_dir / "trim.json").read_text())["rigid_body"]["psi_rad"]
    assert math.degrees(flown["psi"][-1] - trim_psi) == pytest.approx(summary["replanned"]["psi_tf_nonlinear_deg"],
                                                                      abs=1e-12)
    with open(run_dir / "plans.csv") as table:
        rows = list(csv.DictReader(table))
    assert [float(row["time_s"]) for row in rows] == [0.0, 1.0, 2.0]
    assert all((run_dir / "plans" / f"plan_{n}.csv").is_file() for n in range(3))
    assert (run_dir / "replan_flight.png").is_file() and (run_dir / "constraints.csv").is_file()


def test_settings_that_do_not_fit_exit_with_one_line_before_anything_is_solved(tmp_path, capsys):
    status = cli.main(["replan", "--scenario", str(SHORT), "--plan-step", "0.03", "--out", str(tmp_path)])
    assert status == 1
    error = capsys.readouterr().err.strip().splitlines()
    assert error == ["flightval replan: error: replan.plan_step_s = 0.03 s is not a whole number of the scenario's "
                     "samples of 0.02 s"]
    assert not list(tmp_path.iterdir())


def test_ctrl_c_keeps_what_was_flown_and_marks_the_run_folder_interrupted(tmp_path):
    process = subprocess.Popen([sys.executable, "-m", "flightval", "replan", "--scenario", str(SHORT),
                                "--formulation", "constraints", "--interval", "0.5", "--plan-step", "0.1",
                                "--plan-work-limit", "2000", "--out", str(tmp_path)],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(300, process.kill)
    watchdog.start()
    lines = []
    for line in process.stderr:  # the signal goes once the second plan is made: four more are to come
        lines.append(line.rstrip("\n"))
        if "plan 1 at t = 0.5 s" in line:
            process.send_signal(signal.SIGINT)
            break
    rest = process.stderr.read().splitlines()
    process.wait()
    watchdog.cancel()
    assert process.returncode == 130, lines + rest
    assert "Traceback" not in "\n".join(rest)
    assert rest[-1].startswith("flightval replan: interrupted (Ctrl-C) at t = "), rest
    run_dir = Path(re.search(r"run folder (\S+)", "\n".join(lines))[1])
    summary = json.loads((run_dir / "summary.json").read_text())
    assert (summary["complete"], summary["interrupted"], summary["interrupted_by"]) == (False, True, "SIGINT")
    flown = read_time_history(run_dir / "flown.csv")
    assert 26 <= flown.rows < 151  # past the second plan's first sample, short of tf
    assert summary["plans_made"] == len(summary["plans"]) >= 2
    assert summary["replanned"]["status"] == "interrupted"


def test_the_same_flight_re_planned_twice_is_the_same_to_the_last_digit(setup, start_plan):
    # each flight has a predictor of its own: what another flight left in a JSBSim instance does not count
    first, second = (replan_flight(setup, "constraints", start_plan, SETTINGS) for _ in range(2))
    assert np.array_equal(first.flight.heading_change_rad, second.flight.heading_change_rad)
    assert [plan.work for plan in first.plans] == [plan.work for plan in second.plans]
    assert [plan.accepted for plan in first.plans] == [plan.accepted for plan in second.plans]
