"""The exact discrete actuator rule: the hybrid simulator and the mld-exact formulation that matches it."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

from flightval.actuator_logic import Limits, Margins, simulate
from flightval.aircraft import load_spec
from flightval.linearize import LinearModel, Signal, actuator_parameters
from flightval.logics.exact import EXACT, MARGINS
from flightval.options import SolverOptions
from flightval.pipeline import linearize_at, problem_from_scenario
from flightval.scenario import load_scenario
from flightval.solve import solve
from flightval.transcription import transcribe
from flightval.transcription.bounds import state_bounds
from flightval.transcription.logic import valid_modes_along

DEG = math.radians(1.0)
SAMPLES = 6


@pytest.fixture(scope="module")
def lateral_model(spec, reference_trim):
    found = linearize_at(spec, reference_trim.altitude_m, reference_trim.airspeed_mps)
    return found.model, found.lateral


def short_problem(lateral_model, reference_trim, samples, block, initial_state):
    _, lateral = lateral_model
    scenario = load_scenario().with_overrides(final_time_s=0.02 * samples, samples=samples,
                                              binary_block_samples=block)
    problem = problem_from_scenario(scenario, lateral, reference_trim, load_spec(reference_trim.aircraft))
    # no terminal conditions: a random command must be able to have a trajectory
    return dataclasses.replace(problem, terminal={}, initial_state=initial_state)


def trajectories_for_fixed_command(problem, formulation, command):
    """Solve twice with the command fixed: min and max of the sum of all actuator states."""
    tr = transcribe(problem, formulation)
    tr.col_lower[tr.u_index] = tr.col_upper[tr.u_index] = command
    act = [i for a in problem.simulated_actuators() for i in (a.position_index, a.rate_index)]
    c = np.zeros(len(tr.c))
    c[tr.x_index[:, act].ravel()] = 1.0
    found = []
    for sign in (1.0, -1.0):
        result = solve(dataclasses.replace(tr, c=sign * c, offset=0.0), "highspy",
                       SolverOptions(time_limit_s=60, mip_gap=0.0))
        found.append((result.status, tr.unpack(result.z)[0] if result.has_solution else None))
    return found


def _fixed_command_status(problem, command, margins=MARGINS):
    """HiGHS's status for the exact logic with the command fixed (feasibility only: no objective)."""
    tr = transcribe(problem, "mld-exact", margins=margins)
    tr.col_lower[tr.u_index] = tr.col_upper[tr.u_index] = command
    return solve(dataclasses.replace(tr, c=np.zeros(len(tr.c)), offset=0.0), "highspy",
                 SolverOptions(time_limit_s=60)).status


def simulator(problem, command):
    model = problem.model
    X, _ = simulate(model.A, model.B, problem.initial_vector(), problem.input_sequence(command),
                    problem.simulated_actuators())
    return X


def simulate_modes(problem, command):
    """The exact rule's mode of every actuator at every sample under ``command``."""
    return problem.simulate(command)[1]


def valid_along(problem, X, command, actuator):
    """Per sample, the exact logic's modes valid on the trajectory X with the MILP's margins."""
    return valid_modes_along(problem, EXACT, MARGINS, actuator, X, command)


def _passes_through_dead_band(problem, X, command):
    """True if at some sample some actuator's prediction lies in no region of the exact logic with its
    margins: within the margin δ of a switching surface (docs/design.md, "The margin δ")."""
    return any(not all(valid.values()) for a in problem.simulated_actuators()
               for valid in valid_along(problem, X, command, a))


def random_initial_state(problem, draw_fraction):
    """Reachable actuator states: positions and rates anywhere within their limits, except that a surface
    on a stop does not move further into it (the rule leaves a stop only moving away from it).

    Unreachable states trip HiGHS 1.16's MIP presolve: with every surface on its lower stop at
    the lower rate limit it declared a feasible fixed-command instance infeasible.
    """
    state, fractions = {}, iter(draw_fraction)
    for a in problem.actuators:
        lim = a.limits
        position = lim.position_min + next(fractions) * (lim.position_max - lim.position_min)
        rate = lim.rate_min + next(fractions) * (lim.rate_max - lim.rate_min)
        if position <= lim.position_min:
            rate = max(rate, 0.0)
        elif position >= lim.position_max:
            rate = min(rate, 0.0)
        state[a.position_state], state[a.rate_state] = position, rate
    return state


DRAWS = 60


