"""Refinement on the nonlinear aircraft: JSBSim's state saved and restored, the closed loop linearized along a
flight, the time-varying model at zero deviation, and the refinement loop on a short horizon (docs/design.md,
"Refining on the nonlinear aircraft").
"""

import dataclasses
import json
import math
import subprocess
import sys
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np
import pytest

import flightval.solve
from flightval import cli, plots
from flightval.actuator_logic import Limits, depth_in_margins, exact_successor
from flightval.aircraft import rate_state
from flightval.budget import Budget
from flightval.cli import _print_optimize_table
from flightval.errors import FlightvalError
from flightval.heuristic import simulated_block_modes
from flightval.linearize import linearize_along, state_vector
from flightval.logics.exact import MARGINS
from flightval.objective import Objective
from flightval.optimize import solve_formulation
from flightval.options import SolverOptions
from flightval.pipeline import build_problem
from flightval.refine import (
    INITIAL_RADIUS_RAD,
    MIN_RADIUS_RAD,
    SHRINK,
    STATIONARY_TOLERANCE,
    TARGET_MARGINS,
    TOLERANCE,
    Iteration,
    Refinement,
    TerminalAllowance,
    agreement_tolerance,
    logic_actuators,
    next_radius,
    refine_formulation,
    refine_template,
    saturated_predictions,
    solve_in_trust_region,
    stationary,
    terminal_within,
    time_varying_problem,
    trust_region,
)
from flightval.runfolder import read_refinement, read_run, read_time_history
from flightval.scenario import Scenario, load_scenario
from flightval.transcription import transcribe
from flightval.validate import fly, frames_per_sample, validate_run

SHORT = Path(__file__).parent / "scenarios" / "refine_short.toml"
DEG = math.radians(1.0)


