"""Scenario files: the shipped reference, the round trip through TOML and JSON, and validation."""

import json
import math
from dataclasses import replace

import pytest

from flightval.errors import FlightvalError
from flightval.options import HEURISTIC_SHARE
from flightval.scenario import SHIPPED_SCENARIO_DIR, ActuatorLimits, Scenario, list_shipped_scenarios, load_scenario

REFERENCE_FILE = SHIPPED_SCENARIO_DIR / "reference.toml"
REFERENCE_TEXT = REFERENCE_FILE.read_text()


def write(tmp_path, text, name="scenario.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def edited(*edits):
    """The reference file with each (old, new) replaced; old must occur exactly once."""
    text = REFERENCE_TEXT
    for old, new in edits:
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    return text


def test_reference_has_the_design_values_in_si(spec):
    s = load_scenario()
    assert s.name == "reference"
    assert s.aircraft == "twin_turboprop"
    assert s.flight_condition.altitude_m == 2500.0
    assert s.flight_condition.airspeed_mps == 67.0
    assert s.horizon.final_time_s == 10.0
    assert s.horizon.samples == 500
    assert s.horizon.binary_block_samples == 10
    assert s.horizon.blocks == 50
    assert s.horizon.discretization == "euler"
    assert s.dt_s == 0.02
    roll = s.controls["roll_angle"]
    assert (roll.min_rad, roll.max_rad) == (math.radians(-45.0), math.radians(45.0))
    assert s.fixed_commands.lateral_load_factor_g == 0.0
    assert s.fixed_commands.normal_load_factor_g is None  # at trim
    assert s.terminal == {"phi": 0.0, "p": 0.0, "r": 0.0}
    assert (s.objective.sense, s.objective.state) == ("minimize", "psi")
    assert list(s.actuators) == list(spec.surfaces)
    s.check_aircraft(spec)  # the shipped scenario fits the shipped aircraft
    assert s.actuators["aileron_left"] == ActuatorLimits(
        math.radians(-2.0), math.radians(2.0), math.radians(-40.0), math.radians(40.0), "mld")
    assert s.actuators["aileron_left"].position_max_rad == math.radians(2)
    assert s.actuators["aileron_right"].position_max_rad == math.radians(20.0)
    assert s.actuators["rudder"].position_min_rad == math.radians(-25.0)
    assert s.actuators["elevator"].saturation == "constraints"
    assert all(a.rate_max_rad_s == pytest.approx(0.6981317) for a in s.actuators.values())
    assert s.solver.time_limit_s == 600.0 and s.solver.work_limit == 100000
    assert s.solver.mip_gap == 1e-4
    assert s.solver.threads == 2
    assert s.solver.backend == "highspy"
    assert s.source == str(REFERENCE_FILE)


def test_shipped_scenarios_load_by_name_or_path():
    assert "reference" in list_shipped_scenarios()
    assert load_scenario("reference") == load_scenario() == load_scenario(REFERENCE_FILE)
    assert load_scenario(str(REFERENCE_FILE)).name == "reference"


def test_round_trip_through_toml(tmp_path):
    reference = load_scenario()
    text = reference.to_toml()
    again = load_scenario(write(tmp_path, text))
    assert again == reference
    assert again.to_toml() == text
    # degrees at the edge, written as a person would
    assert "position_limit_deg = [-2.0, 2.0]" in text
    assert 'normal_load_factor_g = "trim"' in text


def test_round_trip_is_exact_for_awkward_values(tmp_path):
    # for these, radians(degrees(radians(d))) != radians(d): written naively
    # as degrees(value_rad) they would read back one ulp off
    r = math.radians
    assert all(r(math.degrees(r(d))) != r(d) for d in (-36.8, -22.9, 12.0, 18.4))
    text = edited(
        ("limit_deg = [-45.0, 45.0]", "limit_deg = [-36.8, 0.7]"),
        ("position_limit_deg = [-2.0, 2.0]", "position_limit_deg = [-22.9, 12.0]"),
        ("normal_load_factor_g = \"trim\"", "normal_load_factor_g = 1.25"),
        ("p_deg_s = 0.0\nr_deg_s = 0.0", "p_deg_s = 18.4\nr_deg_s = -22.9\npsi_deg = 12"),
        ('state = "psi"', 'state = "beta"'),
        ('sense = "minimize"', 'sense = "maximize"'),
        ('description = "The reference', 'description = "quote \\" backslash \\\\ tab \\t \\u00e9 The reference'),
    )
    first = load_scenario(write(tmp_path, text, "awkward.toml"))
    assert first.controls["roll_angle"].min_rad == math.radians(-36.8)
    assert first.fixed_commands.normal_load_factor_g == 1.25
    assert first.terminal == {"phi": 0.0, "p": math.radians(18.4), "r": math.radians(-22.9), "psi": math.radians(12)}
    assert first.description.startswith('quote " backslash \\ tab \t é')
    written = first.to_toml()
    assert load_scenario(write(tmp_path, written, "again.toml")) == first
    assert "limit_deg = [-36.8, 0.7]" in written
    assert "position_limit_deg = [-22.9, 12.0]" in written
    assert "p_deg_s = 18.4" in written


def test_empty_terminal_table_round_trips(tmp_path):
    tolerance = REFERENCE_TEXT[REFERENCE_TEXT.index("[terminal_tolerance]"):REFERENCE_TEXT.index("[objective]")]
    text = edited(("phi_deg = 0.0\np_deg_s = 0.0\nr_deg_s = 0.0\n", ""), (tolerance, ""))
    scenario = load_scenario(write(tmp_path, text))
    assert scenario.terminal == {}
    assert "[terminal]" in scenario.to_toml()
    assert load_scenario(write(tmp_path, scenario.to_toml(), "again.toml")) == scenario


def test_a_terminal_tolerance_is_for_terminal_states_only(tmp_path):
    """The reference's [terminal_tolerance] holds each of its terminal states within 1 deg or 1 deg/s; a tolerance
    on a state without a terminal condition is refused, naming it."""
    one_degree = math.radians(1.0)
    assert load_scenario().terminal_tolerance == pytest.approx({"phi": one_degree, "p": one_degree, "r": one_degree})
    with pytest.raises(FlightvalError, match="terminal_tolerance: p has no terminal condition"):
        load_scenario(write(tmp_path, edited(("p_deg_s = 0.0\n", ""))))


def test_round_trip_through_json():
    reference = load_scenario()
    data = json.loads(json.dumps(reference.to_dict()))
    assert data["actuators"]["aileron_left"]["position_limit_deg"] == [-2.0, 2.0]
    assert data["horizon"]["samples"] == 500
    assert Scenario.from_dict(data) == reference


def test_with_overrides_replaces_the_aircraft_as_a_file_would():
    reference = load_scenario()
    assert reference.with_overrides(aircraft="single_aileron").aircraft == "single_aileron"
    assert reference.with_overrides(aircraft="single_aileron").actuators == reference.actuators
    with pytest.raises(FlightvalError, match=r"\(override\): aircraft must be an aircraft's folder name"):
        reference.with_overrides(aircraft="../elsewhere")


def test_with_overrides_replaces_only_what_is_given():
    reference = load_scenario()
    changed = reference.with_overrides(time_limit_s=5.0, threads=1, backend="casadi",
                                       samples=250, binary_block_samples=5)
    assert (changed.solver.time_limit_s, changed.solver.threads, changed.solver.backend) == (5.0, 1, "casadi")
    assert changed.dt_s == 0.04
    assert changed.horizon.blocks == 50
    assert changed.solver.mip_gap == reference.solver.mip_gap
    assert changed.actuators == reference.actuators
    assert changed.source == reference.source
    assert reference.solver.time_limit_s == 600.0  # the original is untouched
    assert replace(changed, solver=reference.solver, horizon=reference.horizon) == reference
    assert reference.with_overrides() == reference


@pytest.mark.parametrize("overrides, message", [
    ({"time_limit_s": -1}, "solver.time_limit_s must be positive, got -1"),
    ({"threads": 0}, "solver.threads must be at least 1, got 0"),
    ({"threads": 1.5}, "solver.threads must be an integer, got 1.5"),
    ({"backend": "gurobi"}, 'solver.backend must be "highspy" or "casadi", got a string ("gurobi")'),
    ({"mip_gap": 1.0}, "solver.mip_gap must be in [0, 1)"),
    ({"heuristic_share": -0.1}, "solver.heuristic_share must be in [0, 1]"),
    ({"samples": 497}, "horizon.samples (497) must be a multiple of horizon.binary_block_samples (10)"),
    ({"airspeed_mps": 0.0}, "flight_condition.airspeed_mps must be positive, got 0.0"),
])
def test_with_overrides_validates_like_a_file(overrides, message):
    with pytest.raises(FlightvalError) as error:
        load_scenario().with_overrides(**overrides)
    assert message in str(error.value)
    assert str(error.value).startswith(f"scenario {REFERENCE_FILE} (override): ")


ACTUATOR_TABLES = REFERENCE_TEXT[REFERENCE_TEXT.index("[actuators.aileron_left]"):REFERENCE_TEXT.index("[solver]")]
ELEVATOR_TABLE = """[actuators.elevator]
position_limit_deg = [-25.0, 25.0]
rate_limit_deg_s = [-40.0, 40.0]
"""

BAD_INPUTS = {
    "unknown solver key": (
        [("time_limit_s = 600.0", "time_limit = 600.0")],
        "unknown key 'solver.time_limit' (known: time_limit_s, mip_gap, threads, backend, encoding, "
        "lp_time_limit_s, heuristic_share, work_limit)"),
    "unknown top-level key": (
        [('aircraft = "twin_turboprop"', 'aircraft = "twin_turboprop"\ncolour = "red"')],
        "unknown key 'colour' (known: name, description, aircraft,"),
    "unknown actuator key": (
        [('[actuators.rudder]\n', '[actuators.rudder]\nbacklash_deg = 0.1\n')],
        "unknown key 'actuators.rudder.backlash_deg' "
        "(known: position_limit_deg, rate_limit_deg_s, saturation)"),
    "missing key": (
        [('threads = 2                    # both cores of the machine the work limit is calibrated on\n', "")],
        "missing key 'solver.threads' (required: time_limit_s, mip_gap, threads, backend, encoding)"),
    "missing table": (
        [("[flight_condition]\naltitude_m = 2500.0\nairspeed_mps = 67.0\n", "")],
        "missing key 'flight_condition' (required: name,"),
    "table given as a value": (
        [("[controls.roll_angle]\nlimit_deg = [-45.0, 45.0]", "[controls]\nroll_angle = 45.0")],
        "controls.roll_angle must be a table, got 45.0"),
    "string for a number": (
        [("altitude_m = 2500.0", 'altitude_m = "2500"')],
        'flight_condition.altitude_m must be a number, got a string ("2500")'),
    "bool is not a number": (
        [("lateral_load_factor_g = 0.0", "lateral_load_factor_g = false")],
        "fixed_commands.lateral_load_factor_g must be a number, got a boolean (false)"),
    "infinite number": (
        [("final_time_s = 10.0", "final_time_s = inf")],
        "horizon.final_time_s must be a finite number, got inf"),
    "nan in a limit": (
        [("limit_deg = [-45.0, 45.0]", "limit_deg = [-45.0, nan]")],
        "controls.roll_angle.limit_deg[1] must be a finite number, got nan"),
    "limit not a pair": (
        [("limit_deg = [-45.0, 45.0]", "limit_deg = [45.0]")],
        "controls.roll_angle.limit_deg must be an array [lower, upper] of two numbers, got an array"),
    "lower limit above upper": (
        [("[actuators.rudder]\nposition_limit_deg = [-25.0, 25.0]",
          "[actuators.rudder]\nposition_limit_deg = [5.0, -5.0]")],
        "actuators.rudder.position_limit_deg: lower limit 5.0 is above upper limit -5.0"),
    "zero-width limit": (
        [("position_limit_deg = [-2.0, 2.0]", "position_limit_deg = [2.0, 2.0]")],
        "actuators.aileron_left.position_limit_deg: lower and upper limit are both 2.0"),
    "rate limit without zero": (
        [("[actuators.aileron_right]\nposition_limit_deg = [-20.0, 20.0]\nrate_limit_deg_s = [-40.0, 40.0]",
          "[actuators.aileron_right]\nposition_limit_deg = [-20.0, 20.0]\nrate_limit_deg_s = [5.0, 40.0]")],
        "actuators.aileron_right.rate_limit_deg_s: the range [5.0, 40.0] must contain 0"),
    "samples not a multiple of the block": (
        [("samples = 500", "samples = 497")],
        "horizon.samples (497) must be a multiple of horizon.binary_block_samples (10)"),
    "samples zero": (
        [("samples = 500", "samples = 0")],
        "horizon.samples must be at least 1, got 0"),
    "samples not an integer": (
        [("samples = 500", "samples = 500.0")],
        "horizon.samples must be an integer, got 500.0"),
    "block length zero": (
        [("binary_block_samples = 10", "binary_block_samples = 0")],
        "horizon.binary_block_samples must be at least 1, got 0"),
    "final time negative": (
        [("final_time_s = 10.0", "final_time_s = -10.0")],
        "horizon.final_time_s must be positive, got -10.0"),
    "discretization unknown": (
        [('discretization = "euler"', 'discretization = "rk4"')],
        'horizon.discretization must be "euler" or "zoh", got a string ("rk4")'),
    "sense unknown": (
        [('sense = "minimize"', 'sense = "min"')],
        'objective.sense must be "minimize" or "maximize", got a string ("min")'),
    "objective state unknown": (
        [('state = "psi"', 'state = "heading"')],
        'objective.state must be "beta", "p", "r", "phi" or "psi", got a string ("heading")'),
    "objective state of the longitudinal model": (
        [('state = "psi"', 'state = "altitude"')],
        'objective.state: altitude is not a state of the lateral problem optimize solves; it must be "beta", "p", '
        '"r", "phi" or "psi"'),
    "objective on a fixed state": (
        [('state = "psi"', 'state = "phi"')],
        "objective.state: phi is fixed by terminal.phi_deg"),
    "saturation unknown": (
        [('saturation = "constraints"', 'saturation = "clip"')],
        'actuators.elevator.saturation must be "mld" or "constraints", got a string ("clip")'),
    "backend unknown": (
        [('backend = "highspy"', 'backend = "gurobi"')],
        'solver.backend must be "highspy" or "casadi", got a string ("gurobi")'),
    "encoding unknown": (
        [('encoding = "big-m"', 'encoding = "sos1"')],
        'solver.encoding must be "big-m" or "hull", got a string ("sos1")'),
    "actuator not a name": (
        [("[actuators.rudder]", '[actuators."rudder-1"]')],
        "actuator 'actuators.rudder-1' is not a name (a letter, then letters, digits or _)"),
    "misspelt actuator key is still checked": (
        [(ELEVATOR_TABLE, "[actuators.elevator_]\n")],
        "missing key 'actuators.elevator_.position_limit_deg'"),
    "no actuators": (
        [(ACTUATOR_TABLES, "[actuators]\n\n")],
        "actuators must hold a table [actuators.<surface>] for each surface of the aircraft, got none"),
    "two controls": (
        [("[controls.roll_angle]\nlimit_deg = [-45.0, 45.0]",
          "[controls.roll_angle]\nlimit_deg = [-45.0, 45.0]\n[controls.yaw]\nlimit_deg = [-1.0, 1.0]")],
        "controls must hold exactly one table, the command to optimize (as [controls.<command>]), got 2"),
    "unknown terminal state": (
        [("phi_deg = 0.0", "gamma_deg = 0.0")],
        "unknown key 'terminal.gamma_deg': 'gamma' is not a state (known: beta_deg, p_deg_s,"),
    "terminal altitude, a state the lateral problem has not": (
        [("r_deg_s = 0.0", "r_deg_s = 0.0\naltitude_m = 2400.0")],
        'terminal.altitude_m: altitude is not a state of the lateral problem optimize solves; it must be "beta", '
        '"p", "r", "phi" or "psi"'),
    "terminal longitudinal state without its unit": (
        [("r_deg_s = 0.0", "r_deg_s = 0.0\ntheta = 2.0")],
        "terminal.theta: theta is not a state of the lateral problem optimize solves; it must be"),
    "wrong terminal unit suffix": (
        [("phi_deg = 0.0", "phi_rad = 0.0")],
        "terminal.phi_rad: unit suffix '_rad' for phi; write phi_deg"),
    "terminal without unit suffix": (
        [("r_deg_s = 0.0", "r = 0.0")],
        "terminal.r: no unit suffix for r; write r_deg_s"),
    "normal load factor word": (
        [('normal_load_factor_g = "trim"', 'normal_load_factor_g = "auto"')],
        'fixed_commands.normal_load_factor_g must be "trim" or a number in g, got a string ("auto")'),
    "mip gap of one": (
        [("mip_gap = 1e-4", "mip_gap = 1.0")],
        "solver.mip_gap must be in [0, 1) (a relative gap), got 1.0"),
    "heuristic share above one": (
        [("mip_gap = 1e-4", "mip_gap = 1e-4\nheuristic_share = 1.5")],
        "solver.heuristic_share must be in [0, 1] (the heuristic's share of a MILP's time), got 1.5"),
    "heuristic share not a number": (
        [("mip_gap = 1e-4", 'mip_gap = 1e-4\nheuristic_share = "half"')],
        'solver.heuristic_share must be a number, got a string ("half")'),
    "mip gap negative": (
        [("mip_gap = 1e-4", "mip_gap = -0.1")],
        "solver.mip_gap must be in [0, 1) (a relative gap), got -0.1"),
    "threads zero": (
        [("threads = 2", "threads = 0")],
        "solver.threads must be at least 1, got 0"),
    "time limit negative": (
        [("time_limit_s = 600.0", "time_limit_s = -1")],
        "solver.time_limit_s must be positive, got -1"),
    "LP time limit negative": (
        [('encoding = "big-m"', 'encoding = "big-m"\nlp_time_limit_s = -5')],
        "solver.lp_time_limit_s must be positive, got -5"),
    "LP time limit a string": (
        [('encoding = "big-m"', 'encoding = "big-m"\nlp_time_limit_s = "600"')],
        'solver.lp_time_limit_s must be a number, got a string ("600")'),
    "aircraft a path": (
        [('aircraft = "twin_turboprop"', 'aircraft = "../twin_turboprop"')],
        "aircraft must be an aircraft's folder name"),
    "empty name": (
        [('name = "reference"', 'name = ""')],
        "name must not be empty"),
    "invalid TOML": (
        [("samples = 500", "samples = = 500")],
        "invalid TOML: Invalid value (at line"),
    # absurd values that loaded before, each refused with the range that makes sense
    "normal load factor of 50 g": (
        [('normal_load_factor_g = "trim"', "normal_load_factor_g = 50")],
        "fixed_commands.normal_load_factor_g must be within -3 to 9 g (beyond every aircraft's limit load "
        "factors), got 50"),
    "lateral load factor of 5 g": (
        [("lateral_load_factor_g = 0.0", "lateral_load_factor_g = 5.0")],
        "fixed_commands.lateral_load_factor_g must be within -2 to 2 g (sideslip gives no aircraft more), got 5.0"),
    "threads beyond any machine": (
        [("threads = 2", "threads = 512")],
        "solver.threads must be within 1 to 256 (optimize uses at most the processors of the machine it runs on), "
        "got 512"),
    "time limit of 1e9 s": (
        [("time_limit_s = 600.0", "time_limit_s = 1e9")],
        "solver.time_limit_s must be within 0 to 604800 s (a week at most), got 1000000000.0"),
    "LP time limit of 1e9 s": (
        [('encoding = "big-m"', 'encoding = "big-m"\nlp_time_limit_s = 1e9')],
        "solver.lp_time_limit_s must be within 0 to 604800 s (a week at most), got 1000000000.0"),
    "airspeed of 1e6 m/s": (
        [("airspeed_mps = 67.0", "airspeed_mps = 1e6")],
        "flight_condition.airspeed_mps must be within 0 to 1000 m/s (true airspeed up to about Mach 3), "
        "got 1000000.0"),
    "altitude below sea level": (
        [("altitude_m = 2500.0", "altitude_m = -100.0")],
        "flight_condition.altitude_m must be within 0 to 15000 m (above sea level, where flightval trims), "
        "got -100.0"),
    "horizon of a day": (
        [("final_time_s = 10.0", "final_time_s = 86400.0")],
        "horizon.final_time_s must be within 0 to 3600 s (the linear model holds around one trim, not for hours), "
        "got 86400.0"),
    "command limit beyond half a turn": (
        [("limit_deg = [-45.0, 45.0]", "limit_deg = [-500.0, 45.0]")],
        "controls.roll_angle.limit_deg must lie within -180 to 180 deg (an angle beyond half a turn is the same "
        "angle again), got [-500.0, 45.0]"),
    "actuator travel beyond half a turn": (
        [("position_limit_deg = [-2.0, 2.0]", "position_limit_deg = [-2.0, 200.0]")],
        "actuators.aileron_left.position_limit_deg must lie within -180 to 180 deg"),
    "binary block longer than the horizon": (
        [("binary_block_samples = 10", "binary_block_samples = 1000")],
        "horizon.samples (500) must be a multiple of horizon.binary_block_samples (1000)"),
}


@pytest.mark.parametrize("edits, message", BAD_INPUTS.values(), ids=BAD_INPUTS.keys())
def test_bad_input_names_file_key_and_problem(tmp_path, edits, message):
    path = write(tmp_path, edited(*edits), "bad.toml")
    with pytest.raises(FlightvalError) as error:
        load_scenario(path)
    text = str(error.value)
    assert text.startswith(f"scenario {path}: ")
    assert message in text
    assert "\n" not in text


def test_missing_file_lists_the_shipped_scenarios(tmp_path):
    with pytest.raises(FlightvalError, match=r"nowhere\.toml: file not found .*: fault-logic-only, reference\)$"):
        load_scenario(tmp_path / "nowhere.toml")
    with pytest.raises(FlightvalError, match="scenario referense: file not found"):
        load_scenario("referense")


def test_unreadable_files_are_one_line(tmp_path):
    with pytest.raises(FlightvalError, match="cannot read the file"):
        load_scenario(tmp_path)
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"name = \"\xff\"\n")
    with pytest.raises(FlightvalError, match="binary.toml: not a UTF-8 text file"):
        load_scenario(binary)


