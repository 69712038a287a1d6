"""Mode-sequence cuts: every trajectory of either logic satisfies them, and they are not vacuous."""

import dataclasses

import numpy as np
import pytest

from flightval.heuristic import solution_block_modes
from flightval.options import SolverOptions
from flightval.problem import transcribe
from flightval.solve import solve
from flightval.transcription.cuts import mode_sequence_rows, with_rows

from toy_problems import DEG, toy_problem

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
def test_every_trajectory_of_the_logic_satisfies_the_cuts_and_they_bind_somewhere(toy, formulation):
    tr = transcribe(toy, formulation)
    A, lower, upper, counts = mode_sequence_rows(tr)
    # leaving a stop: one row per actuator, stop and pair of blocks; travel: one per block of the faulted servo
    assert counts == {"leaving_stop": 2 * 2 * (toy.blocks - 1), "travel": toy.blocks}
    stop = {"mld-paper": ("mode", "lower_position", "upper_position"), "mld-exact": ("stop", "lower_stop", "upper_stop")}
    group, lower_stop, upper_stop = stop[formulation]
    tight = 0
    for z in _points(tr, 6, seed=3):
        rows = A @ z
        assert np.all(rows <= upper + 1e-9) and np.all(rows >= lower - 1e-9)
        tight += int(np.sum(np.abs(rows - upper) <= 1e-9))
        # the premise of the leaving-stop cut: a block in a stop ends at rest on that limit
        X, _, modes = tr.unpack(z)
        for a in toy.simulated_actuators():
            for b, mode in enumerate(modes[a.name][group][::BLOCK]):
                end = X[(b + 1) * BLOCK]
                if mode in (lower_stop, upper_stop):
                    limit = a.limits.position_min if mode == lower_stop else a.limits.position_max
                    assert end[a.position_index] == pytest.approx(limit, abs=1e-7)
                    assert end[a.rate_index] == pytest.approx(0.0, abs=1e-7)
    assert tight > 0  # some cut is active at some point: they are not trivially slack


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


def test_with_rows_appends_rows_and_keeps_the_optimum(toy):
    tr = transcribe(toy, "mld-paper")
    cut = with_rows(tr, *mode_sequence_rows(tr)[:3])
    assert cut.A.shape == (tr.A.shape[0] + mode_sequence_rows(tr)[0].shape[0], tr.A.shape[1])
    assert cut.stats["rows"] == cut.A.shape[0]
    options = SolverOptions(time_limit_s=60, mip_gap=0.0)
    plain, with_cuts = solve(tr, "highspy", options), solve(cut, "highspy", options)
    assert with_cuts.objective == pytest.approx(plain.objective, rel=1e-7)
    assert solution_block_modes(cut, with_cuts.z)  # the same layout reads back
