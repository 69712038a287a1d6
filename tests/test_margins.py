"""The margin δ of the exact MLD: solutions stay δ inside their regions, so a perturbed command keeps its modes.

docs/design.md, "The margin δ". A servo whose command costs holds its stop with the least command: without
margins exactly on the stop's closed boundary (v~ = 0 with Euler; p~ = p_ub and v~ = 0 with zero-order
hold), where a perturbation of 1e-9 rad releases the stop; with them, every perturbation that moves no
prediction by δ keeps every mode. Then the run folder: mld-exact on both shipped scenarios, re-simulated
from its CSV, does what it predicted.
"""

import dataclasses
import math

import numpy as np
import pytest

from flightval import runfolder
from flightval.actuator_logic import Limits, Margins
from flightval.linearize import LinearModel, Signal
from flightval.logics.algorithm1 import ALGORITHM1
from flightval.logics.exact import EXACT, MARGINS
from flightval.optimize import run_optimize
from flightval.options import SolverOptions
from flightval.problem import ActuatorSpec, OptimalControlProblem
from flightval.scenario import load_scenario
from flightval.solution_checks import margin_cost, successor_differences
from flightval.solve import solve
from flightval.transcription import transcribe
from flightval.transcription.dynamics import numeric_predictions
from flightval.transcription.logic import rests_exactly

DEG = math.radians(1.0)
WN, ZETA = 40.0, 0.707
#: How much the command costs in y' = p - COST u (u >= 0): enough to make the optimum hold the stop with the
#: least command, not so much that it leaves the stop alone (with zero-order hold y's row also gains from
#: the unsaturated motion within a sample, which a cost of 0.05 did not outweigh).
COST = 0.2


def held_stop_problem(discretization: str, samples: int = 20, block: int = 5) -> OptimalControlProblem:
    """One servo (wn 40 rad/s, zeta 0.707; +-2 deg, +-40 deg/s) and y' = p - COST u: maximize y(tf).

    The best command drives the servo onto its upper stop and holds it there with the least command that
    keeps it there: without margin, the one whose prediction lies exactly on the stop's closed boundary.
    """
    A = np.array([[0.0, 1.0, 0.0], [-WN**2, -2 * ZETA * WN, 0.0], [1.0, 0.0, 0.0]])
    B = np.array([[0.0], [WN**2], [-COST]])
    states = (Signal("servo_position", "rad"), Signal("servo_rate", "rad/s"), Signal("y", "rad s"))
    model = LinearModel(A, B, np.eye(3), np.zeros((3, 1)), states, (Signal("u", "rad"),), states)
    servo = ActuatorSpec("servo", "servo_position", "servo_rate", Limits(-2 * DEG, 2 * DEG, -40 * DEG, 40 * DEG), "mld")
    return OptimalControlProblem(model.discretize(0.02, discretization), samples, block, "u", (0.0, 1.0), {}, {},
                                 "y", "maximize", (servo,))


def _solved(problem, margins):
    tr = transcribe(problem, "mld-exact", margins=margins)
    result = solve(tr, "highspy", SolverOptions(time_limit_s=60, mip_gap=1e-7))
    assert result.status == "optimal", result.message
    return tr, result


def _rule_modes(tr, z):
    """The MILP's modes of the servo per sample, named as the exact rule names them."""
    _, _, modes = tr.unpack(z)
    groups = modes["servo"]
    return [EXACT.rule_mode({g: groups[g][k] for g in groups}) for k in range(tr.problem.samples)]


def _displacement(problem, control, perturbed):
    """How far the perturbed command moves the predictions p~ (rad) and v~ (rad/s) of the exact rule."""
    moved = []
    for command in (control, perturbed):
        X, _ = problem.simulate(command)
        moved.append(numeric_predictions(problem, X, problem.input_sequence(command)))
    (a,) = problem.simulated_actuators()
    change = np.abs(moved[1] - moved[0])
    return change[:, a.position_index].max(), change[:, a.rate_index].max()


