"""Any aircraft: the manifest and the model files checked, and a second aircraft through every stage.

The second aircraft is ``tests/aircraft/single_aileron``: the twin turboprop
with one symmetric aileron instead of two half-strength ones, and a manifest
whose every name differs from the twin's.
"""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flightval.aircraft import SHIPPED_AIRCRAFT_DIR, Simulation, load_spec
from flightval.errors import FlightvalError
from flightval.linearize import actuator_parameters
from flightval.pipeline import build_problem, linearize_at
from flightval.scenario import load_scenario
from flightval.trim import apply_trim
from flightval.validate import impose_limits

TEST_AIRCRAFT_DIR = Path(__file__).parent / "aircraft"
SHORT_SCENARIO = Path(__file__).parent / "scenarios" / "single_aileron_short.toml"
TWIN = SHIPPED_AIRCRAFT_DIR / "twin_turboprop"
MANIFEST_TEXT = (TWIN / "flightval.toml").read_text()


def cli(*args):
    return subprocess.run([sys.executable, "-m", "flightval", *args], capture_output=True, text=True, timeout=300)


def assert_one_line_error(result, *parts):
    """Exit status 1, nothing on stdout (no truncated JSON), one stderr line holding every part, no traceback."""
    assert result.returncode == 1, result.stderr
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for part in parts:
        assert part in lines[0], (part, lines[0])


def twin_copy(tmp_path, file="flightval.toml", *edits):
    """The twin turboprop copied into tmp_path, each (old, new) of ``edits`` replaced once in ``file``; its folder."""
    folder = tmp_path / "twin_turboprop"
    shutil.copytree(TWIN, folder)
    path = folder / file
    text = path.read_text()
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path.write_text(text)
    return folder


# --- the manifest's keys -----------------------------------------------------

MANIFEST_FAULTS = {
    "unknown top-level key": (
        "jsbsim_dt_s = 0.001", "jsbsim_dt_s = 0.001\nframe_rate = 1000",
        "unknown key 'frame_rate' (known: jsbsim_dt_s, commands, integrators, surfaces, trim, lateral, "
        "payload_point_mass)"),
    "lateral table missing": (
        '[lateral]\nsurfaces = ["aileron_left", "aileron_right", "rudder"]\n'
        'integrators = ["roll_integrator", "lateral_integrator"]\n', "",
        "missing key 'lateral' (required: jsbsim_dt_s, commands, integrators, surfaces, trim, lateral)"),
    "role given twice": (
        'unit = "g", role = "lateral_load_factor" }', 'unit = "g", role = "normal_load_factor" }',
        'commands.normal_load_factor.role: commands.lateral_load_factor has the role "normal_load_factor" '
        "already; each role is one command's"),
    "role unknown": (
        'role = "roll_angle"', 'role = "bank"',
        'commands.roll_angle.role must be "roll_angle", "lateral_load_factor" or "normal_load_factor", '
        'got a string ("bank")'),
    "unit that does not fit the role": (
        'unit = "rad", role = "roll_angle"', 'unit = "deg", role = "roll_angle"',
        'commands.roll_angle.unit must be "rad", got a string ("deg")'),
    "trim elevator not a surface": (
        'elevator_surface = "elevator"', 'elevator_surface = "stabilator"',
        'trim.elevator_surface must be "aileron_left", "aileron_right", "rudder" or "elevator", '
        'got a string ("stabilator")'),
    "lateral surface not a surface": (
        'surfaces = ["aileron_left", "aileron_right", "rudder"]', 'surfaces = ["aileron_left", "aileron", "rudder"]',
        'lateral.surfaces[1] must be "aileron_left", "aileron_right", "rudder" or "elevator", '
        'got a string ("aileron")'),
    "integrator named like a surface state": (
        'name = "roll_integrator"', 'name = "rudder_rate"',
        'integrators[0].name: "rudder_rate" names another FCS state too'),
    "integrator unit unknown": (
        'derivative = "fcs/roll-loop/integrator-dot-rad_s"\nunit = "rad"',
        'derivative = "fcs/roll-loop/integrator-dot-rad_s"\nunit = "deg"',
        'integrators[0].unit must be "rad", "rad/s" or "g", got a string ("deg")'),
    "surface name not a name": (
        'rudder        = "fcs/rudder"', '"rudder-1"    = "fcs/rudder"',
        "surface 'surfaces.rudder-1' is not a name"),
    "throttles empty": (
        'throttles = ["fcs/throttle-cmd-norm[0]", "fcs/throttle-cmd-norm[1]"]', "throttles = []",
        "trim.throttles must be a non-empty array of strings, got an array"),
    "payload point mass not a string": (
        'payload_point_mass = "payload"', "payload_point_mass = 3",
        "payload_point_mass must be a string, got 3"),
    "invalid TOML": (
        "jsbsim_dt_s = 0.001", "jsbsim_dt_s = = 0.001", "invalid TOML: Invalid value (at line"),
}


