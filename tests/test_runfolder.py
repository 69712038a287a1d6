"""The run folder: files read back as written, a run re-simulates from its files, incomplete folders are refused.

One optimize run of the reference scenario on a 1 s horizon (50 samples, every
formulation, MILP time limit 10 s) is made for the module; tests that change a
folder work on copies of it.
"""

import csv
import json
import math
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from flightval import runfolder
from flightval.actuator_logic import simulate
from flightval.errors import FlightvalError
from flightval.formulations import expand
from flightval.logics.exact import MARGINS
from flightval.optimize import run_optimize
from flightval.runfolder import TimeHistory, read_run, read_time_history, write_time_history
from flightval.scenario import load_scenario
from flightval.units import file_unit

SHORT = dict(final_time_s=1.0, samples=50, time_limit_s=10.0)


@pytest.fixture(scope="module")
def optimized(tmp_path_factory):
    """The run as optimize returned it (in memory) and its folder, before validate adds to it; every formulation
    solved, so that every loop over its results below runs over all of them."""
    scenario = load_scenario().with_overrides(**SHORT)
    run = run_optimize(scenario, ["all"], out=tmp_path_factory.mktemp("runs"), progress=False)
    assert list(run.results) == expand(["all"]) and all(r.solve.has_solution for r in run.results.values())
    return run


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "flightval", *args], capture_output=True, text=True, timeout=600)


def _file_values(path):
    """Each column of a CSV as the numbers (or text) written, no unit conversion."""
    with path.open(newline="") as f:
        rows = list(csv.reader(f))
    return {column: [row[i] for row in rows[1:]] for i, column in enumerate(rows[0])}


def assert_reads_back(written: TimeHistory, path):
    """The file holds every value as written in its file unit, bit for bit, and reads back to SI from there."""
    read = read_time_history(path)
    in_file = _file_values(path)
    assert list(read.signals) == list(written.signals) and read.units == written.units
    for name, values in written.signals.items():
        suffix, factor = file_unit(written.units[name])
        as_written = np.asarray(values, dtype=float) * factor
        assert np.array_equal(np.array([float(v) for v in in_file[f"{name}_{suffix}"]]), as_written), name
        # back to SI through the one factor: exact in SI units, within one ulp from degrees
        assert np.array_equal(read[name], as_written / factor), name
        assert np.all(np.abs(read[name] - values) <= np.spacing(np.abs(values))), name
        if factor == 1.0:
            assert np.array_equal(read[name], values), name
    assert read.modes == written.modes


def test_a_time_history_reads_back_bit_for_bit(tmp_path):
    rng = np.random.default_rng(7)
    rows = 40
    scales = {"time": ("s", 10.0), "psi": ("rad", 3.0), "p": ("rad/s", 1e-7), "altitude": ("m", 2500.0),
              "airspeed": ("m/s", 67.0), "nz": ("g", 1.0), "aileron_left_position": ("rad", 1e-300)}
    history = TimeHistory({name: rng.standard_normal(rows) * scale for name, (_, scale) in scales.items()},
                          {name: unit for name, (unit, _) in scales.items()},
                          {"aileron_left": list(rng.choice(["free", "upper_rate", "lower_position"], rows))})
    path = write_time_history(tmp_path / "history.csv", history)
    header = path.read_text().splitlines()[0].split(",")
    assert header == ["time_s", "psi_deg", "p_deg_s", "altitude_m", "airspeed_mps", "nz_g",
                      "aileron_left_position_deg", "aileron_left_mode"]
    assert_reads_back(history, path)


def test_a_column_without_a_unit_is_refused_in_one_line(tmp_path):
    path = tmp_path / "history.csv"
    path.write_text("time_s,heading\n0.0,1.0\n")
    with pytest.raises(FlightvalError, match=r"column heading names no unit \(<signal>_<unit> with unit one of "):
        read_time_history(path)


def test_the_optimize_csv_holds_absolute_values_as_solved(optimized):
    problem, trim = optimized.problem, optimized.trim
    for name, result in optimized.results.items():
        path = optimized.run_dir / runfolder.history_file(name)
        assert_reads_back(runfolder.formulation_history(problem, trim, result), path)
        read = read_time_history(path)
        expected = {f"{problem.control}_cmd": np.append(result.control, result.control[-1])
                    + trim.value(problem.control)}
        for i, state in enumerate(problem.model.states):
            expected[state.name] = result.states[:, i] + trim.value(state.name)
            expected[f"{state.name}_simulated"] = result.simulated_states[:, i] + trim.value(state.name)
        for signal, absolute in expected.items():
            assert np.all(np.abs(read[signal] - absolute) <= np.spacing(np.abs(absolute))), signal
        assert np.array_equal(read["time"], result.time_s)
        assert bool(read.modes) is (name != "constraints")


def test_the_summary_is_written_last_and_says_what_was_solved(optimized):
    folder = optimized.run_dir
    summary = json.loads((folder / runfolder.SUMMARY_FILE).read_text())
    assert summary["complete"] is True and "absolute" in summary["files"]["<formulation>.csv"]
    others = [p for p in folder.iterdir() if p.name != runfolder.SUMMARY_FILE]
    assert others and (folder / runfolder.SUMMARY_FILE).stat().st_mtime_ns >= max(p.stat().st_mtime_ns for p in others)
    assert not [p.name for p in folder.iterdir() if p.name.startswith(".")]  # no temporary file left
    for name, result in optimized.results.items():
        entry = summary["formulations"][name]
        assert entry["solved"] is True and result.states is not None
        assert entry["time_history"] == f"{name}.csv" and (folder / entry["time_history"]).is_file()
    assert read_run(folder).solved == tuple(optimized.results)