@pytest.mark.parametrize("discretization", ["euler", "zoh"])
def test_a_stop_held_on_its_closed_boundary_is_released_by_a_tiny_perturbation_only_without_margins(discretization):
    problem = held_stop_problem(discretization)
    (a,) = problem.simulated_actuators()
    # Euler: p~ = p + dt v, pinned on the stop while the servo rests; zoh: the command reaches p~ too
    assert rests_exactly(problem, a) is (discretization == "euler")
    tr_plain, plain = _solved(problem, Margins())
    tr, robust = _solved(problem, MARGINS)
    X, U, _ = tr_plain.unpack(plain.z)
    p, v = a.position_index, a.rate_index
    resting = np.flatnonzero((np.abs(X[:-1, p] - a.limits.position_max) < 1e-12) & (np.abs(X[:-1, v]) < 1e-12))
    assert len(resting) >= 4
    # without margin the optimum holds the stop exactly on its boundary: v~ = 0 (and p~ = p_ub with zoh),
    # until the last sample on it, where it leaves
    resting = resting[:-1]
    pred = numeric_predictions(problem, X, problem.input_sequence(U))
    assert np.abs(pred[resting, v]).max() < 1e-9 and np.abs(pred[resting, p] - a.limits.position_max).max() < 1e-9
    # a push 1e-9 rad weaker at every sample releases the stop: the exact rule takes other modes
    assert problem.simulate(U - 1e-9)[1]["servo"] != problem.simulate(U)[1]["servo"]
    # with the margin the same push, and any within the margin, keeps every mode
    _, U_robust, _ = tr.unpack(robust.z)
    modes = _rule_modes(tr, robust.z)
    assert problem.simulate(U_robust)[1]["servo"] == modes
    rng = np.random.default_rng(3)
    for direction in [np.full(problem.samples, -1.0), np.full(problem.samples, 1.0)] + [
            rng.uniform(-1.0, 1.0, problem.samples) for _ in range(6)]:
        small = 1e-9 * direction
        moved_p, moved_v = _displacement(problem, U_robust, U_robust + small)
        # linear while the modes hold: scaled to move the predictions by 0.9 delta
        scale = 0.9 / max(moved_p / MARGINS.position, moved_v / MARGINS.rate)
        assert problem.simulate(U_robust + scale * small)[1]["servo"] == modes
        reached_p, reached_v = _displacement(problem, U_robust, U_robust + scale * small)
        assert max(reached_p / MARGINS.position, reached_v / MARGINS.rate) == pytest.approx(0.9, rel=1e-3)
    # and what it costs: never better, worse by no more than the LP sensitivity bound, in degrees
    assert 0.0 <= robust.objective - plain.objective < 1e-3
    cost = margin_cost(tr, robust.z, SolverOptions(time_limit_s=60))
    assert 0.0 <= cost["cost_deg"] <= cost["bound_deg"] + 1e-9 and cost["bound_deg"] < 1e-3
    assert cost["cost_deg"] == pytest.approx(robust.objective - plain.objective, abs=1e-6)


def test_zoh_holds_its_stop_with_the_position_margin_too():
    """With zero-order hold p~ moves with the command, so a resting servo needs p~ >= p_ub + delta as well."""
    problem = held_stop_problem("zoh")
    tr, robust = _solved(problem, MARGINS)
    X, U, _ = tr.unpack(robust.z)
    (a,) = problem.simulated_actuators()
    pred = numeric_predictions(problem, X, problem.input_sequence(U))
    held = [k for k, mode in enumerate(_rule_modes(tr, robust.z)) if mode == "upper_position"]
    assert len(held) >= problem.samples // 2
    assert pred[held, a.position_index].min() >= a.limits.position_max + (1 - 1e-3) * MARGINS.position
    assert pred[held, a.rate_index].min() >= (1 - 1e-3) * MARGINS.rate


