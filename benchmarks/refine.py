"""Benchmark: linearizing the closed loop along a flight, sample by sample, from JSBSim states saved in flight.

    python benchmarks/refine.py [--scenario reference] [--repeat 3]

Flies the scenario's constraints optimum (an LP, solved first) in JSBSim,
saving JSBSim's full state at every sample, then linearizes the closed loop
(all states) at every sample by restoring each saved state
(:func:`flightval.linearize.linearize_along`), and builds the refinement's
time-varying model from it (:func:`flightval.refine.time_varying_problem`).
Prints wall and CPU seconds of each step (the best of ``--repeat``), the
derivative evaluations per sample, and what re-flying from the trim to every
sample instead of restoring it would cost (measured on one flight, scaled).
The issue's bound: at most 20 s for 500 samples on 2 cores.
"""

import argparse
import platform
import time

from flightval.linearize import linearize_along
from flightval.optimize import solve_formulation
from flightval.pipeline import build_problem
from flightval.refine import logic_actuators, refine_template, time_varying_problem
from flightval.runfolder import versions
from flightval.scenario import load_scenario
from flightval.validate import fly


def timed(function, repeat: int):
    """(result, best wall s, its CPU s) of ``function()`` over ``repeat`` runs."""
    best = None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = function()
        measured = (time.perf_counter() - wall, time.process_time() - cpu)
        best = measured if best is None or measured[0] < best[0] else best
    return result, best[0], best[1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    setup = build_problem(scenario)
    sim, N = setup.linearization.sim, scenario.horizon.samples
    print(f"scenario {scenario.name}, {N} samples; {platform.processor() or platform.machine()}, {versions()}")
    optimum = solve_formulation(setup.problem, "constraints", scenario.solver, progress=False)
    replay, fly_s, fly_cpu = timed(lambda: fly(sim, setup.trim, scenario, optimum.control, save_states=True),
                                   args.repeat)
    _, plain_s, _ = timed(lambda: fly(sim, setup.trim, scenario, optimum.control), args.repeat)
    flight, lin_s, lin_cpu = timed(lambda: linearize_along(sim, replay.saved_states), args.repeat)
    template = refine_template(setup)
    _, ltv_s, ltv_cpu = timed(lambda: time_varying_problem(template, flight, setup.trim,
                                                           logic_actuators(template, "mld-paper")), args.repeat)
    states, inputs = len(flight.states), len(flight.inputs)
    evaluations = 1 + 2 * (states + inputs)
    print(f"{'step':<52} {'wall s':>8} {'CPU s':>8}")
    print(f"{'fly, saving JSBSim state at every sample':<52} {fly_s:8.3f} {fly_cpu:8.3f}")
    print(f"{'fly, without saving':<52} {plain_s:8.3f} {'':>8}")
    print(f"{f'linearize along the flight ({N} samples, {states} states)':<52} {lin_s:8.3f} {lin_cpu:8.3f}")
    print(f"{'time-varying model (discretize, affine term)':<52} {ltv_s:8.3f} {ltv_cpu:8.3f}")
    print(f"per sample: {evaluations} derivative evaluations, {1e3 * lin_s / N:.2f} ms "
          f"({1e6 * lin_s / (N * evaluations):.0f} us each)")
    # re-flying from the trim to sample k costs k samples of flight: N (N + 1) / 2 samples in all
    print(f"re-flying from the trim to every sample instead: about {plain_s * (N + 1) / 2:.0f} s of flight "
          f"({(N + 1) / 2:.0f} flights of {plain_s:.3f} s)")


if __name__ == "__main__":
    main()
