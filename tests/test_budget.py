"""A budget counted in work: shares of the work left, the clock as a cap, and which limit stopped a phase."""

import dataclasses
import math
import random
import types

import numpy as np
import pytest
from toy_problems import ManualClock

import flightval.solve
from flightval.budget import MINIMUM_SOLVE_WORK, Budget, Grant
from flightval.errors import FlightvalError
from flightval.heuristic import PATTERN_TIME_LIMIT_S, WARM_CAP_COLD_LPS, WARM_ITERATION_LIMIT
from flightval.options import SolverOptions
from flightval.search import search


def test_counted_in_work_a_phase_gets_a_share_of_the_work_and_all_that_is_left_of_the_clock():
    clock = ManualClock(50.0)
    budget = Budget(100.0, clock, work_limit=10_000)
    clock.now_s += 30.0
    allowance = budget.grant("heuristic", share=0.5)
    # the share is of the work: the clock is only the safety cap, all of what is left of it, or a solve's own
    assert allowance.seconds == 70.0 and allowance.work == 5000
    assert budget.grant("pattern", share=0.5, at_most_s=1.0).seconds == 1.0
    part = budget.phase("heuristic", share=0.5)
    assert part.work_left() == 5000 and part.left_s() == 70.0
    part.charge(4000)
    assert part.work_left() == 1000 and budget.work_left() == 6000 and budget.work_spent() == 4000
    assert part.grant("pattern", at_most_work=300).work == 300
    part.charge(950)
    assert part.exhausted and budget.limit_hit == "work" and not budget.exhausted
    assert budget.grants[-1] == Grant("pattern", 70.0, 30.0, 70.0, 300, 4000, 1000)
    assert [g.phase for g in budget.grants] == ["heuristic", "pattern", "heuristic", "pattern"]


def test_the_clock_cap_is_recorded_as_what_stopped_a_budget_counted_in_work():
    clock = ManualClock()
    budget = Budget(10.0, clock, work_limit=10_000)
    assert budget.limit_hit is None and not budget.exhausted
    clock.now_s += 10.0
    assert budget.exhausted and budget.limit_hit == "time"
    # the clock wins over work in the record: that answer is not reproducible
    budget.charge(10_000, stopped_by="work")
    assert budget.limit_hit == "time"


def test_clock_stops_name_the_phase_the_clock_stopped_by_the_part_it_was_drawn_from_and_count_them():
    clock = ManualClock()
    budget = Budget(10.0, clock, work_limit=10_000)
    native = budget.phase("native search")
    native.charge(300, stopped_by="time", phase="pattern")
    native.charge(300, stopped_by="time", phase="pattern")
    native.charge(300, stopped_by="work", phase="pattern")  # a work limit is reproducible: no clock stop
    budget.charge(50, stopped_by="time", phase="branch and bound root")
    assert budget.clock_stops == {"native search: pattern": 2, "branch and bound root": 1}
    clock.now_s += 10.0
    # a search loop asks whether its part is exhausted again and again: one stop per part that ran out
    assert native.exhausted and native.exhausted and budget.exhausted
    assert native.clock_stops == {"native search: pattern": 2, "branch and bound root": 1,
                                  "native search: no time left": 1, "no time left": 1}
    assert budget.limit_hit == "time" and budget.work_spent() == 950


def test_without_a_clock_stop_clock_stops_is_empty_even_where_work_stopped_phases():
    budget = Budget(10.0, ManualClock(), work_limit=1_000)
    budget.charge(1_000, stopped_by="work", phase="pattern")
    assert budget.exhausted and budget.limit_hit == "work" and budget.clock_stops == {}


def test_a_budget_in_seconds_passes_a_work_cap_through_and_never_runs_out_of_work():
    budget = Budget(10.0, work_limit=None)
    assert not budget.in_work and budget.work_left() == math.inf
    assert budget.grant("pattern", at_most_work=3000).work == 3000 and budget.grant("lp").work is None
    budget.charge(10**9)
    assert not budget.exhausted and budget.limit_hit is None


@pytest.mark.parametrize("work_limit", [-1, 2.5, "many"])
def test_a_bad_work_limit_is_refused(work_limit):
    with pytest.raises(FlightvalError, match="whole number of work units"):
        Budget(10.0, work_limit=work_limit)


