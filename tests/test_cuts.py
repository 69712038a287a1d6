"""Mode-sequence cuts: every trajectory of either logic satisfies them, and they are not vacuous.

docs/design.md, "Cuts on mode sequences", has the argument for each cut;
these tests check it on the MILP's points (both logics) and on the exact
rule's own simulations, without a solver.
"""

import dataclasses

import numpy as np
import pytest
from toy_problems import DEG, toy_problem

from flightval.actuator_logic import Margins
from flightval.heuristic import point_from_command, simulated_block_modes, solution_block_modes
from flightval.options import SolverOptions
from flightval.solve import solve
from flightval.transcription import transcribe
from flightval.transcription.cuts import mode_sequence_rows, with_rows

#: Blocks of ten samples: a block slewing at 40 deg/s moves the faulted servo 7.2 deg, more than its 4 deg.
BLOCK = 10


@pytest.fixture(scope="module")
def toy():
    return toy_problem([("faulted", 2 * DEG), ("healthy", 20 * DEG)], samples=30, block=BLOCK)


def _points(tr, count, seed):
    """Integral points of ``tr`` that push the servos' positions up or down block by block, at random."""
    rng = np.random.default_rng(seed)
    problem, points = tr.problem, []
    for _ in range(count):
        c = np.zeros(len(tr.c))
        for a in problem.simulated_actuators():
            signs = np.repeat(rng.choice([-1.0, 1.0], size=problem.blocks), problem.block_samples)
            c[tr.x_index[1:, a.position_index]] = signs * rng.uniform(0.5, 2.0)
        result = solve(dataclasses.replace(tr, c=c), "highspy", SolverOptions(time_limit_s=5))
        assert result.has_solution, result.message
        points.append(result.z)
    return points


@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_every_point_of_the_milp_satisfies_the_cuts(toy, formulation):
    tr = transcribe(toy, formulation)
    A, lower, upper, counts = mode_sequence_rows(tr)
    # leaving a stop: one row per actuator, stop and pair of blocks; travel: one per block of the faulted servo
    assert counts == {"leaving_stop": 2 * 2 * (toy.blocks - 1), "travel": toy.blocks}
    stop = {"mld-paper": ("mode", "lower_position", "upper_position"),
            "mld-exact": ("stop", "lower_stop", "upper_stop")}
    group, lower_stop, upper_stop = stop[formulation]
    stops_left = 0
    for z in _points(tr, 6, seed=3):
        rows = A @ z
        assert np.all(rows <= upper + 1e-9) and np.all(rows >= lower - 1e-9)
        # the premise of the leaving-stop cut: a block in a stop ends at rest on that limit
        X, _, modes = tr.unpack(z)
        for a in toy.simulated_actuators():
            block_modes = modes[a.name][group][::BLOCK]
            stops_left += sum(m in (lower_stop, upper_stop) for m in block_modes[:-1])
            for b, mode in enumerate(block_modes):
                end = X[(b + 1) * BLOCK]
                if mode in (lower_stop, upper_stop):
                    limit = a.limits.position_min if mode == lower_stop else a.limits.position_max
                    assert end[a.position_index] == pytest.approx(limit, abs=1e-7)
                    assert end[a.rate_index] == pytest.approx(0.0, abs=1e-7)
    assert stops_left > 0  # the points do stop before the last block: the cuts' premise is exercised


def _blockwise_commands(problem, count, seed, levels=(-1.0, -0.3, 0.0, 0.3, 1.0)):
    """Commands (rad) held over random runs of 1 to 3 blocks at random levels, scaled at random."""
    rng = np.random.default_rng(seed)
    commands = []
    for _ in range(count):
        runs = rng.integers(1, 4, size=problem.blocks)
        values = np.repeat(rng.choice(levels, size=problem.blocks) * rng.uniform(0.05, 1.0), runs)
        commands.append(np.repeat(values[:problem.blocks], problem.block_samples)[:problem.samples])
    return commands


def test_exact_rule_simulations_satisfy_the_leaving_stop_cuts():
    """One-sample blocks: every simulation of the exact rule is a point of mld-exact, and each holds the cuts.

    No solver: the point is the simulated trajectory with the modes the
    simulation takes. Among them a stop is left by rising or falling (the
    cut's allowed transition) and held (its other one), never anything else.
    """
    problem = toy_problem([("faulted", 2 * DEG), ("healthy", 20 * DEG)], samples=60, block=1)
    # the exact rule's own regions (no margin δ): a bang-bang simulation touches a stop within δ of its
    # boundary at some sample, which the MILP's margins refuse, and the cuts are argued for the rule itself
    tr = transcribe(problem, "mld-exact", margins=Margins())
    A, lower, upper, counts = mode_sequence_rows(tr)
    assert counts == {"leaving_stop": 2 * 2 * (problem.blocks - 1), "travel": 0}  # no travel cut: L - 1 = 0
    seen = set()
    for control in _blockwise_commands(problem, 20, seed=5):
        point = point_from_command(tr, control)
        assert point is not None  # with one-sample blocks only the dead band eps wide could refuse it
        rows = A @ point.z
        assert np.all(rows <= upper + 1e-9) and np.all(rows >= lower - 1e-9)
        for a in problem.simulated_actuators():
            stops = tr.unpack(point.z)[2][a.name]["stop"]
            seen |= {(before, after) for before, after in zip(stops, stops[1:]) if before.endswith("_stop")}
    assert seen == {("lower_stop", "lower_stop"), ("lower_stop", "rising"),
                    ("upper_stop", "upper_stop"), ("upper_stop", "falling")}


