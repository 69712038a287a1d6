"""The optional command rate limit: |u_k - u_(k-1)| <= rate dt from the trim's command, in every formulation,
in the heuristic and from the scenario file (docs/design.md, "The command rate limit")."""

import dataclasses
import math

import numpy as np
import pytest
from toy_problems import faulted_toy

from flightval.budget import Budget
from flightval.errors import FlightvalError
from flightval.heuristic import pattern_search
from flightval.optimize import run_optimize
from flightval.options import SolverOptions
from flightval.scenario import SHIPPED_SCENARIO_DIR, load_scenario
from flightval.solve import solve
from flightval.transcription import transcribe

#: Tight for the toy: 0.01 rad per 0.02 s sample, where its unlimited LP optimum steps by 0.022 rad and its
#: MILP optima by 0.8 rad (measured); it costs the LP 3 % of its objective and the MILPs 18 %.
TOY_RATE_RAD_S = 0.5
FORMULATIONS = ("constraints", "mld-paper", "mld-exact")


def largest_step(command: np.ndarray) -> float:
    """max_k |u_k - u_(k-1)| with u_(-1) = 0 (the trim's command), rad."""
    return float(np.abs(np.diff(command, prepend=0.0)).max())


def _optimum(problem, formulation):
    tr = transcribe(problem, formulation)
    result = solve(tr, "highspy", SolverOptions(time_limit_s=60, mip_gap=1e-9))
    assert result.status == "optimal", result.message
    return tr, result


@pytest.fixture(scope="module")
def toys():
    free = faulted_toy()
    return free, dataclasses.replace(free, command_rate_limit_rad_s=TOY_RATE_RAD_S)


@pytest.mark.parametrize("formulation", FORMULATIONS)
def test_every_formulation_keeps_the_limit_and_the_limit_binds(toys, formulation):
    free, limited = toys
    step = TOY_RATE_RAD_S * limited.dt_s
    tr, result = _optimum(limited, formulation)
    assert tr.stats["command_rate_rows"] == limited.samples
    assert transcribe(free, formulation).stats["command_rate_rows"] == 0
    command = tr.unpack(result.z)[1]
    assert largest_step(command) <= step + 1e-9
    # binding: the optimum without it jumps further, and the limit costs objective (y(tf), deg)
    free_tr, free_result = _optimum(free, formulation)
    assert largest_step(free_tr.unpack(free_result.z)[1]) > 2 * step
    assert result.objective > free_result.objective + 0.03
    # the first sample moves from the trim's command, too
    assert abs(command[0]) <= step + 1e-9


@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_the_pattern_heuristic_keeps_the_limit(toys, formulation):
    """Every command the search builds (amplified starts) or improves keeps the limit: its sub-problems are
    the full transcription, rate rows included."""
    _, limited = toys
    step = TOY_RATE_RAD_S * limited.dt_s
    tr = transcribe(limited, formulation)
    lp_tr, lp = _optimum(limited, "constraints")
    found = pattern_search(tr, lp_tr.unpack(lp.z)[1], Budget(60.0))
    assert found.best is not None and len(found.commands) >= 1
    for command in found.commands + [tr.unpack(found.best.z)[1]]:
        assert largest_step(command) <= step + 1e-9
    _, optimum = _optimum(limited, formulation)
    assert found.best.objective >= optimum.objective - 1e-6
    rows = tr.A @ found.best.z
    assert np.all(rows >= tr.row_lower - 1e-7) and np.all(rows <= tr.row_upper + 1e-7)


def test_an_admissible_command_is_slewed_from_the_trim_and_clipped():
    problem = dataclasses.replace(faulted_toy(), command_rate_limit_rad_s=TOY_RATE_RAD_S)
    step = TOY_RATE_RAD_S * problem.dt_s  # 0.01 rad
    wanted = np.concatenate([np.full(10, 3.0), np.full(10, -0.005)])
    admissible = problem.admissible_command(wanted)
    # up by 0.01 rad per sample towards the bound (1 rad), then down by 0.01 rad per sample towards -0.005
    np.testing.assert_allclose(admissible[:10], 0.01 * np.arange(1, 11), atol=1e-12)
    np.testing.assert_allclose(admissible[10:], 0.1 - 0.01 * np.arange(1, 11), atol=1e-12)
    assert largest_step(admissible) <= step + 1e-12
    assert np.array_equal(faulted_toy().admissible_command(wanted), np.clip(wanted, -1.0, 1.0))


