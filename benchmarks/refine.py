"""Benchmark of refinement on the nonlinear aircraft: its result on a scenario, and the linearization along a flight.

    python benchmarks/refine.py [--scenario reference] [--formulation both] [--time-limit S] [--iterations 20]
                                [--refine-work-limit UNITS] [--part all|result|linearize] [--repeat 3]
                                [--csv benchmarks/results/refine.csv]

``result`` runs what ``python -m flightval optimize --refine N`` runs (the
linear optima, then each refined on JSBSim to stationarity, at most N
iterations, within the refinement's work limit; ``--time-limit`` the safety
cap) and prints every iteration (radius, prediction, flight, verdict, work,
seconds), then per formulation: the linear prediction, the open-loop flight
of the linear optimum, the refined command's prediction and flight, how far
apart they are as a share of the heading change, the iterations, why it
stopped, the time and work, and the kept flight's terminal errors against
their tolerance. The paper's figures are printed beside them for comparison.

``linearize`` flies the scenario's constraints optimum (an LP, solved first)
saving JSBSim's full state at every sample, then linearizes the closed loop
(all states) at every sample by restoring each saved state
(:func:`flightval.linearize.linearize_along`) and builds the refinement's
time-varying model (:func:`flightval.refine.time_varying_problem`); wall
and CPU seconds of each step (the best of ``--repeat``), and what re-flying
from the trim to every sample instead would cost. The issue's bound: at most
20 s for 500 samples on 2 cores.
"""

import argparse
import math
import platform
import tempfile
import time

from flightval.linearize import linearize_along
from flightval.optimize import run_optimize, solve_formulation
from flightval.pipeline import build_problem
from flightval.refine import logic_actuators, refine_template, time_varying_problem
from flightval.runfolder import versions, write_table
from flightval.scenario import load_scenario
from flightval.units import file_unit
from flightval.validate import fly

#: The paper's Algorithm 1 optimum on its own aircraft: the linear prediction and the nonlinear flight, deg.
PAPER_LINEAR_DEG, PAPER_NONLINEAR_DEG = -28.4, -26.1


def timed(function, repeat: int):
    """(result, best wall s, its CPU s) of ``function()`` over ``repeat`` runs."""
    best = None
    for _ in range(repeat):
        wall, cpu = time.perf_counter(), time.process_time()
        result = function()
        measured = (time.perf_counter() - wall, time.process_time() - cpu)
        best = measured if best is None or measured[0] < best[0] else best
    return result, best[0], best[1]


def linearization(scenario, repeat: int) -> None:
    """Print the cost of flying with saved states and of linearizing along the flight (module docstring)."""
    setup = build_problem(scenario)
    sim, N = setup.linearization.sim, scenario.horizon.samples
    optimum = solve_formulation(setup.problem, "constraints", scenario.solver, progress=False)
    replay, fly_s, fly_cpu = timed(lambda: fly(sim, setup.trim, scenario, optimum.control, save_states=True),
                                   repeat)
    _, plain_s, _ = timed(lambda: fly(sim, setup.trim, scenario, optimum.control), repeat)
    flight, lin_s, lin_cpu = timed(lambda: linearize_along(sim, replay.saved_states), repeat)
    template = refine_template(setup)
    _, ltv_s, ltv_cpu = timed(lambda: time_varying_problem(template, flight, setup.trim,
                                                           logic_actuators(template, "mld-paper")), repeat)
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


def result_rows(run) -> list[dict]:
    """Per formulation of an optimize run with refinement: its figures, degrees and seconds."""
    rows = []
    for name, refinement in run.refinements.items():
        open_loop, kept = refinement.iterations[0], refinement.best
        linear, flown = math.degrees(open_loop.predicted_psi_tf_rad), math.degrees(open_loop.flown_psi_tf_rad)
        predicted, refined = math.degrees(kept.predicted_psi_tf_rad), math.degrees(kept.flown_psi_tf_rad)
        rows.append({"formulation": name, "linear_deg": linear, "open_loop_flown_deg": flown,
                     "open_loop_loss_percent": 100 * (1 - flown / linear), "refined_predicted_deg": predicted,
                     "refined_flown_deg": refined,
                     "refined_difference_percent": 100 * abs(refined - predicted) / abs(refined),
                     "gain_over_open_loop_deg": refined - flown, "iterations": len(refinement.iterations) - 1,
                     "kept_iteration": refinement.kept, "stopped_by": refinement.stopped_by,
                     "solve_time_s": run.results[name].total_time_s, "refine_time_s": refinement.time_s,
                     "refine_work": refinement.work, **_kept_terminal(refinement),
                     "message": refinement.message or ""})
    return rows


def _kept_terminal(refinement) -> dict:
    """The kept flight's terminal errors and their tolerances, in the scenario file's units."""
    allowance, kept = refinement.allowance, refinement.best
    if allowance is None:
        return {}
    out = {}
    for state, error in kept.flown_terminal_error.items():
        suffix, factor = file_unit(allowance.units[state])
        out[f"{state}_tf_flown_error_{suffix}"] = error * factor
        out[f"{state}_tf_tolerance_{suffix}"] = allowance.tolerance[state] * factor
    return out