def test_the_check_counts_a_stop_held_at_a_slightly_negative_rate():
    """The issue's case: Algorithm 1 holds a stop where the predicted rate is -1e-12 rad/s. Its successor is
    within 1e-6 of the exact rule's there, but the rule releases the stop, and the two part at the next
    sample: the check counts it, and the exact-rule simulation departs from the optimizer's trajectory."""
    problem = dataclasses.replace(held_stop_problem("euler", samples=10, block=1),
                                  initial_state={"servo_position": 2 * DEG})
    model = problem.model
    # from rest on the stop: first the command that predicts v~ = -1e-12 rad/s, then one that pushes
    v, u = model.state_index("servo_rate"), model.input_index("u")
    command = np.full(problem.samples, 0.1)
    command[0] = (-1e-12 - model.A[v] @ problem.initial_vector()) / model.B[v, u]
    modes = {"servo": {"mode": ["upper_position"] * problem.samples}}
    replay, _ = problem.simulate(command, modes=modes, logic=ALGORITHM1)
    exact, taken = problem.simulate(command)
    assert successor_differences(problem, ALGORITHM1, modes, replay, command) == {"servo": 1}
    # released at sample 0, the servo is off its stop by 2e-14 rad at sample 1, where the push moves it
    assert taken["servo"][0] == "free" and taken["servo"][1] != "upper_position"
    assert np.abs(exact - replay)[:, v].max() > 0.1  # rad/s
    # resting on the stop with no push at all (v~ = 0 exactly), held or "free" is the same successor: no count
    resting = np.full(problem.samples, 2 * DEG)
    for mode in ("free", "upper_position"):
        held = {"servo": {"mode": [mode] * problem.samples}}
        replay, _ = problem.simulate(resting, modes=held, logic=ALGORITHM1)
        assert np.array_equal(replay, problem.simulate(resting)[0])
        assert successor_differences(problem, ALGORITHM1, held, replay, resting) == {"servo": 0}


def _on_the_stop_with_rate(problem, rate_rad_s, then_rad=0.1):
    """The command that, from rest on the upper stop, predicts v~ = ``rate_rad_s`` at sample 0, then
    ``then_rad`` (0.1 rad pushes the servo into its stop)."""
    model = problem.model
    v, u = model.state_index("servo_rate"), model.input_index("u")
    command = np.full(problem.samples, then_rad)
    command[0] = (rate_rad_s - model.A[v] @ problem.initial_vector()) / model.B[v, u]
    return command


def _with_command_fixed(tr, command):
    fixed = tr.fixed_modes({"servo": {group: [None] * tr.problem.blocks for group, _ in EXACT.groups}})
    fixed.col_lower[tr.u_index] = fixed.col_upper[tr.u_index] = command
    return solve(fixed, "highspy", SolverOptions(time_limit_s=60))


def test_a_command_on_a_stops_boundary_is_no_longer_accepted():
    """The issue's sample 451: a stop held where the predicted rate is -7e-13 rad/s. The closed regions accept
    it (the solver's tolerance counts the rate as 0, or the release, equally feasible, is taken); with the
    margin no mode holds such a command, so no solution can sit there. A rate beyond the margin, either way,
    has exactly the exact rule's trajectory (then commanding the servo to 1.15 deg: released by 2e-4 rad/s and
    pushed again, it would lie within the margin of the stop the next sample, which no mode admits either)."""
    problem = dataclasses.replace(held_stop_problem("euler", samples=10, block=1),
                                  initial_state={"servo_position": 2 * DEG})
    (a,) = problem.simulated_actuators()
    on_boundary = _on_the_stop_with_rate(problem, -7e-13)
    predicted = numeric_predictions(problem, problem.simulate(on_boundary)[0], problem.input_sequence(on_boundary))
    assert predicted[0, a.rate_index] == pytest.approx(-7e-13, abs=1e-15)
    assert predicted[0, a.position_index] == a.limits.position_max  # resting: pinned on the stop
    plain = _with_command_fixed(transcribe(problem, "mld-exact", margins=Margins()), on_boundary)
    assert plain.status == "optimal", plain.message
    robust = transcribe(problem, "mld-exact")
    assert _with_command_fixed(robust, on_boundary).status == "infeasible"
    for rate, mode in ((-2 * MARGINS.rate, "free"), (2 * MARGINS.rate, "upper_position")):
        command = _on_the_stop_with_rate(problem, rate, then_rad=0.02)
        result = _with_command_fixed(robust, command)
        assert result.status == "optimal", result.message
        exact, taken = problem.simulate(command)
        assert taken["servo"][0] == mode and _rule_modes(robust, result.z) == taken["servo"]
        assert np.abs(robust.unpack(result.z)[0] - exact).max() < 1e-7


#: Short horizons (CI time) on which both shipped scenarios' mld-exact holds its faulted aileron on its stops
#: within a few seconds: Algorithm 1's first improving command carries over (2 s, 100 samples did not).
SHORT = dict(final_time_s=3.0, samples=150)


