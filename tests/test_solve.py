"""Solving on toy problems: warm fixed-binary LPs against cold solves, the polish, CasADi against highspy."""

import dataclasses

import numpy as np
import pytest
from toy_problems import DEG, toy_problem

from flightval.budget import Budget
from flightval.heuristic import simulated_block_modes, solution_block_modes
from flightval.options import SolverOptions
from flightval.solve import (
    FEASIBILITY_TOLERANCE,
    POLISH_SHARE,
    ROOT_CALLBACK_WORK,
    FixedBinaryLP,
    _RootLimit,
    parse_highs_log,
    polish,
    solve,
    write_highs_start,
)
from flightval.transcription import transcribe

OPTIONS = SolverOptions(time_limit_s=60, mip_gap=1e-9)


def _row_violation(tr, z):
    rows = tr.A @ z
    return max(np.max(tr.row_lower - rows), np.max(rows - tr.row_upper), 0.0)


def _cold(fixed):
    """The same fixed problem as an LP from scratch (no binaries left)."""
    return solve(dataclasses.replace(fixed, integer=np.zeros_like(fixed.integer)), "highspy",
                 SolverOptions(time_limit_s=60, threads=2))


@pytest.mark.parametrize("warm", [True, False])
def test_fixed_binary_lp_warm_or_not_is_a_cold_solve_of_each_assignment_in_turn(faulted, warm):
    """Warm, each solve after the first starts from the last basis (dual simplex); not warm (refinement's), each
    is interior point from no basis, the first solve's method: the same verdicts and optima either way."""
    tr = transcribe(faulted, "mld-paper")
    lp_tr = transcribe(faulted, "constraints")
    lp_control = lp_tr.unpack(solve(lp_tr, "highspy", OPTIONS).z)[1]
    optimum = solve(tr, "highspy", OPTIONS)
    simulated = simulated_block_modes(tr, lp_control, "complement")
    free = {name: {"mode": ["free"] * faulted.blocks} for name in simulated}
    infeasible = simulated_block_modes(tr, lp_control, "complement")
    # at the start the faulted servo is at zero deflection, not at its lower stop
    infeasible["faulted"]["mode"][0] = "lower_position"
    patterns = [simulated, free, infeasible, solution_block_modes(tr, optimum.z), simulated]
    lp = FixedBinaryLP(tr, SolverOptions(time_limit_s=60, threads=1), warm=warm)
    found, expected, by_simplex = [], [], []
    for pattern in patterns:
        fixed = tr.fixed_modes(pattern)
        found.append(lp.solve(fixed.col_lower[tr.integer], 60.0))
        by_simplex.append(lp.highs.getInfo().simplex_iteration_count > 0)
        # the cold solve runs with another thread count in between: the warm model must not mind
        expected.append(_cold(fixed))
    # the first solve has no basis to start from; a warm one after it starts from the last optimal basis
    assert by_simplex == [False] + [warm] * (len(patterns) - 1)
    assert [r.status for r in found] == [r.status for r in expected] == [
        "optimal", "optimal", "infeasible", "optimal", "optimal"]
    feasible = [0, 1, 3, 4]
    assert [found[i].objective for i in feasible] == pytest.approx([expected[i].objective for i in feasible],
                                                                   rel=1e-9)
    assert found[3].objective == pytest.approx(optimum.objective, rel=1e-9)
    assert found[4].objective == pytest.approx(found[0].objective, rel=1e-12)


@pytest.fixture(scope="module")
def exact_optimum(faulted):
    tr = transcribe(faulted, "mld-exact")
    result = solve(tr, "highspy", OPTIONS)
    assert result.status == "optimal"
    return tr, result


def _nudged(tr, result, by=0.9 * FEASIBILITY_TOLERANCE):
    """The point with every binary moved ``by`` towards the other value: still integral to HiGHS."""
    z = result.z.copy()
    z[tr.integer] = np.where(z[tr.integer] > 0.5, 1.0 - by, by)
    return dataclasses.replace(result, z=z)


