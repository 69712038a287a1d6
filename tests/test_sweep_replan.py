"""A sweep's ``[replan]`` table (flightval/sweep.py, flightval/replan.py): one 3 s case flown re-planned in flight
and in two draws of light turbulence, its entry ``constraints-replanned`` in every output, a draw without
perturbation flying what ``replan_flight`` flies, a bad table refused in one line.

The sweep runs in a subprocess on a LocalCluster of two loopback workers, as from a shell (about 15 s).
"""

import csv
import json
import math
import re

import numpy as np
import pytest
from test_sweep import REFINE_SHORT, figures_of_a_rerun, sweep

#: Three plans over the 3 s (at 0, 1 and 2 s) on a grid of five samples, 2000 work units each, as tests/test_replan.py.
REPLAN = {"formulations": ["constraints"], "interval_s": 1.0, "plan_step_s": 0.1, "work_limit": 2000}

SWEEP = f"""
scenario = "{REFINE_SHORT}"
formulations = ["constraints"]

[vary]
"flight_condition.airspeed_mps" = [67.0]

[refine]                            # the base scenario's five iterations cut to one: the start plan is the refined
iterations = 1                      # command where one is kept, else the LP's own
work_limit = 8000

[criteria]
altitude_lost_max_m = 30.0

[replan]
{chr(10).join(f"{key} = {json.dumps(value)}" for key, value in REPLAN.items())}

[monte_carlo]
draws = 2
seed = 3
turbulence = "light"
"""
ENTRY = "constraints-replanned"


@pytest.fixture(scope="module")
def replanned_sweep(tmp_path_factory):
    """(sweep file, folder, the run's --json, the case's case.json)."""
    folder = tmp_path_factory.mktemp("replanned")
    path, out = folder / "replanned.toml", folder / "out"
    path.write_text(SWEEP)
    result = sweep(path, "--workers", 2, "--out", out, "--json")
    assert result.returncode == 0, result.stderr
    (record,) = out.glob("cases/*/case.json")
    return path, out, json.loads(result.stdout), json.loads(record.read_text())


def _open_loop_entry(record: dict) -> str:
    """The entry whose command the replanned flight started from: the refined one where it was kept."""
    return "constraints-refined" if "constraints-refined" in record["commands_deg"] else "constraints"


def test_cases_csv_and_the_json_hold_the_replanned_entry_with_its_numbers(replanned_sweep):
    _, out, data, record = replanned_sweep
    (row,) = csv.DictReader((out / "cases.csv").open())
    (case,) = data["cases"]
    numbers = record["formulations"][ENTRY]
    assert record["errors"] == [] and row["status"] == "done"
    assert (numbers["plans_made"], numbers["replay"], numbers["stopped_by"]) == (3, "ok", None)
    assert 0 <= numbers["accepted"] <= 3 and numbers["realtime_factor_max"] > 0.0
    for key in ("psi_tf_nonlinear_deg", "phi_tf_nonlinear_deg", "objective_nonlinear", "realtime_factor_max",
                "altitude_lost_max_margin_m"):
        assert float(row[f"{ENTRY}_{key}"]) == numbers[key], key
    assert row[f"{ENTRY}_altitude_lost_max_passed"] == "True" and row[f"{ENTRY}_plans_made"] == "3"
    assert numbers["objective_nonlinear"] == numbers["psi_tf_nonlinear_deg"] < -5.0  # a left turn, as the LP's
    assert case["psi_tf_nonlinear_deg"][ENTRY] == numbers["psi_tf_nonlinear_deg"]
    assert case["plans_made"] == {ENTRY: 3} and case["accepted"] == {ENTRY: numbers["accepted"]}
    # the start plan the draws re-plan from is the command the case flew open loop
    assert record["replan_starts_deg"] == {ENTRY: record["commands_deg"][_open_loop_entry(record)]}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sweep"]["replan"] == REPLAN and "[replan]" in (out / "sweep.toml").read_text()


def test_each_draw_flies_the_replanned_entry_as_another_flight_than_its_start_plan_open_loop(replanned_sweep):
    _, out, _, record = replanned_sweep
    rows = list(csv.DictReader((out / "draws.csv").open()))
    psi = {(int(row["draw"]), row["formulation"]): float(row["psi_tf_nonlinear_deg"]) for row in rows}
    assert {name for _, name in psi} >= {"constraints", ENTRY}
    replanned = [row for row in rows if row["formulation"] == ENTRY]
    assert [row["status"] for row in replanned] == ["ok", "ok"]
    assert all(row["altitude_lost_max_passed"] in ("True", "False") for row in replanned)
    for draw in (0, 1):  # the same turbulence, wind and payload: the plans made in flight turn it otherwise
        assert psi[draw, ENTRY] != psi[draw, _open_loop_entry(record)]
        assert psi[draw, ENTRY] != record["formulations"][ENTRY]["psi_tf_nonlinear_deg"]  # turbulence
    spread = {row["formulation"]: row for row in csv.DictReader((out / "draws_percentiles.csv").open())}
    assert float(spread[ENTRY]["psi_tf_p50_deg"]) == pytest.approx(np.median([psi[0, ENTRY], psi[1, ENTRY]]),
                                                                   rel=1e-12)
    assert "needs 59 draws, 2 flown" in spread[ENTRY]["objective_statement"]