@pytest.fixture(scope="module", params=[("reference", 5000), ("fault-logic-only", 10000)],
                ids=lambda p: f"{p[0]}-{p[1]}-work")
def exact_run(request, tmp_path_factory):
    name, work_limit = request.param
    # work limits, not seconds: the answer (and so whether the aileron reaches both stops) is the machine's no more
    scenario = load_scenario(name).with_overrides(work_limit=work_limit, time_limit_s=600.0, **SHORT)
    return run_optimize(scenario, ["mld-paper", "mld-exact"], out=tmp_path_factory.mktemp("runs"), progress=False)


def test_mld_exact_predicts_what_its_csv_does_when_resimulated(exact_run):
    """From the run folder alone: the CSV's command through the exact rule on problem_model.* gives the
    optimizer's own trajectory and its modes, and Psi(tf) simulated equals Psi(tf) predicted."""
    run = runfolder.read_run(exact_run.run_dir)
    problem, trim = run.problem(), run.trim
    history = run.time_history("mld-exact")
    command = history[f"{problem.control}_cmd"][:-1] - problem.trim_offsets[problem.control]
    states, taken = problem.simulate(command)
    predicted = np.column_stack([history[s.name] - trim.value(s.name) for s in problem.model.states])
    assert np.abs(states - predicted).max() < 1e-8
    logic_actuators = [a.name for a in problem.simulated_actuators() if f"{a.name}_stop" in history.modes]
    assert "aileron_left" in logic_actuators
    for name in logic_actuators:
        groups = {group: history.modes[f"{name}_{group}"][:-1] for group, _ in EXACT.groups}
        written = [EXACT.rule_mode({g: groups[g][k] for g in groups}) for k in range(problem.samples)]
        assert taken[name] == written, name
    summary = run.summary["formulations"]["mld-exact"]
    assert summary["psi_tf_simulated_deg"] == pytest.approx(summary["psi_tf_deg"], abs=1e-6)
    psi = problem.model.state_index("psi")
    assert math.degrees(states[-1, psi]) == pytest.approx(summary["psi_tf_deg"], abs=1e-6)
    checks = summary["checks"]
    assert set(checks["samples_where_successor_differs_from_exact_rule"].values()) == {0}
    assert min(checks["distance_to_switching_surfaces_in_margins"].values()) >= 0.99
    # the modes matter: the faulted aileron rests on both stops, and the optimum turns further than the LP's
    assert {"lower_position", "upper_position"} <= set(taken["aileron_left"])
    lp = transcribe(problem, "constraints")
    lp_optimum = solve(lp, "highspy", SolverOptions(time_limit_s=60))
    assert summary["psi_tf_deg"] < lp_optimum.objective - 0.1


def test_mld_paper_reports_its_departures_from_the_exact_rule_as_they_are(exact_run):
    """Algorithm 1 is not exact: summary.json's Psi(tf) simulated is the CSV's command through the exact rule,
    and the samples it counts are those where the optimizer's modes replayed are not what the rule does."""
    run = runfolder.read_run(exact_run.run_dir)
    problem = run.problem()
    history = run.time_history("mld-paper")
    command = history[f"{problem.control}_cmd"][:-1] - problem.trim_offsets[problem.control]
    states, _ = problem.simulate(command)
    summary = run.summary["formulations"]["mld-paper"]
    psi = problem.model.state_index("psi")
    assert summary["psi_tf_simulated_deg"] == pytest.approx(math.degrees(states[-1, psi]), abs=1e-9)
    # the count from the optimizer's own numbers: its optimum lies on the rule's discontinuities (a surface
    # at its stop to the last bit), where one unit in the last place of the CSV's degrees moves what the rule
    # does (measured on a 3 s reference run: 3 samples from memory, 1 from the CSV)
    result = exact_run.results["mld-paper"]
    replay, _ = problem.simulate(result.control, modes=result.modes, logic=ALGORITHM1)
    counted = summary["checks"]["samples_where_successor_differs_from_exact_rule"]
    assert successor_differences(problem, ALGORITHM1, result.modes, replay, result.control) == counted
    assert set(counted) == set(result.modes)
