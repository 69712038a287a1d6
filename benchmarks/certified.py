"""Instances HiGHS closes: the certified optimum of each, the default search's answer under a work limit, and their distance.

    python benchmarks/certified.py [--scenarios reference fault-logic-only] [--formulations mld-paper mld-exact]
                                   [--horizons 1 2 3 4] [--work-limit N] [--search-time-limit S]
                                   [--certify-time-limit 600] [--out benchmarks/results/certified.json]
                                   [--resume | --search-only]

An instance is a scenario and an MLD formulation on a short horizon: the
shipped scenario with ``final_time_s`` set to the horizon and ``samples`` to
50 per second (dt = 0.02 s, as shipped; ``binary_block_samples`` stays 10).
Per scenario and horizon the LP (saturation as constraints) is solved once;
then per formulation:

- *certified*: plain HiGHS on the whole MILP (:func:`flightval.solve.solve`,
  no MIP start, no heuristic), one thread, relative gap 1e-6, within
  ``--certify-time-limit`` seconds (of which ``solve`` gives branch and
  bound 1 - POLISH_SHARE = 90 %, the rest the polish). Status "optimal" certifies its
  objective; an instance it does not close is listed as "not closed" with
  its incumbent, bound and gap, not dropped;
- *search*: the default search of ``optimize``
  (:func:`flightval.optimize.solve_formulation`: LP -> pattern heuristic ->
  HiGHS branch and bound -> polish) from the LP's optimum, with the
  scenario's solver options (threads, gap, heuristic share) and its work
  limit set to ``--work-limit`` (default: the shipped scenario's
  ``solver.work_limit`` if it has one, else 2 000 000), the clock a safety
  cap of ``--search-time-limit`` seconds (default: the scenario's
  ``solver.time_limit_s``). "stopped by" says which limit ended it: "time"
  means the clock did and that answer is not reproducible;
- *distance*: (search - optimum) / |optimum|, in percent (positive: the
  search is worse; the goal is within 0.5 %). For an instance not closed,
  ``distance_to_incumbent_pct`` compares with HiGHS's incumbent and
  ``search_to_bound_pct`` says how far at most the search can be from the
  optimum (its distance to HiGHS's dual bound);
- *work to 0.5 %*: the search's work when its timeline first came within
  0.5 % of the optimum (None: never). Branch and bound reports no work per
  incumbent; an incumbent it found is given the work of the next timeline
  entry that has it (an upper bound, marked "<=" in the table and
  ``work_to_half_percent_exact`` false in the JSON).

All headings are degrees of psi(tf) (minimized: more negative is better).
Run one benchmark at a time: HiGHS's times are wall-clock. The JSON (full
precision floats) is rewritten after every instance; a markdown table goes
beside it (same name, ``.md``). ``--resume`` keeps the instances the JSON
already holds (of a run stopped half way) and runs only the others;
``--search-only`` keeps the certification of every instance it holds (HiGHS's
part does not depend on the search's code) and runs the search again.
"""  # noqa: E501 (the first line is --help's description: kept whole)

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path

from flightval.optimize import solve_formulation
from flightval.options import SolverOptions
from flightval.pipeline import build_problem
from flightval.runfolder import versions
from flightval.scenario import load_scenario
from flightval.solve import solve
from flightval.transcription import transcribe

#: Samples per second of every horizon (dt = 0.02 s, as the shipped scenarios).
SAMPLES_PER_S = 50
#: The search's work limit where the shipped scenario has none.
DEFAULT_WORK_LIMIT = 2_000_000
#: The distance (fraction of |optimum|) the search should stay within.
GOAL = 0.005
#: HiGHS's relative gap when certifying.
CERTIFY_GAP = 1e-6


def finite(value):
    """``value`` as a float, None where it is None, NaN or infinite (JSON has neither)."""
    return float(value) if value is not None and math.isfinite(value) else None


def distance_pct(value, reference):
    """(value - reference) / |reference| in percent (positive: ``value`` is worse); None without both."""
    if value is None or reference is None:
        return None
    return 100.0 * (value - reference) / max(abs(reference), 1e-12)


def first_within(timeline, optimum, goal=GOAL):
    """(seconds, work, exact) when ``timeline`` ((s, work or None, objective) triples) first came within
    ``goal`` of ``optimum``; work None where no later entry has one; all None if never.

    ``exact`` is False where the entry is branch and bound's (no work of its own): the work is then the
    next entry's that has it, an upper bound."""
    target = optimum + goal * abs(optimum)
    for i, (seconds, work, objective) in enumerate(timeline):
        if objective <= target + 1e-12:
            if work is not None:
                return seconds, int(work), True
            later = [w for _, w, _ in timeline[i + 1:] if w is not None]
            return seconds, (int(later[0]) if later else None), False
    return None, None, None


def certify(problem, name, options):
    """Plain HiGHS on the whole MILP ``name`` of ``problem``: (SolveResult, binaries, rows)."""
    tr = transcribe(problem, name, encoding=options.encoding)
    result = solve(tr, "highspy", options)
    return result, int(tr.stats["binaries"]), int(tr.stats["rows"])


