"""Infeasible means infeasible, and the LP is not the MILP (issue 13, items 6 and 7).

Terminal conditions no command can meet (phi = 80 deg, beta = 20 deg at the
end of a 2 s horizon) must be reported as infeasible, with the conditions
that take part, and with advice that fits the backend in use; HiGHS's dual
simplex, which ends such an LP in "Unknown" or "Solve error", is followed by
its interior point method. The LP has its own time limit, apart from the
MILP's. Horizons of 2 s (100 samples).
"""

import dataclasses
import math
import types

import pytest

from flightval import cli
from flightval.infeasibility import Diagnosis, diagnose, feasibility, relaxations, with_conditions_of
from flightval.optimize import run_optimize
from flightval.pipeline import build_problem
from flightval.scenario import Scenario, load_scenario
from flightval.transcription import transcribe

SHORT = dict(final_time_s=2.0, samples=100)
NO_OTHER = "relaxing any other one terminal condition or limit alone does not make it feasible"


def short(time_limit_s: float = 300.0, backend: str = "highspy", work_limit: int | None = 20_000,
          **terminal) -> Scenario:
    """The reference on a 2 s horizon, with the terminal values ``terminal`` (file keys, e.g. phi_deg=80);
    ``work_limit`` None counts the MILP's budget in seconds."""
    data = load_scenario().with_overrides(**SHORT, time_limit_s=time_limit_s, backend=backend).to_dict()
    data["terminal"].update(terminal)
    if work_limit is None:
        del data["solver"]["work_limit"]
    else:
        data["solver"]["work_limit"] = work_limit
    return Scenario.from_dict(data, "short")


@pytest.fixture(scope="module")
def roll_80(tmp_path_factory):
    """optimize of a final bank of 80 deg, LP and Algorithm 1."""
    return run_optimize(short(phi_deg=80.0), ["both"], out=tmp_path_factory.mktemp("runs"), progress=False)


def test_an_unreachable_bank_angle_is_infeasible_in_the_lp_with_the_condition_named(roll_80):
    lp = roll_80.results["constraints"].solve
    # HiGHS's dual simplex proves it, or ends without a verdict and its interior point method proves it
    # (which one depends on the processor's arithmetic; the fallback is tested on its own below)
    assert lp.status == "infeasible" and not lp.has_solution
    assert roll_80.errors[0] == (
        "constraints: infeasible: no command within the scenario's limits meets its terminal conditions "
        f"(HiGHS: {lp.message}); it becomes feasible without terminal.phi_deg = 80; {NO_OTHER}")


def test_an_unreachable_bank_angle_is_infeasible_in_the_milp_with_the_lps_analysis(roll_80):
    milp = roll_80.results["mld-paper"].solve
    assert milp.status == "infeasible" and not milp.has_solution
    assert roll_80.errors[1] == (
        "mld-paper: infeasible: HiGHS found that no command meets the terminal conditions with the actuators "
        f"saturating as logic (HiGHS: {milp.message}); with the limits as constraints (the LP), it becomes "
        f"feasible without terminal.phi_deg = 80; {NO_OTHER}")
    assert len(roll_80.errors) == 2
    assert not any("time limit" in e or "--solver" in e for e in roll_80.errors)


@pytest.mark.parametrize("backend", ["highspy", "casadi"])
@pytest.mark.parametrize("work_limit, limit, advice", [
    (3000, "the work limit of 3000 work units", "--work-limit"),
    (None, "the time limit of 3 s", "--time-limit")], ids=["work", "seconds"])
def test_no_command_within_the_limit_says_why_and_gives_advice_that_fits(tmp_path, backend, work_limit, limit,
                                                                         advice):
    run = run_optimize(short(time_limit_s=3.0 if work_limit is None else 300.0, beta_deg=20.0, backend=backend,
                             work_limit=work_limit), ["mld"], out=tmp_path, progress=False)
    (error,) = run.errors
    # was "... raise --time-limit, or use --solver highspy" although highspy was in use; both backends now run
    # the heuristic and start HiGHS from its point, so the advice is the same for both
    assert error == (
        f"mld-paper: no feasible command found within {limit}, and no proof that none exists (the "
        "heuristic could not run: it starts from the LP's optimum, and the LP is infeasible: it becomes feasible "
        f"without terminal.beta_deg = 20; {NO_OTHER}); raise {advice}")