def test_without_perturbation_a_draw_flies_what_replan_flight_flies_from_the_same_start_plan(replanned_sweep):
    from flightval.aircraft import load_spec
    from flightval.pipeline import build_problem
    from flightval.replan import ReplanSettings, replan_flight
    from flightval.scenario import Scenario
    from flightval.sweep import draw_task
    from flightval.tasks import pack

    _, _, _, record = replanned_sweep
    scenario = Scenario.from_dict(record["scenario"], source="the case's")
    folder = load_spec(scenario.aircraft).directory
    still = draw_task({"scenario": record["scenario"], "trim": record["trim"], "commands_deg": {},
                       "replan": {"formulations": ["constraints"], "table": REPLAN},
                       "replan_starts_deg": record["replan_starts_deg"],
                       "monte_carlo": {"draws": 1, "seed": 0, "turbulence": "none"}, "case": 0, "draw": 0,
                       "aircraft": {f"{folder.name}/{name}": data for name, data in pack(folder).items()},
                       "label": "a draw without perturbation"})
    assert set(still["flights"]) == {ENTRY} and still["perturbation"]["payload_mass_kg"] == 0.0
    direct = replan_flight(build_problem(scenario), "constraints",
                           np.radians(np.asarray(record["replan_starts_deg"][ENTRY], dtype=float)),
                           ReplanSettings.from_table(REPLAN, "the test"), open_loop=False)
    psi_deg = math.degrees(direct.flight.heading_change_rad[-1])
    assert abs(still["flights"][ENTRY]["psi_tf_nonlinear_deg"] - psi_deg) <= 1e-9
    assert abs(record["formulations"][ENTRY]["psi_tf_nonlinear_deg"] - psi_deg) <= 1e-9  # the case's nominal flight


def test_a_kept_refined_command_is_the_start_plan_and_a_formulation_without_a_command_is_one_line(replanned_sweep):
    from flightval.scenario import Scenario
    from flightval.sweep import replan_case

    _, _, _, record = replanned_sweep
    own = record["commands_deg"]["constraints"]
    refined = (0.9 * np.asarray(own)).tolist()  # a command the case did not fly: no refinement kept one here
    numbers, starts, errors = replan_case({"formulations": ["constraints", "mld-paper"], "table": REPLAN},
                                          Scenario.from_dict(record["scenario"], source="the case's"), None,
                                          {"constraints": own, "constraints-refined": refined}, "the test")
    assert starts == {ENTRY: refined} and set(numbers) == {ENTRY}
    assert numbers[ENTRY]["psi_tf_nonlinear_deg"] != record["formulations"][ENTRY]["psi_tf_nonlinear_deg"]
    assert errors == ["mld-paper-replanned: not flown, mld-paper has no command to start from"]


def test_the_table_and_the_figures_show_the_replanned_entry(replanned_sweep, monkeypatch, capsys):
    from matplotlib.colors import to_rgb

    from flightval.plots import style

    path, out, _, record = replanned_sweep
    figures = figures_of_a_rerun(path, out, monkeypatch)
    header = capsys.readouterr().out.splitlines()[1]
    assert header.split()[:4] == ["case", "constraints", "constraints-refined", ENTRY]
    lighter, own = style(ENTRY)["color"], to_rgb(style("constraints")["color"])
    assert all(light > channel for light, channel in zip(lighter, own))  # towards white
    box_colours = {tuple(patch.get_facecolor()[:3]) for patch in figures["monte_carlo"].axes[0].patches}
    assert tuple(lighter) in box_colours  # the replanned entry's draws as a box of its own
    panels = [ax.get_title() for ax in figures["criteria_map"].axes]
    assert panels == ["constraints", "constraints-refined", ENTRY]  # every entry judged has a panel
    envelope = {line.get_label(): line for line in figures["envelope"].axes[0].get_lines()}
    assert list(envelope[ENTRY].get_ydata()) == [record["formulations"][ENTRY]["objective_nonlinear"]]


def test_a_changed_replan_table_is_another_sweep_for_the_folder(replanned_sweep, tmp_path):
    _, out, _, _ = replanned_sweep
    other = tmp_path / "replanned.toml"
    other.write_text(SWEEP.replace("interval_s = 1.0", "interval_s = 0.5"))
    result = sweep(other, "--out", out, timeout=60)
    errors = [line for line in result.stderr.splitlines() if "error:" in line]
    assert result.returncode == 1 and len(errors) == 1 and "holds another sweep" in errors[0]


@pytest.mark.parametrize("table, says", [
    ("interval = 1.0", "replan.interval is not a key of [replan]"),
    ('interval_s = "1"', "replan.interval_s must be a number, got '1'"),
    ('formulations = ["mld"]', "replan.formulations: 'mld-paper' is not among the sweep's formulations (constraints)"),
    ('formulations = ["nope"]', "replan.formulations: unknown formulation 'nope'"),
    ("plan_step_s = 0.03", "case 0: replan.plan_step_s = 0.03 s is not a whole number of the scenario's samples"),
])
def test_a_bad_replan_table_is_one_line_naming_the_sweep_file_and_the_key(tmp_path, capsys, table, says):
    from flightval import cli

    path = tmp_path / "bad-replan.toml"
    path.write_text(f'scenario = "reference"\nformulations = ["constraints"]\n[vary]\n[replan]\n{table}\n')
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert re.match(rf"flightval sweep: error: sweep {re.escape(str(path))}(: |, case 0: )", line), line
    assert says in line
    assert not (tmp_path / "out").exists()  # refused before anything was written
