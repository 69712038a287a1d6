"""Faults outside the scenario file: a full disk, a read-only folder, damaged or changed inputs, the ground.

Each test reproduces a fault a user met (issue 13) and checks what they see:
one line on stderr naming what is wrong, a non-zero exit, no traceback, and
nothing left that looks finished. The command line runs in-process
(:func:`flightval.cli.main`) where a fault has to be injected, as a
subprocess elsewhere. Run folders come from a 1 s horizon of the reference
scenario, LP only.
"""

import builtins
import csv
import errno
import hashlib
import io
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightval import cli, runfolder
from flightval.aircraft import SHIPPED_AIRCRAFT_DIR, Simulation
from flightval.errors import FlightvalError
from flightval.optimize import run_optimize
from flightval.runfolder import TimeHistory, read_run, read_time_history
from flightval.scenario import Scenario, load_scenario
from flightval.trim import trim
from flightval.validate import command_profile, fly

SHORT = dict(final_time_s=1.0, samples=50, time_limit_s=5.0)
TEST_AIRCRAFT_DIR = Path(__file__).parent / "aircraft"


def subprocess_cli(*args):
    return subprocess.run([sys.executable, "-m", "flightval", *map(str, args)], capture_output=True, text=True,
                          timeout=300)


def in_process_cli(capsys, *args) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``python -m flightval ARGS`` run in this process."""
    capsys.readouterr()
    status = cli.main([str(a) for a in args])
    out, err = capsys.readouterr()
    return status, out, err


def one_line(err: str) -> str:
    """The one line of ``err``, which must hold no traceback."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder`` but those of later validations (validation-<n>/)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()
            and not p.relative_to(folder).parts[0].startswith("validation-")}


@pytest.fixture(scope="module")
def unvalidated(tmp_path_factory, short_scenario):
    """A complete optimize run folder, not validated yet; tests work on copies."""
    run = run_optimize(load_scenario(short_scenario), ["constraints"], out=tmp_path_factory.mktemp("runs"),
                       progress=False)
    return run.run_dir


def copy_of(run_dir: Path, tmp_path: Path) -> Path:
    copy = tmp_path / run_dir.name
    shutil.copytree(run_dir, copy)
    return copy


# --- 2. a full disk --------------------------------------------------------------

