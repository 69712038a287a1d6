"""Solving on toy problems: warm fixed-binary LPs against cold solves, the polish, CasADi against highspy."""

import dataclasses

import numpy as np
import pytest

from flightval.heuristic import simulated_block_modes, solution_block_modes
from flightval.options import SolverOptions
from flightval.problem import transcribe
from flightval.solve import FEASIBILITY_TOLERANCE, FixedBinaryLP, polish, solve

from toy_problems import faulted_toy

OPTIONS = SolverOptions(time_limit_s=60, mip_gap=1e-9)


@pytest.fixture(scope="module")
def toy():
    return faulted_toy()


def _row_violation(tr, z):
    rows = tr.A @ z
    return max(np.max(tr.row_lower - rows), np.max(rows - tr.row_upper), 0.0)


def _cold(fixed):
    """The same fixed problem as an LP from scratch (no binaries left)."""
    return solve(dataclasses.replace(fixed, integer=np.zeros_like(fixed.integer)), "highspy",
                 SolverOptions(time_limit_s=60, threads=2))


def test_fixed_binary_lp_warm_is_a_cold_solve_of_each_assignment_in_turn(toy):
    tr = transcribe(toy, "mld-paper")
    lp_tr = transcribe(toy, "constraints")
    lp_control = lp_tr.unpack(solve(lp_tr, "highspy", OPTIONS).z)[1]
    optimum = solve(tr, "highspy", OPTIONS)
    simulated = simulated_block_modes(tr, lp_control, "complement")
    free = {name: {"mode": ["free"] * toy.blocks} for name in simulated}
    infeasible = simulated_block_modes(tr, lp_control, "complement")
    # at the start the faulted servo is at zero deflection, not at its lower stop
    infeasible["faulted"]["mode"][0] = "lower_position"
    patterns = [simulated, free, infeasible, solution_block_modes(tr, optimum.z), simulated]
    warm = FixedBinaryLP(tr, SolverOptions(time_limit_s=60, threads=1))
    found, expected = [], []
    for pattern in patterns:
        fixed = tr.fixed_modes(pattern)
        found.append(warm.solve(fixed.col_lower[tr.integer], 60.0))
        # the cold solve runs with another thread count in between: the warm model must not mind
        expected.append(_cold(fixed))
    assert [r.status for r in found] == [r.status for r in expected] == [
        "optimal", "optimal", "infeasible", "optimal", "optimal"]
    feasible = [0, 1, 3, 4]
    assert [found[i].objective for i in feasible] == pytest.approx([expected[i].objective for i in feasible],
                                                                   rel=1e-9)
    assert found[3].objective == pytest.approx(optimum.objective, rel=1e-9)
    assert found[4].objective == pytest.approx(found[0].objective, rel=1e-12)


@pytest.fixture(scope="module")
def exact_optimum(toy):
    tr = transcribe(toy, "mld-exact")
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
    assert polish(tr, "highspy", dataclasses.replace(OPTIONS, time_limit_s=0.0), nudged) is nudged


def test_casadi_solves_the_milp_to_the_optimum_highspy_finds(toy):
    tr = transcribe(toy, "mld-paper")
    by_highspy, by_casadi = solve(tr, "highspy", OPTIONS), solve(tr, "casadi", OPTIONS)
    assert by_casadi.backend == "casadi" and by_casadi.status == "optimal" and by_casadi.has_solution
    assert by_casadi.objective == pytest.approx(by_highspy.objective, rel=1e-6)
    assert by_casadi.gap <= 1e-6
    binaries = by_casadi.z[tr.integer]
    assert np.array_equal(binaries, np.round(binaries))
    assert _row_violation(tr, by_casadi.z) <= FEASIBILITY_TOLERANCE


def test_each_warm_solve_gets_its_own_time_limit(toy):
    """HiGHS counts a model's time limit over all its runs; each re-solve must still get the limit it asks for."""
    tr = transcribe(toy, "mld-paper")
    warm = FixedBinaryLP(tr, SolverOptions(time_limit_s=60))
    stop = {"faulted": {"mode": ["free", "upper_position", "upper_position", "free"]},
            "healthy": {"mode": ["free"] * 4}}
    assignments = [np.zeros(int(tr.integer.sum())), tr.fixed_modes(stop).col_lower[tr.integer]]
    limit_s, statuses = 0.05, []
    while warm.highs.getRunTime() < 3 * limit_s:
        statuses.append(warm.solve(assignments[len(statuses) % 2], limit_s).status)
    assert len(statuses) > 3 and set(statuses) == {"optimal"}
