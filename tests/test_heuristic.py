"""The pattern heuristic on toy problems: simulated modes, neighbourhoods, the search and what it returns."""

import dataclasses

import numpy as np
import pytest

from flightval.actuator_logic import MODES, simulate
from flightval.budget import Budget
from flightval.heuristic import neighbours, pattern_search, simulated_block_modes
from flightval.options import SolverOptions
from flightval.problem import transcribe
from flightval.solve import solve

from toy_problems import DEG, faulted_toy, toy_problem

#: Full up for 0.4 s, 0.1 rad for 0.4 s, full down for 0.6 s: the servo slews to its upper stop, leaves
#: it at its rate limit, settles freely, then slews to its lower stop.
UP_THEN_DOWN = np.concatenate([np.full(20, 1.0), np.full(20, 0.1), np.full(30, -1.0)])


def _exact_modes(problem, command):
    model = problem.model
    _, taken = simulate(model.A, model.B, problem.initial_vector(), problem.input_sequence(command),
                        problem.simulated_actuators())
    return taken


def test_simulated_modes_of_algorithm_1_are_the_exact_rules_per_sample():
    problem = toy_problem([("servo", 10 * DEG)], samples=70, block=1)
    tr = transcribe(problem, "mld-paper")
    modes = simulated_block_modes(tr, UP_THEN_DOWN)["servo"]["mode"]
    exact = _exact_modes(problem, UP_THEN_DOWN)["servo"]
    assert modes == exact
    assert {"free", "upper_rate", "upper_position", "lower_rate", "lower_position"} <= set(exact)


def test_a_block_gets_the_exact_rules_mode_only_where_all_its_samples_share_it():
    problem = toy_problem([("servo", 10 * DEG)], samples=70, block=5)
    tr = transcribe(problem, "mld-paper")
    exact = _exact_modes(problem, UP_THEN_DOWN)["servo"]
    shared = [exact[b] if len(set(exact[b:b + 5])) == 1 else None for b in range(0, 70, 5)]
    assert None in shared and len(set(shared) - {None}) >= 3  # the command changes mode inside some blocks
    assert simulated_block_modes(tr, UP_THEN_DOWN, "free")["servo"]["mode"] == shared
    assert simulated_block_modes(tr, UP_THEN_DOWN, "complement")["servo"]["mode"] == [
        "free" if mode is None else mode for mode in shared]


def test_simulated_modes_of_the_exact_logic_admit_only_the_simulators_trajectory():
    """With the command and every binary fixed to its simulated modes, the exact logic's LP is the simulation."""
    problem = toy_problem([("servo", 10 * DEG)], samples=70, block=1)
    tr = transcribe(problem, "mld-exact")
    fixed = tr.fixed_modes(simulated_block_modes(tr, UP_THEN_DOWN))
    fixed.col_lower[tr.u_index] = fixed.col_upper[tr.u_index] = UP_THEN_DOWN
    assert np.array_equal(fixed.col_lower[tr.integer], fixed.col_upper[tr.integer])  # every binary fixed
    result = solve(fixed, "highspy", SolverOptions(time_limit_s=60))
    assert result.status == "optimal", result.message
    model = problem.model
    X, _ = simulate(model.A, model.B, problem.initial_vector(), problem.input_sequence(UP_THEN_DOWN),
                    problem.simulated_actuators())
    assert np.abs(tr.unpack(result.z)[0] - X).max() < 1e-7


def test_neighbours_move_each_mode_change_first_then_change_single_blocks():
    pattern = {"a": {"mode": ["free", "upper_rate", "upper_rate", None]}}
    found = neighbours(pattern, {"mode": MODES})
    assert pattern == {"a": {"mode": ["free", "upper_rate", "upper_rate", None]}}  # not modified
    # the change between blocks 0 and 1, moved one block later and one block earlier
    assert found[:2] == [{"a": {"mode": ["upper_rate", "upper_rate", "upper_rate", None]}},
                         {"a": {"mode": ["free", "free", "upper_rate", None]}}]
    # then every other mode of each block with a mode (a free block keeps None), in the group's order
    singles = found[2:]
    assert len(singles) == 3 * (len(MODES) - 1)
    assert singles[0] == {"a": {"mode": ["lower_rate", "upper_rate", "upper_rate", None]}}
    assert singles[4] == {"a": {"mode": ["free", "free", "upper_rate", None]}}
    assert all(p["a"]["mode"][3] is None for p in found)