class _FullDisk:
    """A file opened for writing on a full disk: a write stores half its bytes, then fails with ENOSPC."""

    def __init__(self, file):
        self._file = file

    def write(self, data):
        self._file.write(data[: len(data) // 2])
        self._file.flush()
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as write() fails: no file name

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._file.close()

    def __getattr__(self, name):
        return getattr(self._file, name)


def fill_the_disk_at(monkeypatch, folder: Path, file_name: str) -> None:
    """From the first file under ``folder`` whose name contains ``file_name`` on, every write fails with ENOSPC.

    open() for writing is wrapped (:class:`_FullDisk`) below ``folder``, so the
    disk fills wherever and however flightval writes; a temporary file keeps
    what was written of it, as on a real full disk.
    """
    root, real_open, full = folder.resolve(), builtins.open, False

    def open_(file, mode="r", *args, **kwargs):
        nonlocal full
        opened = real_open(file, mode, *args, **kwargs)
        if not (isinstance(file, (str, os.PathLike)) and any(flag in mode for flag in "wax+")
                and Path(file).resolve().is_relative_to(root)):
            return opened
        full = full or file_name in Path(file).name
        return _FullDisk(opened) if full else opened

    monkeypatch.setattr(builtins, "open", open_)
    monkeypatch.setattr(io, "open", open_)


@pytest.mark.parametrize("full_at", ["scenario.toml", "twin_turboprop.xml", "constraints.csv", "summary.json"])
def test_a_disk_that_fills_during_optimize_gives_one_line_and_no_finished_folder(
        tmp_path, monkeypatch, capsys, short_scenario, full_at):
    fill_the_disk_at(monkeypatch, tmp_path, full_at)
    status, out, err = in_process_cli(capsys, "optimize", "--scenario", short_scenario, "--formulation",
                                      "constraints", "--out", tmp_path, "--quiet", "--no-validate")
    (folder,) = tmp_path.iterdir()
    line = one_line(err)
    assert status == 1 and out == ""
    assert line.startswith(f"flightval optimize: error: cannot write into {folder}") and "no space left" in line
    assert not (folder / runfolder.SUMMARY_FILE).exists()
    assert not [p for p in folder.rglob("*") if p.name.endswith(".partial")]  # no half-written file left
    monkeypatch.undo()  # the disk has room again: the folder is still refused, saying what is missing
    status, out, err = in_process_cli(capsys, "validate", folder)
    assert status == 1 and f"{folder}: incomplete run folder (no summary.json" in one_line(err)
    with pytest.raises(FlightvalError, match=r"incomplete run folder \(no summary.json"):
        read_run(folder)  # what the notebook reads the run with


def test_a_disk_that_fills_during_validate_leaves_the_run_not_validated(tmp_path, monkeypatch, capsys, unvalidated):
    copy = copy_of(unvalidated, tmp_path)
    fill_the_disk_at(monkeypatch, copy, runfolder.VALIDATION_FILE)
    status, out, err = in_process_cli(capsys, "validate", copy, "--quiet")
    assert status == 1 and out == ""
    line = one_line(err)
    assert f"cannot write into {copy} (no space left on the device)" in line
    assert not (copy / runfolder.VALIDATION_FILE).exists()
    with pytest.raises(FlightvalError, match=r"not validated \(no validation.json marked"):
        read_run(copy).validation()
    monkeypatch.undo()
    assert in_process_cli(capsys, "validate", copy, "--quiet")[0] == 0
    assert read_run(copy).validation_dir() == copy  # the unfinished validation was not one: the first goes in place


# --- 10. unwritable places ----------------------------------------------------------

def make_read_only(monkeypatch, folder: Path) -> None:
    """Make ``folder`` and everything in it read-only, for root too.

    The folder is chmod'ed a-w, which stops any other user; but the tests run
    as root, whom the kernel lets write regardless of permission bits (and
    chattr or a read-only mount are not available here). So the OS calls a
    write goes through, open() for writing, mkdir, rename/replace, unlink,
    chmod and utime, are made to fail under ``folder`` exactly as the kernel
    fails them for a user without write permission: PermissionError(EACCES)
    with the path (FileExistsError and FileNotFoundError first, as the
    kernel checks those first). Every way flightval writes is exercised.
    """
    root = folder.resolve()
    for path in [folder, *folder.rglob("*")]:
        path.chmod(path.stat().st_mode & ~0o222)

    def inside(path) -> bool:
        return isinstance(path, (str, bytes, os.PathLike)) and Path(os.fsdecode(path)).resolve().is_relative_to(root)

    def refuse(path):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fsdecode(path))

    real_open = builtins.open

    def open_(file, mode="r", *args, **kwargs):
        if inside(file) and any(flag in mode for flag in "wax+"):
            refuse(file)
        return real_open(file, mode, *args, **kwargs)

    def guarded(real, exists_is_an_error):
        def call(path, *args, **kwargs):
            if inside(path):
                if exists_is_an_error and os.path.lexists(path):
                    raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), os.fsdecode(path))
                if not exists_is_an_error and not os.path.lexists(path):
                    raise FileNotFoundError(errno.ENOENT, os.strerror(errno.ENOENT), os.fsdecode(path))
                refuse(path)
            return real(path, *args, **kwargs)
        return call

    def moved(real):
        def call(source, target, *args, **kwargs):
            if inside(source) or inside(target):
                refuse(target)
            return real(source, target, *args, **kwargs)
        return call

    monkeypatch.setattr(builtins, "open", open_)
    monkeypatch.setattr(io, "open", open_)
    monkeypatch.setattr(os, "mkdir", guarded(os.mkdir, True))
    for name in ("unlink", "remove", "rmdir", "chmod", "utime"):
        monkeypatch.setattr(os, name, guarded(getattr(os, name), False))
    for name in ("replace", "rename"):
        monkeypatch.setattr(os, name, moved(getattr(os, name)))


def test_validate_into_a_read_only_run_folder_names_the_folder_once(tmp_path, monkeypatch, capsys, unvalidated):
    copy = copy_of(unvalidated, tmp_path)
    before = digests(copy)
    make_read_only(monkeypatch, copy)
    status, out, err = in_process_cli(capsys, "validate", copy)
    assert status == 1 and out == ""
    assert one_line(err) == (f"flightval validate: error: cannot write into {copy} (permission denied); make it "
                             "writable, or write elsewhere (--out; for validate, into a copy of the run folder)")
    monkeypatch.undo()
    assert digests(copy) == before