class LoadedClock:
    """A clock on a machine whose load changes all the time: every reading jumps ahead by 0 to 2 s."""

    def __init__(self, seed: int):
        self.now_s, self.random = 0.0, random.Random(seed)

    def __call__(self):
        self.now_s += 2.0 * self.random.random()
        return self.now_s


@pytest.mark.parametrize("formulation, backend", [("mld-paper", "highspy"), ("mld-exact", "highspy"),
                                                  ("mld-exact", "casadi")])
def test_counted_in_work_the_answer_is_the_same_whatever_the_clock_does(faulted, faulted_lp_optimum, formulation,
                                                                         backend, monkeypatch):
    options = SolverOptions(backend=backend, work_limit=20_000)
    found = []
    for clock in (LoadedClock(1), LoadedClock(2)):
        # the budget's clock and every solve's own timing (what estimates HiGHS's setup) jump about
        monkeypatch.setattr(flightval.solve, "time", types.SimpleNamespace(perf_counter=clock))
        budget = Budget(1e6, clock, work_limit=options.work_limit)
        found.append((search(faulted, formulation, options, budget, lp_optimum=faulted_lp_optimum), budget))
    monkeypatch.undo()
    budget = Budget(1e6, work_limit=options.work_limit)
    found.append((search(faulted, formulation, options, budget, lp_optimum=faulted_lp_optimum), budget))
    (first, first_budget), *others = found
    assert first.solve.has_solution and first_budget.limit_hit == "work"
    assert 0 < first_budget.work_spent() <= options.work_limit + 10_000  # a solve may overdraw by its last step
    for result, budget in others:
        assert np.array_equal(result.solve.z, first.solve.z)
        assert result.solve.objective == first.solve.objective and result.solve.status == first.solve.status
        assert budget.work_spent() == first_budget.work_spent()
        assert [g.work for g in budget.grants] == [g.work for g in first_budget.grants]
        assert [entry[1:] for entry in result.timeline] == [entry[1:] for entry in first.timeline]


class JumpingClock:
    """A clock that moves ``step_s`` ahead at every reading (a machine so loaded that every look at it costs time)."""

    def __init__(self, step_s: float):
        self.now_s, self.step_s = 0.0, step_s

    def __call__(self):
        self.now_s += self.step_s
        return self.now_s


def test_where_the_safety_cap_bites_clock_stops_names_the_phases_it_stopped(faulted, faulted_lp_optimum, monkeypatch):
    clock = JumpingClock(0.5)
    monkeypatch.setattr(flightval.solve, "time", types.SimpleNamespace(perf_counter=clock))
    budget = Budget(5.0, clock, work_limit=1_000_000)  # work enough for everything: only the clock can stop it
    result = search(faulted, "mld-paper", SolverOptions(work_limit=1_000_000), budget, lp_optimum=faulted_lp_optimum)
    assert budget.limit_hit == "time" and result.solve.has_solution
    # the heuristic's parts ran out of time, and branch and bound, with nothing left, was not started
    assert budget.clock_stops["guide: no time left"] == 1 and budget.clock_stops["native search: no time left"] == 1
    assert budget.clock_stops["branch and bound (not started)"] == 1


def _search(faulted, faulted_lp_optimum, work_limit):
    budget = Budget(1e6, work_limit=work_limit)
    options = SolverOptions(work_limit=work_limit)
    return search(faulted, "mld-paper", options, budget, lp_optimum=faulted_lp_optimum), budget


@pytest.mark.parametrize("work_limit", [0, MINIMUM_SOLVE_WORK - 1])
def test_too_little_work_starts_no_solver_and_says_so(faulted, faulted_lp_optimum, work_limit):
    result, budget = _search(faulted, faulted_lp_optimum, work_limit)
    # no pattern LP, no HiGHS: the point is an amplified LP command's simulation, checked row by row
    assert result.heuristic["patterns_tried"] == 0 and budget.work_spent() == 0
    assert result.solve.status == "work_limit" and budget.limit_hit == "work" and result.solve.has_solution


def test_more_work_never_ends_worse(faulted, faulted_lp_optimum):
    values = [_search(faulted, faulted_lp_optimum, work_limit)[0].solve.objective for work_limit in (0, 5_000, 50_000)]
    assert values[0] >= values[1] >= values[2]
    assert values[2] < values[0] - 1e-3  # and the work was worth something