@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_a_run_resimulates_from_its_files(optimized, formulation):
    """Anyone can re-simulate a run: the command of its CSV through the exact rule on problem_model.npz."""
    run = read_run(optimized.run_dir)
    problem = run.problem()
    solved = optimized.problem
    assert np.array_equal(problem.model.A, solved.model.A) and np.array_equal(problem.model.B, solved.model.B)
    assert (problem.actuators, problem.fixed_inputs, problem.trim_offsets, problem.control_bounds) == \
        (solved.actuators, solved.fixed_inputs, solved.trim_offsets, solved.control_bounds)
    history = run.time_history(formulation)
    command = history[f"{problem.control}_cmd"][:-1] - problem.trim_offsets[problem.control]
    states, _ = simulate(problem.model.A, problem.model.B, problem.initial_vector(),
                         problem.input_sequence(command), problem.simulated_actuators())
    stored = np.column_stack([history[f"{s.name}_simulated"] - run.trim.value(s.name) for s in problem.model.states])
    assert np.abs(states - stored).max() < 1e-9
    # the trajectory runs into the faulted aileron's stop and its rate limit: the modes matter
    position, rate = (problem.model.state_index(f"aileron_left_{what}") for what in ("position", "rate"))
    assert np.abs(states[:, position]).max() > math.radians(1.999)
    # Algorithm 1 rides the rate limit itself; mld-exact at most its margin inside it ("mid" holds up to
    # v_ub - delta) unless rate limited ("high", v+ = v_ub)
    reached = np.abs(states[:, rate]).max()
    assert math.radians(40.0) - MARGINS.rate - 1e-12 <= reached <= math.radians(40.0) + 1e-12


def _copy(optimized, tmp_path):
    copy = tmp_path / optimized.run_dir.name
    shutil.copytree(optimized.run_dir, copy)
    return copy


def _drop_completion_mark(copy):
    path = copy / runfolder.SUMMARY_FILE
    summary = json.loads(path.read_text())
    del summary["complete"]
    path.write_text(json.dumps(summary))


@pytest.mark.parametrize("damage, says", [
    (lambda copy: (copy / "summary.json").unlink(),
     "incomplete run folder (no summary.json: the run is still going, was interrupted or failed); "
     "rerun `python -m flightval optimize`"),
    (lambda copy: (copy / "mld-paper.csv").unlink(),
     "summary.json says mld-paper was solved, but mld-paper.csv is missing"),
    (_drop_completion_mark, 'incomplete run folder (summary.json does not say "complete": true'),
])
def test_validate_refuses_an_incomplete_folder_in_one_line(optimized, tmp_path, damage, says):
    copy = _copy(optimized, tmp_path)
    damage(copy)
    result = _cli("validate", str(copy))
    assert result.returncode == 1 and result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert lines[0].startswith(f"flightval validate: error: {copy}: ") and says in lines[0]
    assert not (copy / runfolder.VALIDATION_FILE).exists() and not (copy / runfolder.JSBSIM_ROOT).exists()


def test_an_interrupted_optimize_leaves_a_folder_that_is_refused(tmp_path, monkeypatch):
    from flightval import plots

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "optimize_figures", interrupted)
    scenario = load_scenario().with_overrides(final_time_s=0.2, samples=10)
    with pytest.raises(KeyboardInterrupt):
        run_optimize(scenario, ["constraints"], out=tmp_path, progress=False)
    (folder,) = tmp_path.iterdir()
    assert (folder / "constraints.csv").is_file() and not (folder / runfolder.SUMMARY_FILE).exists()
    with pytest.raises(FlightvalError, match=r"incomplete run folder \(no summary.json"):
        read_run(folder)


def test_an_interrupted_write_leaves_the_old_file_and_no_partial_one(tmp_path, monkeypatch):
    path = runfolder.write_text(tmp_path / "trim.json", "old")

    def interrupted(source, target):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", interrupted)
    with pytest.raises(KeyboardInterrupt):
        runfolder.write_text(path, "new")
    assert path.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["trim.json"]


def test_figures_are_drawn_without_pyplot_and_leave_the_backend_alone(optimized, tmp_path):
    program = textwrap.dedent(f"""
        import sys
        import matplotlib
        from pathlib import Path
        from flightval import plots, runfolder
        run = runfolder.read_run({str(optimized.run_dir)!r})
        histories = {{name: run.time_history(name) for name in run.solved}}
        figures = plots.optimize_figures(histories, run.scenario, run.trim)
        paths = runfolder.write_figures(Path({str(tmp_path)!r}), "optimize", figures)
        print(matplotlib.get_backend(), "matplotlib.pyplot" in sys.modules, *(p.name for p in paths))
    """)
    env = {**os.environ, "MPLBACKEND": "svg"}
    result = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr
    backend, pyplot, *names = result.stdout.split()
    assert backend == "svg" and pyplot == "False"
    assert names == ["optimal_attitude.png", "optimal_attitude.pdf", "optimal_actuators.png", "optimal_actuators.pdf"]
    for name in names:
        assert (tmp_path / name).stat().st_size > 10_000
