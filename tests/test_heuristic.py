"""The pattern heuristic on toy problems: simulated modes, neighbourhoods, the search and what it returns."""

import dataclasses

import numpy as np
import pytest
from toy_problems import DEG, faulted_toy, toy_problem

from flightval.actuator_logic import Margins, simulate
from flightval.budget import Budget
from flightval.heuristic import (
    AMPLIFICATIONS,
    POINT_TOLERANCE,
    carried_pattern,
    moved,
    neighbours,
    pattern_search,
    point_from_command,
    point_from_states,
    restricted,
    row_violation,
    saturating_actuators,
    simulated_block_modes,
    solution_block_modes,
)
from flightval.logics.algorithm1 import MODES
from flightval.options import SolverOptions
from flightval.solve import FixedBinaryLP, solve
from flightval.transcription import transcribe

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
    objectives = [obj for _, _, obj in found.improvements]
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


def test_an_exhausted_budget_solves_nothing_but_keeps_a_start_that_is_a_point_as_it_stands():
    problem = faulted_toy()
    tr = transcribe(problem, "mld-paper")
    found = pattern_search(tr, _lp_control(problem), Budget(0.0))
    assert found.tried == [] and found.cold_lp_s is None  # no LP, no sub-MILP
    lo, hi = problem.control_bounds
    points = [point_from_command(tr, np.clip(s * _lp_control(problem), lo, hi)) for s in AMPLIFICATIONS]
    first = next(p for p in points if p is not None)  # the first start whose simulation is a point of tr
    assert found.best.backend == "simulation" and np.array_equal(found.best.z, first.z)
    assert found.commands and np.array_equal(found.commands[0], tr.unpack(first.z)[1])


def _lp_optimum(problem):
    lp_tr = transcribe(problem, "constraints")
    X, U, _ = lp_tr.unpack(solve(lp_tr, "highspy", SolverOptions(time_limit_s=60)).z)
    return X, U


def test_the_lp_drives_only_the_faulted_servo_to_a_position_limit_and_the_restriction_keeps_the_other_linear():
    problem = faulted_toy()
    X, _ = _lp_optimum(problem)
    assert saturating_actuators(problem, X) == ["faulted"]
    small = restricted(problem, ["faulted"])
    assert [a.saturation for a in small.actuators] == ["mld", "constraints"]
    assert transcribe(small, "mld-paper").stats["logic_actuators"] == ["faulted"]
    assert problem.actuators[1].saturation == "mld"  # the problem itself is untouched


@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_the_restricted_problems_point_is_a_point_of_the_full_problem_at_once(formulation):
    # the healthy servo's travel (60 deg) is never used up: kept within its limits, it never reaches them
    problem = toy_problem([("faulted", 2 * DEG), ("healthy", 60 * DEG)], samples=20, block=5)
    full = transcribe(problem, formulation)
    # the exact logic's complement modes keep its margin from the limits: the restriction keeps it too
    margins = full.margins if full.logic.rest_modes else Margins()
    small = transcribe(restricted(problem, ["faulted"], margins), formulation)
    best = solve(small, "highspy", SolverOptions(time_limit_s=60, mip_gap=1e-9))
    X, U, _ = small.unpack(best.z)
    carried = point_from_states(full, X, U, carried_pattern(small, best.z, full))
    assert carried is not None and row_violation(full, carried.z) <= POINT_TOLERANCE
    assert carried.objective == pytest.approx(best.objective, rel=1e-9)
    assert np.array_equal(carried.z[full.integer], np.round(carried.z[full.integer]))
    # the healthy servo was linear in the restriction: in no block at a stop of the full problem
    group, stops = {"mld-paper": ("mode", ("lower_position", "upper_position")),
                    "mld-exact": ("stop", ("lower_stop", "upper_stop"))}[formulation]
    assert not set(solution_block_modes(full, carried.z)["healthy"][group]) & set(stops)
    if formulation == "mld-exact":
        # the exact logic's point is the simulator's trajectory: the command alone gives it
        assert point_from_command(full, U).objective == pytest.approx(best.objective, rel=1e-9)


