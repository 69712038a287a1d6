"""The search strategy: one budget every phase draws from, the MIP starts, the repair of the incumbent."""

import dataclasses

import numpy as np
import pytest
from toy_problems import ManualClock

import flightval.solve
from flightval.budget import Budget, Grant
from flightval.errors import FlightvalError
from flightval.heuristic import AMPLIFICATIONS, POINT_TOLERANCE, restricted, row_violation
from flightval.optimize import solve_formulation
from flightval.options import HEURISTIC_SHARE, SolverOptions
from flightval.pipeline import build_problem
from flightval.scenario import load_scenario
from flightval.search import (
    GUIDE_SHARE,
    LP_START_MARGIN,
    Guide,
    guide_transcription,
    keep_heuristic_incumbent,
    mip_start,
    search,
)
from flightval.solve import POLISH_SHARE, SolveResult
from flightval.transcription import transcribe


def test_a_grant_is_a_share_of_what_is_left_and_never_more():
    clock = ManualClock()
    budget = Budget(10.0, clock)
    clock.now_s += 4.0
    assert budget.grant("half", share=0.5).seconds == 3.0
    assert budget.grant("capped", at_most_s=1.0).seconds == 1.0
    assert budget.left_s() == 6.0 and not budget.exhausted
    clock.now_s += 7.0
    assert budget.grant("late").seconds == 0.0 and budget.left_s() == 0.0 and budget.exhausted
    assert budget.grants == [Grant("half", 3.0, 4.0, 6.0), Grant("capped", 1.0, 4.0, 6.0),
                             Grant("late", 0.0, 11.0, 0.0)]
    assert budget.limit_hit == "time"


def test_a_phase_ends_no_later_than_its_budget_and_records_into_it():
    clock = ManualClock()
    budget = Budget(10.0, clock)
    clock.now_s += 2.0
    part = budget.phase("heuristic", share=0.5)
    clock.now_s += 1.0
    inner = part.phase("guide", at_most_s=100.0)  # asks for more than the part has: gets what it has
    assert inner.left_s() == part.left_s() == 3.0 and budget.left_s() == 7.0
    assert part.elapsed_s() == 3.0 and part.spent_s() == 1.0 and inner.spent_s() == 0.0
    clock.now_s += 3.0
    assert inner.exhausted and part.exhausted and budget.left_s() == 4.0
    assert [g.phase for g in budget.grants] == ["heuristic", "guide"]
    assert budget.grants[1] == Grant("guide", 3.0, 3.0, 3.0)


@pytest.mark.parametrize("limit_s, share, says", [(-1.0, 0.5, "seconds >= 0"), (float("nan"), 0.5, "seconds >= 0"),
                                                  (1.0, 1.5, "share must be in [0, 1]")])
def test_a_bad_budget_or_share_is_refused(limit_s, share, says):
    with pytest.raises(FlightvalError, match=says.replace("[", r"\[").replace("]", r"\]")):
        Budget(limit_s).grant("phase", share=share)


@pytest.fixture
def solves_use_their_whole_limit(monkeypatch):
    """A manual clock that every HiGHS run moves by its full time limit: the slowest solves possible."""
    clock = ManualClock()
    run = flightval.solve.run_highs

    def slow_run(h):
        limit_s = h.getOptions().time_limit - h.getRunTime()  # HiGHS's limit counts over all runs of h
        run(h)
        clock.now_s += limit_s

    monkeypatch.setattr(flightval.solve, "run_highs", slow_run)
    return clock