def test_polish_gives_integral_binaries_and_a_point_that_holds_every_row(exact_optimum):
    tr, optimum = exact_optimum
    nudged = _nudged(tr, optimum)
    assert _row_violation(tr, nudged.z) > FEASIBILITY_TOLERANCE  # a big M times a tolerance-sized binary
    polished = polish(tr, "highspy", OPTIONS, nudged)
    binaries = polished.z[tr.integer]
    assert np.array_equal(binaries, np.round(binaries))
    assert np.array_equal(binaries, np.round(optimum.z[tr.integer]))
    assert _row_violation(tr, polished.z) <= FEASIBILITY_TOLERANCE
    assert np.all(polished.z >= tr.col_lower - FEASIBILITY_TOLERANCE)
    assert np.all(polished.z <= tr.col_upper + FEASIBILITY_TOLERANCE)
    assert polished.objective == pytest.approx(optimum.objective, rel=1e-9)
    assert polished.message.endswith("polished with the binaries fixed")


def test_a_polish_without_time_keeps_the_mip_point(exact_optimum):
    tr, optimum = exact_optimum
    nudged = _nudged(tr, optimum)
    unfinished = polish(tr, "highspy", dataclasses.replace(OPTIONS, time_limit_s=0.0), nudged)
    assert np.array_equal(unfinished.z, nudged.z) and unfinished.objective == nudged.objective


def test_casadi_solves_the_milp_to_the_optimum_highspy_finds(faulted):
    tr = transcribe(faulted, "mld-paper")
    by_highspy, by_casadi = solve(tr, "highspy", OPTIONS), solve(tr, "casadi", OPTIONS)
    assert by_casadi.backend == "casadi" and by_casadi.status == "optimal" and by_casadi.has_solution
    assert by_casadi.objective == pytest.approx(by_highspy.objective, rel=1e-6)
    assert by_casadi.gap <= 1e-6
    binaries = by_casadi.z[tr.integer]
    assert np.array_equal(binaries, np.round(binaries))
    assert _row_violation(tr, by_casadi.z) <= FEASIBILITY_TOLERANCE


def test_each_warm_solve_gets_its_own_time_limit(faulted):
    """HiGHS counts a model's time limit over all its runs; each re-solve must still get the limit it asks for."""
    tr = transcribe(faulted, "mld-paper")
    warm = FixedBinaryLP(tr, SolverOptions(time_limit_s=60))
    stop = {"faulted": {"mode": ["free", "upper_position", "upper_position", "free"]},
            "healthy": {"mode": ["free"] * 4}}
    assignments = [np.zeros(int(tr.integer.sum())), tr.fixed_modes(stop).col_lower[tr.integer]]
    # what HiGHS is given, not how long a solve took (a loaded machine once made a 0.05 s limit bite): each solve's
    # limit is the model's run time so far plus its own, which a limit counted from the model's first run is not
    limit_s, statuses = 60.0, []
    for k in range(6):
        before = warm.highs.getRunTime()
        statuses.append(warm.solve(assignments[k % 2], limit_s).status)
        after = warm.highs.getRunTime()
        given = warm.highs.getOptions().time_limit
        assert before + limit_s <= given <= after + limit_s
    assert after > 0.0 and statuses == ["optimal"] * 6


def test_a_cutoff_ends_the_warm_solves_whose_optimum_lies_above_it_and_leaves_the_model_as_it_was(faulted):
    # two assignments' optima solved without a cutoff, then warm with one just below each optimum (the solve
    # stops, no point) and just above it (the same optimum, from the basis the cut-off solve did not keep)
    tr = transcribe(faulted, "mld-paper")
    lp_tr = transcribe(faulted, "constraints")
    simulated = simulated_block_modes(tr, lp_tr.unpack(solve(lp_tr, "highspy", OPTIONS).z)[1], "complement")
    free = {name: {"mode": ["free"] * faulted.blocks} for name in simulated}
    cold, *assignments = [tr.fixed_modes(pattern).col_lower[tr.integer]
                          for pattern in (simulated, free, solution_block_modes(tr, solve(tr, "highspy", OPTIONS).z))]
    plain = FixedBinaryLP(tr, SolverOptions(time_limit_s=60, threads=1))
    plain.solve(cold, 60.0)
    optima = [plain.solve(binaries, 60.0).objective for binaries in assignments]
    assert optima[0] > optima[1] + 1.0  # two different optima (the faulted toy's, rad)
    cut = FixedBinaryLP(tr, SolverOptions(time_limit_s=60, threads=1))
    cut.solve(cold, 60.0)  # the cold solve (interior point) is not the dual simplex that reads a cutoff
    for binaries, optimum in zip(assignments, optima):
        below = cut.solve(binaries, 60.0, cutoff=optimum - 1e-6 * abs(optimum))
        assert (below.status, below.has_solution, below.objective) == ("cutoff", False, None)
        above = cut.solve(binaries, 60.0, cutoff=optimum + 1e-6 * abs(optimum))
        assert above.status == "optimal" and above.objective == pytest.approx(optimum, rel=1e-9)
    # no cutoff is left behind for the next solve
    assert cut.solve(assignments[0], 60.0).objective == pytest.approx(optima[0], rel=1e-9)