@pytest.mark.parametrize("command", ["optimize", "linearize"])
def test_out_pointing_at_a_read_only_folder_is_one_line(tmp_path, monkeypatch, capsys, short_scenario, command):
    out_dir = tmp_path / "read-only"
    out_dir.mkdir()
    make_read_only(monkeypatch, out_dir)
    scenario = (("--scenario", short_scenario, "--formulation", "constraints", "--quiet")
                if command == "optimize" else ())
    status, out, err = in_process_cli(capsys, command, *scenario, "--out", out_dir)
    assert status == 1 and out == ""
    assert one_line(err).startswith(f"flightval {command}: error: cannot write into {out_dir} (permission denied)")
    monkeypatch.undo()
    assert list(out_dir.iterdir()) == []


# --- 8. validate flies what the run used --------------------------------------------

def test_optimize_stores_the_aircraft_it_trimmed_and_records_every_file(unvalidated):
    summary = json.loads((unvalidated / runfolder.SUMMARY_FILE).read_text())
    record = summary["aircraft"]
    assert record["name"] == "twin_turboprop" and record["copy"] == "aircraft/twin_turboprop"
    shipped = SHIPPED_AIRCRAFT_DIR / "twin_turboprop"
    assert set(record["sha256"]) >= {"twin_turboprop.xml", "flightval.toml", "Systems/actuators.xml",
                                     "Systems/inner-loops.xml"}
    for name, digest in record["sha256"].items():
        assert hashlib.sha256((shipped / name).read_bytes()).hexdigest() == digest, name
        assert (unvalidated / record["copy"] / name).read_bytes() == (shipped / name).read_bytes(), name


def _edit_wing_area(folder: Path) -> None:
    model = folder / "twin_turboprop" / "twin_turboprop.xml"
    text = model.read_text()
    old = '<wingarea unit="M2"> 39.0 </wingarea>'
    assert text.count(old) == 1
    model.write_text(text.replace(old, '<wingarea unit="M2"> 35.0 </wingarea>'))


def test_validate_flies_the_runs_copy_and_says_when_other_files_differ(tmp_path, capsys, short_scenario):
    aircraft = tmp_path / "aircraft"
    shutil.copytree(SHIPPED_AIRCRAFT_DIR / "twin_turboprop", aircraft / "twin_turboprop")
    run_dir = run_optimize(load_scenario(short_scenario), ["constraints"], out=tmp_path / "runs",
                           aircraft_dir=aircraft, progress=False).run_dir
    assert in_process_cli(capsys, "validate", run_dir, "--quiet")[0] == 0
    first = digests(run_dir)
    psi_first = read_run(run_dir).validation()["formulations"]["constraints"]["psi_tf_nonlinear_deg"]
    _edit_wing_area(aircraft)  # the aircraft the run was made with changes afterwards

    # by default the run's copy flies: the same replay, bit for bit, and nothing said
    status, out, err = in_process_cli(capsys, "validate", run_dir, "--quiet")
    assert status == 0 and err == ""
    second = read_run(run_dir)
    assert second.validation_dir() == run_dir / "validation-2"
    assert second.validation()["formulations"]["constraints"]["psi_tf_nonlinear_deg"] == psi_first
    assert second.validation()["aircraft"]["flown"] == str(runfolder.aircraft_copy(run_dir, "twin_turboprop"))

    # the edited files, asked for: one line says where they differ and that the trim no longer holds
    status, out, err = in_process_cli(capsys, "validate", run_dir, "--quiet", "--aircraft-dir", aircraft)
    assert status == 0
    assert one_line(err) .startswith(
        f"validate: flying {(aircraft / 'twin_turboprop').resolve()}, which differs from the run's copy of its "
        "aircraft in twin_turboprop.xml; the run's trim is no longer a trim of these files (accelerations up to ")
    third = read_run(run_dir)
    assert third.validation_dir() == run_dir / "validation-3"  # the newest: the highest number
    flown = third.validation()
    assert flown["aircraft"]["differs_from_run"] == ["twin_turboprop.xml"]
    assert abs(flown["formulations"]["constraints"]["psi_tf_nonlinear_deg"] - psi_first) > 1e-3
    assert read_time_history(run_dir / "validation-3" / "constraints_nonlinear.csv").rows == 51
    assert digests(run_dir) == first  # the run's own validation, byte for byte