@pytest.mark.parametrize("old, new, message", MANIFEST_FAULTS.values(), ids=MANIFEST_FAULTS.keys())
def test_manifest_keys_are_checked_with_one_line_naming_file_and_key(tmp_path, old, new, message):
    folder = twin_copy(tmp_path, "flightval.toml", (old, new))
    with pytest.raises(FlightvalError) as error:
        load_spec("twin_turboprop", tmp_path)
    text = str(error.value)
    assert text.startswith(f"{folder.resolve() / 'flightval.toml'}: "), text
    assert message in text
    assert "\n" not in text


def test_a_manifest_fault_is_one_line_on_the_command_line(tmp_path):
    folder = twin_copy(tmp_path, "flightval.toml", ('elevator_integrator = "normal_integrator"',
                                                     'elevator_integrator = "pitch_integrator"'))
    result = cli("trim", "--json", "--aircraft-dir", str(tmp_path))
    assert_one_line_error(result, f"{folder.resolve() / 'flightval.toml'}: trim.elevator_integrator must be "
                                  '"roll_integrator", "lateral_integrator" or "normal_integrator", '
                                  'got a string ("pitch_integrator")')


def test_shipped_manifest_reads_as_documented(spec):
    assert spec.payload_point_mass == "payload"
    assert (spec.roles.roll_angle, spec.roles.lateral_load_factor, spec.roles.normal_load_factor) == (
        "roll_angle", "lateral_load_factor", "normal_load_factor")
    assert spec.lateral_surfaces == ("aileron_left", "aileron_right", "rudder")
    assert spec.lateral_integrators == ("roll_integrator", "lateral_integrator")
    assert (spec.trim_elevator_surface, spec.trim_elevator_integrator) == ("elevator", "normal_integrator")
    assert spec.directory.is_absolute()
    # every key of the manifest is explained in a comment of the shipped one
    comments = " ".join(line.split("#", 1)[1] for line in MANIFEST_TEXT.splitlines() if "#" in line)
    for key in ("jsbsim_dt_s", "[commands]", "property", "unit", "role", "[[integrators]]", "name", "derivative",
                "[surfaces]", "[trim]", "elevator_surface", "elevator_integrator", "throttles", "[lateral]"):
        assert key in comments, key
    for role in ("roll_angle", "lateral_load_factor", "normal_load_factor"):
        assert f'role "{role}"' in comments, role


# --- the manifest's properties against the loaded model -----------------------