def test_phases_draw_from_one_budget_and_end_within_it_however_long_each_solve_takes(
        faulted, faulted_lp_optimum, solves_use_their_whole_limit):
    budget = Budget(100.0, solves_use_their_whole_limit)
    found = search(faulted, "mld-exact", SolverOptions(), budget, lp_optimum=faulted_lp_optimum)
    grants = budget.grants
    phases = [g.phase for g in grants]
    # the guide (Algorithm 1 on the faulted restricted to its faulted servo), then the exact logic's own search
    assert phases[:3] == ["heuristic", "guide", "pattern"] and "native search" in phases
    assert "branch and bound" in phases and phases[-1] in ("branch and bound", "polish")
    for g in grants:
        assert g.seconds <= g.left_s and g.elapsed_s + g.seconds <= budget.limit_s, g
    assert budget.limit_hit == "time"
    by_phase = {g.phase: g for g in grants}  # the last grant of each
    assert grants[0].seconds == HEURISTIC_SHARE * grants[0].left_s
    assert grants[1].seconds == GUIDE_SHARE * grants[0].seconds
    assert by_phase["branch and bound"].seconds == pytest.approx(
        (1.0 - POLISH_SHARE) * by_phase["branch and bound"].left_s)
    # every solve took its whole limit, and the limit still holds
    assert budget.elapsed_s() <= budget.limit_s
    assert found.heuristic["time_s"] <= grants[0].seconds
    assert found.solve.has_solution


def test_with_no_time_left_no_solver_runs_and_the_answer_is_a_start_as_it_stands(faulted, faulted_lp_optimum):
    budget = Budget(0.0)
    found = search(faulted, "mld-paper", SolverOptions(), budget, lp_optimum=faulted_lp_optimum)
    assert all(g.seconds == 0.0 for g in budget.grants)
    assert [g.phase for g in budget.grants] == ["heuristic", "guide", "native search", "branch and bound"]
    # no pattern LP, no HiGHS: an amplified LP command whose simulation is a point of the MILP, checked row by row
    assert found.heuristic["patterns_tried"] == 0 and found.heuristic["cold_lp_s"] is None
    assert found.solve.status == "time_limit" and found.solve.message.startswith("no branch and bound")
    assert found.solve.objective == found.heuristic["best_deg"] and found.solve.dual_bound is None
    assert row_violation(found.transcription, found.solve.z) <= POINT_TOLERANCE
    lo, hi = faulted.control_bounds
    command = found.transcription.unpack(found.solve.z)[1]
    assert any(np.array_equal(command, np.clip(a * faulted_lp_optimum[1], lo, hi)) for a in AMPLIFICATIONS)


@pytest.mark.parametrize("formulation, scale", [("mld-paper", 1.0), ("mld-exact", 1.0 - LP_START_MARGIN)])
def test_the_fallback_mip_start_from_the_lp_optimum_is_feasible(faulted, faulted_lp_optimum, formulation, scale):
    tr = transcribe(faulted, formulation)
    z = mip_start(tr, None, faulted_lp_optimum)
    rows = tr.A @ z
    assert np.all(rows >= tr.row_lower - 1e-9) and np.all(rows <= tr.row_upper + 1e-9)
    assert np.all(z >= tr.col_lower - 1e-12) and np.all(z <= tr.col_upper + 1e-12)
    assert np.array_equal(tr.unpack(z)[1], scale * faulted_lp_optimum[1])
    fallback_objective = float(tr.c @ z) + tr.offset
    better = _result(fallback_objective - 1.0)
    assert mip_start(tr, better, faulted_lp_optimum) is better.z
    # a heuristic stopped early may hold a worse point: HiGHS then starts from the LP's
    assert np.array_equal(mip_start(tr, _result(fallback_objective + 1.0), faulted_lp_optimum), z)


def _result(objective, has_solution=True, dual_bound=-10.0):
    z = np.full(3, objective) if has_solution else None
    return SolveResult("highspy", "time_limit", has_solution, z, objective if has_solution else None, dual_bound,
                       0.5 if has_solution else None, 1.0, 7, "Time limit reached", "HiGHS")


def test_the_heuristics_point_replaces_a_lost_or_worse_incumbent_and_only_that():
    heuristic = _result(-4.0)
    better = _result(-5.0)
    assert keep_heuristic_incumbent(better, heuristic) is better
    assert keep_heuristic_incumbent(better, None) is better
    for lost in (_result(None, has_solution=False), _result(-3.0)):
        kept = keep_heuristic_incumbent(lost, heuristic)
        assert kept.has_solution and kept.objective == -4.0 and np.array_equal(kept.z, heuristic.z)
        assert kept.status == "time_limit" and kept.dual_bound == -10.0 and kept.nodes == 7
        assert kept.gap == pytest.approx(6.0 / 4.0)
        assert kept.message == "Time limit reached; heuristic's incumbent"