def _lp_control(problem):
    lp_tr = transcribe(problem, "constraints")
    lp = solve(lp_tr, "highspy", SolverOptions(time_limit_s=60))
    return lp_tr.unpack(lp.z)[1]


@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_pattern_search_improves_on_its_start_to_a_feasible_point_of_the_milp(formulation):
    problem = faulted_toy()
    tr = transcribe(problem, formulation)
    optimum = solve(tr, "highspy", SolverOptions(time_limit_s=60, mip_gap=1e-9))
    assert optimum.status == "optimal"
    found = pattern_search(tr, _lp_control(problem), Budget(60.0))
    first = next(t["objective"] for t in found.tried if t["objective"] is not None)
    objectives = [obj for _, obj in found.improvements]
    assert objectives == sorted(objectives, reverse=True) and len(set(objectives)) == len(objectives)
    assert optimum.objective - 1e-6 <= found.best.objective <= first
    # on this toy the local optimum the search stops at is the MILP's optimum; for the exact logic up to the
    # margin: its moving modes core and rising share a successor but keep different margins (found 1.5e-6 off)
    assert found.best.objective == pytest.approx(optimum.objective, rel=1e-6 if formulation == "mld-paper" else 1e-5)
    z = found.best.z
    rows = tr.A @ z
    assert np.all(rows >= tr.row_lower - 1e-7) and np.all(rows <= tr.row_upper + 1e-7)
    assert np.all(z >= tr.col_lower - 1e-9) and np.all(z <= tr.col_upper + 1e-9)
    assert np.array_equal(z[tr.integer], np.round(z[tr.integer]))
    assert found.time_s < 60.0 and found.block_modes is not None


def test_pattern_search_point_of_the_exact_logic_is_what_the_exact_rule_does():
    problem = faulted_toy()
    tr = transcribe(problem, "mld-exact")
    X, U, _ = tr.unpack(pattern_search(tr, _lp_control(problem), Budget(60.0)).best.z)
    model = problem.model
    simulated, _ = simulate(model.A, model.B, problem.initial_vector(), problem.input_sequence(U),
                            problem.simulated_actuators())
    assert np.abs(simulated - X).max() < 1e-7


def test_an_exhausted_budget_tries_no_pattern():
    problem = faulted_toy()
    found = pattern_search(transcribe(problem, "mld-paper"), _lp_control(problem), Budget(0.0))
    assert found.best is None and found.tried == [] and found.commands == []


def test_within_the_margins_a_rate_at_its_limit_is_read_as_the_rules_own_case():
    """A rate exactly at its limit (where Algorithm 1's optima put it) is within the margin of both
    ``mid`` and ``high``. Under one command a healthy twin bounded as a state constraint (as in
    fault-logic-only) has the same predicted rate, so ``high`` (v~ >= v_ub + delta) cannot be reached; the
    rule's own case, ``mid``, can, by a command a hair weaker."""
    faulted, healthy = faulted_toy().actuators
    problem = dataclasses.replace(faulted_toy(), block_samples=1,
                                  actuators=(faulted, dataclasses.replace(healthy, saturation="constraints")))
    tr = transcribe(problem, "mld-exact")
    v, u = problem.model.state_index("faulted_rate"), problem.model.input_index("u")
    command = np.full(problem.samples, 0.01)
    command[0] = faulted.limits.rate_max / problem.model.B[v, u]  # from rest: v~(0) = v_ub
    X, _ = problem.simulate(command)
    (a, _) = problem.simulated_actuators()
    assert tr.valid_modes_along(a, X, command)[0]["rate_clip"] == []  # within the margin of both
    near = tr.valid_modes_along(a, X, command, reachable=True)[0]["rate_clip"]
    assert {"mid", "high"} <= set(near)
    pattern = simulated_block_modes(tr, command, "majority", within_margins=True)
    assert pattern["faulted"]["rate_clip"][0] == "mid"
    options = SolverOptions(time_limit_s=60)
    assert solve(tr.fixed_modes(pattern), "highspy", options).status == "optimal"
    pattern["faulted"]["rate_clip"][0], pattern["faulted"]["stop"][0] = "high", "rising"
    assert solve(tr.fixed_modes(pattern), "highspy", options).status == "infeasible"