@pytest.mark.parametrize("work_limit", [20_000, None])
def test_counted_in_work_a_pattern_lps_clock_cap_scales_with_the_cold_lps_time(faulted, faulted_lp_optimum,
                                                                              work_limit, monkeypatch):
    # a fixed per-pattern clock cut, on a loaded machine, LPs that end by themselves when idle
    calls = {}  # per pattern search (its FixedBinaryLP): (cap, result) of each of its LPs
    solve_lp = flightval.solve.FixedBinaryLP.solve

    def recorded(lp, binaries, time_limit_s, iteration_limit=None, cutoff=None):
        result = solve_lp(lp, binaries, time_limit_s, iteration_limit, cutoff)
        calls.setdefault(lp, []).append((time_limit_s, result))  # the key keeps lp alive: no id reused
        return result

    monkeypatch.setattr(flightval.solve.FixedBinaryLP, "solve", recorded)
    budget = Budget(1e6, work_limit=work_limit)
    search(faulted, "mld-paper", SolverOptions(work_limit=work_limit), budget, lp_optimum=faulted_lp_optimum)
    assert sum(len(lps) for lps in calls.values()) > 3
    for (cold_cap_s, cold), *warm in calls.values():
        if work_limit is None:  # counted in seconds, every pattern LP has the same fixed cap
            expected_s = [PATTERN_TIME_LIMIT_S] * (len(warm) + 1)
        else:  # the cold LP all that is left of the budget's clock, a warm one ten cold LPs (at least 10 s)
            warm_cap_s = max(PATTERN_TIME_LIMIT_S, WARM_CAP_COLD_LPS * cold.solve_time_s)
            expected_s = [budget.limit_s] + [warm_cap_s] * len(warm)
        assert [cold_cap_s] + [cap_s for cap_s, _ in warm] == pytest.approx(expected_s, rel=1e-3)


def test_a_pattern_lp_stalled_at_its_cap_costs_the_same_wherever_the_cap_fell_and_is_solved_by_interior_point(
        faulted, faulted_lp_optimum, monkeypatch):
    solve_lp = flightval.solve.FixedBinaryLP.solve

    def run(stalled_call=None, iterations_before_the_cap=0):
        calls = []

        def stalls(lp, binaries, time_limit_s, iteration_limit=None, cutoff=None, interior_point=False):
            result = solve_lp(lp, binaries, time_limit_s, iteration_limit, cutoff, interior_point)
            calls.append((iteration_limit, interior_point, result))
            if len(calls) - 1 != stalled_call:
                return result
            # the dual simplex lost its way: the clock cap stopped it after some iterations
            return dataclasses.replace(result, status="time_limit", has_solution=False, z=None, objective=None,
                                       solve_time_s=1e4, work=iterations_before_the_cap)

        monkeypatch.setattr(flightval.solve.FixedBinaryLP, "solve", stalls)
        budget = Budget(1e6, work_limit=20_000)
        result = search(faulted, "mld-paper", SolverOptions(work_limit=20_000), budget, lp_optimum=faulted_lp_optimum)
        return result, budget, calls

    plain, _, plain_calls = run()
    assert plain.heuristic["pattern_lps_stalled"] == 0 and not any(ipm for _, ipm, _ in plain_calls)
    warm = [i for i, (limit, _, _) in enumerate(plain_calls) if limit == WARM_ITERATION_LIMIT]
    # an infeasible pattern and a feasible one: interior point, from no basis, gives the dual simplex's verdict
    for stalled_call in (warm[0], next(i for i in warm if plain_calls[i][2].status == "optimal")):
        (first, first_budget, first_calls), (other, other_budget, _) = (run(stalled_call, done) for done in (17, 230))
        assert first.heuristic["pattern_lps_stalled"] == other.heuristic["pattern_lps_stalled"] == 1
        assert [ipm for _, ipm, _ in first_calls] == [i == stalled_call + 1 for i in range(len(first_calls))]
        alone, again = plain_calls[stalled_call][2], first_calls[stalled_call + 1][2]
        assert again.status == alone.status and again.has_solution == alone.has_solution
        assert (again.objective is None) == (alone.objective is None)
        assert (again.objective or 0.0) == pytest.approx(alone.objective or 0.0, rel=1e-7, abs=1e-9)
        assert first_budget.clock_stops == other_budget.clock_stops == {}  # not the clock's decision
        assert [g.work for g in first_budget.grants] == [g.work for g in other_budget.grants]
        assert first_budget.work_spent() == other_budget.work_spent()
        assert np.array_equal(first.solve.z, other.solve.z)