def work_limit_of(scenario, given):
    if given is not None:
        return given
    return scenario.solver.work_limit if scenario.solver.work_limit is not None else DEFAULT_WORK_LIMIT


def certified_fields(problem, formulation, certify_options):
    """HiGHS's certification of the instance, as the JSON holds it."""
    started = time.perf_counter()
    cert, binaries, rows = certify(problem, formulation, certify_options)
    closed = cert.status == "optimal" and cert.has_solution
    return {"samples": problem.samples, "binaries": binaries, "rows": rows, "closed": closed,
            "optimum_deg": finite(cert.objective) if closed else None,
            "highs_status": cert.status, "highs_time_s": cert.solve_time_s,
            "highs_wall_s": time.perf_counter() - started,
            "highs_incumbent_deg": finite(cert.objective), "highs_bound_deg": finite(cert.dual_bound),
            "highs_gap": finite(cert.gap), "highs_nodes": cert.nodes, "highs_message": cert.message}


def run_instance(scenario_name, horizon_s, formulation, problem, lp, search_options, certify_options,
                 certified=None):
    """One instance's row: ``certified`` (an earlier row's certification) or HiGHS's, then the search."""
    load = os.getloadavg()[0]
    cert = {key: certified[key] for key in CERTIFICATION} if certified else certified_fields(
        problem, formulation, certify_options)
    optimum, incumbent, bound = cert["optimum_deg"], cert["highs_incumbent_deg"], cert["highs_bound_deg"]
    closed = cert["closed"]
    started = time.perf_counter()
    found = solve_formulation(problem, formulation, search_options, lp_result=lp, progress=False)
    search_wall_s = time.perf_counter() - started
    answer = finite(found.psi_tf_deg)
    seconds, work, exact = first_within(found.timeline, optimum) if optimum is not None else (None, None, None)
    return {
        "scenario": scenario_name, "formulation": formulation, "horizon_s": horizon_s,
        "lp_psi_deg": finite(lp.psi_tf_deg), **cert, "certification_reused": certified is not None,
        "search_psi_deg": answer, "search_status": found.solve.status, "search_message": found.solve.message,
        "search_nodes": found.solve.nodes, "search_work": found.work,
        "search_work_limit": found.work_limit, "search_stopped_by": found.limit_hit,
        "search_time_s": found.total_time_s, "search_wall_s": search_wall_s,
        "search_bound_deg": finite(found.solve.dual_bound), "search_gap": finite(found.solve.gap),
        "search_simulated_psi_deg": finite(found.psi_tf_simulated_deg),
        "search_heuristic_best_deg": (found.heuristic or {}).get("best_deg"),
        "distance_pct": distance_pct(answer, optimum),
        "within_goal": None if optimum is None or answer is None else distance_pct(answer, optimum) <= 100 * GOAL,
        "distance_to_incumbent_pct": None if closed else distance_pct(answer, incumbent),
        "search_to_bound_pct": distance_pct(answer, bound),
        "time_to_half_percent_s": seconds, "work_to_half_percent": work, "work_to_half_percent_exact": exact,
        "timeline": [[s, w, obj] for s, w, obj in found.timeline],
        "load_1min": load,
    }


#: The fields of a row that HiGHS's certification gives (the rest are the search's).
CERTIFICATION = ("samples", "binaries", "rows", "closed", "optimum_deg", "highs_status", "highs_time_s",
                 "highs_wall_s", "highs_incumbent_deg", "highs_bound_deg", "highs_gap", "highs_nodes",
                 "highs_message")


COLUMNS = ["scenario", "formulation", "horizon", "binaries", "optimum deg", "HiGHS s", "HiGHS status",
           "search deg", "search work", "stopped by", "search s", "distance %", "work to 0.5 %"]


def cells(r):
    def num(v, fmt):
        return "-" if v is None else format(v, fmt)

    if r["closed"]:
        optimum = f"{r['optimum_deg']:.6f}"
        distance = num(r["distance_pct"], ".4f")
    else:
        gap = "-" if r["highs_gap"] is None else f"{100 * r['highs_gap']:.3g} %"
        optimum = (f"not closed (gap {gap}; inc {num(r['highs_incumbent_deg'], '.4f')}, "
                   f"bound {num(r['highs_bound_deg'], '.4f')})")
        distance = f"vs inc {num(r['distance_to_incumbent_pct'], '.3f')}"
    work = r["work_to_half_percent"]
    to_goal = ("never" if r["closed"] else "-") if work is None and r["time_to_half_percent_s"] is None else (
        ("" if r["work_to_half_percent_exact"] else "<=") + (str(work) if work is not None else "?"))
    return [r["scenario"], r["formulation"], f"{r['horizon_s']:g} s", str(r["binaries"]), optimum,
            f"{r['highs_time_s']:.1f}", r["highs_status"], num(r["search_psi_deg"], ".6f"), str(r["search_work"]),
            r["search_stopped_by"] or "-", f"{r['search_time_s']:.1f}", distance, to_goal]