FITS_AIRCRAFT = {
    "actuator the aircraft lacks": (
        [("[actuators.rudder]", "[actuators.flap]")],
        "actuators.flap: aircraft 'twin_turboprop' has no such surface "
        "(its surfaces: aileron_left, aileron_right, rudder, elevator)"),
    "surface the scenario does not limit": (
        [(ELEVATOR_TABLE + 'saturation = "constraints"', "")],
        "actuators: no table actuators.elevator, but aircraft 'twin_turboprop' has surface 'elevator' "
        "(its surfaces: aileron_left, aileron_right, rudder, elevator; the scenario limits each)"),
    "control that is not the roll-angle command": (
        [("[controls.roll_angle]", "[controls.bank_angle]")],
        "controls.bank_angle: aircraft 'twin_turboprop' has no such command to optimize; "
        "its roll-angle command is 'roll_angle' ([controls.roll_angle])"),
}


@pytest.mark.parametrize("edits, message", FITS_AIRCRAFT.values(), ids=FITS_AIRCRAFT.keys())
def test_scenario_is_checked_against_the_aircraft_where_both_meet(tmp_path, spec, edits, message):
    # the file alone is valid: names of surfaces and commands are the aircraft's to judge
    path = write(tmp_path, edited(*edits), "other.toml")
    scenario = load_scenario(path)
    with pytest.raises(FlightvalError) as error:
        scenario.check_aircraft(spec)
    assert str(error.value) == f"scenario {path}: {message}"


