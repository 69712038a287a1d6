"""Optimal control with saturating actuators: Algorithm 1 on small instances, the reference LP, the CLI."""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from toy_problems import DEG, WN, ZETA, toy_problem

from flightval.actuator_logic import Limits, exact_successor, simulate
from flightval.errors import FlightvalError
from flightval.logics.algorithm1 import ALGORITHM1, mode_condition_violation, mode_successor
from flightval.options import SolverOptions
from flightval.pipeline import build_problem
from flightval.scenario import load_scenario
from flightval.solve import solve
from flightval.transcription import transcribe


def _solve(problem, formulation, **kwargs):
    tr = transcribe(problem, formulation, **kwargs)
    result = solve(tr, "highspy", SolverOptions(time_limit_s=60, mip_gap=1e-9))
    assert result.status == "optimal", result.message
    return tr, result


def test_mld_beats_constraints_when_one_actuator_is_faulted(faulted):
    tr_lp, lp = _solve(faulted, "constraints")
    tr_mld, mld = _solve(faulted, "mld-paper")
    X_lp, _, _ = tr_lp.unpack(lp.z)
    X, U, modes = tr_mld.unpack(mld.z)
    # LP: same command, same dynamics, so the healthy servo is held to the faulted one's +-2 deg
    assert np.abs(X_lp[:, 2]).max() <= 2 * DEG + 1e-9
    assert np.allclose(X_lp[:, 0], X_lp[:, 2])
    # MILP: the faulted servo sits at its stop while the healthy one goes far beyond
    assert np.abs(X[:, 0]).max() <= 2 * DEG + 1e-9
    assert X[:, 2].max() > 5 * DEG
    assert -mld.objective > -lp.objective * 1.2  # maximizing y: objective is -y in deg
    assert "upper_position" in modes["faulted"]["mode"]


def test_every_big_m_is_valid_scaling_it_by_ten_keeps_the_optimum(faulted):
    _, base = _solve(faulted, "mld-paper")
    _, scaled = _solve(faulted, "mld-paper", m_scale=10.0)
    _, per_sample = _solve(faulted, "mld-paper", per_sample_bounds=True)
    assert scaled.objective == pytest.approx(base.objective, rel=1e-6)
    assert per_sample.objective == pytest.approx(base.objective, rel=1e-6)


@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_every_tightening_keeps_the_optimum(faulted, formulation):
    _, base = _solve(faulted, formulation)
    for options in ({"per_sample_bounds": True}, {"valid_inequalities": True},
                    {"per_sample_bounds": True, "valid_inequalities": True}, {"m_scale": 10.0},
                    {"encoding": "hull"}, {"encoding": "hull", "hull_dynamics": True, "per_sample_bounds": False},
                    {"encoding": "hull", "hull_dynamics": True, "valid_inequalities": True}):
        tr, tight = _solve(faulted, formulation, **options)
        assert tight.objective == pytest.approx(base.objective, rel=1e-6), options
        if options.get("valid_inequalities"):
            assert tr.stats["valid_inequality_rows"] == 2 * 2 * faulted.samples


def test_each_mode_of_algorithm_1_holds_its_condition_and_successor():
    problem = toy_problem([("servo", 10 * DEG)], samples=60, block=1)
    tr = transcribe(problem, "mld-paper")
    # a fixed command: full up for 0.6 s, then full down: slews, stops, leaves the stop, slews, stops
    command = np.where(np.arange(60) < 30, 1.0, -1.0)
    tr.col_lower[tr.u_index] = tr.col_upper[tr.u_index] = command
    result = solve(tr, "highspy", SolverOptions(time_limit_s=60))
    assert result.has_solution
    X, U, modes = tr.unpack(result.z)
    model, (a,) = problem.model, problem.simulated_actuators()
    seen = set()
    for k, mode in enumerate(modes["servo"]["mode"]):
        pred = model.A @ X[k] + model.B @ U[k:k + 1]
        p_pred, v_pred = pred[a.position_index], pred[a.rate_index]
        assert mode_condition_violation(mode, p_pred, v_pred, a.limits) < 1e-7, (k, mode)
        assert (X[k + 1, a.position_index], X[k + 1, a.rate_index]) == pytest.approx(
            mode_successor(mode, p_pred, v_pred, a.limits), abs=1e-7)
        seen.add(mode)
    assert {"upper_rate", "upper_position", "lower_rate", "lower_position"} <= seen
    # the MILP's modes replayed through the model reproduce its trajectory
    replay, _ = simulate(model.A, model.B, X[0], problem.input_sequence(U), [a], modes=modes, logic=ALGORITHM1)
    assert np.abs(replay - X).max() < 1e-7