def test_a_command_whose_simulation_breaks_a_row_is_no_point():
    problem = faulted_toy()
    tr = transcribe(problem, "mld-paper")
    _, U = _lp_optimum(problem)
    assert point_from_command(tr, U).objective == pytest.approx(
        -np.degrees(problem.simulate(U)[0][-1, problem.model.state_index("y")]), rel=1e-9)
    # five times the LP's command: the terminal conditions of the toy hold no more... it has none, so the
    # command bounds do: a command outside them is no point
    assert point_from_command(tr, 5 * U) is None


def test_a_carried_pattern_leaves_a_stop_rising_or_falling_in_the_exact_logic():
    problem = toy_problem([("servo", 2 * DEG)], samples=40, block=5)
    paper, exact = transcribe(problem, "mld-paper"), transcribe(problem, "mld-exact")
    modes = ["free", "lower_position", "lower_position", "free", "upper_position", "free", "free", "free"]
    z = paper.fixed_modes({"servo": {"mode": modes}}).col_lower  # only the binaries matter here
    carried = carried_pattern(paper, z, exact)["servo"]
    assert carried["stop"] == ["core", "lower_stop", "lower_stop", "rising", "upper_stop", "falling", "core", "core"]
    assert carried["position_clip"][1] == carried["rate_clip"][4] == "unused"
    back = carried_pattern(exact, exact.fixed_modes({"servo": carried}).col_lower, paper)["servo"]["mode"]
    assert back == modes


def test_the_move_estimate_never_promises_less_than_the_move_gives():
    """The LP's optimum is convex in a binary's fixed value, so reduced cost times the step bounds the change
    from below: the estimate that ranks the neighbours is optimistic, never pessimistic."""
    problem = faulted_toy()
    tr = transcribe(problem, "mld-paper")
    pattern = solution_block_modes(tr, solve(tr, "highspy", SolverOptions(time_limit_s=60)).z)
    binaries = tr.fixed_modes(pattern).col_lower[tr.integer]
    lp = FixedBinaryLP(tr, SolverOptions(time_limit_s=60))
    base = lp.solve(binaries, 60.0)
    assert base.status == "optimal"
    slopes = lp.reduced_costs.copy()
    feasible = strict = 0
    for j in range(len(binaries)):
        flipped = binaries.copy()
        flipped[j] = 1.0 - flipped[j]
        moved_lp = lp.solve(flipped, 60.0)
        if moved_lp.status != "optimal":
            continue
        estimate = (flipped[j] - binaries[j]) * slopes[j]
        assert moved_lp.objective >= base.objective + estimate - 1e-7
        feasible += 1
        strict += moved_lp.objective > base.objective + estimate + 1e-6
    assert feasible >= 3 and strict >= 1  # a bound, and not an equality: degenerate LPs have kinks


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


def test_a_move_into_a_stop_takes_the_clip_cases_along():
    """With the margins a stop (p~ >= p_ub + delta) and an unclipped position (p~ <= p_ub) exclude each other:
    a move of the stop group alone could never hold. The block's clip cases follow: unused in a stop, the
    complement when it leaves one."""
    problem = toy_problem([("servo", 2 * DEG)], samples=20, block=5)
    tr = transcribe(problem, "mld-exact")
    pattern = {"servo": {"position_clip": ["inside"] * 4, "rate_clip": ["mid"] * 4,
                         "stop": ["core", "core", "upper_stop", "upper_stop"]}}
    pattern["servo"]["position_clip"][2:] = pattern["servo"]["rate_clip"][2:] = ["unused", "unused"]
    into = moved(pattern, ("servo", "stop", 1, "upper_stop"), tr.logic)["servo"]
    assert [into[g][1] for g in ("position_clip", "rate_clip", "stop")] == ["unused", "unused", "upper_stop"]
    out = moved(pattern, ("servo", "stop", 2, "falling"), tr.logic)["servo"]
    assert [out[g][2] for g in ("position_clip", "rate_clip", "stop")] == ["inside", "mid", "falling"]
    assert moved(pattern, ("servo", "stop", 1, "upper_stop"))["servo"]["position_clip"][1] == "inside"  # unlinked
    assert pattern["servo"]["stop"] == ["core", "core", "upper_stop", "upper_stop"]  # not modified