def _optional_solver_key(tmp_path, key: str, value):
    """The reference without solver.KEY (what it reads as), and with ``KEY = value`` read, written and read back."""
    without = "\n".join(line for line in REFERENCE_TEXT.splitlines() if not line.startswith(key))
    absent = getattr(load_scenario(write(tmp_path, without, "old.toml")).solver, key)
    given = without.replace("mip_gap = 1e-4", f"mip_gap = 1e-4\n{key} = {value}")
    scenario = load_scenario(write(tmp_path, given, "given.toml"))
    assert getattr(scenario.solver, key) == value
    again = load_scenario(write(tmp_path, scenario.to_toml(), "again.toml"))
    assert getattr(again.solver, key) == value and again == scenario
    return absent, scenario


def test_heuristic_share_is_read_written_back_and_defaults_for_files_without_it(tmp_path):
    absent, scenario = _optional_solver_key(tmp_path, "heuristic_share", 0.25)
    assert absent == HEURISTIC_SHARE
    assert scenario.with_overrides(heuristic_share=0.9).solver.heuristic_share == 0.9


def test_a_work_limit_is_read_written_back_and_absent_means_counted_in_seconds(tmp_path):
    absent, scenario = _optional_solver_key(tmp_path, "work_limit", 123456)
    assert absent is None
    assert scenario.with_overrides(work_limit=7).solver.work_limit == 7
    # refinement's work: its own key, else a tenth of the solver's per iteration
    refined = scenario.with_overrides(refine_iterations=3)
    assert refined.refine_work_limit == 3 * 12346
    assert refined.with_overrides(refine_work_limit=99).refine_work_limit == 99