def _resting_in_the_dead_band(base):
    """The right aileron at rest on its upper stop, every other state at the trim, and the one command
    under which its predicted rate is half the rate margin: p~ is pinned on the stop, v~ within δ of 0."""
    a = base.actuators[1]
    problem = dataclasses.replace(base, initial_state={a.position_state: a.limits.position_max})
    model, x0 = problem.model, problem.initial_vector()
    v, u = model.state_index(a.rate_state), model.input_index(problem.control)
    fixed = problem.input_sequence(np.zeros(problem.samples))[0]
    command = (0.5 * MARGINS.rate - model.A[v] @ x0 - model.B[v] @ fixed) / model.B[v, u]
    return problem, np.full(problem.samples, command)


def test_mld_exact_has_exactly_one_trajectory_the_simulators(lateral_model, reference_trim):
    """Without blocks a fixed command has exactly one trajectory, the simulator's, unless the simulator's
    passes within the margin δ of a switching surface: there (a dead band) it has none. Random commands
    from random reachable states, and one built to rest on a stop inside the dead band; both counted."""
    base = short_problem(lateral_model, reference_trim, SAMPLES, 1, {})
    rng = np.random.default_rng(11)
    cases = [(dataclasses.replace(base, initial_state=random_initial_state(base, rng.uniform(size=6))),
              rng.uniform(-45, 45, SAMPLES) * DEG) for _ in range(DRAWS)] + [_resting_in_the_dead_band(base)]
    in_dead_band = [_passes_through_dead_band(problem, simulator(problem, command), command)
                    for problem, command in cases]
    # no trajectory: one feasibility solve says it (the second objective once gave HiGHS 1.16 a "Solve error")
    dead_band = [_fixed_command_status(problem, command) for (problem, command), dead in zip(cases, in_dead_band)
                 if dead]
    unique = [(trajectories_for_fixed_command(problem, "mld-exact", command), simulator(problem, command))
              for (problem, command), dead in zip(cases, in_dead_band) if not dead]
    assert dead_band == ["infeasible"] * len(dead_band)
    assert [(low[0], high[0]) for (low, high), _ in unique] == [("optimal", "optimal")] * len(unique)
    assert max(np.abs(low[1] - high[1]).max() for (low, high), _ in unique) < 1e-6  # unique
    assert max(np.abs(low[1] - expected).max() for (low, _), expected in unique) < 1e-6  # the simulator's
    # the constructed case is in the dead band; so are random draws whose rate-limited surface lands exactly
    # on a stop (p~ = p_lb + dt v_ub + dt v_lb = p_lb), 5 of these 60
    assert in_dead_band[-1] and 3 <= len(dead_band) <= 10 and len(unique) == len(cases) - len(dead_band)
    # without margins the same fixed command has a trajectory: the stop's closed side admits v~ = 0.5 delta
    assert _fixed_command_status(*_resting_in_the_dead_band(base), margins=Margins()) == "optimal"


def _one_mode_per_block(problem, command, blocks=None) -> bool:
    """True if, in each of the first ``blocks`` blocks (all by default), each actuator has one mode per group
    valid at every sample of the block (with the logic's links between groups): what blocking requires of
    the simulator's trajectory."""
    L = problem.block_samples
    X = simulator(problem, command)
    names = [group for group, _ in EXACT.groups]
    for a in problem.simulated_actuators():
        valid = valid_along(problem, X, command, a)
        for b in range(problem.blocks if blocks is None else blocks):
            common = [[m for m in modes if all(m in v[group] for v in valid[b * L:(b + 1) * L])]
                      for group, modes in EXACT.groups]
            linked = [choice for choice in itertools.product(*common)
                      if all(choice[names.index(g)] != m or choice[names.index(o)] in allowed
                             for (g, m), (o, allowed) in EXACT.only_with)]
            if not linked:
                return False
    return True


LEVELS_DEG = (-45, -30, -10, -3, 0, 3, 10, 30, 45)


def _one_mode_command(problem, rng):
    """A command of one level per block under which the simulator keeps one mode per block, by construction:
    block after block, the first level (in random order) that keeps this block's modes; None if none does."""
    L, command = problem.block_samples, np.zeros(problem.samples)
    for b in range(problem.blocks):
        for level in rng.permutation(LEVELS_DEG):
            command[b * L:(b + 1) * L] = level * DEG
            if _one_mode_per_block(problem, command, blocks=b + 1):
                break
        else:
            return None
    return command


def _reachable_state(problem, rng):
    """Each surface at rest on its lower stop, its upper stop or inside its range."""
    state = {}
    for a in problem.actuators:
        lim = a.limits
        state[a.position_state] = rng.choice([lim.position_min, lim.position_max,
                                              0.5 * rng.uniform(lim.position_min, lim.position_max)])
        state[a.rate_state] = 0.0
    return state