@pytest.fixture(scope="module")
def saturating():
    """The reference (left aileron jammed to +-2 deg) over 2 s, and a +-45 deg square wave flown in JSBSim that
    drives the left aileron onto its stops and the right one into its rate limit; the flight's states saved."""
    scenario = load_scenario().with_overrides(final_time_s=2.0, samples=100)
    setup = build_problem(scenario)
    command = np.where((np.arange(100) // 20) % 2 == 0, -1.0, 1.0) * math.radians(45.0)
    replay = fly(setup.linearization.sim, setup.trim, scenario, command, save_states=True)
    return setup, command, replay


@pytest.fixture(scope="module")
def along(saturating):
    """The square wave's flight linearized at every sample, and the refinement's problem template."""
    setup, _, replay = saturating
    return linearize_along(setup.linearization.sim, replay.saved_states), refine_template(setup)


def test_a_restored_state_flies_on_as_the_saved_flight(saturating):
    setup, command, replay = saturating
    sim, scenario = setup.linearization.sim, setup.scenario
    frames = frames_per_sample(scenario, sim)
    states = setup.model.states  # the closed loop's, all 21
    names = [s.name for s in states]
    saved = replay.saved_states
    for k in (0, 37, 81):
        sim.restore_state(saved[k])
        sim.set_command(next(iter(scenario.controls)), float(command[k]))
        sim.step(frames)
        after, expected, before = (state_vector(states, s) for s in (sim.save_state(), saved[k + 1], saved[k]))
        # the flight moves each sample by far more than the restore misses by
        assert np.max(np.abs(expected - before)) > 1e-3
        # the airframe to 1e-6 (measured 3e-8: JSBSim's multistep integrators restart); the FCS to 1e-4 (measured
        # 5e-5 rad/s on the rudder: its loop reads ny, which the restore computes at the state while the flight
        # read the previous frame's, and accelerations/Ny is read-only)
        miss = np.abs(after - expected)
        assert np.max(miss[:10]) < 1e-6 and np.max(miss[10:]) < 1e-4, dict(zip(names, miss))
        assert sim.save_state().engines == pytest.approx(saved[k + 1].engines, abs=1e-9)


def test_the_flight_saturates_the_ailerons_both_ways(saturating, along):
    """What the zero-deviation tests below rely on: stops and rate limits in the flight."""
    _, template = along
    _, x = time_varying_problem(template, along[0], saturating[0].trim, set())
    limits = {a.name: (a, a.limits) for a in template.simulated_actuators()}
    left, lim = limits["aileron_left"]
    resting = (np.abs(x[1:, left.rate_index]) < 1e-12) & (np.abs(np.abs(x[1:, left.position_index])
                                                                  - lim.position_max) < 1e-12)
    right, lim = limits["aileron_right"]
    slewing = np.abs(np.abs(x[1:, right.rate_index]) - lim.rate_max) < 1e-12
    assert resting.sum() > 20 and slewing.sum() > 20


@pytest.mark.parametrize("formulation", ["constraints", "mld-paper", "mld-exact"])
def test_zero_deviation_reproduces_the_flight_and_is_a_point_of_the_milp(saturating, along, formulation):
    setup, command, _ = saturating
    flight, template = along
    problem, x = time_varying_problem(template, flight, setup.trim, logic_actuators(template, formulation))
    simulated, _ = problem.simulate(command)
    assert len(problem.model.states) == 21
    assert np.max(np.abs(simulated - x)) < 1e-9
    # the MILP at zero deviation: every row and bound holds, the command fixed by a trust region of zero
    assert _holds_every_row_at_zero_deviation(problem, formulation, x, command) < 1e-9


def _holds_every_row_at_zero_deviation(problem, formulation, states, command) -> float:
    """The largest violation of a row or bound of ``formulation`` on ``problem`` at (``states``, ``command``)
    and the exact rule's modes, the command fixed by a trust region of zero and the terminal states allowed
    where ``states`` end."""
    ended = {s: states[-1, problem.model.state_index(s)] - v for s, v in problem.terminal.items()}
    tr = trust_region(terminal_within(transcribe(problem, formulation), {s: (e, e) for s, e in ended.items()}),
                      command, 0.0)
    z = tr.mip_start(states, command, simulated_block_modes(tr, command, "complement"))
    rows = tr.A @ z
    return float(max(np.max(np.maximum(tr.row_lower - rows, rows - tr.row_upper)),
                     np.max(np.maximum(tr.col_lower - z, z - tr.col_upper))))


def test_zero_deviation_keeps_the_exact_milps_margins_where_the_flight_passes_within_them(saturating, along):
    """The flight edited at two samples of the rudder (free in it): its rate 3e-5 rad/s short of its limit, then
    its position 1e-6 rad short of its stop at 2e-5 rad/s. The exact MILP keeps every prediction its margin delta
    inside its region (1e-5 rad, 1e-4 rad/s), where no point has these successors: the model's flight moves them
    onto the margin's edge, and zero deviation from it is a point of the MILP."""
    setup, command, _ = saturating
    flight, template = along
    rudder = next(a for a in template.simulated_actuators() if a.name == "rudder")
    p, v, limits = rudder.position_index, rudder.rate_index, rudder.limits
    offset = setup.trim.value(template.model.states[p].name)
    x = flight.x.copy()
    assert np.max(np.abs(x[1:, v])) < 0.5 * limits.rate_max
    assert np.max(np.abs(x[1:, p] - offset)) < 0.5 * limits.position_max
    x[31, v] = limits.rate_max - 3e-5
    x[61, p], x[61, v] = offset + limits.position_max - 1e-6, 2e-5
    edited = dataclasses.replace(flight, x=x)
    problem, reference = time_varying_problem(template, edited, setup.trim, logic_actuators(template, "mld-exact"))
    flown = x - np.array([setup.trim.value(s.name) for s in template.model.states])
    assert np.argwhere(reference != flown).tolist() == [[31, v], [61, p]]
    assert 0.0 < flown[31, v] - reference[31, v] < TARGET_MARGINS.rate
    assert 0.0 < flown[61, p] - reference[61, p] < TARGET_MARGINS.position
    assert np.max(np.abs(problem.simulate(command)[0] - reference)) < 1e-9
    assert _holds_every_row_at_zero_deviation(problem, "mld-exact", reference, command) < 1e-9
    # the flight itself, as it was, is not a point of it
    assert _holds_every_row_at_zero_deviation(problem, "mld-exact", flown, command) > 1e-6


def test_a_surface_on_its_stop_stays_there_for_a_small_change_as_in_jsbsim(saturating, along):
    """The affine term of a logic actuator keeps the push of the command: the naive one (the flown successor,
    v~ = 0 at the stop) lets the smallest pull release the stop, which JSBSim's servo does not do."""
    setup, command, replay = saturating
    flight, template = along
    logic, _ = time_varying_problem(template, flight, setup.trim, {"aileron_left"})
    naive, x = time_varying_problem(template, flight, setup.trim, set())
    left = next(a for a in template.simulated_actuators() if a.name == "aileron_left")
    pushing = [k for k in range(1, 99) if abs(x[k + 1, left.rate_index]) < 1e-12
               and abs(x[k, left.rate_index]) < 1e-12 and abs(x[k, left.position_index]) == left.limits.position_max]
    k = pushing[len(pushing) // 2]
    A, B, c = logic.sample_model(k)
    side = np.sign(x[k + 1, left.position_index])
    control = template.model.input_index(template.control)
    pull = -side * np.sign(B[left.rate_index, control]) * 0.1 * DEG  # drives v~ away from the stop
    u = template.input_sequence(command)[k]
    u[control] += pull
    sim, scenario = setup.linearization.sim, setup.scenario
    sim.restore_state(replay.saved_states[k])
    sim.set_command(template.control, float(command[k] + pull))
    sim.step(frames_per_sample(scenario, sim))
    assert sim.fcs_states()[rate_state(left.name)] == 0.0  # JSBSim: still on the stop

    def successor(problem):
        A, B, c = problem.sample_model(k)
        predicted = A @ x[k] + B @ u + c
        return exact_successor(predicted[left.position_index], predicted[left.rate_index], left.limits)

    assert successor(logic)[2] == ("upper_position" if side > 0 else "lower_position")
    assert successor(naive)[1] != 0.0  # released


def test_saturated_predictions_map_onto_the_flown_successor_and_keep_the_push():
    limits = Limits(-0.1, 0.1, -0.7, 0.7)
    mp, mv = TARGET_MARGINS.position, TARGET_MARGINS.rate
    # (Taylor p~, v~) and the flown successor (p+, v+): resting on either stop, slewing, free, falling from the upper
    # limit, arrived on the stop; then pushed onto the stop or beyond the rate limit by less than the margin
    taylor = np.array([[0.1, 3.0], [-0.1, -2.0], [0.05, 0.9], [0.02, 0.3], [0.11, -0.2], [0.099, 0.01],
                       [0.1 + 1e-7, 1e-7], [0.05, 0.7 + 1e-7]])
    flown = np.array([[0.1, 0.0], [-0.1, 0.0], [0.049, 0.7], [0.021, 0.31], [0.1, -0.2], [0.1, 0.0],
                      [0.1, 0.0], [0.05, 0.7]])
    predicted, successor = saturated_predictions(taylor, flown, limits)
    assert successor.tolist() == flown.tolist()
    for (p, v), (p_next, v_next) in zip(predicted, flown):
        assert exact_successor(p, v, limits)[:2] == (p_next, v_next)
        # at least the exact MILP's margin delta inside the region it takes (with the margin to spare)
        assert depth_in_margins(p, v, limits, MARGINS) >= 2.0 - 1e-9
    assert predicted[0].tolist() == [0.1 + mp, 3.0]      # the push into the stop is kept
    assert predicted[1].tolist() == [-0.1 - mp, -2.0]
    assert predicted[2].tolist() == [0.049, 0.9]         # beyond the rate limit by the Taylor rate
    assert predicted[3].tolist() == [0.021, 0.31]        # free: the flown successor itself
    assert predicted[4].tolist() == [0.1, -0.2]          # falling: may start from the upper limit
    assert predicted[5].tolist() == [0.1 + mp, 0.01]     # arrived on the stop: pushed by the margin
    assert predicted[6].tolist() == [0.1 + mp, mv]
    assert predicted[7].tolist() == [0.05, 0.7 + mv]


def test_a_flight_within_the_margin_of_a_limit_moves_onto_the_margins_edge():
    """A rate just below its limit, a slow surface just short of its stop: no point of the exact MILP's regions
    has that successor, so the prediction moves the margin inside and the successor with it, by less than 2 delta."""
    limits = Limits(-0.1, 0.1, -0.7, 0.7)
    mp, mv = TARGET_MARGINS.position, TARGET_MARGINS.rate
    taylor = np.array([[0.05, 0.7 - 3e-5], [0.1 - 1e-6, 2e-5], [-0.1 + 1e-6, 0.3]])
    flown = np.array([[0.05, 0.7 - 3e-5], [0.1 - 1e-6, 2e-5], [-0.1 + 1e-6, 0.3]])
    predicted, successor = saturated_predictions(taylor, flown, limits)
    assert predicted.tolist() == [[0.05, 0.7 - mv], [0.1 - mp, 2e-5], [-0.1 + 1e-6, 0.3]]  # the last: rising
    for (p, v), moved in zip(predicted, successor):
        assert depth_in_margins(p, v, limits, MARGINS) >= 2.0 - 1e-9
        assert exact_successor(p, v, limits)[:2] == tuple(moved)
    assert np.all(np.max(np.abs(successor - flown), axis=0) <= [mp, mv])
    assert np.array_equal(successor[2], flown[2])


def test_the_time_varying_model_predicts_a_perturbed_flight_better_than_the_trim_model():
    scenario = load_scenario(SHORT)
    setup = build_problem(scenario)
    optimum = solve_formulation(setup.problem, "constraints", scenario.solver, progress=False)
    sim, N = setup.linearization.sim, scenario.horizon.samples
    replay = fly(sim, setup.trim, scenario, optimum.control, save_states=True)
    template = refine_template(setup)
    problem, _ = time_varying_problem(template, linearize_along(sim, replay.saved_states), setup.trim, set())
    doublet = np.zeros(N)
    doublet[30:60], doublet[60:90] = 0.5 * DEG, -0.5 * DEG
    command = optimum.control + doublet
    flown = fly(sim, setup.trim, scenario, command).signals
    lateral = setup.problem
    errors = {}
    for state in ("psi", "phi", "p", "beta"):
        truth = flown[state] - setup.trim.value(state)
        errors[state] = (np.max(np.abs(problem.simulate(command)[0][:, problem.model.state_index(state)] - truth)),
                         np.max(np.abs(lateral.simulate(command)[0][:, lateral.model.state_index(state)] - truth)))
    # measured: psi 0.025 deg against 0.92 deg, phi 0.12 against 0.75, p 0.36 against 0.92 deg/s
    assert errors["psi"][0] < 0.1 * errors["psi"][1], errors
    assert all(along < trim for along, trim in errors.values()), errors


def _iteration(number, predicted_deg, flown_deg, accepted=True, step_deg=5.0, radius_deg=5.0):
    """An iteration of a psi objective: its heading change and objective the same numbers."""
    return Iteration(number, math.radians(radius_deg), "optimal", np.zeros(3), math.radians(predicted_deg),
                     math.radians(flown_deg), accepted, math.radians(step_deg), predicted_objective=predicted_deg,
                     flown_objective=flown_deg)


def test_the_trust_region_shrinks_where_flight_and_prediction_disagree():
    best, widest, radius = _iteration(0, -43.9, -37.5), math.radians(90.0), INITIAL_RADIUS_RAD
    # predicted 2 deg better, flew 0.5 deg better: the model is not to be trusted that far
    assert next_radius(radius, _iteration(1, -39.5, -38.0), best, widest) == radius * SHRINK
    assert next_radius(radius, _iteration(1, -39.5, -37.0, accepted=False), best, widest) == radius * SHRINK
    # flew as predicted with the whole region used: it grows; within it: it stays
    assert next_radius(radius, _iteration(1, -39.5, -39.45), best, widest) > radius
    assert next_radius(radius, _iteration(1, -39.5, -39.45, step_deg=2.0), best, widest) == radius
    # within the tolerance it never shrinks, however small the predicted gain
    assert next_radius(radius, _iteration(1, -37.51, -37.51 - 0.8 * TOLERANCE, step_deg=1.0),
                       best, widest) == radius
    # a solve that found no command shrinks it too (the same solve again would find the same nothing), and it
    # never shrinks below the smallest radius
    nothing = Iteration(1, radius, "work_limit", None, None)
    assert next_radius(radius, nothing, best, widest) == radius * SHRINK
    assert next_radius(MIN_RADIUS_RAD, nothing, best, widest) == MIN_RADIUS_RAD
    assert next_radius(1.5 * MIN_RADIUS_RAD, _iteration(1, -39.5, -37.0, accepted=False), best,
                       widest) == MIN_RADIUS_RAD


def test_refinement_stops_at_stationarity_at_the_smallest_radius_or_where_the_models_optimum_gains_nothing():
    smallest, tolerance = MIN_RADIUS_RAD, STATIONARY_TOLERANCE
    radius_deg = math.degrees(smallest)

    def judged(improvement, accepted=True, radius=radius_deg, **changes):
        iteration = _iteration(1, -40.0, -40.0, accepted=accepted, step_deg=radius, radius_deg=radius)
        return dataclasses.replace(iteration, **{"improvement": improvement, "status": "work_limit", **changes})

    # at the smallest radius: a step that improves by less than the tolerance, or none, is the end
    assert stationary(judged(0.5 * tolerance), smallest, tolerance)
    assert stationary(judged(None, accepted=False), smallest, tolerance)
    assert stationary(judged(-1.0, accepted=False), smallest, tolerance)
    assert not stationary(judged(2.0 * tolerance), smallest, tolerance)
    # one that brought the terminal conditions within their tolerance is progress, whatever it cost
    assert not stationary(judged(-1.0, restored=True), smallest, tolerance)
    # above the smallest radius a step that gains little is not the end while the solve proved nothing
    wide = 4.0 * radius_deg
    assert not stationary(judged(0.0, radius=wide, predicted_improvement=0.0), smallest, tolerance)
    assert not stationary(judged(None, accepted=False, radius=wide), smallest, tolerance)
    # ... but where the model's optimum within the region, proven, gains less than the tolerance, and so does
    # the flight, no step is worth flying at any radius: the command refined around as its optimum is the
    # extreme case
    proven = {"status": "optimal", "radius": wide, "held_center": True}
    assert stationary(judged(0.5 * tolerance, predicted_improvement=0.5 * tolerance, **proven), smallest, tolerance)
    assert stationary(judged(None, accepted=False, predicted_improvement=0.0, step_rad=0.0, **proven), smallest,
                      tolerance)
    assert not stationary(judged(2.0 * tolerance, predicted_improvement=0.5 * tolerance, **proven), smallest,
                          tolerance)
    assert not stationary(judged(0.0, predicted_improvement=2.0 * tolerance, **proven), smallest, tolerance)
    # a problem whose terminal band left out where the flight refined around ended proves nothing of it
    assert not stationary(judged(0.0, predicted_improvement=-0.5 * tolerance, **{**proven, "held_center": False}),
                          smallest, tolerance)


def test_the_terminal_allowance_is_the_stated_tolerance_or_the_open_loops_miss_and_never_worse_than_the_best():
    units = {"phi": "rad", "p": "rad/s"}
    open_loop = {"phi": math.radians(0.3), "p": math.radians(-2.0)}
    allowance = TerminalAllowance.of({"p": math.radians(1.0)}, open_loop, units)
    # phi has no stated tolerance: the open loop's miss plus 0.1 deg; p its stated 1 deg/s
    assert allowance.tolerance == pytest.approx({"phi": math.radians(0.4), "p": math.radians(1.0)})
    assert allowance.to_dict() == pytest.approx({"phi_tf_tolerance_deg": 0.4, "p_tf_tolerance_deg_s": 1.0})
    # the open loop ends outside p's tolerance: a flight refined around it may end as far, not further
    assert allowance.flown("p", open_loop) == pytest.approx(math.radians(2.0))
    assert not allowance.within(open_loop)
    worse = {"phi": 0.0, "p": math.radians(2.5)}
    assert allowance.violation(worse, open_loop) == "ends 2.5 deg/s from its terminal p, more than 2"
    assert allowance.violation({"phi": 0.0, "p": math.radians(1.9)}, open_loop) is None
    # a prediction is held in a band shifted by the error the model made at the end of its last step, reaching
    # the tolerance less twice that error either side, at least half the tolerance; with no estimate, half of it
    bands = allowance.predicted({"p": math.radians(0.25), "phi": math.radians(-0.5)})
    assert bands["p"] == pytest.approx((math.radians(-0.25 - 0.5), math.radians(-0.25 + 0.5)))
    assert bands["phi"] == pytest.approx((math.radians(0.5 - 0.2), math.radians(0.5 + 0.2)))
    assert allowance.predicted({})["p"] == pytest.approx((math.radians(-0.5), math.radians(0.5)))


def test_a_step_is_accepted_only_where_its_flight_agrees_with_its_prediction():
    assert agreement_tolerance(-41.0) == pytest.approx(0.005 * 41.0)
    assert agreement_tolerance(-4.0) == TOLERANCE  # a small objective: the floor
    assert _iteration(1, -41.0, -40.9).agreement_tolerance == pytest.approx(0.205)


def test_the_refine_key_is_read_checked_and_written():
    scenario = load_scenario(SHORT)
    assert (scenario.refine.iterations, scenario.refine.time_limit_s, scenario.refine_work_limit) == (5, 1800.0, 40000)
    assert scenario.terminal_tolerance == {"phi": math.radians(1.0)}
    assert load_scenario().refine is None
    written = scenario.to_toml()
    assert "[refine]" in written and Scenario.from_dict(scenario.to_dict()) == scenario
    refine_table = written[written.index("[refine]"):]
    assert "# all iterations of one formulation" in refine_table and "MILPs" not in refine_table
    # without its own time limit, each iteration may take the solver's
    plain = load_scenario().with_overrides(refine_iterations=3, time_limit_s=7.0)
    assert (plain.refine.iterations, plain.refine_time_limit_s) == (3, 21.0)
    data = scenario.to_dict()
    for bad, message in (({"iterations": 0}, "refine.iterations must be at least 1"),
                         ({"iterations": 2, "time_limit_s": -1.0}, "refine.time_limit_s must be positive"),
                         ({"time_limit_s": 3.0}, "missing key 'refine.iterations'"),
                         ({"iterations": 2, "radius": 1.0}, "unknown key 'refine.radius'"),
                         ({"iterations": 2, "stationary_tolerance": 0.0},
                          "refine.stationary_tolerance must be positive"),
                         ({"iterations": 2, "min_radius_deg": 200.0}, "refine.min_radius_deg must be within 0 to 180"),
                         (5, "refine must be a table")):
        with pytest.raises(FlightvalError, match=message):
            Scenario.from_dict({**data, "refine": bad})
    stationary_keys = {**data, "refine": {"iterations": 2, "stationary_tolerance": 0.05, "min_radius_deg": 0.25}}
    assert (Scenario.from_dict(stationary_keys).refine.stationary_tolerance,
            Scenario.from_dict(stationary_keys).refine.min_radius_rad) == (0.05, math.radians(0.25))
    for bad, message in (({"beta_deg": 1.0}, "terminal_tolerance: beta has no terminal condition"),
                         ({"phi_deg": 0.0}, "terminal_tolerance.phi_deg must be positive"),
                         ({"phi": 1.0}, "terminal_tolerance.phi: no unit suffix")):
        with pytest.raises(FlightvalError, match=message):
            Scenario.from_dict({**data, "terminal_tolerance": bad})


def test_refine_on_the_command_line_must_be_a_positive_number(tmp_path):
    done = subprocess.run([sys.executable, "-m", "flightval", "optimize", "--refine", "0", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "--refine: must be at least 1" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_a_step_rejected_for_its_terminal_state_says_which_by_how_much_and_what_was_allowed():
    """One iteration of the short scenario's LP without a stated terminal tolerance: the refined command turns
    further but ends 1.15 deg banked (measured), beyond the open loop's miss plus 0.1 deg, so it is rejected for
    that, and the open-loop command is kept."""
    data = load_scenario(SHORT).with_overrides(refine_iterations=1).to_dict()
    del data["terminal_tolerance"]
    scenario = Scenario.from_dict(data)
    setup = build_problem(scenario)
    optimum = solve_formulation(setup.problem, "constraints", scenario.solver, progress=False)
    refinement = refine_formulation(setup, optimum)
    assert refinement.stopped_by == "iterations" and refinement.kept == 0 and refinement.result is None
    open_loop, first = refinement.iterations
    allowed_deg = abs(math.degrees(open_loop.flown_terminal_error["phi"])) + 0.1
    assert refinement.summary()["terminal_tolerance"] == pytest.approx({"phi_tf_tolerance_deg": allowed_deg})
    ended_deg = abs(math.degrees(first.flown_terminal_error["phi"]))
    assert ended_deg > allowed_deg and not first.accepted and first.improvement > 0.0  # it did turn further
    assert first.rejected == f"ends {ended_deg:.3g} deg from its terminal phi, more than {allowed_deg:.3g}"
    assert "keeping iteration 0's command" in refinement.message
    assert refinement.summary()["psi_tf_refined_nonlinear_deg"] == math.degrees(open_loop.flown_psi_tf_rad)


def test_refinement_stops_where_the_time_varying_problems_optimum_gains_nothing():
    """2 s, no terminal condition, the roll command within [-2, 0] deg: the linear optimum banks left as far as
    it may at almost every sample, and the model along its flight agrees: the LP's optimum within the first
    trust region, proven, betters the flight by a thousandth of a degree (measured), in prediction and in flight.
    No step is worth flying, at this radius or a smaller one, so refinement stops there and says so."""
    data = load_scenario(SHORT).with_overrides(final_time_s=2.0, samples=100).to_dict()
    data["terminal"], data["controls"]["roll_angle"]["limit_deg"] = {}, [-2.0, 0.0]
    del data["terminal_tolerance"]
    scenario = Scenario.from_dict(data)
    setup = build_problem(scenario)
    optimum = solve_formulation(setup.problem, "constraints", scenario.solver, progress=False)
    refinement = refine_formulation(setup, optimum)
    open_loop, final = refinement.iterations[0], refinement.iterations[-1]
    assert refinement.stopped_by == "stationary" and final.number == 1 and final.radius_rad == INITIAL_RADIUS_RAD
    assert final.status == "optimal"
    assert final.predicted_improvement == pytest.approx(open_loop.flown_objective - final.predicted_objective)
    assert 0.0 <= final.predicted_improvement < STATIONARY_TOLERANCE
    assert abs(final.improvement) < STATIONARY_TOLERANCE
    assert f"the optimum of iteration 1 within {math.degrees(INITIAL_RADIUS_RAD):.3g} deg bettered" in \
        refinement.message


@pytest.fixture(scope="module")
def refined_run(tmp_path_factory):
    """``optimize --refine`` on the short scenario, LP and Algorithm 1, flown and validated."""
    out = tmp_path_factory.mktemp("runs")
    done = subprocess.run([sys.executable, "-m", "flightval", "optimize", "--scenario", str(SHORT), "--refine", "5",
                           "--json", "--quiet", "--out", str(out)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


@pytest.mark.parametrize("formulation", ["constraints", "mld-paper"])
def test_every_iteration_follows_the_rules_and_the_stop_is_the_one_the_rows_call_for(refined_run, formulation):
    """Every iteration of this run ends on a command and flies it, so each is checked from its row: its step within
    its radius and the radius never below the smallest; accepted exactly when not rejected, and only when it flew
    the objective better than the best before it, ended within the terminal tolerance and flew its prediction
    within the agreement it needed; the kept command is the last accepted. Why refinement stopped is worked out
    again from the rows (the rule of refine.stationary, or the iterations asked for) and must be what it said."""
    result = refined_run[formulation]
    summary = read_run(refined_run["run_dir"]).summary["formulations"][formulation]["refine"]
    rows = read_refinement(refined_run["run_dir"], formulation)
    refined, smallest = rows[1:], summary["min_radius_deg"]
    assert len(refined) == result["refine_iterations"] >= 1 and smallest == 0.3125  # refine_short.toml's
    assert all(row["psi_tf_flown_deg"] is not None and row["objective_flown_deg"] is not None for row in refined)
    assert all(row["step_deg"] <= row["radius_deg"] * (1 + 1e-9) for row in refined)
    assert all(row["radius_deg"] >= smallest * (1 - 1e-9) for row in refined)
    assert all(row["accepted"] == (row["rejected"] is None) for row in refined)
    tolerance = summary["terminal_tolerance"]["phi_tf_tolerance_deg"]
    assert tolerance == 1.0  # refine_short.toml's [terminal_tolerance]
    best = rows[0]
    for row in refined:
        improvement = best["objective_flown_deg"] - row["objective_flown_deg"]  # minimized: positive is better
        assert row["objective_improvement_deg"] == pytest.approx(improvement, abs=1e-12)
        fits = (improvement >= 0.0 and abs(row["phi_tf_flown_error_deg"]) <= tolerance
                and row["objective_difference_deg"] <= row["objective_agreement_tolerance_deg"])
        assert row["accepted"] == fits, row
        best = row if row["accepted"] else best
    (kept,) = [row for row in rows if row["kept"]]
    assert kept is best and kept["psi_tf_flown_deg"] == pytest.approx(result["psi_tf_refined_nonlinear_deg"])
    last = refined[-1]
    at_the_end = (last["radius_deg"] <= smallest * (1 + 1e-9)
                  and not (last["accepted"] and last["objective_improvement_deg"] >= summary["stationary_tolerance"]))
    expected = "stationary" if at_the_end else "iterations" if len(refined) == 5 else "budget"
    assert result["refine_stopped_by"] == expected and result["refine_converged"] == (expected == "stationary")
    assert result["refine_message"].startswith(f"{formulation}: refinement ")


def test_validate_flies_the_refined_command_as_refinement_did(refined_run):
    run = read_run(refined_run["run_dir"])
    validation = run.validation()["formulations"]
    assert {"constraints-refined", "mld-paper-refined"} <= set(run.solved)
    for name in ("constraints", "mld-paper"):
        entry = validation[f"{name}-refined"]
        assert entry["status"] == "ok"
        assert entry["psi_tf_nonlinear_deg"] == pytest.approx(refined_run[name]["psi_tf_refined_nonlinear_deg"],
                                                               abs=1e-9)
        assert entry["psi_tf_linear_deg"] == pytest.approx(refined_run[name]["psi_tf_refined_deg"], abs=1e-9)
        history = read_time_history(run.path / f"{name}-refined.csv")
        assert "altitude" in history and "airspeed" in history  # the refined model has every state
        assert (run.path / "jsbsim" / "scripts" / f"{name}-refined.xml").is_file()
        commands = read_time_history(run.path / f"{name}_refine_commands.csv")
        kept = next(row for row in read_refinement(run.path, name) if row["kept"])
        assert np.array_equal(commands[f"roll_angle_cmd_iteration_{int(kept['iteration'])}"],
                              history["roll_angle_cmd"])
    assert (run.path / "refine_convergence.png").is_file() and (run.path / "refine_convergence.pdf").is_file()


def test_every_iteration_is_in_the_run_folder(refined_run):
    """Per iteration: its prediction, flight, trust radius and command; iteration 0 is the open loop as optimize
    solved it and validate flew it."""
    run = read_run(refined_run["run_dir"])
    for name in ("constraints", "mld-paper"):
        result, rows = refined_run[name], read_refinement(run.path, name)
        recorded = run.summary["formulations"][name]["refine"]["iterations"]
        assert [row["iteration"] for row in rows] == list(range(result["refine_iterations"] + 1)) == \
               [entry["iteration"] for entry in recorded]
        open_loop = rows[0]
        assert open_loop["radius_deg"] is None and open_loop["kept"] == (result["psi_tf_refined_deg"] is None)
        assert open_loop["psi_tf_predicted_deg"] == pytest.approx(result["psi_tf_deg"], abs=1e-9)
        assert open_loop["psi_tf_flown_deg"] == pytest.approx(result["psi_tf_nonlinear_deg"], abs=1e-9)
        commands = read_time_history(run.path / f"{name}_refine_commands.csv")
        assert np.array_equal(commands["roll_angle_cmd_iteration_0"], run.time_history(name)["roll_angle_cmd"])
        center = commands["roll_angle_cmd_iteration_0"]
        for row, entry in zip(rows[1:], recorded[1:]):
            assert row["radius_deg"] > 0.0 and row["radius_deg"] == pytest.approx(entry["radius_deg"], rel=1e-12)
            # every iteration of this run ends on a command (its column) and flies it
            column = commands[f"roll_angle_cmd_iteration_{int(row['iteration'])}"]
            assert row["psi_tf_flown_deg"] == pytest.approx(entry["psi_tf_flown_deg"], abs=1e-9)
            # the step recorded is the column's distance from the command refined around, and one that did
            # not move is refused as such
            assert row["step_deg"] == pytest.approx(math.degrees(np.max(np.abs(column - center))), abs=1e-9)
            assert row["step_deg"] > 1e-3 or (not row["accepted"] and row["rejected"].startswith("no other command"))
            center = column if row["accepted"] else center
        kept = next(row for row in rows if row["kept"])
        assert kept["psi_tf_predicted_deg"] == pytest.approx(result["psi_tf_refined_deg"], abs=1e-9)
        # the refined entry's solve time is its iteration's, within the refinement's
        entry = run.summary["formulations"][f"{name}-refined"]
        assert 0.0 < entry["solve_time_s"] <= run.summary["formulations"][name]["refine"]["time_s"]


def test_the_convergence_figure_draws_every_iteration_predicted_and_flown():
    iterations = [_iteration(0, -43.9, -37.5), _iteration(1, -41.0, -38.9), _iteration(2, -40.0, -39.5, False),
                  _iteration(3, -39.2, -39.15, radius_deg=2.5)]
    iterations[0].radius_rad = None
    figure = plots.refine_figures({"mld-paper": Refinement("mld-paper", Objective("minimize", "psi"), iterations,
                                                           kept=3, stopped_by="stationary")})
    heading, difference, radius = figure["convergence"].axes
    lines = {line.get_label(): line for line in heading.get_lines()}
    predicted, flown = lines["MLD, Algorithm 1 (MILP), predicted"], lines["MLD, Algorithm 1 (MILP), JSBSim"]
    assert predicted.get_xdata().tolist() == flown.get_xdata().tolist() == [0, 1, 2, 3]
    assert predicted.get_ydata() == pytest.approx([-43.9, -41.0, -40.0, -39.2])
    assert flown.get_ydata() == pytest.approx([-37.5, -38.9, -39.5, -39.15])
    # the best flown so far stays on iteration 1's flight through the rejected iteration 2
    best = lines["MLD, Algorithm 1 (MILP), best flown so far"]
    assert best.get_ydata() == pytest.approx([-37.5, -38.9, -38.9, -39.15])
    below = {line.get_label(): line for line in difference.get_lines()}
    assert below["MLD, Algorithm 1 (MILP)"].get_ydata() == pytest.approx([6.4, 2.1, 0.5, 0.05])
    needed = below["MLD, Algorithm 1 (MILP), accepted below"].get_ydata()
    assert needed == pytest.approx([0.005 * 43.9, 0.005 * 41.0, 0.005 * 40.0, 0.005 * 39.2])
    radii = {line.get_label(): line for line in radius.get_lines()}
    assert radii["MLD, Algorithm 1 (MILP)"].get_xdata().tolist() == [1, 2, 3]
    assert radii["MLD, Algorithm 1 (MILP)"].get_ydata() == pytest.approx([5.0, 5.0, 2.5])
    assert radii["smallest radius"].get_ydata()[0] == pytest.approx(math.degrees(MIN_RADIUS_RAD))
    assert (heading.get_ylabel(), difference.get_ylabel()) == ("psi(tf) (deg), minimized", "|JSBSim − predicted| (deg)")


def test_validate_draws_and_exports_the_refined_command_beside_the_open_loop(refined_run, monkeypatch):
    drawn = {}

    def recording(*args):
        drawn.update(validation_figures(*args))
        return drawn

    validation_figures = plots.validation_figures
    monkeypatch.setattr(plots, "validation_figures", recording)
    validation = validate_run(refined_run["run_dir"])
    run = validation.run
    command_axis = drawn["attitude"].axes[3]
    steps = {line.get_label(): line.get_ydata() for line in command_axis.get_lines()}
    for name in ("mld-paper", "mld-paper-refined"):
        command_deg = np.degrees(run.time_history(name)["roll_angle_cmd"])
        assert steps[plots.entry_label(name)] == pytest.approx(command_deg, abs=1e-9)
        # the script JSBSim flies alone embeds the same command, sample by sample
        script = ElementTree.parse(validation.folder / "jsbsim" / "scripts" / f"{name}.xml").getroot()
        table = next(e for e in script.iter("event") if "zero-order hold" in e.get("name")).find(".//tableData")
        values = np.array([float(line.split()[1]) for line in table.text.strip().splitlines()])
        assert np.degrees(values) == pytest.approx(command_deg[:-1], abs=1e-9)
        assert ("refined on the nonlinear aircraft" in script.findtext("description")) == name.endswith("-refined")
    assert np.max(np.abs(steps[plots.entry_label("mld-paper")] - steps[plots.entry_label("mld-paper-refined")])) > 0.1


def test_the_optimize_table_has_the_refined_columns(refined_run, capsys):
    run = read_run(refined_run["run_dir"])
    table = {name: {**run.summary["formulations"][name],
                    "psi_tf_nonlinear_deg": refined_run[name]["psi_tf_nonlinear_deg"],
                    "objective_nonlinear": refined_run[name]["objective_nonlinear"]}
             for name in ("constraints", "mld-paper")}
    refined = {name: run.summary["formulations"][name]["refine"] for name in table}
    _print_optimize_table(run.scenario, table, refined, flown="flown")
    lines = capsys.readouterr().out.splitlines()
    header = lines[1].split()
    assert header[header.index("nonlinear") + 1:header.index("nonlinear") + 4] == ["refined", "ref.", "flown"]
    for name in table:
        row = next(line.split() for line in lines if line.split()[:1] == [name])
        assert row[3:6] == [f"{refined_run[name][key]:.3f}" for key in
                            ("objective_nonlinear", "objective_refined", "objective_refined_nonlinear")]
        assert f"  {refined_run[name]['refine_message']}" in lines


def test_ctrl_c_during_refinement_keeps_the_iterations_done_and_says_so(tmp_path):
    from test_interrupt import INTERRUPTED_LINE, interrupted, one_interrupted_line, summary_of

    # sent at the first line of the pattern search in Algorithm 1's first refinement iteration, which then has
    # seconds of its search and HiGHS to go; the LP's refinement is finished, mld-exact's not started
    stopped = interrupted(["optimize", "--scenario", SHORT, "--formulation", "all", "--time-limit", 2, "--out",
                           tmp_path], r"\[mld-paper\] refine heuristic")
    assert stopped.returncode == 130
    line = one_interrupted_line(stopped)
    run_dir, summary = summary_of(stopped)
    assert (summary["complete"], summary["interrupted"]) == (False, True)
    assert summary["interrupted_during"] == "the refinement of mld-paper"
    formulations = summary["formulations"]
    assert formulations["constraints"]["refine"]["refine_interrupted"] is False
    refine = formulations["mld-paper"]["refine"]
    assert (refine["refine_interrupted"], refine["refine_converged"], refine["refine_iterations"]) == (True, False, 0)
    assert [row["iteration"] for row in read_refinement(run_dir, "mld-paper")] == [0]  # iteration 1 dropped
    assert "refinement stopped by Ctrl-C after 0 iterations done" in refine["refine_message"]
    assert refine["refine_stopped_by"] == "interrupted"
    assert "keeping iteration 0's command" in refine["refine_message"]
    assert "refine" not in formulations["mld-exact"]  # never started
    assert line.startswith(f"{INTERRUPTED_LINE}during the refinement of mld-paper; kept constraints optimal"), line
    assert line.endswith(f"; {refine['refine_message']}; not refined: mld-exact; {run_dir / 'summary.json'} "
                         "marks the run interrupted"), line
    # the linear optima and the LP's refined command are whole: validate flies them
    assert read_run(run_dir).solved[:3] == ("constraints", "mld-paper", "mld-exact")


def test_refinement_judges_by_the_objective_asked_for_not_the_heading(tmp_path, monkeypatch, capsys):
    """Maximize p(tf) over 2 s, no terminal condition, one LP iteration: the refined command rolls faster at tf in
    JSBSim but turns further left, so it is accepted as judged by p(tf) (a judge by the heading, in the sense
    asked, refused it: measured p 36.52 -> 36.79 deg/s, psi -1.42 -> -1.78 deg)."""
    text = load_scenario(SHORT).with_overrides(final_time_s=2.0, samples=100).to_toml()
    assert "phi_deg = 0.0" in text and 'state = "psi"' in text and "[terminal_tolerance]\nphi_deg = 1.0\n" in text
    text = text.replace("[terminal_tolerance]\nphi_deg = 1.0\n", "").replace("phi_deg = 0.0", "")
    text = text.replace('sense = "minimize"', 'sense = "maximize"', 1)
    scenario = tmp_path / "p.toml"
    scenario.write_text(text.replace('state = "psi"', 'state = "p"', 1))
    drawn, refine_figures = {}, plots.refine_figures
    for name in ("optimize_figures", "validation_figures"):
        monkeypatch.setattr(plots, name, lambda *args, **kwargs: {})
    monkeypatch.setattr(plots, "refine_figures", lambda refinements: drawn.update(refinements) or {})
    status = cli.main(["optimize", "--scenario", str(scenario), "--formulation", "constraints", "--refine", "1",
                       "--out", str(tmp_path / "runs"), "--quiet", "--json"])
    printed = json.loads(capsys.readouterr().out)
    assert status == 0, printed["errors"]
    lp = printed["constraints"]
    open_loop, refined = drawn["constraints"].iterations
    assert refined.accepted and drawn["constraints"].kept == 1
    assert refined.flown_objective > open_loop.flown_objective
    assert refined.flown_psi_tf_rad < open_loop.flown_psi_tf_rad  # worse for a heading maximized
    assert (lp["objective_refined"], lp["objective_refined_nonlinear"]) == (refined.predicted_objective,
                                                                           refined.flown_objective)
    assert lp["psi_tf_refined_nonlinear_deg"] == pytest.approx(math.degrees(refined.flown_psi_tf_rad), abs=1e-9)
    # the refined command as validate flew it: its p(tf) in JSBSim is the one refinement judged it by
    flown = json.loads((Path(printed["run_dir"]) / "validation.json").read_text())["formulations"]
    assert flown["constraints-refined"]["objective_nonlinear"] == pytest.approx(refined.flown_objective, abs=1e-9)
    rows = read_refinement(printed["run_dir"], "constraints")
    assert [row["objective_flown_deg_s"] for row in rows] == pytest.approx([open_loop.flown_objective,
                                                                            refined.flown_objective], abs=1e-9)
    assert rows[1]["objective_difference_deg_s"] == pytest.approx(refined.disagreement, abs=1e-9)
    heading, difference, _ = refine_figures(drawn)["convergence"].axes
    assert (heading.get_ylabel(), difference.get_ylabel()) == ("p(tf) (deg/s), maximized",
                                                               "|JSBSim − predicted| (deg/s)")


def test_a_trust_region_search_with_cold_lps_solves_each_by_interior_point_and_finds_what_warm_ones_do(
        faulted, faulted_lp_optimum, monkeypatch):
    """Refinement's pattern search solves every pattern LP by interior point from no basis (the warm dual simplex
    stalled on its time-varying problems); on the faulted toy it ends at the point a warm search ends at."""
    made = []
    init = flightval.solve.FixedBinaryLP.__init__

    def recorded(lp, tr, options, warm=True):
        made.append(warm)
        init(lp, tr, options, warm=warm)

    monkeypatch.setattr(flightval.solve.FixedBinaryLP, "__init__", recorded)
    found = {}
    for warm in (False, True):
        _, found[warm] = solve_in_trust_region(faulted, "mld-paper", faulted_lp_optimum[1], math.radians(30.0), [{}],
                                               SolverOptions(work_limit=20_000), Budget(600.0, work_limit=20_000),
                                               warm_lps=warm)
    assert made == [False, True]
    cold, warm = found[False], found[True]
    assert cold.status == warm.status == "heuristic" and cold.has_solution
    assert cold.objective == pytest.approx(warm.objective, rel=1e-7)
    assert np.allclose(cold.z, warm.z, atol=1e-6)