def test_the_runs_copy_changed_after_the_run_is_refused(tmp_path, capsys, unvalidated):
    copy = copy_of(unvalidated, tmp_path)
    _edit_wing_area(copy / "aircraft")
    status, out, err = in_process_cli(capsys, "validate", copy)
    assert status == 1 and out == ""
    assert one_line(err) == (f"flightval validate: error: {copy / 'aircraft' / 'twin_turboprop'}: the run's copy of "
                             "its aircraft was changed after the run (twin_turboprop.xml); to fly other files, give "
                             "them with --aircraft-dir")
    assert not (copy / runfolder.VALIDATION_FILE).exists()


def test_a_run_without_an_aircraft_copy_flies_only_files_asked_for(tmp_path, capsys, unvalidated):
    copy = copy_of(unvalidated, tmp_path)
    shutil.rmtree(copy / "aircraft")
    summary = json.loads((copy / runfolder.SUMMARY_FILE).read_text())
    del summary["aircraft"]  # as an earlier flightval wrote it
    (copy / runfolder.SUMMARY_FILE).write_text(json.dumps(summary))
    status, out, err = in_process_cli(capsys, "validate", copy)
    assert status == 1 and "no copy of the aircraft flown" in one_line(err) and "--aircraft-dir" in err
    status, out, err = in_process_cli(capsys, "validate", copy, "--quiet", "--aircraft-dir", SHIPPED_AIRCRAFT_DIR)
    assert status == 0 and "the run holds no copy of its aircraft to compare with" in one_line(err)


# --- 9. damaged inputs -----------------------------------------------------------------

def _set_command(run_dir: Path, row: int, degrees: str) -> Path:
    source = run_dir / "constraints.csv"
    with source.open(newline="") as f:
        rows = list(csv.reader(f))
    rows[row][rows[0].index("roll_angle_cmd_deg")] = degrees
    with source.open("w", newline="") as f:
        csv.writer(f, lineterminator="\n").writerows(rows)
    return source


def test_a_command_beyond_the_scenarios_bounds_is_refused_with_its_file_and_row(tmp_path, unvalidated):
    copy = copy_of(unvalidated, tmp_path)
    source = _set_command(copy, 17, "500")
    result = subprocess_cli("validate", copy)
    assert result.returncode == 1 and result.stdout == ""
    assert one_line(result.stderr) == (
        f"flightval validate: error: {source}: the command of row 17, 500 deg, is outside the scenario's "
        "controls.roll_angle.limit_deg [-45, 45]; the file was changed after the run; rerun "
        "`python -m flightval optimize`")
    assert set(digests(copy)) == set(digests(unvalidated))  # nothing flown, nothing written


def test_a_command_on_its_bound_reads_back_within_the_bound_slack(tmp_path):
    """Written in degrees and read back, a command on its bound can land one ulp beyond it: still accepted."""
    bound_deg = 164.4758157482645  # one of the bounds for which that happens (about 4 % of them)
    data = load_scenario().with_overrides(**SHORT).to_dict()
    data["controls"]["roll_angle"]["limit_deg"] = [-bound_deg, bound_deg]
    scenario = Scenario.from_dict(data)
    bound = scenario.controls["roll_angle"].max_rad
    rows = scenario.horizon.samples + 1
    path = runfolder.write_time_history(tmp_path / "constraints.csv", TimeHistory(
        {"time": np.arange(rows) * scenario.dt_s, "roll_angle_cmd": np.full(rows, bound)},
        {"time": "s", "roll_angle_cmd": "rad"}))
    history = read_time_history(path)
    assert history["roll_angle_cmd"][0] == np.nextafter(bound, np.inf)  # one ulp beyond, from the round trip
    assert np.array_equal(command_profile(history, scenario, path), history["roll_angle_cmd"][:-1])
    beyond = TimeHistory({**history.signals, "roll_angle_cmd": history["roll_angle_cmd"] + 10 * np.spacing(bound)},
                         history.units)
    with pytest.raises(FlightvalError, match=r"constraints.csv: the command of row 1, 164.476 deg, is outside"):
        command_profile(beyond, scenario, path)


def test_commands_on_the_bounds_fly_and_a_millionth_of_a_degree_beyond_does_not(tmp_path, capsys, unvalidated):
    copy = copy_of(unvalidated, tmp_path)
    _set_command(copy, 3, "-45.0")
    _set_command(copy, 4, "45.0")
    assert in_process_cli(capsys, "validate", copy, "--quiet")[0] == 0
    _set_command(copy, 4, "45.000001")
    status, out, err = in_process_cli(capsys, "validate", copy, "--quiet")
    assert status == 1 and "the command of row 4, 45 deg, is outside" in one_line(err)