def _worse_point(tr):
    """A feasible point of ``tr`` short of its optimum: the faulted servo never at a stop (all free)."""
    free = {name: {"mode": ["free"] * tr.problem.blocks} for name in tr.d_index}
    lp = FixedBinaryLP(tr, SolverOptions(time_limit_s=60))
    result = lp.solve(tr.fixed_modes(free).col_lower[tr.integer], 60.0)
    assert result.status == "optimal"
    return result


@pytest.mark.parametrize("backend", ["casadi", "highspy"])
def test_both_backends_take_the_mip_start_report_it_feasible_and_end_at_least_there(faulted, backend):
    tr = transcribe(faulted, "mld-paper")
    start = _worse_point(tr)
    optimum = solve(tr, "highspy", OPTIONS)
    assert optimum.objective < start.objective - 1e-3  # the start leaves room to improve
    result = solve(tr, backend, OPTIONS, mip_start=start.z)
    assert result.backend == backend
    assert result.start_objective == pytest.approx(start.objective, rel=1e-9)
    assert result.has_solution and result.objective <= start.objective + 1e-9
    assert result.objective == pytest.approx(optimum.objective, rel=1e-6)
    # without a start HiGHS reports none
    assert solve(tr, backend, OPTIONS).start_objective is None


def test_highspy_reports_the_start_as_its_first_incumbent(faulted):
    """highspy's callbacks (CasADi's HiGHS calls nothing back: its log is shown, never read for a result)."""
    tr = transcribe(faulted, "mld-paper")
    start = _worse_point(tr)
    result = solve(tr, "highspy", OPTIONS, mip_start=start.z)
    assert result.history and result.history[0][1] == pytest.approx(start.objective, rel=1e-9)


@pytest.mark.parametrize("backend", ["casadi", "highspy"])
def test_a_start_is_reported_as_what_highs_made_of_its_binaries(faulted, backend):
    tr = transcribe(faulted, "mld-paper")
    start = _worse_point(tr)
    moved = start.z.copy()
    moved[tr.u_index[3]] += 0.2  # breaks the dynamics rows: HiGHS completes the binaries by an LP
    repaired = solve(tr, backend, OPTIONS, mip_start=moved).start_objective
    # the start was the best point with its binaries, and so is HiGHS's completion
    assert repaired == pytest.approx(start.objective, rel=1e-9)
    # binaries no continuous point completes (the faulted servo on its stop at the first block): no start
    X, U, _ = tr.unpack(start.z)
    stop = {name: {"mode": ["free"] * faulted.blocks} for name in tr.d_index}
    stop["faulted"]["mode"][0] = "lower_position"
    assert solve(tr, backend, OPTIONS, mip_start=tr.mip_start(X, U, stop)).start_objective is None


@pytest.mark.parametrize("backend", ["casadi", "highspy"])
def test_highs_options_pass_through_both_backends(faulted, backend):
    tr = transcribe(faulted, "mld-paper")
    start = _worse_point(tr)
    # a time limit of zero, given as a HiGHS option, overrides the solve's own: HiGHS ends on the start
    stopped = solve(tr, backend, OPTIONS, mip_start=start.z, highs={"time_limit": 0.0})
    assert stopped.status == "time_limit" and stopped.objective == pytest.approx(start.objective, rel=1e-9)
    assert stopped.message.endswith("ended on the MIP start")