def test_algorithm_1_is_not_well_posed_at_a_stop():
    """At the upper stop with the command pushing, 'free' and 'upper_position' are both feasible."""
    limits = Limits(-0.1, 0.1, -0.7, 0.7)
    p, v, dt = 0.1, 0.0, 0.02
    p_pred, v_pred = p + dt * v, v + dt * (WN**2 * (0.11 - p) - 2 * ZETA * WN * v)
    free = mode_successor("free", p_pred, v_pred, limits)
    stop = mode_successor("upper_position", p_pred, v_pred, limits)
    assert mode_condition_violation("upper_position", p_pred, v_pred, limits) == 0.0
    assert limits.position_min <= free[0] <= limits.position_max and free[1] <= limits.rate_max
    assert free != stop  # two successors: v+ = 0.32 rad/s (free) or 0 (stop)
    assert exact_successor(p_pred, v_pred, limits)[:2] == stop


@pytest.fixture(scope="module")
def reference_problem():
    return build_problem(load_scenario()).problem


def test_reference_constraints_lp(reference_problem):
    tr = transcribe(reference_problem, "constraints")
    result = solve(tr, "highspy", SolverOptions())
    assert result.status == "optimal"
    X, U, _ = tr.unpack(result.z)
    model = reference_problem.model
    for a in reference_problem.simulated_actuators():
        assert np.all(X[:, a.position_index] >= a.limits.position_min - 1e-9)
        assert np.all(X[:, a.position_index] <= a.limits.position_max + 1e-9)
        assert np.all(np.abs(X[:, a.rate_index]) <= a.limits.rate_max + 1e-9)
    left, right = X[:, model.state_index("aileron_left_position")], X[:, model.state_index("aileron_right_position")]
    assert np.abs(right).max() <= 2 * DEG + 1e-9 and np.allclose(left, right, atol=1e-9)
    for state in ("phi", "p", "r"):
        assert abs(X[-1, model.state_index(state)]) < 1e-6
    psi = math.degrees(X[-1, model.state_index("psi")])
    assert -30.0 < psi < -5.0  # a turn, limited by the faulted aileron
    # the same command through the exact actuator rule: the LP never saturates, so nothing changes
    sim, _ = simulate(model.A, model.B, X[0], reference_problem.input_sequence(U),
                      reference_problem.simulated_actuators())
    assert np.abs(sim - X).max() < 1e-6


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "flightval", *args], capture_output=True, text=True,
                          timeout=600, cwd=cwd)


@pytest.mark.slow
def test_optimize_reference_end_to_end(tmp_path):
    result = _cli("optimize", "--work-limit", "20000", "--out", str(tmp_path), "--json", "--quiet")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    lp, mld = data["constraints"], data["mld-paper"]
    assert lp["status"] == "optimal" and lp["gap"] is None
    # the MLD command turns more than three times as far as the LP's (-12.48 deg) with the jammed aileron
    assert mld["psi_tf_deg"] < 3.0 * lp["psi_tf_deg"]
    # the search of a 10 s horizon does not end by itself within 20000 work units: a limit stopped it and the
    # JSON says which (the work limit, or a pattern LP's 10 s safety cap on a slow machine)
    assert mld["work_limit"] == 20000 and mld["limit_hit"] is not None and lp["limit_hit"] is None
    # the phases a clock stopped are named exactly when the clock stopped any
    assert (mld["limit_hit"] == "time") == bool(mld["clock_stops"]) and lp["clock_stops"] == {}
    # Algorithm 1's relaxation is weak: its root LP bounds psi(tf) far below the incumbent, and the gap
    # is HiGHS's |incumbent - bound| / |incumbent|
    assert mld["status"] == "work_limit"
    assert mld["dual_bound_deg"] < mld["psi_tf_deg"] - 10.0
    assert mld["gap"] == pytest.approx((mld["psi_tf_deg"] - mld["dual_bound_deg"]) / abs(mld["psi_tf_deg"]), rel=1e-6)
    run = tmp_path / next(p.name for p in tmp_path.iterdir())
    for name in ("scenario.toml", "trim.json", "linear_model.npz", "summary.json", "constraints.csv",
                 "mld-paper.csv", "optimal_attitude.png", "optimal_actuators.pdf"):
        assert (run / name).is_file(), name
    summary = json.loads((run / "summary.json").read_text())
    checks = summary["formulations"]["mld-paper"]["checks"]
    assert checks["mode_replay_max_deviation"] < 1e-6
    left, right = checks["aileron_left_position_range_deg"], checks["aileron_right_position_range_deg"]
    assert max(abs(v) for v in left) <= 2.0 + 1e-7
    assert max(abs(v) for v in right) > 2.5  # asymmetric use of the two ailerons
    assert summary["versions"]["highspy"] and summary["formulations"]["constraints"]["solver"]["status"] == "optimal"
    header = (run / "mld-paper.csv").read_text().splitlines()[0].split(",")
    # the paper's answer, checked by the exact rule: the heading it predicts is what the actuator does
    assert abs(mld["psi_tf_simulated_deg"] - mld["psi_tf_deg"]) < 0.05 * abs(mld["psi_tf_deg"])
    assert header[:2] == ["time_s", "roll_angle_cmd_deg"] and "aileron_left_position_deg" in header