def test_with_blocks_a_trajectory_is_the_simulators_or_none(lateral_model, reference_trim):
    """Blocked binaries: the simulator's trajectory when it keeps one mode per block, no trajectory otherwise.

    From surfaces at rest on a stop or inside, a command built to keep one mode per block (saturating:
    stops and rate limits) has the simulator's trajectory, unique; a random command per sample changes
    modes inside a block and has none.
    """
    base = short_problem(lateral_model, reference_trim, 20, 10, {})
    rng = np.random.default_rng(2)
    built, saturating = 0, set()
    for _ in range(25):
        problem = dataclasses.replace(base, initial_state=_reachable_state(base, rng))
        command = _one_mode_command(problem, rng)
        if command is not None:
            built += 1
            (status_min, low), (status_max, high) = trajectories_for_fixed_command(problem, "mld-exact", command)
            assert status_min == status_max == "optimal"
            expected = simulator(problem, command)
            assert np.abs(low - high).max() < 1e-6 and np.abs(low - expected).max() < 1e-6
            saturating |= {m for modes in simulate_modes(problem, command).values() for m in modes} - {"free"}
        mixed = rng.uniform(-45, 45, problem.samples) * DEG
        assert not _one_mode_per_block(problem, mixed)
        assert [status for status, _ in trajectories_for_fixed_command(problem, "mld-exact", mixed)] == [
            "infeasible", "infeasible"]
    assert built >= 15, built  # 18 of the 25 draws here
    assert saturating == {"lower_rate", "upper_rate", "lower_position", "upper_position"}


def test_blocked_constant_command_is_feasible(lateral_model, reference_trim):
    """A command the actuators follow without changing mode inside a block has its trajectory."""
    problem = short_problem(lateral_model, reference_trim, 20, 10, {})
    command = np.full(20, 0.1 * DEG)  # tiny: every actuator stays free
    (status, low), _ = trajectories_for_fixed_command(problem, "mld-exact", command)
    assert status == "optimal" and np.abs(low - simulator(problem, command)).max() < 1e-6


def test_algorithm_1_has_several_successors_and_dead_ends(lateral_model, reference_trim):
    """The same fixed-command test on mld-paper: what docs/design.md ("Why Algorithm 1 is ill posed") says."""
    rng = np.random.default_rng(7)
    base = short_problem(lateral_model, reference_trim, SAMPLES, 1, {})
    non_unique = dead_end = 0
    for _ in range(12):
        problem = dataclasses.replace(base, initial_state=random_initial_state(base, rng.uniform(size=6)))
        command = rng.uniform(-45, 45, SAMPLES) * DEG
        (status_min, low), (status_max, high) = trajectories_for_fixed_command(problem, "mld-paper", command)
        if status_min == "infeasible":
            dead_end += 1
            continue
        # two trajectories for one command: at most one of them is what the actuator does
        non_unique += np.abs(low - high).max() > 1e-6
    assert non_unique > 0, "no state with two successors found"
    assert dead_end > 0, "no state without a successor found"


def test_dead_end_of_algorithm_1_has_a_successor_in_the_exact_rule(lateral_model, reference_trim):
    """p~ below the lower stop with v~ > 0: Algorithm 1 has no mode for it, the exact rule has one."""
    base = short_problem(lateral_model, reference_trim, 1, 1, {})
    a = base.actuators[2]  # rudder
    lim = a.limits
    # 2 mrad above the stop at the rate limit: p~ = p + dt v_lb falls 12 mrad below the stop, while the
    # servo's spring, -dt wn^2 p with p near the stop, makes the predicted rate positive whatever the command
    problem = dataclasses.replace(base, initial_state={a.position_state: lim.position_min + 0.002,
                                                      a.rate_state: lim.rate_min})
    command = np.array([45 * DEG])
    pred = problem.model.A @ problem.initial_vector() + problem.model.B @ problem.input_sequence(command)[0]
    assert pred[problem.model.state_index(a.position_state)] < lim.position_min - 0.01
    assert pred[problem.model.state_index(a.rate_state)] > 0.0
    expected = simulator(problem, command)
    paper = trajectories_for_fixed_command(problem, "mld-paper", command)
    exact = trajectories_for_fixed_command(problem, "mld-exact", command)
    assert paper[0][0] == "infeasible"
    assert exact[0][0] == "optimal" and np.abs(exact[0][1] - expected).max() < 1e-6