PROPERTY_FAULTS = {
    # a misspelt roll command would leave the optimizer with a command that moves nothing (psi = -0.000)
    "roll command": ("fcs/roll-angle-cmd-rad", "fcs/roll-angle-cmd-rads",
                     "commands.roll_angle.property: aircraft 'twin_turboprop' defines no property "
                     "'fcs/roll-angle-cmd-rads'"),
    # a misspelt surface prefix gave "zeta nan" and a traceback in the middle of linearize --json
    "surface prefix": ('aileron_left  = "fcs/aileron-left"', 'aileron_left  = "fcs/aileron-lef"',
                       "surfaces.aileron_left: aircraft 'twin_turboprop' defines no property "
                       "'fcs/aileron-lef/position-rad'"),
    # a misspelt throttle read as "throttle at its limit"
    "throttle": ("fcs/throttle-cmd-norm[1]", "fcs/throttle-cmd-norm[2]",
                 "trim.throttles[1]: aircraft 'twin_turboprop' defines no property 'fcs/throttle-cmd-norm[2]'"),
    "integrator derivative": ("fcs/lateral-loop/integrator-dot-rad_s", "fcs/lateral-loop/integrator-dot",
                              "integrators[1].derivative: aircraft 'twin_turboprop' defines no property "
                              "'fcs/lateral-loop/integrator-dot'"),
    "command that JSBSim computes": ("fcs/lateral-load-factor-cmd-g", "accelerations/Ny",
                                     "commands.lateral_load_factor.property: property 'accelerations/Ny' of "
                                     "aircraft 'twin_turboprop' is read-only, but flightval sets it"),
}


@pytest.mark.parametrize("old, new, message", PROPERTY_FAULTS.values(), ids=PROPERTY_FAULTS.keys())
def test_every_manifest_property_must_exist_in_the_model(tmp_path, old, new, message):
    folder = twin_copy(tmp_path, "flightval.toml", (old, new))
    result = cli("linearize", "--json", "--aircraft-dir", str(tmp_path), "--out", str(tmp_path / "runs"))
    assert_one_line_error(result, f"{folder.resolve() / 'flightval.toml'}: {message}")
    assert not (tmp_path / "runs").exists()


def test_an_fcs_state_named_like_a_rigid_body_state_is_refused(tmp_path):
    folder = twin_copy(tmp_path, "flightval.toml", ('name = "roll_integrator"', 'name = "phi"'),
                       ('integrators = ["roll_integrator", ', 'integrators = ["phi", '))
    result = cli("linearize", "--aircraft-dir", str(tmp_path), "--out", str(tmp_path / "runs"))
    assert_one_line_error(result, f"{folder.resolve() / 'flightval.toml'}: FCS state 'phi' has the name of a "
                                  "rigid-body state")


def test_properties_are_checked_before_any_is_set(tmp_path):
    # the first set would create the misspelt property; the check must have run before
    twin_copy(tmp_path, "flightval.toml", ("fcs/roll-angle-cmd-rad", "fcs/roll-angle-cmd-rads"))
    spec = load_spec("twin_turboprop", tmp_path)
    with pytest.raises(FlightvalError, match="defines no property 'fcs/roll-angle-cmd-rads'"):
        Simulation(spec)
    good = Simulation(load_spec("twin_turboprop"))
    good.set("fcs/roll-angle-cmd-rads", 0.1)  # what JSBSim does with any name: creates it
    assert good.get("fcs/roll-angle-cmd-rads") == 0.1


# --- broken model files --------------------------------------------------------

def _truncated(path, fraction):
    """Cut ``path`` after the line at ``fraction`` of its length, as a copy interrupted; the line after the cut."""
    text = path.read_text()
    cut = text[: text.rindex("\n", 0, int(len(text) * fraction)) + 1]
    path.write_text(cut)
    return cut.count("\n") + 1


@pytest.mark.parametrize("file", ["twin_turboprop.xml", "Systems/actuators.xml", "Systems/inner-loops.xml"])
def test_a_truncated_model_file_is_one_line_with_its_file_and_line(tmp_path, file):
    folder = twin_copy(tmp_path)
    line = _truncated(folder / file, 0.5)
    result = cli("trim", "--aircraft-dir", str(tmp_path))
    assert_one_line_error(result, f"{folder.resolve() / file}, line {line}: broken XML (no element found)")


def test_a_malformed_line_is_reported_where_it_is(tmp_path):
    folder = twin_copy(tmp_path)
    path = folder / "Systems" / "inner-loops.xml"
    lines = path.read_text().splitlines(keepends=True)
    lines[99] = "  <summer><input>x</summer>\n"  # line 100: mismatched tag
    path.write_text("".join(lines))
    result = cli("trim", "--aircraft-dir", str(tmp_path))
    assert_one_line_error(result, f"{path.resolve()}, line 100: broken XML (mismatched tag)")


