"""Command line: ``python -m flightval trim|...``.

Each subcommand runs one stage of the pipeline and prints a table, or with
``--json`` one JSON object on stdout. Errors the user can act on print one
line on stderr and exit with status 1 (2 for malformed arguments). Every
command runs with Ctrl-C, SIGTERM and SIGHUP handled by
:mod:`flightval.interrupt`: the first prints one line at once and stops the
current solve or replay, the command writes what is finished (marked
interrupted), prints one line and exits with status 128 + the signal's
number (130 for Ctrl-C, 143 for SIGTERM); a second ends the process at once.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from pathlib import Path

from flightval import __version__, console, interrupt
from flightval.aircraft import load_spec
from flightval.errors import FlightvalError
from flightval.formulations import choices as formulation_choices
from flightval.formulations import formulation as find_formulation
from flightval.formulations import sets as formulation_sets
from flightval.linearize import actuator_parameters, classify_modes
from flightval.options import BACKENDS
from flightval.pipeline import linearize_at
from flightval.runfolder import (
    LATERAL_MODEL,
    SUMMARY_FILE,
    TRIM_FILE,
    VALIDATION_FILE,
    new_run_dir,
    newest_run_folder,
    read_run,
    refined_from,
    save_model,
    write_json,
)
from flightval.scenario import DEFAULT_REFINE_ITERATIONS, load_scenario
from flightval.transcription.encoders import ENCODERS
from flightval.trim import trim
from flightval.units import degrees
from flightval.validate import FINAL_STATES, NO_DISTURBANCE, final_state_key

DEFAULT_AIRCRAFT = "twin_turboprop"


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line and no abbreviated options.

    Prefix matching would take an option that does not exist for one that
    does (``--aircraft`` for ``--aircraft-dir``, ``--time`` for ``--time-limit``).
    """

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D102 - argparse's signature
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _add_condition_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--altitude-m", type=float, default=2500.0, help="altitude above sea level, m (default 2500)")
    parser.add_argument("--airspeed-mps", type=float, default=67.0, help="true airspeed, m/s (default 67)")


_AIRCRAFT_HELP = f"the aircraft, a folder NAME/ of --aircraft-dir (default: {DEFAULT_AIRCRAFT})"
#: What --aircraft-dir says of its default, for every command that loads an aircraft.
_AIRCRAFT_DIR_HELP = ("folder that holds the aircraft folders (default: $FLIGHTVAL_AIRCRAFT_DIR if set, else the "
                      "shipped aircraft/)")


def _add_aircraft_options(parser: argparse.ArgumentParser, default: str | None, aircraft_help: str,
                          dir_help: str = "") -> None:
    """The --aircraft NAME / --aircraft-dir DIR pair of every command that loads an aircraft."""
    parser.add_argument("--aircraft", default=default, metavar="NAME", help=aircraft_help)
    parser.add_argument("--aircraft-dir", default=None, metavar="DIR", help=_AIRCRAFT_DIR_HELP + dir_help)