# --- 4. names that do not exist ------------------------------------------------------

@pytest.mark.parametrize("args, says", [
    (("optimize", "--aircraft", "my_plane"), "unknown aircraft 'my_plane' in "),
    (("validate", "{run}", "--aircraft", "my_plane"), "unknown aircraft 'my_plane' in "),
    (("optimize", "--aircraft", "../twin_turboprop"), "aircraft must be an aircraft's folder name"),
])
def test_an_aircraft_that_does_not_exist_is_refused(unvalidated, args, says):
    result = subprocess_cli(*(a.format(run=unvalidated) for a in args))
    assert result.returncode == 1 and result.stdout == ""
    assert says in one_line(result.stderr)


def test_optimize_aircraft_replaces_the_scenarios_and_passes_its_checks(tmp_path, capsys):
    # the single-aileron scenario pointed at the twin: --aircraft puts it back on its own aircraft
    scenario = tmp_path / "pointed_at_the_twin.toml"
    scenario.write_text((TEST_AIRCRAFT_DIR.parent / "scenarios" / "single_aileron_short.toml").read_text()
                        .replace('aircraft = "single_aileron"', 'aircraft = "twin_turboprop"'))
    status, out, err = in_process_cli(capsys, "optimize", "--scenario", scenario, "--formulation", "constraints",
                                      "--quiet", "--no-validate", "--out", tmp_path / "runs")
    assert status == 1 and "actuators.aileron: aircraft 'twin_turboprop' has no such surface" in one_line(err)
    status, out, err = in_process_cli(capsys, "optimize", "--scenario", scenario, "--formulation", "constraints",
                                      "--quiet", "--no-validate", "--out", tmp_path / "runs", "--json",
                                      "--aircraft", "single_aileron", "--aircraft-dir", TEST_AIRCRAFT_DIR)
    assert status == 0, err
    run = read_run(json.loads(out)["run_dir"])
    assert run.scenario.aircraft == "single_aileron" and run.summary["aircraft"]["name"] == "single_aileron"
    assert (runfolder.aircraft_copy(run.path, "single_aileron") / "single_aileron.xml").is_file()


# --- 12. a progress line per replay ----------------------------------------------------

def test_validate_prints_one_progress_line_per_formulation_unless_quiet(tmp_path, unvalidated):
    copy = copy_of(unvalidated, tmp_path)
    result = subprocess_cli("validate", copy)
    assert result.returncode == 0, result.stderr
    line = one_line(result.stderr)
    assert line.startswith("validate constraints: flown in JSBSim in ") and " s, psi(tf) -" in line
    result = subprocess_cli("validate", copy, "--quiet")
    assert result.returncode == 0 and result.stderr == ""


# --- 11. absurd values that passed ---------------------------------------------------------

def test_more_threads_than_processors_run_on_the_processors_there_are(tmp_path, capsys, short_scenario):
    processors = os.cpu_count()
    text = short_scenario.read_text()
    assert text.count("threads = 2") == 1
    scenario = tmp_path / "many_threads.toml"
    scenario.write_text(text.replace("threads = 2", f"threads = {processors + 62}"))
    status, out, err = in_process_cli(capsys, "optimize", "--scenario", scenario, "--formulation", "constraints",
                                      "--quiet", "--no-validate", "--out", tmp_path / "runs", "--json")
    assert status == 0
    assert one_line(err) == (f"flightval optimize: note: scenario {scenario}: solver.threads = {processors + 62}, "
                             f"but this machine has {processors} processors; using {processors}")
    assert read_run(json.loads(out)["run_dir"]).scenario.solver.threads == processors  # the run records what ran


def test_a_replay_that_reaches_the_ground_stops_there(spec):
    # from 30 m, a 45 deg bank held for the whole horizon sinks into the terrain before tf
    sim = Simulation(spec)
    start = trim(spec, 30.0, 67.0, sim)
    replay = fly(sim, start, load_scenario(), np.full(500, -math.radians(45.0)))
    assert replay.diverged is not None and "the landing gear touched the ground" in replay.diverged
    assert replay.time_s[-1] < 9.0 and replay.signals["altitude"][-1] < 2.64 + 1.0  # the CG is 2.64 m above the gear
    assert np.all(replay.signals["altitude"][:-1] > 2.6)  # it stops at the first sample in contact