def _write(tmp_path, text):
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


@pytest.fixture
def earlier_run(tmp_path):
    runs = tmp_path / "runs"
    runs.mkdir()
    earlier = runs / "20000101-000000-optimize"
    earlier.mkdir()
    (earlier / "summary.json").write_text('{"kept": true}')
    return runs, earlier


def _assert_untouched(runs, earlier):
    assert (earlier / "summary.json").read_text() == '{"kept": true}'
    assert sorted(p.name for p in earlier.iterdir()) == ["summary.json"]


@pytest.mark.parametrize("edit, says", [
    (('samples = 500', 'samples = 505'), "must be a multiple"),
    (('mip_gap = ', 'mip_gapp = '), "unknown key"),
    (('position_limit_deg = [-2.0, 2.0]', 'position_limit_deg = [2.0, -2.0]'), "above upper limit"),
])
def test_bad_scenario_is_one_line_and_leaves_runs_alone(tmp_path, earlier_run, edit, says):
    runs, earlier = earlier_run
    text = load_scenario().to_toml()
    assert edit[0] in text
    path = _write(tmp_path, text.replace(edit[0], edit[1], 1))
    result = _cli("optimize", "--scenario", str(path), "--out", str(runs))
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0] and "Traceback" not in result.stderr
    _assert_untouched(runs, earlier)


def test_negative_time_limit_is_refused(earlier_run):
    runs, earlier = earlier_run
    result = _cli("optimize", "--time-limit", "-5", "--out", str(runs))
    assert result.returncode != 0 and "time_limit_s must be positive" in result.stderr
    _assert_untouched(runs, earlier)


def test_infeasible_scenario_says_so(tmp_path, earlier_run):
    runs, earlier = earlier_run
    text = load_scenario().with_overrides(final_time_s=0.2, samples=10, binary_block_samples=5).to_toml()
    text = text.replace("phi_deg = 0.0", "phi_deg = 60.0")  # 60 deg of bank in 0.2 s
    result = _cli("optimize", "--scenario", str(_write(tmp_path, text)), "--formulation", "constraints",
                  "--out", str(runs), "--quiet")
    assert result.returncode != 0
    assert "infeasible" in result.stderr and "Traceback" not in result.stderr
    _assert_untouched(runs, earlier)


