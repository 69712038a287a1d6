"""The command line as a user meets it: a subprocess, its exit code, stdout and stderr."""

import json
import subprocess
import sys

import pytest


def run(*args):
    return subprocess.run([sys.executable, "-m", "flightval", *args],
                          capture_output=True, text=True, timeout=120)


def test_version_and_help():
    from flightval import __version__
    assert run("--version").stdout.strip() == f"flightval {__version__}"
    help_text = run("--help").stdout
    assert "trim" in help_text and "COMMAND --help" in help_text


def test_trim_json_is_machine_readable():
    result = run("trim", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    for key in ("altitude_m", "airspeed_mps", "alpha_deg", "theta_deg", "throttle", "elevator_deg"):
        assert isinstance(data[key], float)
    assert set(data["residuals"]) == {"u_dot", "v_dot", "w_dot", "p_dot", "q_dot", "r_dot"}
    assert data["altitude_m"] == 2500.0 and data["airspeed_mps"] == 67.0


def test_trim_table_names_its_rows():
    result = run("trim", "--altitude-m", "2000", "--airspeed-mps", "70")
    assert result.returncode == 0, result.stderr
    for label in ("angle of attack", "pitch attitude", "throttle", "elevator", "aileron left",
                  "aileron right", "rudder", "u_dot", "r_dot", "2000 m", "70 m/s"):
        assert label in result.stdout


@pytest.mark.parametrize("args, says", [
    (("trim", "--airspeed-mps", "20"), "cannot trim"),
    (("trim", "--altitude-m", "-100"), "altitude must be between"),
    (("trim", "--aircraft", "no_such_plane"), "unknown aircraft 'no_such_plane'"),
    (("trim", "--airspeed-mps", "fast"), "invalid float value"),
    (("fly",), "invalid choice"),
    (("optimize", "--encoding", "sos1"), "invalid choice: 'sos1'"),
    # no prefix matching: an option that does not exist is refused, not taken for one that does
    (("trim", "--alt", "0"), "unrecognized arguments: --alt 0"),
    (("linearize", "--aircraft-d", "elsewhere"), "unrecognized arguments: --aircraft-d elsewhere"),
    (("optimize", "--time", "5"), "unrecognized arguments: --time 5"),
    (("validate", "--runs", "elsewhere"), "unrecognized arguments: --runs (see --help)"),
    (("trim", "--altitude-m", "0"), "the landing gear is on the ground there"),
])
def test_bad_input_gives_one_clear_line_and_nonzero_exit(args, says):
    result = run(*args)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert says in lines[0]
    assert "Traceback" not in result.stderr
    assert result.stdout == ""


def test_every_command_that_loads_an_aircraft_takes_the_same_pair_and_says_what_it_reads():
    from flightval.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    assert set(commands) == {"trim", "linearize", "optimize", "validate", "sweep", "replan"}
    for name, parser in commands.items():
        assert parser.allow_abbrev is False, name
        options = {option: action for action in parser._actions for option in action.option_strings}
        assert options["--aircraft"].metavar == "NAME" and options["--aircraft-dir"].metavar == "DIR", name
        assert "$FLIGHTVAL_AIRCRAFT_DIR" in options["--aircraft-dir"].help, name


def one_line(result) -> str:
    """The one line on stderr of a command refused: non-zero exit, no traceback, nothing on stdout."""
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr and result.stdout == ""
    (line,) = result.stderr.splitlines()
    return line


@pytest.mark.parametrize("command, out, says", [
    (("optimize", "--formulation", "constraints", "--no-validate", "--quiet"), "{file}",
     "flightval optimize: error: cannot create the folder {file}: it is a file; give --out a folder, new or existing"),
    (("linearize",), "{file}/sub", "flightval linearize: error: cannot create the folder {file}/sub: {file} is a "
                                   "file; give --out a folder, new or existing"),
    (("sweep", "example"), "{file}", "flightval sweep: error: cannot create the folder {file}/cases: {file} is a "
                                     "file; give --out a folder, new or existing"),
])
def test_out_naming_a_file_is_one_line_and_the_file_is_kept(tmp_path, command, out, says):
    file = tmp_path / "results.txt"
    file.write_text("an earlier result\n")
    assert one_line(run(*command, "--out", out.format(file=file))) == says.format(file=file)
    assert file.read_text() == "an earlier result\n" and list(tmp_path.iterdir()) == [file]


def test_validate_says_what_it_was_given_instead_of_an_optimize_run_folder(tmp_path):
    assert run("linearize", "--out", str(tmp_path)).returncode == 0
    (folder,) = tmp_path.iterdir()
    assert one_line(run("validate", str(folder))) == (
        f"flightval validate: error: {folder}: this is a linearize run folder, not an optimize one: it holds a "
        "linear model, no commands to fly; give a folder written by `python -m flightval optimize`")
    summary = folder / "summary.json"
    assert one_line(run("validate", str(summary))) == (
        f"flightval validate: error: {summary}: a file, not a run folder (give a folder written by "
        "`python -m flightval optimize`)")


@pytest.mark.parametrize("airspeed, says", [
    ("200", " m/s (throttle 1.00 at its limit); "),
    # the throttle no longer changes the thrust there: wherever it ends, its limit is not why
    ("400", " m/s (residual u_dot "),
])
def test_a_trim_failure_names_the_limit_that_holds_it_back_or_none(airspeed, says):
    line = one_line(run("trim", "--airspeed-mps", airspeed))
    assert line.startswith(f"flightval trim: error: cannot trim twin_turboprop in level flight at 2500 m, {airspeed}")
    assert says in line and line.count("throttle") == says.count("throttle"), line
