"""How much work the default search needs to reach its answer, and the best command known, on a full scenario.

    python benchmarks/search_speed.py [--scenario reference] [--formulation mld-paper]
                                      [--work-limits N ...] [--target DEG] [--out benchmarks/results/search_speed.json]

Per work limit (default: the scenario's ``solver.work_limit``), the default
search of ``optimize`` (:func:`flightval.optimize.solve_formulation`: LP ->
pattern heuristic -> HiGHS branch and bound -> polish) from the LP's optimum,
with the scenario's solver options and that work limit, the clock a safety
cap (the scenario's ``solver.time_limit_s``). Printed: every improvement of
its incumbent (seconds since the search began, work units spent, Ψ(tf)), and
the work and seconds at which it first reached

- its own final answer (to 1e-9 deg),
- the target (``--target``, default -45.27 deg: the best command known on the
  reference, found in 25.7 s of an idle machine by the search of an earlier
  commit, counted in seconds),
- within 0.1 % and 0.5 % of the target.

Work is the same on any machine (README, "Same inputs, same answer"); the
seconds are this machine's at its load, printed with the load average. An
incumbent that branch and bound found has no work of its own: it is given
the next timeline entry's that has one, an upper bound marked "<=". The
JSON (full precision) is written at the end.
"""

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

from certified import finite, first_within

from flightval.errors import FlightvalError
from flightval.optimize import solve_formulation
from flightval.pipeline import build_problem
from flightval.runfolder import versions
from flightval.scenario import load_scenario

#: The best Ψ(tf) known on the reference, deg (README, "How good the answer is").
BEST_KNOWN_DEG = -45.27
#: The distances to the target the table reports, as fractions of |target|.
WITHIN = (0.001, 0.005)


def reached(timeline, value_deg, fraction=0.0):
    """(seconds, work, exact) when ``timeline`` first came within ``fraction`` of ``value_deg`` (1e-9 deg at 0)."""
    if fraction == 0.0:
        return first_within(timeline, value_deg + 1e-9, goal=0.0)
    return first_within(timeline, value_deg, goal=fraction)


def improving(timeline):
    """The entries of ``timeline`` that better every one before them (branch and bound repeats its incumbent)."""
    best = float("inf")
    for entry in timeline:
        if entry[2] < best - 1e-12:
            best = entry[2]
            yield entry


def describe(point) -> str:
    seconds, work, exact = point
    if seconds is None:
        return "never"
    work_text = "?" if work is None else f"{'' if exact else '<='}{work}"
    return f"{work_text} units, {seconds:.1f} s"


def run(scenario, problem, formulation: str, work_limit: int, lp, target_deg: float) -> dict:
    """One search of ``problem`` (``scenario``'s) with ``work_limit``: its answer, timeline and the work to each
    mark."""
    options = dataclasses.replace(scenario.solver, work_limit=work_limit)
    load = os.getloadavg()[0]
    started = time.perf_counter()
    found = solve_formulation(problem, formulation, options, lp_result=lp, progress=False)
    wall_s = time.perf_counter() - started
    answer = finite(found.psi_tf_deg)
    marks = {"answer": reached(found.timeline, answer), "target": reached(found.timeline, target_deg)}
    marks |= {f"within_{100 * f:g}_pct": reached(found.timeline, target_deg, f) for f in WITHIN}
    return {"work_limit": work_limit, "psi_tf_deg": answer, "work": found.work, "limit_hit": found.limit_hit,
            "status": found.solve.status, "wall_s": wall_s, "load_1min_at_start": load,
            "heuristic_best_deg": (found.heuristic or {}).get("best_deg"),
            "marks": {k: {"seconds": s, "work": w, "exact": e} for k, (s, w, e) in marks.items()},
            "timeline": [[s, w, obj] for s, w, obj in found.timeline]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="reference")
    parser.add_argument("--formulation", default="mld-paper", choices=("mld-paper", "mld-exact"))
    parser.add_argument("--work-limits", nargs="+", type=int, default=None,
                        help="work units per search (default: the scenario's solver.work_limit)")
    parser.add_argument("--target", type=float, default=BEST_KNOWN_DEG, help="the value to reach, deg")
    parser.add_argument("--out", default="benchmarks/results/search_speed.json")
    args = parser.parse_args()
    try:
        scenario = load_scenario(args.scenario)
    except FlightvalError as error:  # one line, as the command line says it
        parser.error(str(error))
    limits = args.work_limits or [scenario.solver.work_limit]
    if None in limits:
        parser.error(f"scenario {args.scenario!r} has no solver.work_limit: give --work-limits")
    print(f"versions: {versions()}; load average {os.getloadavg()}", flush=True)
    problem = build_problem(scenario).problem  # the trim and linearization, once for every work limit
    lp = solve_formulation(problem, "constraints", scenario.solver, progress=False)
    rows = []
    for limit in limits:
        row = run(scenario, problem, args.formulation, limit, lp, args.target)
        rows.append(row)
        print(f"\n{args.scenario} {args.formulation}, work limit {limit}: psi(tf) {row['psi_tf_deg']!r} deg, "
              f"{row['work']} units, stopped by {row['limit_hit'] or 'nothing (it ended)'}, {row['wall_s']:.1f} s "
              f"(load {row['load_1min_at_start']:.1f})")
        for seconds, work, objective in improving(row["timeline"]):
            print(f"  {seconds:8.1f} s  {'-' if work is None else work:>8}  {objective:.6f} deg")
        for name, mark in row["marks"].items():
            print(f"  first at {name}: {describe((mark['seconds'], mark['work'], mark['exact']))}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"versions": versions(), "scenario": args.scenario, "formulation": args.formulation,
                               "target_deg": args.target, "runs": rows}, indent=1, allow_nan=False) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