@pytest.mark.parametrize("value, message", [
    ("0", "solver.work_limit must be at least 1, got 0"),
    ("2.5", "solver.work_limit must be an integer, got 2.5"),
    ('"lots"', 'solver.work_limit must be an integer, got a string ("lots")'),
    ("10000000000", "solver.work_limit must be within 1 to 1e+09"),
])
def test_a_bad_work_limit_names_file_and_key(tmp_path, value, message):
    text = "\n".join(line for line in REFERENCE_TEXT.splitlines() if not line.startswith("work_limit"))
    path = write(tmp_path, text.replace("mip_gap = 1e-4", f"mip_gap = 1e-4\nwork_limit = {value}"), "bad.toml")
    with pytest.raises(FlightvalError) as error:
        load_scenario(path)
    assert str(error.value).startswith(f"scenario {path}: ") and message in str(error.value)


def test_a_criteria_table_in_a_file_is_read_and_a_bad_key_names_the_file(tmp_path):
    good = write(tmp_path, REFERENCE_TEXT + "\n[criteria]\nphi_tf_abs_max_deg = 2.5\nairspeed_min_mps = 55.0\n")
    scenario = load_scenario(good)
    assert [(c.name, c.limit_si) for c in scenario.criteria] == [("phi_tf_abs_max", math.radians(2.5)),
                                                                 ("airspeed_min", 55.0)]
    assert load_scenario(write(tmp_path, scenario.to_toml(), "again.toml")) == scenario
    bad = write(tmp_path, REFERENCE_TEXT + "\n[criteria]\nphi_tf_abs_max_rad = 0.04\n", "bad.toml")
    with pytest.raises(FlightvalError) as error:
        load_scenario(bad)
    assert str(error.value) == (f"scenario {bad}: criteria.phi_tf_abs_max_rad: unit suffix '_rad' for phi_tf_abs; "
                                "write phi_tf_abs_max_deg (phi_tf_abs is in deg)")