def test_the_start_file_is_read_back_as_what_was_written(faulted, tmp_path):
    tr = transcribe(faulted, "mld-paper")
    z = _worse_point(tr).z
    text = write_highs_start(tmp_path / "start.sol", z, tr).read_text().splitlines()
    assert text[:5] == ["Model status", "Optimal", "", "# Primal solution values", "Feasible"]
    assert text[6] == f"# Columns {len(z)}"
    values = [float(line.split()[1]) for line in text[7:]]
    assert [line.split()[0] for line in text[7:]] == [f"c{j}" for j in range(len(z))]
    assert np.array_equal(values, z)  # repr round-trips every double


def test_the_highs_log_is_read_in_both_versions_formats():
    log_113 = ("MIP start solution is feasible, objective value is -1\n"
               "        Nodes      |    B&B Tree     |            Objective Bounds              |"
               "  Dynamic Constraints |       Work\n"
               "Src  Proc. InQueue |  Leaves   Expl. | BestBound       BestSol              Gap |"
               "   Cuts   InLp Confl. | LpIters     Time\n"
               "\n"
               " J       0       0         0   0.00%   -inf            -2                 Large  "
               "      0      0      0         0     0.0s\n"
               "         1       0         1 100.00%   -2.5            -2                25.00%  "
               "      0      0      0         0     0.3s\n")
    assert parse_highs_log(log_113) == [(0.0, -2.0, None), (0.3, -2.0, -2.5)]
    assert parse_highs_log("MIP start solution is feasible: objective value is -3.056\n"
                           "         0       0         0   0.00%   -inf            inf                  inf"
                           "        0      0      0         0     3.2s\n") == [(3.2, None, None)]
    assert parse_highs_log("MIP start solution is infeasible\n") == []


def test_a_solve_shorter_than_the_setup_returns_the_start_without_branch_and_bound(faulted):
    tr = transcribe(faulted, "mld-paper")
    start = _worse_point(tr)
    result = solve(tr, "highspy", OPTIONS, mip_start=start.z, setup_s=1e6)
    assert result.status == "time_limit" and result.has_solution and result.dual_bound is None
    assert np.array_equal(result.z, start.z) and result.objective == pytest.approx(start.objective, rel=1e-12)
    assert result.message.startswith("no branch and bound")


def _root_limited(tr, work_limit, time_limit_s):
    budget = Budget(time_limit_s, work_limit=work_limit)
    return solve(tr, "highspy", SolverOptions(time_limit_s=time_limit_s, work_limit=work_limit), budget=budget), budget


def test_counted_in_work_the_root_node_stops_at_its_callback_number_whatever_the_clock_allows():
    # a root node that makes many callbacks before its first branching (90 and more on this toy)
    tr = transcribe(toy_problem([("faulted", 2 * DEG), ("healthy", 20 * DEG)], samples=60, block=5), "mld-paper")
    allowance_work = int((1.0 - POLISH_SHARE) * 20_000)
    stopped = [_root_limited(tr, 20_000, time_limit_s) for time_limit_s in (60.0, 1e6)]
    (first, first_budget), (other, other_budget) = stopped
    limit = allowance_work // ROOT_CALLBACK_WORK
    assert first.status == "work_limit" and first.message.startswith(f"work limit reached in the root node ({limit} ")
    # a safety cap 16000 times longer changes nothing: the root stopped at the same callback, on the same bound
    assert other.status == first.status and other.message == first.message
    assert other.dual_bound == first.dual_bound and other.work == first.work
    assert first.has_solution and np.array_equal(other.z, first.z)
    assert first_budget.limit_hit == other_budget.limit_hit == "work" and first_budget.clock_stops == {}
    # with more work the root goes further: its bound (of the minimized objective) is at least as tight
    further, _ = _root_limited(tr, 200_000, 60.0)
    assert further.dual_bound >= first.dual_bound - 1e-9


def test_the_root_limit_counts_only_callbacks_before_the_first_branching():
    root = _RootLimit(2)
    assert [root.reached(0), root.reached(0), root.reached(5)] == [False, False, False]
    assert root.reached(0) and root.stopped and root.callbacks == 3
    assert not _RootLimit(None).reached(0)