def test_the_time_limit_holds_from_the_transcription_to_the_polished_answer():
    """Reference, 2 s horizon: mld-exact took 23 s of a 5 s limit (24 s of 8 s) before its phases shared one budget."""
    scenario = load_scenario().with_overrides(final_time_s=2.0, samples=100, time_limit_s=8.0)
    options = dataclasses.replace(scenario.solver, work_limit=None)  # counted in seconds, as it was then
    problem = build_problem(scenario).problem
    lp = solve_formulation(problem, "constraints", options, progress=False)
    result = solve_formulation(problem, "mld-exact", options, lp_result=lp, progress=False)
    assert result.total_time_s <= options.time_limit_s + 3.0
    assert result.heuristic["time_s"] <= HEURISTIC_SHARE * options.time_limit_s
    assert result.limit_hit == "time" and result.work_limit is None
    assert sum(result.clock_stops.values()) >= 1  # and which phases the clock stopped
    # at least the fallback start's heading (the LP's command scaled by 1 - LP_START_MARGIN)
    assert result.psi_tf_deg <= (1.0 - LP_START_MARGIN) * lp.psi_tf_deg + 1e-9
    times = [t for t, _, _ in result.timeline]
    assert times == sorted(times) and times[-1] <= result.total_time_s
    assert result.timeline[-1][-1] == pytest.approx(result.solve.objective, rel=1e-12)


def test_both_backends_run_the_heuristic_and_end_at_least_at_its_point(faulted, faulted_lp_optimum):
    found = {}
    for backend in ("highspy", "casadi"):
        result = search(faulted, "mld-paper", SolverOptions(time_limit_s=30, backend=backend), Budget(30.0),
                        lp_optimum=faulted_lp_optimum)
        assert result.heuristic is not None and result.heuristic["best_deg"] is not None
        assert result.solve.backend == backend and result.solve.has_solution
        assert result.solve.objective <= result.heuristic["best_deg"] + 1e-9
        # HiGHS was started from the heuristic's point, as flightval evaluated it
        assert result.solve.start_objective == pytest.approx(result.heuristic["best_deg"], rel=1e-9)
        found[backend] = result.solve.objective
    assert found["casadi"] == pytest.approx(found["highspy"], rel=1e-6)


def test_a_formulation_given_anothers_points_starts_from_them_without_a_guide_search(faulted, faulted_lp_optimum):
    paper = search(faulted, "mld-paper", SolverOptions(time_limit_s=30), Budget(30.0), lp_optimum=faulted_lp_optimum)
    assert paper.points and paper.heuristic["guide_patterns_tried"] > 0
    budget = Budget(30.0)
    exact = search(faulted, "mld-exact", SolverOptions(time_limit_s=30), budget, lp_optimum=faulted_lp_optimum,
                   guide=Guide(paper.transcription, paper.points))
    assert exact.heuristic["guide"] == "mld-paper" and exact.heuristic["guide_patterns_tried"] == 0
    assert "guide" not in [g.phase for g in budget.grants]
    assert exact.solve.has_solution and exact.heuristic["best_deg"] is not None
    # the exact logic's answer is what the exact rule does with its command
    X, U, _ = exact.transcription.unpack(exact.solve.z)
    assert np.abs(faulted.simulate(U)[0] - X).max() < 1e-6


def test_the_guide_is_the_problem_restricted_to_what_the_lp_saturates(faulted, faulted_lp_optimum):
    paper = transcribe(faulted, "mld-paper")
    guide, logic = guide_transcription(paper, faulted_lp_optimum[0])
    assert logic == ["faulted"] and guide is not paper and guide.stats["logic_actuators"] == ["faulted"]
    only_faulted = transcribe(restricted(faulted, ["faulted"]), "mld-paper")
    # a MILP that is its own guide: Algorithm 1 with big-M with logic on the saturating actuator only
    assert guide_transcription(only_faulted, faulted_lp_optimum[0])[0] is only_faulted