def markdown(rows, meta):
    lines = ["# Certified optima against the default search", "",
             f"Work limit {meta['work_limit']}, search clock cap {meta['search_time_limit_s']} s, "
             f"HiGHS certification {meta['certify_time_limit_s']} s (1 thread, gap {CERTIFY_GAP:g}); "
             f"distance = (search - optimum) / |optimum|, goal <= {100 * GOAL:g} %. "
             f"Total {meta.get('total_s', 0.0):.0f} s" + (f" (resumed after {meta['resumed_after_s']:.0f} s)"
                                                         if meta.get("resumed_after_s") else "")
             + f". Versions: {meta['versions']}.", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cells(r)) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def write(out, rows, meta):
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "instances": rows}, indent=1, allow_nan=False) + "\n")
    out.with_suffix(".md").write_text(markdown(rows, meta))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["reference", "fault-logic-only"])
    parser.add_argument("--formulations", nargs="+", default=["mld-paper", "mld-exact"],
                        choices=("mld-paper", "mld-exact"))
    parser.add_argument("--horizons", nargs="+", type=float, default=[1.0, 2.0, 3.0, 4.0], help="final times, s")
    parser.add_argument("--work-limit", type=int, default=None,
                        help=f"the search's work units (default: the scenario's, else {DEFAULT_WORK_LIMIT})")
    parser.add_argument("--search-time-limit", type=float, default=None,
                        help="the search's clock cap, s (default: the scenario's solver.time_limit_s)")
    parser.add_argument("--certify-time-limit", type=float, default=600.0, help="HiGHS's time limit, s")
    parser.add_argument("--out", default="benchmarks/results/certified.json")
    parser.add_argument("--resume", action="store_true",
                        help="keep the instances --out already holds and run only the others")
    parser.add_argument("--search-only", action="store_true",
                        help="keep the certification of each instance --out holds and run the search again")
    args = parser.parse_args()
    out = Path(args.out)
    meta = {"versions": versions(), "scenarios": args.scenarios, "formulations": args.formulations,
            "horizons_s": args.horizons, "certify_time_limit_s": args.certify_time_limit,
            "certify_gap": CERTIFY_GAP, "certify_threads": 1, "goal_fraction": GOAL,
            "work_limit": args.work_limit, "search_time_limit_s": args.search_time_limit,
            "load_at_start": list(os.getloadavg())}
    print(f"versions: {meta['versions']}; load average {os.getloadavg()}", flush=True)
    certify_options = SolverOptions(time_limit_s=args.certify_time_limit, mip_gap=CERTIFY_GAP, threads=1)
    rows, begun, done = [], time.perf_counter(), {}
    if (args.resume or args.search_only) and out.exists():
        earlier = json.loads(out.read_text())
        done = {(r["scenario"], r["formulation"], r["horizon_s"]): r for r in earlier["instances"]}
        meta["resumed_after_s"] = earlier["meta"].get("total_s") if args.resume else None
    certified = done if args.search_only else {}
    done = {} if args.search_only else done
    for name in args.scenarios:
        shipped = load_scenario(name)
        work_limit = work_limit_of(shipped, args.work_limit)
        cap_s = args.search_time_limit if args.search_time_limit is not None else shipped.solver.time_limit_s
        meta["work_limit"], meta["search_time_limit_s"] = work_limit, cap_s  # the last scenario's, for the md header
        meta.setdefault("per_scenario", {})[name] = {"work_limit": work_limit, "search_time_limit_s": cap_s,
                                                     "search_threads": shipped.solver.threads}
        for horizon_s in args.horizons:
            problem = lp = None
            for formulation in args.formulations:
                if (name, formulation, horizon_s) in done:
                    rows.append(done[name, formulation, horizon_s])
                    continue
                if problem is None:
                    samples = round(SAMPLES_PER_S * horizon_s)
                    scenario = shipped.with_overrides(final_time_s=horizon_s, samples=samples,
                                                      work_limit=work_limit, time_limit_s=cap_s)
                    problem = build_problem(scenario).problem
                    lp = solve_formulation(problem, "constraints",
                                           dataclasses.replace(scenario.solver, backend="highspy"), progress=False)
                row = run_instance(name, horizon_s, formulation, problem, lp, scenario.solver, certify_options,
                                   certified.get((name, formulation, horizon_s)))
                rows.append(row)
                meta["total_s"] = time.perf_counter() - begun
                write(out, rows, meta)
                print(" | ".join(cells(row)), flush=True)
    meta["total_s"] = time.perf_counter() - begun
    write(out, rows, meta)
    print("\n" + " | ".join(COLUMNS))
    for r in rows:
        print(" | ".join(cells(r)))
    off = [r for r in rows if r["within_goal"] is False]
    for r in off:
        print(f"more than {100 * GOAL:g} % off: {r['scenario']} {r['formulation']} {r['horizon_s']:g} s: "
              f"search {r['search_psi_deg']} deg against {r['optimum_deg']} deg ({r['distance_pct']:.3f} %)")
    print(f"total {meta['total_s']:.0f} s; wrote {out} and {out.with_suffix('.md')}")


if __name__ == "__main__":
    main()