def test_a_missing_system_file_names_the_element_and_where_it_was_looked_for(tmp_path):
    folder = twin_copy(tmp_path, "twin_turboprop.xml", ('<system file="actuators"/>', '<system file="actuator"/>'))
    line = 1 + (folder / "twin_turboprop.xml").read_text().split('<system file="actuator"/>')[0].count("\n")
    result = cli("trim", "--aircraft-dir", str(tmp_path))
    assert_one_line_error(result, f'twin_turboprop.xml, line {line}: <system file="actuator"> names no file',
                          f"{folder.resolve() / 'Systems' / 'actuator.xml'}")


# --- the scenario against the aircraft ------------------------------------------

def test_a_scenario_for_another_aircraft_is_rejected_before_the_trim(tmp_path):
    # the twin's reference scenario pointed at the single-aileron aircraft: its actuators are the twin's
    text = load_scenario().to_toml().replace('aircraft = "twin_turboprop"', 'aircraft = "single_aileron"')
    path = tmp_path / "wrong.toml"
    path.write_text(text)
    result = cli("optimize", "--scenario", str(path), "--aircraft-dir", str(TEST_AIRCRAFT_DIR),
                 "--out", str(tmp_path / "runs"), "--quiet")
    assert_one_line_error(result, f"scenario {path}: actuators.aileron_left: aircraft 'single_aileron' has no "
                                  "such surface (its surfaces: aileron, rudder, stabilator)")
    assert not (tmp_path / "runs").exists()


def test_the_replay_checks_the_scenario_against_the_aircraft_too(spec):
    sim = Simulation(load_spec("single_aileron", TEST_AIRCRAFT_DIR))
    with pytest.raises(FlightvalError, match="actuators.aileron_left: aircraft 'single_aileron' has no such surface"):
        impose_limits(sim, load_scenario())


# --- the second aircraft, through every stage -------------------------------------

@pytest.fixture(scope="module")
def single():
    spec = load_spec("single_aileron", TEST_AIRCRAFT_DIR)
    return linearize_at(spec, 2500.0, 67.0)


@pytest.fixture(scope="module")
def twin(spec):
    return linearize_at(spec, 2500.0, 67.0)


def test_single_aileron_trims_as_the_twin_does(single, twin):
    # the airframes differ only in how the aileron moment is split: at zero aileron the trims are equal
    a, b = single.trim, twin.trim
    assert a.aircraft == "single_aileron"
    assert list(a.surfaces_rad) == ["aileron", "rudder", "stabilator"]
    assert list(a.commands) == ["bank_angle", "ny_command", "nz_command"]
    for name in ("alpha_rad", "throttle", "elevator_rad", "mass_kg"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9), name
    assert a.surfaces_rad["stabilator"] == a.elevator_rad == a.fcs_states["pitch_loop"]
    assert a.commands["nz_command"] == pytest.approx(b.commands["normal_load_factor"], rel=1e-9)
    assert max(abs(v) for v in a.residuals.values()) < 1e-9