def test_simulator_matches_the_jsbsim_actuator_and_converges_with_dt(trimmed_sim, lateral_model):
    """One aileron driven by the same command: JSBSim at 1 kHz against the discrete rule at dt."""
    model, _ = lateral_model
    sim = trimmed_sim
    sim.set("forces/hold-down", 1)
    sim.set("fcs/roll-loop/roll-angle-gain", 1.0)
    sim.set("fcs/roll-loop/integral-gain-1_s", 0.0)
    sim.set("fcs/roll-loop/roll-rate-gain-s", 0.0)
    wn, zeta = actuator_parameters(model, "aileron_right")
    s = sim.spec.surfaces["aileron_right"]
    limits_rad = [sim.get(s.prop(p)) for p in ("position-min-rad", "position-max-rad", "rate-min-rad_s",
                                               "rate-max-rad_s")]
    # up beyond the stop, back down through the range, then a small unsaturated step
    segments = [(0.6, 30 * DEG), (0.8, -10 * DEG), (0.6, -2 * DEG)]
    frames_per_s = round(1 / sim.dt_s)
    jsbsim_pos = []
    for seconds, cmd in segments:
        sim.set_command("roll_angle", cmd)
        for _ in range(round(seconds * frames_per_s)):
            sim.step()
            jsbsim_pos.append(sim.get(s.prop("position-rad")))
    jsbsim_pos = np.array(jsbsim_pos)
    servo = LinearModel(np.array([[0.0, 1.0], [-wn**2, -2 * zeta * wn]]), np.array([[0.0], [wn**2]]),
                        np.eye(2), np.zeros((2, 1)), (Signal("p", "rad"), Signal("v", "rad/s")),
                        (Signal("cmd", "rad"),), (Signal("p", "rad"), Signal("v", "rad/s")))
    from flightval.actuator_logic import Limits, SimulatedActuator
    actuator = [SimulatedActuator("aileron_right", 0, 1, Limits(*limits_rad))]
    errors = {}
    for dt in (0.02, 0.01, 0.005, 0.002):
        discrete = servo.discretize(dt, "euler")
        steps = [round(seconds / dt) for seconds, _ in segments]
        u = np.concatenate([np.full(n, cmd) for n, (_, cmd) in zip(steps, segments)])[:, None]
        X, _ = simulate(discrete.A, discrete.B, np.zeros(2), u, actuator)
        stride = round(dt * frames_per_s)
        errors[dt] = np.abs(X[1:, 0] - jsbsim_pos[stride - 1::stride][:len(u)]).max()
    values = [errors[dt] for dt in sorted(errors, reverse=True)]
    assert all(later < earlier for earlier, later in zip(values, values[1:])), errors
    assert errors[0.002] < 0.25 * errors[0.02]
    assert errors[0.02] < 2.0 * DEG  # the 0.02 s Euler actuator is within 2 deg of the 1 kHz one


@pytest.mark.parametrize("per_sample", [True, False])
def test_state_bounds_contain_every_simulated_trajectory(lateral_model, reference_trim, per_sample):
    """The bounds the big-M and hull boxes come from hold for the hybrid simulator under random commands."""
    problem = short_problem(lateral_model, reference_trim, 100, 10, {})
    lo, hi = state_bounds(problem, per_sample=per_sample)
    rng = np.random.default_rng(7)
    u_lo, u_hi = problem.control_bounds
    widths = []
    for trial in range(40):
        # bang-bang, random-walk and constant commands: saturating and not
        kind = trial % 3
        if kind == 0:
            command = rng.choice([u_lo, u_hi], size=problem.samples)
        elif kind == 1:
            command = np.clip(np.cumsum(rng.normal(0, 0.1, problem.samples)), u_lo, u_hi)
        else:
            command = np.full(problem.samples, rng.uniform(u_lo, u_hi))
        X = simulator(problem, command)
        assert np.all(X >= lo - 1e-9) and np.all(X <= hi + 1e-9)
        widths.append(X.max(axis=0) - X.min(axis=0))
    assert np.max(widths) > 0.0


def test_clip_groups_are_unused_exactly_in_a_stop():
    """In a stop the successor takes neither clip, so a block resting on a stop may have its predicted
    rate cross a rate limit; 'unused' is valid there and nowhere else."""
    limits = Limits(-2 * DEG, 2 * DEG, -40 * DEG, 40 * DEG)
    for rate in (1 * DEG, 39 * DEG, 41 * DEG, 400 * DEG):  # pressing on the upper stop, below and above the limit
        valid = EXACT.valid_modes(2.5 * DEG, rate, limits)
        assert valid["stop"] == ["upper_stop"]
        assert "unused" in valid["position_clip"] and "unused" in valid["rate_clip"]
    for position, rate in ((0.0, 10 * DEG), (0.0, 400 * DEG), (-2.5 * DEG, 10 * DEG)):  # moving or leaving
        valid = EXACT.valid_modes(position, rate, limits)
        assert "unused" not in valid["position_clip"] and "unused" not in valid["rate_clip"]