def test_exact_rule_simulations_never_slew_the_faulted_servo_for_a_whole_block(toy):
    """The travel cut's premise on simulations: no block of the faulted servo is rate limited at every sample
    while moving, though the healthy servo's are under the same commands; the simulations that are points
    of the blocked MILP hold every cut."""
    tr = transcribe(toy, "mld-exact")
    A, lower, upper, _ = mode_sequence_rows(tr)
    slewing = {a.name: 0 for a in toy.simulated_actuators()}
    points = 0
    for control in _blockwise_commands(toy, 30, seed=7, levels=(-1.0, 0.0, 1.0)):
        pattern = simulated_block_modes(tr, control, "free")
        for name, groups in pattern.items():
            slewing[name] += sum(clip in ("low", "high") and stop in ("core", "rising", "falling")
                                 for clip, stop in zip(groups["rate_clip"], groups["stop"]))
        point = point_from_command(tr, control)
        if point is not None:
            points += 1
            rows = A @ point.z
            assert np.all(rows <= upper + 1e-9) and np.all(rows >= lower - 1e-9)
    assert slewing["faulted"] == 0 and slewing["healthy"] > 0
    assert points > 0


@pytest.mark.parametrize("formulation", ["mld-paper", "mld-exact"])
def test_the_relaxation_violates_the_cuts_somewhere(toy, formulation):
    """The cuts are not implied by the relaxation: each row maximized over it, some exceeds its right-hand side."""
    tr = transcribe(toy, formulation)
    A, _, upper, _ = mode_sequence_rows(tr)
    relaxed = dataclasses.replace(tr, integer=np.zeros_like(tr.integer), offset=0.0)
    largest = []
    for row in range(A.shape[0]):
        result = solve(dataclasses.replace(relaxed, c=-A[row].toarray().ravel()), "highspy",
                       SolverOptions(time_limit_s=30))
        assert result.status == "optimal", result.message
        largest.append(-result.objective)
    assert np.max(np.array(largest) - upper) > 0.5  # a relaxed point breaks a cut by half a binary or more


def test_the_travel_cut_forbids_what_no_block_can_do(toy):
    """A block of the faulted servo at its rate limit is infeasible, with or without the cut."""
    tr = transcribe(toy, "mld-paper")
    pattern = {name: {"mode": ["free"] * toy.blocks} for name in tr.d_index}
    pattern["faulted"]["mode"][2] = "lower_rate"
    fixed = tr.fixed_modes(pattern)
    assert solve(fixed, "highspy", SolverOptions(time_limit_s=60)).status == "infeasible"
    A, lower, upper, _ = mode_sequence_rows(tr)
    z = fixed.col_lower.copy()
    assert np.any(A[:, tr.integer] @ z[tr.integer] > upper)  # the cut says so from the binaries alone


def test_one_sample_blocks_let_algorithm_1_take_its_rate_mode_on_the_stop():
    """Lower stop, then lower_rate (p+ = p~ = p_lb, v+ = v_lb), then the stop again: a point of Algorithm 1
    with one-sample blocks, which the leaving-stop cut must keep (with longer blocks it cannot exist)."""
    problem = toy_problem([("faulted", 2 * DEG), ("healthy", 20 * DEG)], samples=20, block=1)
    tr = transcribe(problem, "mld-paper")
    pattern = {name: {"mode": [None] * problem.blocks} for name in tr.d_index}
    pattern["faulted"]["mode"][8:11] = ["lower_position", "lower_rate", "lower_position"]
    fixed = dataclasses.replace(tr.fixed_modes(pattern), c=np.zeros(len(tr.c)))
    result = solve(fixed, "highspy", SolverOptions(time_limit_s=30))
    assert result.has_solution, result.message
    X = tr.unpack(result.z)[0]
    assert X[10, 0] == pytest.approx(-2 * DEG, abs=1e-9) and X[10, 1] == pytest.approx(-40 * DEG, abs=1e-9)
    A, lower, upper, _ = mode_sequence_rows(tr)
    rows = A @ result.z
    assert np.all(rows <= upper + 1e-9) and np.all(rows >= lower - 1e-9)


def test_with_rows_appends_rows_and_keeps_the_optimum(toy):
    tr = transcribe(toy, "mld-paper")
    cut = with_rows(tr, *mode_sequence_rows(tr)[:3])
    assert cut.A.shape == (tr.A.shape[0] + mode_sequence_rows(tr)[0].shape[0], tr.A.shape[1])
    assert cut.stats["rows"] == cut.A.shape[0]
    options = SolverOptions(time_limit_s=60, mip_gap=0.0)
    plain, with_cuts = solve(tr, "highspy", options), solve(cut, "highspy", options)
    assert with_cuts.objective == pytest.approx(plain.objective, rel=1e-7)
    assert solution_block_modes(cut, with_cuts.z)  # the same layout reads back