def test_single_aileron_linearizes_to_the_twin_without_its_second_aileron(single, twin):
    lateral = single.lateral
    assert lateral.state_names == ["beta", "p", "r", "phi", "psi", "roll_loop", "yaw_loop",
                                   "aileron_position", "aileron_rate", "rudder_position", "rudder_rate"]
    assert lateral.input_names == ["bank_angle", "ny_command", "nz_command"]
    for surface in ("aileron", "rudder", "stabilator"):
        wn, zeta = actuator_parameters(single.model, surface)
        assert wn == pytest.approx(40.0, rel=1e-6) and zeta == pytest.approx(0.707, rel=1e-6), surface
    # the bank command reaches the one aileron's rate as it reaches each of the twin's
    i, j = lateral.state_index("aileron_rate"), lateral.input_index("bank_angle")
    k, m = twin.lateral.state_index("aileron_left_rate"), twin.lateral.input_index("roll_angle")
    assert lateral.B[i, j] == pytest.approx(twin.lateral.B[k, m], rel=1e-9)
    # with both ailerons driven alike, the twin has one more mode: its ailerons' difference, a pure actuator
    ours = np.sort_complex(lateral.eigenvalues())
    theirs = list(twin.lateral.eigenvalues())
    for lam in ours:
        nearest = min(theirs, key=lambda mu: abs(mu - lam))
        assert abs(nearest - lam) <= 1e-6 * abs(lam) + 1e-9, (lam, nearest)
        theirs.remove(nearest)
    wn, zeta = 40.0, 0.707
    actuator = -zeta * wn + 1j * wn * math.sqrt(1 - zeta**2)
    assert np.sort_complex(theirs) == pytest.approx(np.sort_complex([actuator, actuator.conjugate()]), rel=1e-6)


def test_single_aileron_problem_has_its_own_actuators_and_control():
    setup = build_problem(load_scenario(SHORT_SCENARIO), TEST_AIRCRAFT_DIR)
    problem = setup.problem
    assert problem.control == "bank_angle"
    assert [a.name for a in problem.actuators] == ["aileron", "rudder"]  # the stabilator is not lateral
    assert set(problem.fixed_inputs) == {"ny_command", "nz_command"}
    assert problem.samples == 100 and problem.model.dt_s == 0.02


def test_single_aileron_optimizes_and_flies(tmp_path):
    result = cli("optimize", "--scenario", str(SHORT_SCENARIO), "--aircraft-dir", str(TEST_AIRCRAFT_DIR),
                 "--out", str(tmp_path), "--json", "--quiet")
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    assert out["errors"] == []
    run = Path(out["run_dir"])
    assert run.parent == tmp_path
    for name in ("scenario.toml", "trim.json", "summary.json", "constraints.csv", "mld-paper.csv",
                 "validation.json", "constraints_nonlinear.csv", "jsbsim/scripts/mld-paper.xml",
                 "jsbsim/scripts/mld-paper_bank_angle_cmd.csv", "jsbsim/aircraft/single_aileron/single_aileron.xml"):
        assert (run / name).is_file(), name
    header = (run / "mld-paper.csv").read_text().splitlines()[0].split(",")
    assert header[:2] == ["time_s", "bank_angle_cmd_deg"] and "aileron_position_deg" in header
    lp, mld = out["constraints"], out["mld-paper"]
    assert lp["status"] == "optimal"
    assert lp["psi_tf_deg"] < -1.0  # a turn to the left
    # the servo slowed to +-10 deg/s: the LP keeps the aileron's rate inside it, the MLD lets the aileron slew at
    # it, which turns further (measured: -4.108 against -4.095 deg within the scenario's work limit, so on any
    # machine; 3000 units find nothing better than the LP)
    assert mld["psi_tf_deg"] < lp["psi_tf_deg"] - 0.005
    assert mld["psi_tf_simulated_deg"] == pytest.approx(mld["psi_tf_deg"], abs=1e-6)
    # flown in JSBSim, each command turns the aircraft as the linear model predicted, within 10 %
    for row in (lp, mld):
        assert row["psi_tf_nonlinear_deg"] == pytest.approx(row["psi_tf_deg"], rel=0.1)


# --- hidden state ------------------------------------------------------------------

def test_engine_properties_are_those_initialize_settled(spec, reference_trim):
    sim = Simulation(spec)
    with pytest.raises(RuntimeError, match="call initialize"):
        sim.engine_properties()
    apply_trim(sim, reference_trim)
    settled = sim.engine_properties()
    n1 = next(name for name in settled if name.endswith("/n1"))
    sim.set_throttle(1.0)
    sim.step(3000)
    # the engines spooled up, but what engine_properties gives is still the start's
    assert sim.get(n1) > settled[n1] + 1.0
    assert sim.engine_properties() == settled