def test_each_terminal_condition_and_limit_is_relaxed_once():
    scenario = short()
    setup = build_problem(scenario)
    found = [r.what for r in relaxations(setup.problem, scenario)]
    assert found == (["without terminal.phi_deg = 0", "without terminal.p_deg_s = 0", "without terminal.r_deg_s = 0",
                      "with controls.roll_angle.limit_deg removed"]
                     + [f"with actuators.{a}.{key} removed" for a in ("aileron_left", "aileron_right", "rudder")
                        for key in ("position_limit_deg", "rate_limit_deg_s")])
    relaxed = relaxations(setup.problem, scenario)
    assert relaxed[0].problem.terminal == {"p": 0.0, "r": 0.0}
    assert relaxed[3].problem.control_bounds == (-math.inf, math.inf)
    assert relaxed[4].problem.actuators[0].limits.position_max == math.inf
    assert relaxed[4].problem.actuators[0].limits.rate_max == setup.problem.actuators[0].limits.rate_max
    # the reference as stated is feasible; its feasibility LP says so, and so does the LP with a 10 deg bank
    lp = transcribe(setup.problem, "constraints")
    assert feasibility(with_conditions_of(lp, setup.problem), scenario.solver, 60.0) == "feasible"


def test_a_limit_that_takes_part_is_named_beside_the_terminal_condition():
    # 10 deg of bank in 2 s: the jammed left aileron (+-2 deg) is what the LP cannot get past
    scenario = short(phi_deg=10.0)
    diagnosis = diagnose(build_problem(scenario).problem, scenario, scenario.solver)
    assert diagnosis.feasible == ("without terminal.phi_deg = 10", "with actuators.aileron_left.position_limit_deg "
                                                                   "removed")
    assert len(diagnosis.infeasible) == 8 and diagnosis.undecided == ()


def test_conditions_that_take_part_together_are_said_to():
    scenario = short(phi_deg=80.0, beta_deg=20.0)
    diagnosis = diagnose(build_problem(scenario).problem, scenario, scenario.solver)
    assert diagnosis.feasible == () and diagnosis.undecided == () and len(diagnosis.infeasible) == 11
    assert diagnosis.sentence() == ("no one terminal condition dropped or limit removed makes it feasible: several "
                                    "take part together, or the horizon is too short for them")


def test_what_was_not_decided_in_time_is_said():
    sentence = Diagnosis(("without terminal.phi_deg = 80",), (), ("with controls.roll_angle.limit_deg removed",))
    assert sentence.sentence() == ("it becomes feasible without terminal.phi_deg = 80 (not decided before the "
                                   "analysis stopped, at its time limit or Ctrl-C: with controls.roll_angle.limit_deg "
                                   "removed)")


# --- item 7: the LP's own time limit ---------------------------------------------------------------

def test_the_lp_is_not_held_to_the_milp_time_limit(tmp_path, capsys):
    path = tmp_path / "short.toml"
    path.write_text(short().to_toml())
    capsys.readouterr()
    # a MILP limit of 1 ms: before, the LP failed with it
    status = cli.main(["optimize", "--scenario", str(path), "--formulation", "constraints", "--time-limit", "0.001",
                       "--no-validate", "--quiet", "--out", str(tmp_path / "runs")])
    out, err = capsys.readouterr()
    assert (status, err) == (0, "")
    assert " constraints " in out and " optimal " in out


def test_the_lp_has_a_time_limit_of_its_own(tmp_path):
    scenario = short().with_overrides(lp_time_limit_s=0.001)
    assert scenario.solver.lp_time_limit_s == 0.001 and load_scenario().solver.lp_time_limit_s == 600.0
    run = run_optimize(scenario, ["constraints"], out=tmp_path, progress=False)
    assert run.results["constraints"].solve.status == "time_limit"
    assert run.errors == ["constraints: the LP was not solved within its time limit of 0.001 s; raise "
                          "solver.lp_time_limit_s in the scenario"]
    # the key is written into the run's scenario.toml and read back
    assert load_scenario(run.run_dir / "scenario.toml").solver.lp_time_limit_s == 0.001


def test_an_lp_the_dual_simplex_gives_no_verdict_on_is_decided_by_the_interior_point(roll_80):
    """What a processor whose dual simplex loses its way on this LP gets (the verdict comes from the IPM)."""
    from flightval.budget import Budget
    from flightval.optimize import _by_interior_point

    found = roll_80.results["constraints"]
    lost = dataclasses.replace(found.solve, status="error", message="Solve error")
    again = _by_interior_point(types.SimpleNamespace(solve=lost, transcription=found.transcription),
                               short(phi_deg=80.0).solver, Budget(600.0))
    assert again.status == "infeasible" and not again.has_solution
    assert again.message == "Solve error by dual simplex, then Infeasible by interior point"