def test_casadi_with_no_time_for_branch_and_bound_answers_with_the_heuristics_point(earlier_run, tmp_path):
    """A limit the transcription alone uses up: no HiGHS run, the answer is the heuristic's point, whichever backend."""
    runs, earlier = earlier_run
    result = _cli("optimize", "--formulation", "mld", "--solver", "casadi", "--time-limit", "0.001",
                  "--out", str(tmp_path), "--quiet", "--no-validate", "--json")
    assert result.returncode == 0, result.stderr
    printed = json.loads(result.stdout)
    assert printed["interrupted"] is False
    summary = json.loads((Path(printed["run_dir"]) / "summary.json").read_text())["formulations"]["mld-paper"]
    # the heuristic had no time for a pattern LP: its point is the LP's command as it stands, checked by simulation
    assert summary["heuristic"]["patterns_tried"] == 0
    assert summary["status"] == "time_limit" and summary["objective_deg"] == summary["heuristic"]["best_deg"]
    assert summary["solver"]["message"].startswith("no branch and bound: 0.0 s left")
    assert summary["dual_bound_deg"] is None  # no bound was computed, and none is made up
    assert printed["mld-paper"]["psi_tf_simulated_deg"] == pytest.approx(printed["mld-paper"]["psi_tf_deg"], abs=1e-9)
    _assert_untouched(runs, earlier)


@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_hull_relaxation_is_at_least_as_tight_as_big_m(faulted, formulation):
    """The hull of a disjunction lies inside every big-M relaxation of it; the basic step tightens it further."""
    def relaxed(**options):
        tr = transcribe(faulted, formulation, per_sample_bounds=True, **options)
        result = solve(dataclasses.replace(tr, integer=np.zeros_like(tr.integer)), "highspy", SolverOptions(60))
        assert result.status == "optimal"
        return result.objective  # maximizing: the objective is -y, so a larger value is a tighter bound

    big_m, hull, hull_dynamics = relaxed(), relaxed(encoding="hull"), relaxed(encoding="hull", hull_dynamics=True)
    _, integral = _solve(faulted, formulation)
    assert big_m - 1e-6 <= hull <= hull_dynamics + 1e-6 <= integral.objective + 2e-6
    assert hull_dynamics > big_m + 1e-3  # strictly tighter here, or the encoding would be pointless


def test_hull_mip_start_from_a_solution_is_feasible(faulted):
    """mip_start fills every disaggregated copy: the point satisfies all rows of the hull encoding."""
    tr_m, solved = _solve(faulted, "mld-paper")
    X, U, modes = tr_m.unpack(solved.z)
    tr = transcribe(faulted, "mld-paper", encoding="hull", hull_dynamics=True)
    L = faulted.block_samples
    z = tr.mip_start(X, U, {n: {g: m[::L] for g, m in gs.items()} for n, gs in modes.items()})
    assert tr.stats["hull_copies"] > 0 and len(z) == tr.A.shape[1]
    rows = tr.A @ z
    assert np.all(rows >= tr.row_lower - 1e-7) and np.all(rows <= tr.row_upper + 1e-7)
    assert np.all(z >= tr.col_lower - 1e-9) and np.all(z <= tr.col_upper + 1e-9)


def test_unknown_encoding_is_refused(faulted):
    with pytest.raises(FlightvalError, match="unknown encoding 'sos1'"):
        transcribe(faulted, "mld-paper", encoding="sos1")


def test_scenario_encoding_reaches_the_transcription(tmp_path):
    """The scenario's solver.encoding is what optimize transcribes with, and what the run records."""
    from flightval.optimize import run_optimize

    assert load_scenario("fault-logic-only").solver.encoding == "big-m"
    scenario = load_scenario("fault-logic-only").with_overrides(final_time_s=1.0, samples=50, time_limit_s=20.0,
                                                                encoding="hull")
    run = run_optimize(scenario, ["constraints", "mld"], out=str(tmp_path), progress=False)
    mld = run.results["mld-paper"]
    assert mld.transcription.stats["encoding"] == "hull" and mld.transcription.stats["hull_copies"] > 0, mld.solve
    assert mld.states is not None, (mld.solve, run.errors)
    assert mld.psi_tf_deg <= run.results["constraints"].psi_tf_deg + 1e-6
    summary = json.loads((run.run_dir / "summary.json").read_text())
    assert summary["scenario"]["solver"]["encoding"] == "hull"
    assert summary["formulations"]["mld-paper"]["size"]["encoding"] == "hull"


def test_one_process_may_solve_with_different_thread_counts(faulted):
    """HiGHS fixes its thread count at its first run in a process; a later count must still solve."""
    tr = transcribe(faulted, "constraints")
    results = [solve(tr, "highspy", SolverOptions(time_limit_s=30, threads=threads)) for threads in (1, 2, 1)]
    assert [r.status for r in results] == ["optimal"] * 3
    assert results[1].objective == pytest.approx(results[0].objective, rel=1e-9)
