"""Benchmark of re-planning in flight: the flown result and the real-time factor per plan grid.

    python benchmarks/replan.py [--scenario reference] [--formulation mld-paper] [--interval 1.0]
                                [--plan-steps 0.1 0.2 0.5] [--plan-work-limit UNITS] [--wind-step T N E]
                                [--csv benchmarks/results/replan.csv]

Solves the scenario's formulation once (the start plan, as ``python -m
flightval replan`` does) and flies it re-planned once per plan step asked
for (:func:`flightval.replan.replan_flight`, the same start plan each time).
Prints, per grid: the flown objective and terminal states of the start plan
open loop and of the re-planned flight, whether they are within the
scenario's ``[terminal_tolerance]``, the plans made and taken, their work,
and the real-time factor (a plan's wall-clock time over the interval):
worst and median over all plans, and over the plans made in flight (after
the first, which can be made before the manoeuvre starts). The factor is
wall-clock time: it depends on this machine and its load (printed with
it); the flight does not (each plan's budget is work).
"""

import argparse
import os
import platform
import time

from flightval.perturbations import WindStep
from flightval.pipeline import build_problem
from flightval.replan import ReplanSettings, flight_result, plans_summary, replan_flight, start_plan
from flightval.runfolder import versions, write_table
from flightval.scenario import load_scenario
from flightval.validate import NO_DISTURBANCE

COLUMNS = ("plan_step_s", "objective_open_loop", "objective_replanned", "phi_tf_deg", "p_tf_deg_s", "r_tf_deg_s",
           "within_tolerance", "plans_made", "accepted", "work", "realtime_factor_max", "realtime_factor_median",
           "realtime_factor_in_flight_max", "realtime_factor_in_flight_median", "wall_s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="reference")
    parser.add_argument("--formulation", default="mld-paper")
    parser.add_argument("--interval", type=float, default=1.0)
    parser.add_argument("--plan-steps", type=float, nargs="+", default=[0.1, 0.2, 0.5])
    parser.add_argument("--plan-work-limit", type=int, default=None)
    parser.add_argument("--wind-step", type=float, nargs=3, default=None, metavar=("T_S", "NORTH_MPS", "EAST_MPS"))
    parser.add_argument("--csv", default=None)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    print(f"{platform.node()}: {os.cpu_count()} processors, load average {os.getloadavg()[0]:.2f} at the start; "
          f"flightval {versions()['flightval']}, jsbsim {versions()['jsbsim']}, highspy {versions()['highspy']}")
    setup = build_problem(scenario)
    started = time.perf_counter()
    result = start_plan(setup, args.formulation, progress=False)
    print(f"start plan: {args.formulation} {result.solve.status}, predicted {result.objective_tf():.3f}, "
          f"{result.solve.work} work units, {time.perf_counter() - started:.1f} s")
    command = result.control + setup.trim.value(setup.problem.control)
    disturbance = NO_DISTURBANCE if args.wind_step is None else WindStep(*args.wind_step)
    rows = [measured(setup, args, command, step, disturbance) for step in args.plan_steps]
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    if args.csv:
        write_table(args.csv, list(COLUMNS), [[row[key] for key in COLUMNS] for row in rows])


def measured(setup, args, command, plan_step_s: float, disturbance) -> dict:
    """One grid: the re-planned flight and its plans, printed and returned as a row of :data:`COLUMNS`."""
    scenario = setup.scenario
    settings = ReplanSettings(interval_s=args.interval, plan_step_s=plan_step_s, work_limit=args.plan_work_limit)
    started = time.perf_counter()
    replanned = replan_flight(setup, args.formulation, command, settings, disturbance=disturbance)
    wall = time.perf_counter() - started
    tolerance = None if replanned.allowance is None else replanned.allowance.tolerance
    flown, open_loop = (flight_result(scenario, replay, tolerance) for replay in (replanned.flight,
                                                                                  replanned.open_loop))
    plans = plans_summary(replanned)
    row = {"plan_step_s": plan_step_s, "objective_open_loop": open_loop["objective_nonlinear"],
           "objective_replanned": flown["objective_nonlinear"], "phi_tf_deg": flown["phi_tf_nonlinear_deg"],
           "p_tf_deg_s": flown["p_tf_nonlinear_deg_s"], "r_tf_deg_s": flown["r_tf_nonlinear_deg_s"],
           "within_tolerance": flown["within_terminal_tolerance"], "wall_s": wall,
           **{key: plans[key] for key in COLUMNS if key in plans}}
    print(f"plan step {plan_step_s:g} s, every {args.interval:g} s, {settings.plan_work_limit(scenario)} work per "
          f"plan: open loop {open_loop['objective_nonlinear']:.3f} (phi, p, r at tf "
          f"{open_loop['phi_tf_nonlinear_deg']:.3f}, {open_loop['p_tf_nonlinear_deg_s']:.3f}, "
          f"{open_loop['r_tf_nonlinear_deg_s']:.3f}), re-planned {flown['objective_nonlinear']:.3f} "
          f"({row['phi_tf_deg']:.3f}, {row['p_tf_deg_s']:.3f}, {row['r_tf_deg_s']:.3f}; within tolerance: "
          f"{row['within_tolerance']}); {plans['accepted']} of {plans['plans_made']} plans taken, {plans['work']} "
          f"work; real-time factor worst {plans['realtime_factor_max']:.2f}, median "
          f"{plans['realtime_factor_median']:.2f}, in flight worst {plans['realtime_factor_in_flight_max']:.2f}, "
          f"median {plans['realtime_factor_in_flight_median']:.2f}; {wall:.1f} s in all", flush=True)
    for plan in replanned.plans:
        print(f"    plan {plan.number} at {plan.time_s:g} s: {plan.reason} ({plan.plan_time_s:.2f} s, "
              f"{plan.work} work)")
    return row


if __name__ == "__main__":
    main()