def print_iterations(run) -> None:
    """Every iteration of every refinement: radius, prediction, flight, verdict, work and time."""
    for name, refinement in run.refinements.items():
        print(f"  {name}: {'iter':>4}{'radius':>8}{'predicted':>11}{'flown':>10}{'work':>8}{'time s':>8}  verdict")
        for it in refinement.iterations:
            radius = "" if it.radius_rad is None else f"{math.degrees(it.radius_rad):8.3f}"
            flown = "" if it.flown_objective is None else f"{it.flown_objective:10.3f}"
            predicted = "" if it.predicted_objective is None else f"{it.predicted_objective:11.3f}"
            verdict = "open loop" if it.number == 0 else "accepted" if it.accepted else f"rejected: {it.rejected}"
            work = "" if it.work is None else f"{it.work:8d}"
            print(f"  {'':{len(name)}}  {it.number:4d}{radius:>8}{predicted:>11}{flown:>10}{work:>8}"
                  f"{it.time_s:8.1f}  {verdict}{', kept' if it.number == refinement.kept else ''}")


def refinement_result(scenario, formulation: str, time_limit_s: float | None, iterations: int, csv,
                      refine_work_limit: int | None = None) -> None:
    """Run optimize with refinement on ``scenario`` and print (and write to ``csv``) its figures."""
    scenario = scenario.with_overrides(time_limit_s=time_limit_s, refine_iterations=iterations,
                                       refine_work_limit=refine_work_limit)
    limit, work = scenario.solver.time_limit_s, scenario.refine_work_limit
    print(f"python -m flightval optimize --scenario {scenario.name} --formulation {formulation} --refine {iterations}"
          f" --refine-work-limit {work}  ({scenario.solver.work_limit} work units per MILP solve, {work} for each "
          f"formulation's refinement; {limit:g} s the safety cap)")
    wall, cpu = time.perf_counter(), time.process_time()
    with tempfile.TemporaryDirectory() as out:
        run = run_optimize(scenario, [formulation], out=out, progress=False)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    rows = result_rows(run)
    print_iterations(run)
    print(f"{'formulation':<13}{'linear':>9}{'flown':>9}{'loss %':>8}{'refined':>9}{'flown':>9}{'|d| %':>7}"
          f"{'gain':>7}{'iter':>6}{'kept':>5}{'stopped by':>12}{'solve s':>9}{'refine s':>10}{'work':>9}")
    for r in rows:
        print(f"{r['formulation']:<13}{r['linear_deg']:9.2f}{r['open_loop_flown_deg']:9.2f}"
              f"{r['open_loop_loss_percent']:8.1f}{r['refined_predicted_deg']:9.2f}{r['refined_flown_deg']:9.2f}"
              f"{r['refined_difference_percent']:7.2f}{r['gain_over_open_loop_deg']:+7.2f}{r['iterations']:6d}"
              f"{r['kept_iteration']:5d}{r['stopped_by']:>12}{r['solve_time_s']:9.1f}"
              f"{r['refine_time_s']:10.1f}{r['refine_work'] or 0:9d}")
        ends = [f"{key.split('_tf_')[0]} {r[key]:+.3f} (tolerance {r[key.replace('flown_error', 'tolerance')]:g})"
                for key in r if "_tf_flown_error_" in key]
        print(f"  {r['formulation']}: the kept flight ends " + ", ".join(ends))
    for r in rows:
        if r["message"]:
            print(f"  {r['message']}")
    print("  linear, flown: the linear optimum's prediction and its open-loop JSBSim flight; refined, flown: the "
          "kept refined command's prediction and flight; |d| %: |flown - predicted| of the heading change; "
          "gain: refined flight - open-loop flight (deg)")
    print(f"  the paper (Algorithm 1, its own transport aircraft, not refined): linear {PAPER_LINEAR_DEG}, "
          f"nonlinear {PAPER_NONLINEAR_DEG} ({100 * (1 - PAPER_NONLINEAR_DEG / PAPER_LINEAR_DEG):.1f} % lost)")
    print(f"  whole run {wall:.0f} s wall, {cpu:.0f} s CPU of this process (HiGHS threads: "
          f"{scenario.solver.threads})")
    if csv:
        write_table(csv, list(rows[0]), [list(r.values()) for r in rows])
        print(f"  wrote {csv}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--formulation", default="both")
    parser.add_argument("--time-limit", type=float, default=None, help="s per MILP solve and per iteration")
    parser.add_argument("--iterations", type=int, default=20, help="at most this many (it stops at stationarity)")
    parser.add_argument("--refine-work-limit", type=int, default=None,
                        help="work units of one formulation's refinement (default: iterations x the MILP's)")
    parser.add_argument("--part", choices=("all", "result", "linearize"), default="all")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--csv", default=None, help="write the result's rows here too")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    print(f"scenario {scenario.name}, {scenario.horizon.samples} samples; "
          f"{platform.processor() or platform.machine()}, {versions()}")
    if args.part in ("all", "result"):
        refinement_result(scenario, args.formulation, args.time_limit, args.iterations, args.csv,
                          args.refine_work_limit)
    if args.part in ("all", "linearize"):
        linearization(scenario, args.repeat)


if __name__ == "__main__":
    main()