def _print_json(data: dict) -> None:
    json.dump(data, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def _cmd_trim(args: argparse.Namespace) -> int:
    spec = load_spec(args.aircraft, args.aircraft_dir)
    point = trim(spec, args.altitude_m, args.airspeed_mps)
    interrupt.check("during the trim; nothing was printed")
    if args.json:
        _print_json(point.to_dict())
        return 0
    rows = [
        ("angle of attack", f"{degrees(point.alpha_rad):9.4f} deg"),
        ("pitch attitude", f"{degrees(point.theta_rad):9.4f} deg"),
        ("throttle", f"{point.throttle:9.4f}"),
        *((f"{name.replace('_', ' ')}", f"{degrees(value):9.4f} deg") for name, value in point.surfaces_rad.items()),
        ("normal load factor command", f"{point.commands[spec.roles.normal_load_factor]:9.4f} g"),
        ("mass", f"{point.mass_kg:9.1f} kg"),
    ]
    units = {"u_dot": "m/s2", "v_dot": "m/s2", "w_dot": "m/s2",
             "p_dot": "rad/s2", "q_dot": "rad/s2", "r_dot": "rad/s2"}
    print(f"Trim of {point.aircraft}: straight and level at {point.altitude_m:g} m, "
          f"{point.airspeed_mps:g} m/s true airspeed, engines running")
    for label, value in rows:
        print(f"  {label:<28s}{value}")
    print("  residual accelerations")
    for key, value in point.residuals.items():
        print(f"    {key:<26s}{value:10.2e} {units[key]}")
    return 0


def _cmd_linearize(args: argparse.Namespace) -> int:
    spec = load_spec(args.aircraft, args.aircraft_dir)
    found = linearize_at(spec, args.altitude_m, args.airspeed_mps)
    point, model, lateral = found.trim, found.model, found.lateral
    modes = classify_modes(model)
    actuators = {name: dict(zip(("natural_frequency_rad_s", "damping_ratio"), actuator_parameters(model, name)))
                 for name in spec.surfaces}
    interrupt.check("during the linearization; nothing was written")
    run_dir = new_run_dir(args.out, "linearize")
    npz, meta = save_model(model, run_dir)
    save_model(lateral, run_dir, stem=LATERAL_MODEL)
    write_json(run_dir / TRIM_FILE, point.to_dict())
    summary = {
        "run_dir": str(run_dir),
        "states": [{"name": s.name, "unit": s.unit} for s in model.states],
        "inputs": [{"name": s.name, "unit": s.unit} for s in model.inputs],
        "outputs": [{"name": s.name, "unit": s.unit} for s in model.outputs],
        "eigenvalues": [[mode.eigenvalue.real, mode.eigenvalue.imag] for mode in modes],
        "modes": [mode.label for mode in modes],
        "mode_states": [dict(mode.states) for mode in modes],
        "mode_unstable": [mode.unstable for mode in modes],
        "lateral_states": lateral.state_names,
        "lateral_neglected_coupling": lateral.notes["neglected_coupling"],
        "actuators": actuators,
    }
    write_json(run_dir / SUMMARY_FILE, {**summary, "complete": True})  # the folder's completion mark, last
    if args.json:
        _print_json(summary)
        return 0
    print(f"Closed-loop linear model of {spec.name} at {point.altitude_m:g} m, {point.airspeed_mps:g} m/s "
          f"({len(model.states)} states, {len(model.inputs)} inputs, {len(model.outputs)} outputs)")
    print("  states: " + ", ".join(f"{s.name} [{s.unit}]" for s in model.states))
    print("  inputs: " + ", ".join(f"{s.name} [{s.unit}]" for s in model.inputs))
    print("  eigenvalues (1/s)                          mode                                  lives in (share)")
    for mode in modes:
        lam, freq = mode.eigenvalue, abs(mode.eigenvalue)
        detail = f"wn {freq:7.3f} rad/s, zeta {-lam.real / freq:6.3f}" if abs(lam.imag) > 1e-9 else ""
        states = ", ".join(f"{name} {share:.2f}" for name, share in mode.states)
        print(f"    {lam.real:10.4f} {lam.imag:+10.4f}j   {detail:<32s} {mode.label:<37s} {states}"
              + ("  UNSTABLE" if mode.unstable else ""))
    print("  actuators read back from the model:")
    for name, a in actuators.items():
        print(f"    {name:<14s} wn {a['natural_frequency_rad_s']:7.3f} rad/s, zeta {a['damping_ratio']:.4f}")
    entry = lateral.notes.get("neglected_coupling_entry")
    print(f"  lateral subsystem ({len(lateral.states)} states): neglected coupling "
          f"{lateral.notes['neglected_coupling']:.2e} of its largest entry"
          + (f" (d {entry[0]}/dt from {entry[1]}: {entry[2]:.3g})" if entry else ""))
    print(f"  wrote {npz}, {meta} and the lateral model beside them")
    return 0


def _cmd_optimize(args: argparse.Namespace) -> int:
    from flightval.optimize import run_optimize

    scenario = load_scenario(args.scenario).with_overrides(
        aircraft=args.aircraft, time_limit_s=args.time_limit, backend=args.solver, encoding=args.encoding,
        refine_iterations=args.refine, refine_time_limit_s=args.refine_time_limit, work_limit=args.work_limit,
        refine_work_limit=args.refine_work_limit)
    scenario = _threads_of_this_machine(scenario)
    run = run_optimize(scenario, [args.formulation], out=args.out, aircraft_dir=args.aircraft_dir,
                       progress=not args.quiet)
    errors = list(run.errors)
    nonlinear, validation = {}, None
    # the replay needs a solved formulation: the run folder's summary says which are
    if not args.no_validate and not interrupt.requested() and read_run(run.run_dir).solved:
        from flightval.validate import validate_run

        try:
            validation = validate_run(run.run_dir, progress=not args.quiet)  # the run's own copy of the aircraft
        except interrupt.Interrupted:
            pass  # before anything was flown: the run folder is whole, only not validated
        else:
            nonlinear = {name: {"psi_tf_nonlinear_deg": r.psi_tf_nonlinear_deg,
                                "objective_nonlinear": r.objective_nonlinear(scenario.objective),
                                **{key: r.final_states()[key] for key in _FLOWN_FINAL_KEYS}}
                         for name, r in validation.results.items()}
            errors += validation.errors
    unflown = dict.fromkeys(("psi_tf_nonlinear_deg", "objective_nonlinear", *_FLOWN_FINAL_KEYS))
    table = {name: {**row, **nonlinear.get(name, unflown)} for name, row in run.summaries().items()}
    refined = {name: refinement.summary() for name, refinement in run.refinements.items()}
    stopped = _optimize_interrupted(run, validation, args.no_validate) if interrupt.requested() else None
    if args.json:
        formulations = {name: {**{k: row[k] for k in _OPTIMIZE_JSON_KEYS},
                               **({k: refined[name][k] for k in _REFINE_KEYS} if name in refined else {})}
                        for name, row in table.items()}
        _print_json({"run_dir": str(run.run_dir), **formulations, "errors": errors, "interrupted": stopped or False})
    else:
        _print_optimize_table(scenario, table, refined, "flown" if nonlinear else "stopped" if stopped else None)
        print(f"  wrote {run.run_dir}")
    for message in errors:
        print(f"flightval optimize: error: {message}", file=sys.stderr)
    if stopped:
        print(f"flightval optimize: {stopped}", file=sys.stderr)
        return interrupt.exit_status()
    return 1 if errors else 0


#: How the table names what stopped a search (the summary's ``limit_hit``).
_LIMIT_WORDS = {None: "none (it ended)", "work": "work (reproducible)", "time": "clock (not reproducible)"}
#: The roll-out's states at tf as JSBSim flew them: optimize's table and ``--json`` show them.
_FLOWN_FINAL_KEYS = tuple(final_state_key(state, "nonlinear") for state in FINAL_STATES)
#: What ``optimize --json`` says of each formulation: ``psi_tf_*`` are the heading change whatever the objective,
#: ``objective_*`` and ``dual_bound`` the objective's state in its unit (``objective_unit``) and sense.
_OPTIMIZE_JSON_KEYS = ("psi_tf_deg", "psi_tf_simulated_deg", "psi_tf_nonlinear_deg", "status", "solve_time_s", "gap",
                       "dual_bound_deg", "limit_hit", "clock_stops", "work", "work_limit", "objective_state",
                       "objective_sense", "objective_unit", "objective_value", "objective_simulated",
                       "objective_nonlinear", "dual_bound",
                       *_FLOWN_FINAL_KEYS)
#: What ``optimize --json`` adds per formulation when it was refined on the nonlinear aircraft.
_REFINE_KEYS = ("psi_tf_refined_deg", "psi_tf_refined_nonlinear_deg", "objective_refined",
                "objective_refined_nonlinear", "refine_iterations", "refine_converged",
                "refine_stopped_by", "refine_message")


def _print_optimize_table(scenario, table: dict, refined: dict, flown: str | None) -> None:
    """optimize's table: one row per formulation; the refined columns where refinement ran.

    ``flown`` says whether the commands were flown in JSBSim: "flown", "stopped" (Ctrl-C) or None (--no-validate).
    """
    objective = scenario.objective
    print(f"Scenario '{scenario.name}': {objective.words} at "
          f"tf = {scenario.horizon.final_time_s:g} s, N = {scenario.horizon.samples}, "
          f"{scenario.horizon.discretization}, solver {scenario.solver.backend}, "
          f"encoding {scenario.solver.encoding}")
    extra = f"{'refined':>10s}{'ref. flown':>11s}" if refined else ""
    print(f"  {'formulation':<13s}{objective.label:>14s}{'simulated':>11s}{'nonlinear':>11s}{extra}"
          f"{_final_headers(('',))}{'time s':>9s}  {'status':<11s}{'gap':>11s}{'work':>10s}  limit")
    for name, row in table.items():
        gap = f"{100 * row['gap']:.2f} %" if row["gap"] is not None else "-"
        columns = (f"{_num(refined[name]['objective_refined'], '10.3f')}"
                   f"{_num(refined[name]['objective_refined_nonlinear'], '11.3f')}") if name in refined else ""
        print(f"  {name:<13s}{_num(row['objective_value'], '14.3f')}{_num(row['objective_simulated'], '11.3f')}"
              f"{_num(row['objective_nonlinear'], '11.3f')}{columns}{_final_columns(row, ('nonlinear',))}"
              f"{_num(row['solve_time_s'], '9.1f')}  "
              f"{row['status']:<11s}{gap:>11s}{row['work']:>10d}  {_LIMIT_WORDS[row['limit_hit']]}")
    print("  work: work units spent (one per LP iteration; README, \"Same inputs, same answer\"); limit: what "
          "stopped the search")
    if any(row["limit_hit"] == "time" for row in table.values()):
        print("  the clock stopped a search: that answer depends on the machine's speed and load (give the scenario "
              "a solver.work_limit, or raise its time_limit_s, the safety cap)")
    gaps = [f"{name} {100 * row['gap']:.0f} %" for name, row in table.items() if row["gap"] is not None]
    print("  quality: " + (f"HiGHS's bound leaves a gap of {', '.join(gaps)}" if gaps else "no bound was computed")
          + "; on the instances HiGHS closes, the search's distance to the certified optimum is measured by "
          "benchmarks/certified.py (README, \"How good the answer is\")")
    print("  simulated: the same command through the exact discrete actuator rule")
    print(f"  {_FINAL_LEGEND}: flown in JSBSim (the terminal conditions hold them on the linear model)")
    print({"flown": "  nonlinear: the same command flown in JSBSim (full 6-DoF, actuators saturating)",
           "stopped": f"  nonlinear: not flown ({interrupt.cause()})"}.get(
        flown, "  nonlinear: not flown (--no-validate); `python -m flightval validate` flies it"))
    if refined:
        print("  refined: the command refined on JSBSim (README, \"Refine\"), its prediction; ref. flown: its flight")
        for summary in refined.values():
            print(f"  {summary['refine_message']}")


def _optimize_interrupted(run, validation, no_validate: bool) -> str:
    """The one line optimize prints after Ctrl-C: when it came, what was kept, what the run folder says."""
    if run.interrupted_run:
        kept = [f"{name} {r.solve.status} {r.as_asked(r.solve.objective):.3f} {r.objective.displayed_unit}"
                for name, r in run.results.items()
                if r.solve.has_solution]
        return (f"interrupted ({interrupt.cause()}) during {run.interrupted}; "
                f"kept {', '.join(kept) or 'no solution'}"
                + (f"; not run: {', '.join(run.not_run)}" if run.not_run else "")
                + "".join(f"; {r.message}" for r in run.refinements.values() if r.interrupted)
                + (f"; not refined: {', '.join(run.not_refined)}" if run.not_refined else "")
                + f"; {run.run_dir / SUMMARY_FILE} marks the run interrupted")
    if validation is None:
        return (f"interrupted ({interrupt.cause()}) after the last solve; {run.run_dir} is complete"
                + ("" if no_validate else f", not flown in JSBSim (`python -m flightval validate {run.run_dir}`)"))
    return (f"interrupted ({interrupt.cause()}) during the replay in JSBSim; {run.run_dir} is complete, "
            f"{_validation_interrupted(validation)}")


def _validation_interrupted(validation) -> str:
    """What an interrupted validation kept, and where its validation.json says so."""
    flown = [name for name, r in validation.results.items() if r.replay.status != "interrupted"]
    stopped = [name for name, r in validation.results.items() if r.replay.status == "interrupted"]
    return (f"flown: {', '.join(flown) or 'none'}"
            + (f"; stopped: {', '.join(stopped)}" if stopped else "")
            + (f"; not flown: {', '.join(validation.not_flown)}" if validation.not_flown else "")
            + f"; {validation.folder / VALIDATION_FILE} marks the validation "
            + ("interrupted" if validation.interrupted else "complete"))


def _threads_of_this_machine(scenario):
    """``scenario`` with at most as many HiGHS threads as this machine has processors, saying so if it lowers them.

    A file written on a larger machine still runs here; more threads than
    processors only slow HiGHS down, and the run folder records the threads used.
    """
    processors = os.cpu_count() or 1
    if scenario.solver.threads <= processors:
        return scenario
    print(f"flightval optimize: note: scenario {scenario.source or scenario.name}: solver.threads = "
          f"{scenario.solver.threads}, but this machine has {processors} processors; using {processors}",
          file=sys.stderr)
    return scenario.with_overrides(threads=processors)


#: What the final-state columns' headers name, and in which units.
_FINAL_LEGEND = "phi(tf) deg, p(tf), r(tf) deg/s"


def _final_headers(kinds: tuple[str, ...]) -> str:
    """The headers of :data:`flightval.validate.FINAL_STATES` at tf, one per state and kind ('' or 'flown')."""
    return "".join(f"{kind or f'{state}(tf)':>9s}" for state in FINAL_STATES for kind in kinds)


def _final_columns(row: dict, kinds: tuple[str, ...]) -> str:
    """A row's :data:`flightval.validate.FINAL_STATES` at tf, per state and kind ("linear", "nonlinear")."""
    return "".join(_num(row.get(final_state_key(state, kind)), "9.3f") for state in FINAL_STATES for kind in kinds)


def _num(value: float | None, fmt: str) -> str:
    """``value`` formatted, or a right-aligned "-" of the same width for no value."""
    width = int(fmt.lstrip("+").split(".")[0])
    return format(value, fmt) if value is not None else format("-", f">{width}")


def _cmd_validate(args: argparse.Namespace) -> int:
    from flightval.validate import validate_run

    run_dir = args.run_dir if args.run_dir is not None else newest_run_folder(args.runs_dir)
    validation = validate_run(run_dir, aircraft=args.aircraft, aircraft_dir=args.aircraft_dir,
                              progress=not args.quiet)
    scenario = validation.run.scenario
    table = {name: r.summary(scenario) for name, r in validation.results.items()}
    stopped = (f"interrupted ({interrupt.cause()}); {_validation_interrupted(validation)}" if interrupt.requested()
               else None)
    if args.json:
        _print_json({"run_dir": str(validation.run.path), "validation_dir": str(validation.folder), **table,
                     "aircraft_differs_from_run": validation.aircraft_differs, "errors": validation.errors,
                     "interrupted": stopped or False})
    else:
        flown, differs = validation.aircraft, len(validation.aircraft_differs)
        aircraft = (f"{flown.name}, the run's copy" if flown.is_relative_to(validation.run.path.resolve()) else
                    f"{flown.name} of {flown.parent}, " + (f"differing from the run's copy in {differs} file(s)"
                                                           if differs else "identical to the run's copy"))
        print(f"Replay in JSBSim of {validation.run.path}: {aircraft}, full 6-DoF, from the trim, "
              "the scenario's actuator limits")
        width = max(13, *(len(name) + 1 for name in table))  # a refined entry's name is longer
        print(f"  {'formulation':<{width}s}{'psi(tf) deg':>12s}{'nonlinear':>11s}{'difference':>12s}"
              f"{_final_headers(('', 'flown'))}{'altitude m':>12s}{'airspeed m/s':>15s}  status")
        for name, row in table.items():
            ok = row["status"] == "ok"
            airspeed = "{:.1f} to {:.1f}".format(*row["airspeed_range_mps"]) if ok else "-"
            print(f"  {name:<{width}s}{_num(row['psi_tf_linear_deg'], '12.3f')}"
                  f"{_num(row['psi_tf_nonlinear_deg'], '11.3f')}"
                  f"{_num(row.get('psi_tf_difference_deg'), '+12.3f')}{_final_columns(row, ('linear', 'nonlinear'))}"
                  f"{_num(row.get('altitude_change_tf_m'), '+12.1f')}"
                  f"{airspeed:>15s}  {row['status']}")
        print("  psi(tf): the optimizer's (linear) heading change; nonlinear: the same command in JSBSim;")
        if any(refined_from(name) for name in table):
            print("  <formulation>-refined: the command refined on JSBSim; "
                  "its psi(tf) is the refined model's prediction")
        print("  difference: nonlinear - linear; altitude: change at tf; airspeed: range over the replay")
        print(f"  {_FINAL_LEGEND}: the optimizer's (linear) at tf; flown: the same in JSBSim")
        print(f"  wrote {', '.join(Path(r.files['nonlinear_csv']).name for r in validation.results.values())}, "
              f"{VALIDATION_FILE}, validation_*.png/pdf and JSBSim scripts in jsbsim/scripts/ into {validation.folder}")
    for message in validation.errors:
        print(f"flightval validate: error: {message}", file=sys.stderr)
    if stopped:
        print(f"flightval validate: {stopped}", file=sys.stderr)
        return interrupt.exit_status()
    return 1 if validation.errors else 0


def _positive_int(text: str) -> int:
    """An argparse type: an integer of at least 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    """An argparse type: a finite number above 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got '{text}'") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _cmd_sweep(args: argparse.Namespace) -> int:
    from flightval.sweep import SweepInterrupted, errors_of, format_table, load_sweep, run_sweep, summary_for_json

    if args.scheduler is not None and args.workers is not None:
        raise FlightvalError("--workers sizes a local cluster; with --scheduler the workers are those started "
                             "with `dask worker ADDRESS`: give one of the two")
    spec = load_sweep(args.sweep)
    if args.aircraft is not None:
        # the base scenario's aircraft is the one checked and shipped to the workers; a [vary] key with one
        # value is an override every case shares, which sweep.toml records
        spec = dataclasses.replace(spec, base=spec.base.with_overrides(aircraft=args.aircraft),
                                   vary={**spec.vary, "aircraft": [args.aircraft]})
    try:
        run = run_sweep(spec, out=args.out, workers=args.workers, scheduler=args.scheduler,
                        aircraft_dir=args.aircraft_dir)
    except (SweepInterrupted, KeyboardInterrupt) as stop:
        print(f"flightval sweep: {stop or 'interrupted; finished cases are kept; rerun the same command to resume'}",
              file=sys.stderr)
        return interrupt.exit_status()
    if args.json:
        _print_json(summary_for_json(run))
    else:
        print("\n".join(format_table(run)))
    errors = errors_of(run)
    for message in errors:
        print(f"flightval sweep: error: {message}", file=sys.stderr)
    return 1 if errors else 0


def _cmd_replan(args: argparse.Namespace) -> int:
    from flightval.perturbations import WindStep
    from flightval.replan import ReplanSettings, run_replan

    scenario = load_scenario(args.scenario).with_overrides(aircraft=args.aircraft, work_limit=args.work_limit)
    scenario = _threads_of_this_machine(scenario)
    defaults = ReplanSettings()
    settings = ReplanSettings(interval_s=args.interval, plan_step_s=args.plan_step, block_steps=args.block_steps,
                              work_limit=args.plan_work_limit,
                              time_limit_s=args.plan_time_limit or defaults.time_limit_s)
    disturbance = NO_DISTURBANCE if args.wind_step is None else WindStep(*args.wind_step)
    replanned, run_dir, summary = run_replan(scenario, find_formulation(args.formulation).name, settings, out=args.out,
                                             aircraft_dir=args.aircraft_dir, disturbance=disturbance,
                                             progress=not args.quiet)
    if args.json:
        _print_json({key: summary[key] for key in _REPLAN_JSON_KEYS})
    else:
        _print_replan_table(scenario, summary)
        print(f"  wrote {run_dir}")
    if replanned.interrupted:
        print(f"flightval replan: interrupted ({interrupt.cause()}) at t = {replanned.flight.time_s[-1]:g} s; "
              f"{run_dir} keeps the flight and the {len(replanned.plans)} plans made up to then, its summary.json "
              "marked interrupted", file=sys.stderr)
        return interrupt.exit_status()
    if replanned.stopped_by is not None:
        print(f"flightval replan: error: the re-planned flight left the envelope {replanned.stopped_by}; "
              f"{run_dir} keeps it", file=sys.stderr)
        return 1
    return 0


#: What ``replan --json`` prints (summary.json has these and the scenario, versions and every plan).
_REPLAN_JSON_KEYS = ("run_dir", "formulation", "settings", "start_plan", "replanned", "open_loop",
                     "terminal_tolerance", "plans_made", "accepted", "work", "limits_hit", "realtime_factor_max",
                     "realtime_factor_median", "realtime_factor_in_flight_max", "realtime_factor_in_flight_median",
                     "stopped_by")


def _print_replan_table(scenario, summary: dict) -> None:
    """replan's table: the start plan open loop against the re-planned flight, and the plans in numbers."""
    objective, settings = scenario.objective, summary["settings"]
    print(f"Scenario '{scenario.name}': {objective.words} at tf = {scenario.horizon.final_time_s:g} s, "
          f"{summary['formulation']} re-planned every {settings['interval_s']:g} s on a {settings['plan_step_s']:g} s "
          f"grid, {settings['work_limit']} work units per solve")
    print(f"  {'flight':<24s}{objective.label:>14s}{_final_headers(('',))}  within tolerance")
    for label, key in (("start plan, open loop", "open_loop"), ("re-planned", "replanned")):
        row = summary[key]
        if row is None:
            continue
        within = {True: "yes", False: "no", None: "-"}[row["within_terminal_tolerance"]]
        print(f"  {label:<24s}{_num(row['objective_nonlinear'], '14.3f')}{_final_columns(row, ('nonlinear',))}"
              f"  {within}")
    print(f"  plans: {summary['plans_made']} made, {summary['accepted']} replaced the plan in force, {summary['work']} "
          f"work units; real-time factor (plan time / interval) worst {_num(summary['realtime_factor_max'], '4.2f')}, "
          f"median {_num(summary['realtime_factor_median'], '4.2f')}; in flight worst "
          f"{_num(summary['realtime_factor_in_flight_max'], '4.2f')}")
    if summary["limits_hit"]:
        print(f"  a plan's solve was stopped by: {', '.join(summary['limits_hit'])}"
              + (" (the clock: that flight depends on the machine's load)" if "time" in summary["limits_hit"] else ""))
    print(f"  {_FINAL_LEGEND}: flown in JSBSim; tolerance: the scenario's [terminal_tolerance]")


def build_parser() -> argparse.ArgumentParser:
    """The ``flightval`` argument parser with all subcommands."""
    parser = _Parser(
        prog="flightval",
        description=("Optimal command profiles for an aircraft whose actuators saturate, "
                     "validated on the nonlinear JSBSim model. Stages: trim -> linearize -> "
                     "optimize -> validate."),
        epilog="Run 'python -m flightval COMMAND --help' for a command's options.")
    parser.add_argument("--version", action="version", version=f"flightval {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_trim_command(commands)
    _add_linearize_command(commands)
    _add_optimize_command(commands)
    _add_validate_command(commands)
    _add_sweep_command(commands)
    _add_replan_command(commands)
    return parser


def _add_trim_command(commands) -> None:
    """The ``trim`` command: straight and level flight, printed as a table or JSON."""
    p = commands.add_parser("trim", help="trim straight and level flight and print the trim table",
                            description=("Trim the aircraft in straight and level flight with the engines "
                                         "running and the flight control system in the loop."))
    _add_condition_options(p)
    p.add_argument("--json", action="store_true", help="print the trim as one JSON object")
    _add_aircraft_options(p, DEFAULT_AIRCRAFT, _AIRCRAFT_HELP)
    p.set_defaults(handler=_cmd_trim)


def _add_linearize_command(commands) -> None:
    """The ``linearize`` command: the closed loop linearized at the trim, written to a run folder."""
    p = commands.add_parser("linearize", help="linearize the closed loop at the trim and write the model",
                            description=("Trim, then linearize the closed loop (airframe, inner loops, "
                                         "actuators) by central differences of JSBSim's own derivatives. "
                                         "Writes linear_model.npz/.json and lateral_model.npz/.json into a "
                                         "new run folder."))
    _add_condition_options(p)
    p.add_argument("--out", default=None, help="folder that collects run folders (default: runs/)")
    p.add_argument("--json", action="store_true", help="print states, inputs, outputs and eigenvalues as JSON")
    _add_aircraft_options(p, DEFAULT_AIRCRAFT, _AIRCRAFT_HELP)
    p.set_defaults(handler=_cmd_linearize)


def _add_optimize_command(commands) -> None:
    """The ``optimize`` command: the scenario's problem per formulation, written to a run folder."""
    p = commands.add_parser("optimize", help="optimal commands: saturation as constraints (LP) against MLD (MILP)",
                            description=("Solve the scenario's optimal control problem with actuator "
                                         "saturation as state constraints (an LP) and as mixed logical "
                                         "dynamics (a MILP), and write both into a new run folder: "
                                         "scenario, trim, models, CSV time histories, figures, summary.json."))
    p.add_argument("--scenario", default=None,
                   help="scenario TOML file or shipped scenario name (default: the reference scenario)")
    p.add_argument("--formulation", default="both",
                   choices=formulation_choices(),
                   help="which problem to solve (default: both; mld is the paper's Algorithm 1)")
    p.add_argument("--time-limit", type=float, default=None,
                   help="MILP time limit, s (default: the scenario's solver.time_limit_s; the LP has its own, "
                        "solver.lp_time_limit_s); with a work limit, a safety cap")
    p.add_argument("--work-limit", type=_positive_int, default=None, metavar="UNITS",
                   help="MILP work limit in work units, one per LP iteration (default: the scenario's "
                        "solver.work_limit): the same answer on any machine, idle or loaded")
    p.add_argument("--solver", default=None, choices=BACKENDS,
                   help="HiGHS through highspy (MIP start) or through CasADi (default: the scenario's)")
    p.add_argument("--encoding", default=None, choices=ENCODERS.names(),
                   help="the MLD logic as big-M rows or as the convex hull of each block's disjunction "
                        "(default: the scenario's)")
    p.add_argument("--out", default=None, help="folder that collects run folders (default: runs/)")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--no-validate", action="store_true",
                   help="do not fly the optimal commands in JSBSim afterwards (see the validate command)")
    p.add_argument("--refine", type=_positive_int, nargs="?", const=DEFAULT_REFINE_ITERATIONS, default=None,
                   metavar="N",
                   help="refine each optimal command on the nonlinear aircraft until it is stationary, at most N "
                        f"iterations (default {DEFAULT_REFINE_ITERATIONS}; the scenario's [refine] otherwise)")
    p.add_argument("--refine-time-limit", type=float, default=None, metavar="S",
                   help="seconds the refinement of one formulation may take (default: the scenario's "
                        "[refine] time_limit_s, else the MILP time limit per iteration)")
    p.add_argument("--refine-work-limit", type=_positive_int, default=None, metavar="UNITS",
                   help="work units the refinement of one formulation may take (default: the scenario's "
                        "[refine] work_limit, else a tenth of the MILP work limit per iteration)")
    _add_aircraft_options(p, None, "the aircraft, a folder NAME/ of --aircraft-dir, instead of the scenario's "
                                   "aircraft key (checked against the scenario as a file would be)")
    p.set_defaults(handler=_cmd_optimize)


def _add_validate_command(commands) -> None:
    """The ``validate`` command: an optimize run's commands flown in JSBSim."""
    p = commands.add_parser("validate", help="fly an optimize run's commands in JSBSim: linear against nonlinear",
                            description=("Replay each formulation's optimal command of an optimize run folder in "
                                         "JSBSim (full nonlinear 6-DoF from the trim, zero-order hold, the "
                                         "scenario's actuator limits) on the copy of the aircraft the run "
                                         "stored, and write beside it <formulation>_nonlinear.csv, "
                                         "validation.json, validation_*.png/pdf and a JSBSim root with one "
                                         "script per formulation that JSBSim flies alone. An earlier "
                                         "validation is never written over: a later one goes into a new "
                                         "validation-<n>/ of the run folder, the highest n the newest."))
    p.add_argument("run_dir", nargs="?", default=None, metavar="RUN_DIR",
                   help="an optimize run folder (default: the newest in --runs-dir)")
    p.add_argument("--runs-dir", default=None, help="where to look for the newest run folder (default: runs/)")
    p.add_argument("--json", action="store_true", help="print the comparison as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    _add_aircraft_options(p, None, "fly aircraft NAME (default: the run's) from --aircraft-dir instead of the "
                                   "copy the run stored; a line on stderr says in which files they differ",
                          "; without --aircraft and --aircraft-dir, validate flies the run's copy and reads "
                          "neither")
    p.set_defaults(handler=_cmd_validate)


def _add_sweep_command(commands) -> None:
    """The ``sweep`` command: many cases and Monte Carlo replays as Dask tasks."""
    p = commands.add_parser("sweep", help="many cases of a scenario (and Monte Carlo replays) on Dask",
                            description=("Run every case of a sweep file (a base scenario, a grid of varied "
                                         "scenario keys, solver overrides, an optional Monte Carlo table) as "
                                         "tasks on Dask: a LocalCluster, or the scheduler at --scheduler. Writes "
                                         "one run folder per case, cases.csv, draws.csv, figures and summary.json; "
                                         "rerun the same command to resume."))
    p.add_argument("sweep", metavar="SWEEP", help="sweep TOML file or shipped sweep name (flightval/sweeps/)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes of the local Dask cluster (default: the CPU count)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://host:8786, instead of a local cluster")
    p.add_argument("--out", default=None, help="the sweep folder (default: runs/sweep-<name>)")
    p.add_argument("--json", action="store_true", help="print sweep_dir, engine and every case as one JSON object")
    _add_aircraft_options(p, None, "the aircraft, a folder NAME/ of --aircraft-dir, instead of the base scenario's "
                                   "`aircraft` (every case is checked against it)")
    # the sweep's client waits on Dask, which only a KeyboardInterrupt stops
    p.set_defaults(handler=_cmd_sweep, stop_handling=dict(
        stopping="cancelling the cases under way; the finished ones are kept", raise_keyboard_interrupt=True))


def _add_replan_command(commands) -> None:
    """The ``replan`` command: the formulation as a shrinking-horizon controller flown in JSBSim."""
    p = commands.add_parser("replan", help="fly the scenario in JSBSim, planning the rest of the horizon again "
                                           "every interval from the measured state",
                            description=("Solve the scenario's formulation open loop (the start plan), then fly it "
                                         "in JSBSim and, every --interval seconds, plan the rest of the horizon "
                                         "again from JSBSim's state: the closed loop linearized along the plan's "
                                         "continuation, the formulation solved on it within a work budget, the "
                                         "new plan kept if it flies better in a second JSBSim (README, "
                                         "\"Re-plan\"). Writes a new run folder: the flight, every "
                                         "plan, figures, summary.json."))
    p.add_argument("--scenario", default=None,
                   help="scenario TOML file or shipped scenario name (default: the reference scenario)")
    p.add_argument("--formulation", default="mld-paper", choices=[c for c in formulation_choices()
                                                                  if c not in formulation_sets()],
                   help="the formulation every plan solves (default: mld-paper)")
    p.add_argument("--interval", type=_positive_float, default=1.0, metavar="S",
                   help="seconds between plans (default 1)")
    p.add_argument("--plan-step", type=_positive_float, default=0.2, metavar="S",
                   help="the plan grid's step, a whole number of the scenario's samples (default 0.2)")
    p.add_argument("--block-steps", type=_positive_int, default=1, metavar="N",
                   help="plan steps over which an MLD formulation's binaries are held (default 1)")
    p.add_argument("--plan-work-limit", type=_positive_int, default=None, metavar="UNITS",
                   help="work units per solve, at most three solves a plan (default: 2 %% of the scenario's "
                        "solver.work_limit)")
    p.add_argument("--plan-time-limit", type=_positive_float, default=None, metavar="S",
                   help="each solve's safety cap on the clock, s (default 60)")
    p.add_argument("--work-limit", type=_positive_int, default=None, metavar="UNITS",
                   help="the start plan's MILP work limit (default: the scenario's solver.work_limit)")
    p.add_argument("--wind-step", type=float, nargs=3, default=None, metavar=("T_S", "NORTH_MPS", "EAST_MPS"),
                   help="a steady wind (north, east, m/s, the way the air moves) that starts at T_S and blows on: "
                        "a disturbance the start plan flown open loop cannot answer")
    p.add_argument("--out", default=None, help="folder that collects run folders (default: runs/)")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    _add_aircraft_options(p, None, "the aircraft, a folder NAME/ of --aircraft-dir, instead of the scenario's "
                                   "aircraft key")
    p.set_defaults(handler=_cmd_replan)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    with interrupt.handling(f"flightval {args.command}", **getattr(args, "stop_handling", {})):
        try:
            return args.handler(args)
        except interrupt.Interrupted as stopped:  # the exit status says which signal: read it before handling ends
            print(f"flightval {args.command}: interrupted ({interrupt.cause()}) {stopped}", file=sys.stderr)
            return interrupt.exit_status()
        except BrokenPipeError:
            # the reader went away (``| head``): nothing is wrong with the run; silence the flush at exit
            console.point_at("devnull", (sys.stdout.fileno(),))
            return 0
        except FlightvalError as error:
            print(f"flightval {args.command}: error: {error}", file=sys.stderr)
            return 1