@pytest.mark.parametrize("rate", [0.0, -30.0, float("nan")])
def test_a_rate_limit_that_is_not_a_positive_number_is_refused(rate):
    with pytest.raises(FlightvalError, match="rate limit must be a positive number"):
        dataclasses.replace(faulted_toy(), command_rate_limit_rad_s=rate)


REFERENCE_TEXT = (SHIPPED_SCENARIO_DIR / "reference.toml").read_text()
CONTROLS = "[controls.roll_angle]\nlimit_deg = [-45.0, 45.0]\n"


def _with_rate_line(tmp_path, line):
    assert REFERENCE_TEXT.count(CONTROLS) == 1
    path = tmp_path / "rate.toml"
    path.write_text(REFERENCE_TEXT.replace(CONTROLS, CONTROLS + line + "\n"))
    return path


def test_the_scenario_key_is_read_in_deg_s_and_written_back(tmp_path):
    scenario = load_scenario(_with_rate_line(tmp_path, "rate_limit_deg_s = 30.0"))
    assert scenario.controls["roll_angle"].rate_limit_rad_s == pytest.approx(math.radians(30.0), rel=1e-15)
    assert scenario.to_dict()["controls"]["roll_angle"]["rate_limit_deg_s"] == 30.0
    assert "rate_limit_deg_s" not in load_scenario("reference").to_dict()["controls"]["roll_angle"]
    assert load_scenario("reference").controls["roll_angle"].rate_limit_rad_s is None


@pytest.mark.parametrize("line, message", [("rate_limit_deg_s = 0.0", "must be positive"),
                                           ("rate_limit_deg_s = \"fast\"", "rate_limit_deg_s"),
                                           ("rate_limit_deg = 30.0", "unknown key")])
def test_a_bad_scenario_rate_limit_is_one_line(tmp_path, line, message):
    with pytest.raises(FlightvalError, match=message) as error:
        load_scenario(_with_rate_line(tmp_path, line))
    assert "\n" not in str(error.value)


def test_a_rate_limited_short_reference_keeps_the_limit_in_every_formulation(tmp_path):
    """The scenario key through the whole optimize stage: 1 s of the reference at 30 deg/s, 0.6 deg per 0.02 s
    sample (the unlimited LP optimum steps its roll command by 1.87 deg, and the limit costs it 8 %)."""
    rate_deg_s = 30.0
    path = _with_rate_line(tmp_path, f"rate_limit_deg_s = {rate_deg_s}")
    scenario = load_scenario(path).with_overrides(final_time_s=1.0, samples=50, binary_block_samples=5,
                                                  time_limit_s=4.0)
    run = run_optimize(scenario, list(FORMULATIONS), out=tmp_path / "runs", progress=False)
    assert run.problem.command_rate_limit_rad_s == pytest.approx(math.radians(rate_deg_s))
    step_deg = rate_deg_s * run.problem.dt_s
    for formulation in FORMULATIONS:
        command = run.results[formulation].control
        assert math.degrees(largest_step(command)) <= step_deg + 1e-7, formulation
        assert run.results[formulation].checks["command_rate_max_deg_s"] <= rate_deg_s + 1e-6
    # binding on the LP: without the limit its optimum steps further than the limit allows
    free = dataclasses.replace(run.problem, command_rate_limit_rad_s=None)
    free_tr, free_lp = _optimum(free, "constraints")
    assert math.degrees(largest_step(free_tr.unpack(free_lp.z)[1])) > 1.5 * step_deg
    assert run.results["constraints"].psi_tf_deg > free_lp.objective + 1e-3
