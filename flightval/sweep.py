"""The sweep stage: one scenario over a grid of cases, and Monte Carlo replays of their commands, on Dask.

A sweep file names a base scenario, a ``[vary]`` table of dotted scenario keys
with lists of values (the cases are their product), ``[solver]`` overrides,
the formulations, an optional ``[criteria]`` table (:mod:`flightval.criteria`),
an optional ``[refine]`` table (a scenario's: each case's commands refined on
JSBSim, :mod:`flightval.refine`), an optional ``[monte_carlo]`` table
(:mod:`flightval.perturbations`), an optional ``[worst_case]`` table
(:mod:`flightval.worst_case`) and an optional ``[replan]`` table (which
formulations each case also flies re-planned in flight, and how:
:mod:`flightval.replan`). Every case is validated as a scenario before
anything is submitted.

Each case is one task (:func:`case_task`): trim, linearize, optimize every
formulation and replay in JSBSim, in a temporary folder on the worker, whose
files come back as bytes with the case's numbers; the client writes them
into the sweep folder. With ``[refine]`` a case's refined commands are entries
of their own, ``<formulation>-refined``, flown like the others; with
``[replan]`` each formulation it names is flown re-planned from its
command (the refined one where one was kept) as the entry
``<formulation>-replanned``. Each Monte Carlo draw is one task
(:func:`draw_task`) flying the case's commands, the refined ones too, and
the re-planned flights, in perturbed conditions. Once a case's draws are
back, each of its commands has its worst case searched, one search after
another, each population a batch of flight tasks. Tasks are pure functions
of their inputs, with one HiGHS thread each. The engine is Dask
(``dask.distributed``): a ``LocalCluster`` by default, or the scheduler at
``--scheduler``.

The sweep folder::

    sweep.toml                the sweep as used
    cases/NNN-<parameters>/   one run folder per case (optimize's and validate's files),
                              case.json (written last: the case is complete), monte_carlo.json
    cases.csv                 one row per case
    draws.csv, draws_percentiles.csv        Monte Carlo: one row per draw and formulation; percentiles
    cases/NNN-<parameters>/worst_case-<formulation>/   with [worst_case]: the worst flight's CSV and figure,
                              worst_case.json (written last)
    worst_case.csv            with [worst_case]: one row per case and formulation
    envelope.png/.pdf, monte_carlo.png/.pdf figures (:mod:`flightval.sweep_plots`), and
    criteria_map.png/.pdf                   with a [criteria] table: which cases pass
    summary.json              versions, engine, workers, wall time, per-task times, failures

A sweep resumes: a case with its ``case.json`` is read back, not computed
again; a case that failed, or was interrupted, is computed again (a failure
is retried once per run, then reported).
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import importlib.util
import itertools
import json
import logging
import os
import re
import shutil
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from flightval import interrupt
from flightval.clearance import criteria_summary, statements, summary_line
from flightval.criteria import ALL_PASSED, Criterion, criteria_from_table, flight_columns
from flightval.errors import FlightvalError
from flightval.formulations import expand
from flightval.objective import Objective
from flightval.perturbations import MonteCarlo, monte_carlo_from_dict, payload_index, perturb
from flightval.pipeline import build_problem
from flightval.replan import ReplanSettings, plans_summary, replan_flight
from flightval.runfolder import (
    DEFAULT_RUNS_DIR,
    history_file,
    make_folder,
    nonlinear_file,
    read_run,
    read_time_history,
    refined_name,
    replanned_from,
    replanned_name,
    versions,
    write_figures,
    write_json,
    write_table,
    write_text,
)
from flightval.scenario import Scenario, load_scenario, refine_from_table
from flightval.tasks import pack, quiet_worker, unpack, worker_name
from flightval.toml_table import Invalid
from flightval.trim import TrimPoint
from flightval.units import RAD_TO_DEG, degrees, radians
from flightval.worst_case import (
    WorstCase,
    read_result,
    result_lines,
    result_row,
    search,
    worst_case_from_dict,
    write_result,
)

#: Where the shipped sweeps live; a bare name given to :func:`load_sweep` is looked up here.
SHIPPED_SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"
SWEEP_KEYS = ("name", "description", "scenario", "formulations", "solver", "vary", "criteria", "refine",
              "monte_carlo", "worst_case", "replan")
#: HiGHS threads of every case: one per task, so that workers sharing a machine do not fight over its cores.
CASE_THREADS = 1
#: A failed task is submitted again this many times before it is reported.
RETRIES = 1
PERCENTILES = (5, 25, 50, 75, 95)
CASE_MARK = "case.json"
#: A sweep file's tables that each case's scenario takes, added to the base scenario's tables of the same name.
SCENARIO_TABLES = ("criteria", "refine")
MONTE_CARLO_FILE = "monte_carlo.json"


class SweepInterrupted(Exception):
    """Ctrl-C during a sweep: the finished cases are kept; the message says how many."""


# --- the sweep file ----------------------------------------------------------

@dataclass(frozen=True)
class SweepReplan:
    """A sweep's ``[replan]`` table, validated: the formulations each case re-plans in flight (names, resolved),
    the settings of every re-planned flight, and the table as the file gives it (what sweep.toml records)."""

    formulations: tuple[str, ...]
    settings: ReplanSettings
    table: dict

    @property
    def entries(self) -> list[str]:
        """The entries ``<formulation>-replanned``, in formulation order."""
        return [replanned_name(name) for name in self.formulations]

    def to_task(self) -> dict:
        """What a case's or a draw's task takes: the formulations and the table (plain data)."""
        return {"formulations": list(self.formulations), "table": dict(self.table)}


def replan_from_table(data, formulations: tuple[str, ...], where: str) -> SweepReplan:
    """A sweep file's ``[replan]`` table: ``formulations`` (names or aliases among the sweep's ``formulations``;
    default all of them) and the keys of :meth:`flightval.replan.ReplanSettings.from_table` (s, deg).

    Raises
    ------
    FlightvalError
        One line naming ``where`` and the key: not a table, an unknown key, a value of the wrong type, a
        formulation unknown or not the sweep's.
    """
    settings = ReplanSettings.from_table(data, where)
    names = _formulation_names(data.get("formulations", list(formulations)), "replan.formulations", where)
    outside = [name for name in names if name not in formulations]
    if outside:
        raise FlightvalError(f"{where}: replan.formulations: '{outside[0]}' is not among the sweep's formulations "
                             f"({', '.join(formulations)})")
    return SweepReplan(names, settings, dict(data))


@dataclass(frozen=True)
class SweepSpec:
    """A sweep file, validated: base scenario, formulations, solver overrides, grid, criteria, Monte Carlo.

    ``criteria`` is the sweep's ``[criteria]`` table as the file gives it (:mod:`flightval.criteria`): every
    case's scenario takes the base scenario's criteria with these added (a key of both: the sweep's value).
    ``refine`` is its ``[refine]`` table as the file gives it (a scenario's keys), added to the base scenario's
    ``[refine]`` in the same way; empty: each case refines as its base scenario says. ``replan`` is its
    ``[replan]`` table (None: nothing is re-planned).
    """

    name: str
    description: str
    source: str
    scenario_ref: str
    base: Scenario
    formulations: tuple[str, ...]
    solver: dict
    vary: dict[str, list]
    monte_carlo: MonteCarlo | None = None
    criteria: dict = field(default_factory=dict)
    worst_case: WorstCase | None = None
    refine: dict = field(default_factory=dict)
    replan: SweepReplan | None = None

    def to_dict(self) -> dict:
        """The sweep as used, in its file's layout."""
        data = {"name": self.name, "description": self.description, "scenario": self.scenario_ref,
                "formulations": list(self.formulations), "solver": dict(self.solver), "vary": dict(self.vary)}
        for table in SCENARIO_TABLES:  # only where given: an earlier sweep's folder reads back as the same sweep
            if getattr(self, table):
                data[table] = dict(getattr(self, table))
        if self.monte_carlo is not None:
            data["monte_carlo"] = self.monte_carlo.to_dict()
        if self.worst_case is not None:
            data["worst_case"] = self.worst_case.to_dict()
        if self.replan is not None:  # as the file gave it: a resume compares sweep.toml with this
            data["replan"] = dict(self.replan.table)
        return data

    def to_toml(self) -> str:
        """The sweep as a sweep file (JSON's strings, numbers and arrays are TOML's too)."""
        lines = [f"# flightval sweep '{self.name}', as used; `python -m flightval sweep` reads it.", ""]
        data = self.to_dict()
        tables = {key: value for key, value in data.items() if isinstance(value, dict)}
        lines += [f"{key} = {json.dumps(value)}" for key, value in data.items() if key not in tables]
        for table, values in tables.items():
            lines += ["", f"[{table}]"] + [f"{json.dumps(key)} = {json.dumps(v)}" for key, v in values.items()]
        return "\n".join(lines) + "\n"


def load_sweep(path: str | os.PathLike) -> SweepSpec:
    """Read and validate a sweep file (or a shipped sweep's name, see ``flightval/sweeps/``).

    The base scenario is a shipped scenario's name or a scenario file,
    relative to the sweep file. Cases are checked by :func:`expand_cases`.

    Raises
    ------
    FlightvalError
        File missing or not TOML, an unknown or missing key, a bad value.
    """
    file = Path(path)
    if not file.is_file() and (SHIPPED_SWEEP_DIR / f"{path}.toml").is_file():
        file = SHIPPED_SWEEP_DIR / f"{path}.toml"
    where = f"sweep {file}"
    try:
        data = tomllib.loads(file.read_text())
    except FileNotFoundError:
        shipped = ", ".join(sorted(p.stem for p in SHIPPED_SWEEP_DIR.glob("*.toml"))) or "none"
        raise FlightvalError(f"{where}: file not found (give a sweep file or a shipped sweep's name: "
                             f"{shipped})") from None
    except (OSError, UnicodeDecodeError) as error:
        raise FlightvalError(f"{where}: cannot read the file ({error})") from None
    except tomllib.TOMLDecodeError as error:
        raise FlightvalError(f"{where}: invalid TOML: {error}") from None
    for key in data:
        if key not in SWEEP_KEYS:
            raise FlightvalError(f"{where}: unknown key '{key}' (known: {', '.join(SWEEP_KEYS)})")
    if "scenario" not in data:
        raise FlightvalError(f"{where}: missing key 'scenario' (a shipped scenario's name or a scenario file)")
    scenario_ref = _string(data, "scenario", where)
    relative = file.parent / scenario_ref
    scenario_ref = str(relative.resolve()) if relative.is_file() else scenario_ref
    formulations = _formulation_names(data.get("formulations", ["both"]), "formulations", where)
    criteria, refine = data.get("criteria", {}), data.get("refine", {})
    try:
        base = load_scenario(scenario_ref)
        criteria_from_table(criteria)  # checked here, then again in each case's scenario
        if "refine" in data:
            refine_from_table(refine)
    except FlightvalError as error:
        raise FlightvalError(f"{where}: {error}") from None
    except Invalid as issue:
        raise FlightvalError(f"{where}: {issue}") from None
    monte_carlo = None if "monte_carlo" not in data else monte_carlo_from_dict(data["monte_carlo"], where)
    worst_case = None if "worst_case" not in data else worst_case_from_dict(
        data["worst_case"], monte_carlo, tuple(c.name for c in (*base.criteria, *criteria_from_table(criteria))), where)
    replan = None if "replan" not in data else replan_from_table(data["replan"], formulations, where)
    return SweepSpec(name=_string(data, "name", where, default=file.stem),
                     description=_string(data, "description", where, default=""),
                     source=str(file), scenario_ref=scenario_ref, base=base,
                     formulations=formulations, solver=_solver_overrides(data.get("solver", {}), where),
                     vary=_vary(data.get("vary", {}), where), criteria=dict(criteria), refine=dict(refine),
                     monte_carlo=monte_carlo, worst_case=worst_case, replan=replan)


def _formulation_names(value, key: str, where: str) -> tuple[str, ...]:
    """The formulations a sweep file's ``key`` names (names, aliases, sets), resolved; one line naming ``key``."""
    if not (isinstance(value, list) and value and all(isinstance(name, str) for name in value)):
        raise FlightvalError(f"{where}: {key} must be a non-empty array of names, got {value!r}")
    try:
        return tuple(expand(value))
    except FlightvalError as error:
        raise FlightvalError(f"{where}: {key}: {error}") from None


def _string(data: dict, key: str, where: str, default: str | None = None) -> str:
    value = data.get(key, default)
    if not isinstance(value, str):
        raise FlightvalError(f"{where}: {key} must be a string, got {value!r}")
    return value


def _solver_overrides(solver, where: str) -> dict:
    if not isinstance(solver, dict):
        raise FlightvalError(f"{where}: [solver] must be a table of the scenario's solver keys")
    if "threads" in solver:
        raise FlightvalError(f"{where}: solver.threads: a sweep runs every case with {CASE_THREADS} HiGHS "
                             "thread (its tasks share the workers' cores); remove the key")
    return dict(solver)


def _vary(vary, where: str) -> dict[str, list]:
    if not isinstance(vary, dict):
        raise FlightvalError(f"{where}: [vary] must be a table of dotted scenario keys, each with an array")
    for key, values in vary.items():
        if not (isinstance(values, list) and values):
            raise FlightvalError(f"{where}: vary.\"{key}\" must be a non-empty array of values, got {values!r}")
        if key == "solver.threads":
            raise FlightvalError(f"{where}: vary.\"solver.threads\": a sweep runs every case with "
                                 f"{CASE_THREADS} HiGHS thread")
    return dict(vary)


# --- cases -------------------------------------------------------------------

@dataclass(frozen=True)
class Case:
    """One point of the grid: its index, the values of every ``[vary]`` key (as in the file), its scenario.

    ``varied`` are the keys with more than one value; a key with one value
    is an override shared by every case, left out of names and labels.
    """

    index: int
    parameters: dict
    scenario: Scenario
    varied: tuple[str, ...] = ()

    @property
    def folder_name(self) -> str:
        """``NNN-<short key>=<value>-...``: index first (unique), then the varied values, safe for a file system."""
        parts = [f"{_short_key(key)}={_compact(self.parameters[key])}" for key in self.varied]
        name = re.sub(r"[^A-Za-z0-9._,=+-]", "_", "-".join(parts))
        return f"{self.index:03d}-{name}".rstrip("-")[:120]

    @property
    def label(self) -> str:
        """The varied values for a person: ``airspeed_mps=67.0, ...``."""
        return ", ".join(f"{_short_key(key)}={json.dumps(self.parameters[key])}" for key in self.varied) or "-"


def _short_key(key: str) -> str:
    """A dotted key without its top-level table: ``aileron_left.position_limit_deg``."""
    return key.split(".", 1)[-1]


def _compact(value) -> str:
    if isinstance(value, list):
        return ",".join(_compact(v) for v in value)
    return format(value, "g") if isinstance(value, float) else str(value)


def expand_cases(spec: SweepSpec) -> list[Case]:
    """Every case of the grid, each validated as a scenario file would be, with one HiGHS thread.

    Raises
    ------
    FlightvalError
        A ``[vary]`` or ``[solver]`` key that is not a scenario key, a case
        whose scenario is invalid, or whose horizon the ``[replan]`` plan grid
        does not fit: one line naming the sweep file, the case index and the key.
    """
    base = spec.base.to_dict()
    for table in SCENARIO_TABLES:
        if getattr(spec, table):
            base[table] = {**base.get(table, {}), **getattr(spec, table)}
    where = f"sweep {spec.source}"
    for key in spec.solver:
        if key not in base["solver"]:
            raise FlightvalError(f"{where}: solver.{key} is not a solver key of the scenario "
                                 f"(known: {', '.join(k for k in base['solver'] if k != 'threads')})")
    for key in spec.vary:
        _check_path(base, key, where)
    cases = []
    varied = tuple(key for key, values in spec.vary.items() if len(values) > 1)
    for index, values in enumerate(itertools.product(*spec.vary.values())):
        parameters = dict(zip(spec.vary, values))
        data = json.loads(json.dumps(base))  # a deep copy of plain data
        data["solver"].update(spec.solver, threads=CASE_THREADS)
        for key, value in parameters.items():
            *tables, last = key.split(".")
            target = data
            for table in tables:
                target = target[table]
            target[last] = value
        label = f"of sweep {spec.source}, case {index}"
        cases.append(Case(index, parameters, Scenario.from_dict(data, source=label), varied))
    for case in cases if spec.replan is not None else ():
        try:  # a plan grid that does not fit a case's horizon: refused before anything runs
            spec.replan.settings.grid(case.scenario)
        except FlightvalError as error:
            raise FlightvalError(f"{where}, case {case.index}: {error}") from None
    return cases


def _check_path(data: dict, key: str, where: str) -> None:
    """Raise unless dotted ``key`` names a value of the scenario layout ``data``."""
    target, walked = data, []
    for part in key.split("."):
        if not isinstance(target, dict) or part not in target:
            known = ", ".join(target) if isinstance(target, dict) else "none: it is a value"
            at = ".".join(walked) or "the top level"
            raise FlightvalError(f"{where}: vary.\"{key}\" is not a scenario key: no '{part}' in {at} "
                                 f"(known: {known})")
        target = target[part]
        walked.append(part)
    if isinstance(target, dict):
        raise FlightvalError(f"{where}: vary.\"{key}\" names a table; vary one of its keys "
                             f"({', '.join(target)})")


# --- tasks (run on the workers) ------------------------------------------------

def case_task(task: dict) -> dict:
    """Trim, linearize, optimize and replay one case in a temporary folder; return its files and numbers.

    Parameters
    ----------
    task : dict
        ``scenario`` (the case's scenario, :meth:`Scenario.to_dict` layout),
        ``formulations`` (names), ``aircraft`` (the aircraft folder as
        :func:`flightval.tasks.pack` gives it, so a remote worker flies the client's
        aircraft), ``label`` (for messages), optionally ``replan``
        (:meth:`SweepReplan.to_task`: the formulations to fly re-planned, and how).

    Returns
    -------
    dict
        ``files`` (the run folder, relative path -> bytes), ``formulations``
        (name -> Ψ(tf) linear, exact-rule and flown in deg, terminal bank angle
        flown, the objective predicted and flown (:data:`OBJECTIVE_KEYS`, in
        ``objective_unit``), solver status, gap, times), ``errors``, ``trim`` and
        ``commands_deg`` (the absolute command of each solved formulation,
        for the Monte Carlo draws), ``replan_starts_deg`` (each re-planned
        entry's start plan, absolute, deg: :func:`replan_case`), ``times`` (s)
        and ``worker``.

    Raises
    ------
    FlightvalError
        The case cannot be built (e.g. no trim at its flight condition).
    """
    from flightval.optimize import run_optimize
    from flightval.validate import validate_run

    started = time.perf_counter()
    scenario = Scenario.from_dict(task["scenario"], source=task["label"])
    (control,) = scenario.controls
    with tempfile.TemporaryDirectory(prefix="flightval-case-") as tmp, quiet_worker():
        aircraft_dir = unpack(task["aircraft"], Path(tmp) / "aircraft")
        run = run_optimize(scenario, list(task["formulations"]), out=Path(tmp) / "runs",
                           aircraft_dir=aircraft_dir, progress=False)
        optimized = time.perf_counter()
        numbers = optimized_numbers(run)
        errors, commands = list(run.errors), {}
        if any((run.run_dir / history_file(name)).is_file() for name in run.results):
            validation = validate_run(run.run_dir, aircraft_dir=aircraft_dir)
            errors += validation.errors
            for name, flown in validation.results.items():
                replay = flown.replay
                numbers[name].update(flight_numbers(scenario, replay), replay="diverged" if replay.diverged else "ok")
                commands[name] = (flown.linear[f"{control}_cmd"][:-1] * RAD_TO_DEG).tolist()
        validated = time.perf_counter()
        replanned, starts, replan_errors = replan_case(task.get("replan"), scenario, aircraft_dir, commands,
                                                       task["label"])
        numbers.update(replanned)
        errors += replan_errors
        files = pack(run.run_dir)
    done = time.perf_counter()
    return {"files": files, "formulations": numbers, "errors": errors, "trim": run.trim.to_dict(),
            "commands_deg": commands, "replan_starts_deg": starts, "worker": worker_name(),
            "times": {"task_s": done - started, "optimize_s": optimized - started,
                      "validate_s": validated - optimized, "replan_s": done - validated}}


#: What a case records of a re-planned flight besides its flight numbers (:func:`flightval.replan.plans_summary`).
REPLAN_KEYS = ("plans_made", "accepted", "realtime_factor_max")


def replan_case(replan: dict | None, scenario: Scenario, aircraft_dir, commands_deg: dict[str, list],
                label: str) -> tuple[dict, dict, list[str]]:
    """A case's re-planned flights, nominal conditions: each formulation of ``replan`` from its start plan.

    Parameters
    ----------
    replan : dict or None
        :meth:`SweepReplan.to_task` (None: nothing to re-plan).
    scenario : Scenario
        The case's.
    aircraft_dir : path
        The aircraft folder the case flew.
    commands_deg : dict
        Entry -> absolute command per sample flown, deg (:func:`case_task`'s ``commands_deg``): the start plan is
        the formulation's refined command where one was kept, else its own.
    label : str
        For messages.

    Returns
    -------
    (dict, dict, list)
        Entry ``<formulation>-replanned`` -> its numbers (:func:`replanned_numbers`); entry -> the start plan
        flown (deg), which the draws re-plan from; one line per formulation not re-planned.
    """
    if not replan:
        return {}, {}, []
    settings = ReplanSettings.from_table(replan["table"], label)
    setup = build_problem(scenario, aircraft_dir)  # one trim and linearization for every formulation re-planned
    numbers, starts, errors = {}, {}, []
    for name in replan["formulations"]:
        entry, start = replanned_name(name), commands_deg.get(refined_name(name), commands_deg.get(name))
        if start is None:
            errors.append(f"{entry}: not flown, {name} has no command to start from")
            continue
        try:
            replanned = replan_flight(setup, name, radians(np.asarray(start, dtype=float)), settings,
                                      open_loop=False)
        except FlightvalError as error:
            errors.append(f"{entry}: {_one_line(error)}")
            continue
        numbers[entry], starts[entry] = replanned_numbers(scenario, replanned), start
    return numbers, starts, errors


def replanned_numbers(scenario: Scenario, replanned) -> dict:
    """What a case records of a re-planned flight (:class:`flightval.replan.Replanned`): its objective, flight
    numbers (:func:`flight_numbers`) and ``replay`` status as every flight's, ``stopped_by`` (None: flown to tf)
    and :data:`REPLAN_KEYS`."""
    replay, plans = replanned.flight, plans_summary(replanned)
    return {**scenario.objective.summary_keys(), **flight_numbers(scenario, replay),
            "replay": "diverged" if replay.diverged else "ok", "stopped_by": replanned.stopped_by,
            **{key: plans[key] for key in REPLAN_KEYS}}


#: Each formulation's objective in a case's numbers, cases.csv and ``sweep --json``: what was asked (in that case's
#: scenario) and its state at tf predicted and flown, in ``objective_unit``.
OBJECTIVE_KEYS = ("objective_state", "objective_sense", "objective_unit", "objective_value", "objective_nonlinear")
#: What a case records of each formulation's solve (and of each refined command's, on its time-varying model).
SOLVE_KEYS = ("psi_tf_deg", "psi_tf_simulated_deg", "status", "gap", "solve_time_s", "dual_bound_deg", "limit_hit",
              "clock_stops", "work", *OBJECTIVE_KEYS[:-1])
#: What a case records of each formulation's refinement (:meth:`flightval.refine.Refinement.summary`, degrees and
#: the objective's unit): the kept command's prediction and flight, why it stopped, the iterations it ran.
REFINE_KEYS = ("psi_tf_refined_deg", "psi_tf_refined_nonlinear_deg", "objective_refined",
               "objective_refined_nonlinear", "refine_stopped_by", "refine_iterations")


def optimized_numbers(run) -> dict[str, dict]:
    """A case's numbers before its flights, by entry: per formulation :data:`SOLVE_KEYS` and, where it was
    refined, :data:`REFINE_KEYS`; per kept refined command its entry ``<formulation>-refined`` with
    :data:`SOLVE_KEYS` of its solve.

    Parameters
    ----------
    run : flightval.optimize.OptimizeRun
        The case's optimize run (its results and refinements).
    """
    kept = {refined_name(name): r.result for name, r in run.refinements.items() if r.result is not None}
    numbers = {name: {key: result.summary()[key] for key in SOLVE_KEYS}
               for name, result in {**run.results, **kept}.items()}
    for name, refinement in run.refinements.items():
        numbers[name].update({key: refinement.summary()[key] for key in REFINE_KEYS})
    return numbers


def draw_task(task: dict) -> dict:
    """Fly each command of a case once in the conditions of one Monte Carlo draw.

    Parameters
    ----------
    task : dict
        ``scenario``, ``trim`` (:meth:`TrimPoint.to_dict`), ``commands_deg``
        (formulation -> absolute command per sample, deg), ``monte_carlo``
        (the table as used), ``case`` and ``draw`` (indices; with the seed they
        fix the draw), ``aircraft`` (as in :func:`case_task`), ``label``;
        optionally ``replan`` (:meth:`SweepReplan.to_task`) and
        ``replan_starts_deg`` (entry ``<formulation>-replanned`` -> its start
        plan, absolute, deg, as the case flew it): each flown re-planned.

    Returns
    -------
    dict
        ``perturbation`` (the draw's conditions, SI), ``flights`` (entry
        -> Ψ(tf) and Φ(tf) flown in deg, the objective asked for and its state
        at tf flown (:data:`DRAW_OBJECTIVE_KEYS`, in ``objective_unit``), mass
        and CG at the start, status), ``worker``, ``times``.
    """
    from flightval.aircraft import Simulation, load_spec
    from flightval.trim import TrimPoint
    from flightval.validate import fly

    started = time.perf_counter()
    scenario = Scenario.from_dict(task["scenario"], source=task["label"])
    trim = TrimPoint.from_dict(task["trim"])
    perturbation = monte_carlo_from_dict(task["monte_carlo"], task["label"]).draw(task["case"], task["draw"])
    flights = {}
    with tempfile.TemporaryDirectory(prefix="flightval-draw-") as tmp, quiet_worker():
        aircraft_dir = unpack(task["aircraft"], Path(tmp) / "aircraft")
        spec = load_spec(scenario.aircraft, aircraft_dir)
        for name, command_deg in task["commands_deg"].items():
            sim = Simulation(spec)  # a fresh JSBSim per flight: it keeps turbulence states across flights
            start, mass = perturb(sim, trim, perturbation)
            replay = fly(sim, start, scenario, radians(np.asarray(command_deg, dtype=float)))
            flights[name] = drawn_numbers(scenario, replay, mass)
        starts = task.get("replan_starts_deg") or {}
        setup = build_problem(scenario, aircraft_dir) if starts else None  # one trim and linearization per task
        for entry, start_deg in starts.items():
            sim = Simulation(spec)  # fresh, loaded as the other flights': the same wind, payload and turbulence seed
            start, mass = perturb(sim, trim, perturbation)
            # the predictor is setup's JSBSim, the nominal aircraft: a plan knows the state and the steady wind only
            replanned = replan_flight(setup, replanned_from(entry), radians(np.asarray(start_deg, dtype=float)),
                                      ReplanSettings.from_table(task["replan"]["table"], task["label"]), sim=sim,
                                      start=start, open_loop=False)
            flights[entry] = drawn_numbers(scenario, replanned.flight, mass)
    return {"perturbation": perturbation.to_dict(), "flights": flights, "worker": worker_name(),
            "times": {"task_s": time.perf_counter() - started}}


def drawn_numbers(scenario: Scenario, replay, mass: dict[str, float]) -> dict:
    """A draw's row of one flight (:class:`flightval.validate.Replay`): the objective asked for, the flight numbers
    (:func:`flight_numbers`), ``status`` and ``diverged``, and ``mass`` (the start's mass, kg, and CG, m)."""
    return {**scenario.objective.summary_keys(), **flight_numbers(scenario, replay),
            "status": "ok" if replay.diverged is None else "diverged", "diverged": replay.diverged, **mass}


def flight_numbers(scenario: Scenario, replay) -> dict:
    """What a sweep records of one flight in JSBSim, a case's nominal one or a draw's.

    Parameters
    ----------
    scenario : Scenario
        The case's: its objective and criteria.
    replay : flightval.validate.Replay
        The flight; its ``start`` is the reference of heading change and altitude lost.

    Returns
    -------
    dict
        ``psi_tf_nonlinear_deg`` and ``phi_tf_nonlinear_deg`` (deg), ``objective_nonlinear`` (in the objective's
        unit), None where the flight did not reach tf, and each criterion's columns
        (:func:`flightval.criteria.flight_columns`).
    """
    ok = replay.status == "ok"
    return {"psi_tf_nonlinear_deg": float(degrees(replay.heading_change_rad[-1])) if ok else None,
            "phi_tf_nonlinear_deg": float(degrees(replay.signals["phi"][-1])) if ok else None,
            "objective_nonlinear": scenario.objective.final_value(replay.signals) if ok else None,
            **flight_columns(scenario.criteria, replay.signals if ok else None, replay.start)}


# --- the engine ----------------------------------------------------------------

@contextlib.contextmanager
def dask_engine(workers: int | None = None, scheduler: str | None = None):
    """A Dask client: on a new ``LocalCluster`` of ``workers`` processes, or on the scheduler at ``scheduler``.

    Yields
    ------
    (distributed.Client, dict)
        The client and the engine's description for summary.json: ``name``,
        ``version``, ``scheduler_address``, ``workers``, ``dashboard``
        (a link, or None without bokeh).

    Raises
    ------
    FlightvalError
        The scheduler cannot be reached.
    """
    import dask
    from distributed import Client, LocalCluster

    cluster, scratch = None, contextlib.ExitStack()
    try:
        if scheduler is None:
            count = workers if workers is not None else os.cpu_count() or 1
            # the cluster's scratch space, Dask's and its workers' temporary files (dask_setup), is the client's to
            # remove after the cluster: a worker killed in the middle of a case leaves nothing behind
            folder = scratch.enter_context(interrupt.temporary_folder("flightval-dask-"))
            with dask.config.set({"temporary-directory": str(folder)}):
                # one thread per worker: a case is one HiGHS thread; loopback only, any free ports
                cluster = LocalCluster(n_workers=count, threads_per_worker=1, processes=True, host="127.0.0.1",
                                       dashboard_address="127.0.0.1:0", preload=[__name__],
                                       # a failed task is reported once, in one line, by the sweep itself
                                       silence_logs=logging.CRITICAL)
            client = Client(cluster)
        else:
            try:
                client = Client(scheduler, timeout=10)
            except (OSError, TimeoutError) as error:
                raise FlightvalError(f"cannot reach the Dask scheduler at {scheduler} ({error}); start one with "
                                     "`dask scheduler` and workers with `dask worker ADDRESS`, or leave out "
                                     "--scheduler for a local cluster") from None
    except BaseException:
        if cluster is not None:
            cluster.close()
        scratch.close()
        raise
    try:
        dashboard = client.dashboard_link if importlib.util.find_spec("bokeh") else None
        engine = {"name": "dask", "version": importlib.metadata.version("distributed"),
                  "scheduler_address": client.scheduler.address,
                  "cluster": "LocalCluster" if cluster is not None else "existing scheduler",
                  "workers": len(client.scheduler_info()["workers"]), "dashboard": dashboard}
        yield client, engine
    finally:
        client.close(timeout=10)
        if cluster is not None:
            cluster.close(timeout=10)
        scratch.close()


def dask_setup(worker) -> None:
    """Dask's preload hook, run in each worker of :func:`dask_engine`'s local cluster, also when one restarts.

    The worker's temporary files (a case's, a draw's, CasADi's HiGHS's)
    go into its folder of the cluster's scratch space.
    """
    tempfile.tempdir = worker.local_directory


# --- the sweep folder ----------------------------------------------------------

def prepare_sweep_dir(spec: SweepSpec, out: str | os.PathLike | None) -> Path:
    """The sweep folder (``out``, or ``runs/sweep-<name>``), created, with ``sweep.toml`` as used.

    Raises
    ------
    FlightvalError
        The folder holds another sweep (its ``sweep.toml`` differs): resuming
        it would mix two sweeps.
    """
    folder = Path(out) if out is not None else DEFAULT_RUNS_DIR / f"sweep-{spec.name}"
    used = folder / "sweep.toml"
    if used.is_file():
        try:
            before = tomllib.loads(used.read_text())
        except (OSError, tomllib.TOMLDecodeError) as error:
            raise FlightvalError(f"{used}: unreadable ({error}); give another --out") from None
        if before != spec.to_dict():
            raise FlightvalError(f"{folder} holds another sweep (its sweep.toml differs from {spec.source}); "
                                 "give another --out, or remove the folder to start again")
    make_folder(folder / "cases")
    write_text(used, spec.to_toml())
    return folder


def read_case(folder: Path, case: Case) -> dict | None:
    """The record of a complete case in the sweep folder, or None (missing, unfinished, or another scenario).

    A case is complete when its ``case.json`` exists (written last) and its
    run folder is complete as :func:`flightval.runfolder.read_run` judges it,
    with validate finished when a formulation was solved.

    Raises
    ------
    FlightvalError
        The folder holds this case computed from another scenario.
    """
    case_dir = folder / "cases" / case.folder_name
    try:
        record = json.loads((case_dir / CASE_MARK).read_text())
    except (OSError, ValueError):
        return None
    if record.get("scenario") != case.scenario.to_dict():
        raise FlightvalError(f"{case_dir} was computed from another scenario than case {case.index} of the sweep; "
                             "give another --out, or remove the folder to start again")
    try:
        run = read_run(case_dir)
        if run.solved:
            run.validation()
    except FlightvalError:
        return None
    return record


def write_case(folder: Path, case: Case, result: dict, attempts: int) -> dict:
    """Write a finished case's run folder, then its ``case.json``; return the record."""
    case_dir = folder / "cases" / case.folder_name
    partial = case_dir.with_name(f".{case_dir.name}.partial")
    for stale in (partial, case_dir):  # an interrupted earlier write of this case
        shutil.rmtree(stale, ignore_errors=True)
    unpack(result["files"], partial)
    os.replace(partial, case_dir)
    record = {"index": case.index, "folder": case.folder_name, "parameters": case.parameters, "status": "done",
              "error": None, "scenario": case.scenario.to_dict(), "formulations": result["formulations"],
              "errors": result["errors"], "trim": result["trim"], "commands_deg": result["commands_deg"],
              "replan_starts_deg": result["replan_starts_deg"],
              "task": {"worker": result["worker"], "attempts": attempts, **result["times"]}}
    write_json(case_dir / CASE_MARK, record)
    return record


def read_draws(folder: Path, case: Case) -> list[dict] | None:
    """The Monte Carlo draws of a case, when all were flown (its ``monte_carlo.json``), else None.

    Draws a flightval flew before it recorded the objective (no
    :data:`DRAW_OBJECTIVE_KEYS`) are None too: flown again, not reported without it.
    """
    try:
        draws = json.loads((folder / "cases" / case.folder_name / MONTE_CARLO_FILE).read_text())["draws"]
    except (OSError, ValueError, KeyError):
        return None
    flights = [flight for draw in draws for flight in draw.get("flights", {}).values()]
    return draws if all(key in flight for flight in flights for key in DRAW_OBJECTIVE_KEYS) else None


# --- running -------------------------------------------------------------------

@dataclass
class SweepRun:
    """What a sweep did: every case's record (reused or computed), the draws, the engine, the failures."""

    spec: SweepSpec
    folder: Path
    cases: list[Case]
    records: dict[int, dict]
    draws: dict[int, list[dict]]
    engine: dict
    reused: list[int]
    tasks: list[dict] = field(default_factory=list)
    wall_time_s: float = 0.0
    #: (case index, formulation) -> its worst case (:func:`flightval.worst_case.search`'s result, or a failure)
    worst: dict[tuple[int, str], dict] = field(default_factory=dict)

    @property
    def failed(self) -> list[dict]:
        """Records of the cases that failed, and draws that failed, as one-line errors."""
        return [r for r in self.records.values() if r["status"] == "failed"] + [
            d for draws in self.draws.values() for d in draws if d.get("error")]


def _one_line(error: BaseException) -> str:
    text = str(error) if isinstance(error, FlightvalError) else f"{type(error).__name__}: {error}"
    return " ".join(text.split()) or type(error).__name__


def _error_of(future) -> str:
    """The one-line error of a failed task; a cancelled one (its scheduler lost it) has no exception to fetch."""
    try:
        return _one_line(future.exception())
    except Exception as error:  # noqa: BLE001 - CancelledError and what a lost connection raises
        return _one_line(error)


def _log(message: str) -> None:
    print(f"sweep: {message}", file=sys.stderr, flush=True)


class _Tasks:
    """Submitted tasks and their retries: each failed task is submitted again up to :data:`RETRIES` times."""

    def __init__(self, client):
        from distributed import as_completed

        self.client = client
        self.futures = {}
        self.completed = as_completed()

    def submit(self, kind: str, key, function, payload: dict, attempt: int = 1) -> None:
        future = self.client.submit(function, payload, pure=False, key=f"{kind}-{key}-{attempt}-{time.time_ns()}")
        self.futures[future] = (kind, key, function, payload, attempt, time.perf_counter())
        self.completed.add(future)

    def results(self):
        """Yield (kind, key, attempt, result or None, error or None, client-side seconds) as tasks finish."""
        for future in self.completed:
            kind, key, function, payload, attempt, submitted = self.futures.pop(future)
            if future.status == "finished":
                yield kind, key, attempt, future.result(), None, time.perf_counter() - submitted
            elif attempt <= RETRIES:
                _log(f"{kind} {key} failed ({_error_of(future)}); trying it again")
                self.submit(kind, key, function, payload, attempt + 1)
            else:
                yield kind, key, attempt, None, _error_of(future), time.perf_counter() - submitted
            future.release()

    def cancel(self) -> None:
        self.client.cancel(list(self.futures))


def run_sweep(spec: SweepSpec, out: str | os.PathLike | None = None, workers: int | None = None,
              scheduler: str | None = None, aircraft_dir: str | os.PathLike | None = None) -> SweepRun:
    """Run (or resume) a sweep on Dask and write its folder.

    Parameters
    ----------
    spec : SweepSpec
        From :func:`load_sweep`.
    out : path, optional
        The sweep folder (default ``runs/sweep-<name>``); rerun with the same
        one to resume.
    workers : int, optional
        Worker processes of the local cluster (default: the CPU count).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) instead of a local cluster.
    aircraft_dir : path, optional
        Folder that holds the aircraft; its files travel with every task.

    Returns
    -------
    SweepRun

    Raises
    ------
    FlightvalError
        An invalid case (before anything runs), a folder holding another sweep, no engine.
    SweepInterrupted
        Ctrl-C: finished cases are kept, and a rerun resumes.
    """
    from flightval.aircraft import load_spec

    started = time.perf_counter()
    if workers is not None and workers < 1:
        raise FlightvalError(f"--workers must be at least 1, got {workers}")
    cases = expand_cases(spec)
    aircraft_spec = load_spec(spec.base.aircraft, aircraft_dir)
    if any(table is not None and table.ranges.get("payload_mass_kg", (0.0, 0.0))[1] > 0.0
           for table in (spec.monte_carlo, spec.worst_case)):
        payload_index(aircraft_spec)  # refused here, in one line, rather than in every draw
    folder = prepare_sweep_dir(spec, out)
    aircraft_folder = aircraft_spec.directory
    aircraft = {f"{aircraft_folder.name}/{name}": data for name, data in pack(aircraft_folder).items()}
    records = {c.index: r for c in cases if (r := read_case(folder, c)) is not None}
    draws = {c.index: d for c in cases if c.index in records and (d := read_draws(folder, c)) is not None}
    run = SweepRun(spec, folder, cases, records, draws, {}, reused=sorted(records))
    _read_worst_cases(run)
    if run.reused:
        _log(f"{len(run.reused)} of {len(cases)} cases read back from {folder / 'cases'} (done before)")
    if _nothing_left(run):
        # a resume of a finished sweep only writes its outputs again: no cluster to start and wait for
        run.engine = {"name": "dask", "version": importlib.metadata.version("distributed"), "scheduler_address": None,
                      "cluster": "none: nothing left to compute", "workers": 0, "dashboard": None}
        _log("nothing left to compute: no cluster started")
    else:
        _compute(run, workers, scheduler, aircraft)
    run.wall_time_s = time.perf_counter() - started
    write_outputs(run)
    return run


def _nothing_left(run: SweepRun) -> bool:
    """Whether every case was read back, with its Monte Carlo draws where it has any to fly."""
    mc = run.spec.monte_carlo
    return len(run.records) == len(run.cases) and all(
        mc is None or index in run.draws or not record["commands_deg"] for index, record in run.records.items()
    ) and not list(_worst_cases_to_search(run))


def _compute(run: SweepRun, workers: int | None, scheduler: str | None, aircraft: dict) -> None:
    """Compute what ``run`` still lacks on a Dask engine; Ctrl-C keeps what finished."""
    with dask_engine(workers, scheduler) as (client, engine):
        run.engine = engine
        _log(f"{len(run.cases) - len(run.reused)} cases to compute on {engine['cluster']} "
             f"{engine['scheduler_address']} ({engine['workers']} workers, dask {engine['version']})")
        if engine["dashboard"]:
            _log(f"Dask dashboard: {engine['dashboard']}")
        tasks = _Tasks(client)
        try:
            _schedule(run, tasks, aircraft)
            _search_worst_cases(run, client, aircraft)
        except KeyboardInterrupt:
            tasks.cancel()
            done = sum(1 for r in run.records.values() if r["status"] == "done")
            raise SweepInterrupted(f"interrupted: {done} of {len(run.cases)} cases are done and kept in "
                                   f"{run.folder}; rerun the same command to resume") from None


def _schedule(run: SweepRun, tasks: _Tasks, aircraft: dict) -> None:
    """Submit every case not done, then each finished case's draws; record results as they come back."""
    by_index = {c.index: c for c in run.cases}
    pending_draws: dict[int, dict] = {}

    def submit_draws(case: Case) -> None:
        record, mc = run.records[case.index], run.spec.monte_carlo
        if mc is None or case.index in run.draws or not record["commands_deg"]:
            return
        pending_draws[case.index] = {}
        replan = None if run.spec.replan is None else run.spec.replan.to_task()
        for k in range(mc.draws):
            tasks.submit("draw", (case.index, k), draw_task, {
                "scenario": record["scenario"], "trim": record["trim"], "commands_deg": record["commands_deg"],
                "replan": replan, "replan_starts_deg": record.get("replan_starts_deg", {}),
                "monte_carlo": mc.to_dict(), "case": case.index, "draw": k, "aircraft": aircraft,
                "label": f"case {case.index}, draw {k} of sweep {run.spec.source}"})

    for case in run.cases:
        if case.index in run.records:
            submit_draws(case)
        else:
            tasks.submit("case", case.index, case_task, {
                "scenario": case.scenario.to_dict(), "formulations": run.spec.formulations,
                "replan": None if run.spec.replan is None else run.spec.replan.to_task(),
                "aircraft": aircraft, "label": f"of sweep {run.spec.source}, case {case.index}"})
    for kind, key, attempt, result, error, seconds in tasks.results():
        run.tasks.append({"kind": kind, "case": key if kind == "case" else key[0],
                          "draw": None if kind == "case" else key[1], "attempts": attempt, "error": error,
                          "wall_time_s": seconds, "worker": result["worker"] if result else None,
                          "task_time_s": result["times"]["task_s"] if result else None})
        if kind == "case":
            _case_finished(run, by_index[key], result, error, attempt)
            if error is None:
                submit_draws(by_index[key])
        else:
            case_index, k = key
            pending_draws[case_index][k] = result or {"error": error}
            if len(pending_draws[case_index]) == run.spec.monte_carlo.draws:
                _draws_finished(run, by_index[case_index], pending_draws.pop(case_index))


def _worst_cases_to_search(run: SweepRun):
    """Yield (case, formulation) of every command of a done case whose worst case ``run`` lacks (none without a
    ``[worst_case]`` table); with ``[monte_carlo]``, only once the case's draws are back, which start it."""
    if run.spec.worst_case is None:
        return
    for case in run.cases:
        record = run.records.get(case.index, {"status": "not run"})
        if record["status"] != "done" or (run.spec.monte_carlo is not None and case.index not in run.draws):
            continue
        yield from ((case, name) for name in record["commands_deg"] if (case.index, name) not in run.worst)


def _read_worst_cases(run: SweepRun) -> None:
    """The worst cases a finished search wrote for the same tables, read back into ``run``."""
    for case, name in list(_worst_cases_to_search(run)):
        found = read_result(run.folder / "cases" / case.folder_name, name, _worst_case_tables(run, case))
        if found is not None:
            run.worst[(case.index, name)] = found


def _worst_case_tables(run: SweepRun, case: Case) -> dict:
    """What a case's worst case answers: the sweep's ``worst_case`` and ``monte_carlo`` tables, its scenario
    and trim."""
    record = run.records[case.index]
    return {"worst_case": run.spec.worst_case.to_dict(), "scenario": record["scenario"], "trim": record["trim"],
            "monte_carlo": None if run.spec.monte_carlo is None else run.spec.monte_carlo.to_dict()}


def _search_worst_cases(run: SweepRun, client, aircraft: dict) -> None:
    """Search every command's worst case, one search after another: each flies a whole population at a time,
    which is wider than the cluster; a search that fails is reported, the others go on."""
    for case, name in list(_worst_cases_to_search(run)):
        record, case_dir = run.records[case.index], run.folder / "cases" / case.folder_name
        flight = {"scenario": record["scenario"], "trim": record["trim"], "command_deg": record["commands_deg"][name],
                  "aircraft": aircraft, "label": f"of sweep {run.spec.source}, case {case.index}"}
        try:
            result, flown = search(client, run.spec.worst_case, run.spec.monte_carlo, case.index, name, flight,
                                   run.draws.get(case.index, []), _log)
        except Exception as error:  # noqa: BLE001 - a flight's exception, or a lost worker: reported, not raised
            run.worst[(case.index, name)] = {"case": case.index, "formulation": name, "status": "failed",
                                             "error": _one_line(error)}
            _log(f"worst case, case {case.index}, {name}: failed: {_one_line(error)}")
            continue
        nominal = case_dir / nonlinear_file(name)
        result = write_result(case_dir, _worst_case_tables(run, case), result, flown,
                              read_time_history(nominal) if nominal.is_file() else None)
        run.worst[(case.index, name)] = result
        _log("\n".join(result_lines(result, case.scenario, TrimPoint.from_dict(record["trim"])))
             .replace("  Worst case", "worst case", 1))


def _case_finished(run: SweepRun, case: Case, result: dict | None, error: str | None, attempts: int) -> None:
    done = sum(1 for r in run.records.values() if r["status"] == "done") + 1
    if error is not None:
        run.records[case.index] = {"index": case.index, "folder": case.folder_name, "parameters": case.parameters,
                                   "label": case.label, "status": "failed", "error": error, "formulations": {},
                                   "errors": [], "task": {"attempts": attempts}}
        _log(f"case {case.index} ({case.label}) failed {attempts} times: {error}")
        return
    record = write_case(run.folder, case, result, attempts)
    run.records[case.index] = record
    objective = case.scenario.objective
    numbers = ", ".join(f"{name} {_deg(f.get('objective_value'))} (flown {_deg(f.get('objective_nonlinear'))})"
                        for name, f in record["formulations"].items())
    _log(f"case {case.index} done, {done} of {len(run.cases)}, in {result['times']['task_s']:.1f} s on "
         f"{result['worker']}: {case.label}: {objective.state}(tf) {numbers} {objective.displayed_unit}")


def _deg(value) -> str:
    return "-" if value is None else f"{value:.2f}"


def _draws_finished(run: SweepRun, case: Case, results: dict[int, dict]) -> None:
    draws = [{"case": case.index, "draw": k, **results[k]} for k in sorted(results)]
    run.draws[case.index] = draws
    failed = [d for d in draws if d.get("error")]
    if not failed:  # all flown: the case's Monte Carlo is complete and is read back on a rerun
        write_json(run.folder / "cases" / case.folder_name / MONTE_CARLO_FILE,
                   {"monte_carlo": run.spec.monte_carlo.to_dict(), "draws": draws})
    spread = ", ".join(f"{row['formulation']} {_objective_spread(row, case.scenario.objective)}"
                       for row in draw_percentiles(case, draws, run.spec.monte_carlo))
    _log(f"case {case.index} Monte Carlo: {len(draws)} draws ({len(failed)} failed): flown {spread}")


def _objective_spread(row: dict, objective: Objective) -> str:
    """A percentiles row's objective for a person: ``phi(tf) p5 1.20 p50 3.31 p95 4.02 deg``."""
    return (f"{objective.state}(tf) p5 {_deg(row['objective_p5'])} p50 {_deg(row['objective_p50'])} "
            f"p95 {_deg(row['objective_p95'])} {objective.displayed_unit}")


# --- outputs -------------------------------------------------------------------

#: What a draw's flights record and its percentiles report: (a flight's key, the percentile key's prefix and
#: suffix). Ψ(tf) and Φ(tf) in deg whatever was asked; the objective in its ``objective_unit``.
SPREAD_QUANTITIES = (("psi_tf_nonlinear_deg", "psi_tf", "_deg"), ("phi_tf_nonlinear_deg", "phi_tf", "_deg"),
                     ("objective_nonlinear", "objective", ""))
#: The objective in each flight of a draw (draws.csv's columns) and in its case's percentiles.
DRAW_OBJECTIVE_KEYS = ("objective_state", "objective_sense", "objective_unit", "objective_nonlinear")


def draw_percentiles(case: Case, draws: list[dict], monte_carlo: MonteCarlo) -> list[dict]:
    """Per formulation, percentiles over the draws that flew of :data:`SPREAD_QUANTITIES` at tf: Ψ and Φ
    (``psi_tf_p<k>_deg``, ``phi_tf_p<k>_deg``), and the case's objective (``objective_p<k>``, in
    ``objective_unit``, beside ``objective_state`` and ``objective_sense``); None where none flew. Then the
    statement ``monte_carlo`` asks for, on the objective and each criterion of the case, over the draws flown
    and diverged (:func:`flightval.clearance.statements`)."""
    rows = []
    names = dict.fromkeys(name for d in draws for name in d.get("flights", {}))
    for name in names:
        flights = [d["flights"][name] for d in draws if name in d.get("flights", {})]
        flown = [f for f in flights if f["status"] == "ok"]
        row = {"case": case.index, "formulation": name, "draws": len(draws), "flown": len(flown),
               "diverged": len(flights) - len(flown), "failed": sum(1 for d in draws if d.get("error")),
               **case.scenario.objective.summary_keys()}
        for flight_key, prefix, suffix in SPREAD_QUANTITIES:
            values = np.array([f[flight_key] for f in flown])
            for p in PERCENTILES:
                row[f"{prefix}_p{p}{suffix}"] = float(np.percentile(values, p)) if values.size else None
        bound = replace(monte_carlo, draws=len(flights)).bound
        row.update(statements(bound, case.scenario.objective, case.scenario.criteria, flights))
        rows.append(row)
    return rows


def monte_carlo_percentiles(run: SweepRun) -> list[dict]:
    """:func:`draw_percentiles` of every case with draws, in case order."""
    cases = {case.index: case for case in run.cases}
    return [row for i in sorted(run.draws) for row in draw_percentiles(cases[i], run.draws[i], run.spec.monte_carlo)]


def sweep_criteria(run: SweepRun) -> list[Criterion]:
    """Every criterion the cases ask, by name in the order the cases name them (the first case's limit where a
    ``[vary]`` key changes it; each flight is judged by its own case's)."""
    found = {}
    for case in run.cases:
        for criterion in case.scenario.criteria:
            found.setdefault(criterion.name, criterion)
    return list(found.values())


def sweep_flights(run: SweepRun) -> list[tuple[dict, dict]]:
    """Every flight of the sweep as (where, numbers): each case's nominal flight per formulation, then each
    draw's; ``where`` holds ``case``, ``draw`` (None: nominal), ``formulation``."""
    nominal = [({"case": i, "draw": None, "formulation": name}, numbers) for i, record in sorted(run.records.items())
               for name, numbers in record["formulations"].items() if "replay" in numbers]
    drawn = [({"case": i, "draw": d["draw"], "formulation": name}, flight) for i in sorted(run.draws)
             for d in run.draws[i] for name, flight in d.get("flights", {}).items()]
    return nominal + drawn


def refines(run: SweepRun) -> bool:
    """Whether the cases refine their commands on JSBSim: the sweep's ``[refine]``, or its base scenario's."""
    return any(case.scenario.refine is not None for case in run.cases)


def replanned_entries(run: SweepRun) -> list[str]:
    """The entries ``<formulation>-replanned`` of the sweep's ``[replan]`` (none without one)."""
    return [] if run.spec.replan is None else run.spec.replan.entries


#: What cases.csv holds of a re-planned entry's flight besides its objective and criteria columns.
REPLANNED_COLUMNS = ("psi_tf_nonlinear_deg", "phi_tf_nonlinear_deg", "replay", "stopped_by", *REPLAN_KEYS)
#: What cases.csv holds of a kept refined command (its prediction on its time-varying model, its nominal flight)
#: besides its objective and criteria columns: the refined flight is the one a clearance is about.
REFINED_COLUMNS = ("psi_tf_deg", "psi_tf_nonlinear_deg", "phi_tf_nonlinear_deg", "status", "work", "replay")


def _entry_columns(run: SweepRun) -> list[tuple[str, tuple[str, ...]]]:
    """The entries of cases.csv besides the formulations, each with its columns: every formulation's refined
    command where the cases refine (empty cells where a case kept none), every re-planned entry."""
    refined = [(refined_name(name), REFINED_COLUMNS) for name in run.spec.formulations] if refines(run) else []
    return refined + [(entry, REPLANNED_COLUMNS) for entry in replanned_entries(run)]


def case_rows(run: SweepRun) -> list[dict]:
    """One row per case for cases.csv: index, folder, the varied values, status, per formulation the numbers
    (where the cases refine, :data:`REFINE_KEYS` too), per refined and re-planned entry its columns
    (:func:`_entry_columns`), objective and criteria."""
    rows = []
    refined = REFINE_KEYS if refines(run) else ()
    criteria = [key for c in sweep_criteria(run) for key in (c.column("value"), c.column("margin"), c.column("passed"))]
    criteria += [ALL_PASSED] if criteria else []
    for case in run.cases:
        record = run.records.get(case.index, {"status": "not run", "error": None, "formulations": {}, "errors": []})
        row = {"case": case.index, "folder": f"cases/{case.folder_name}",
               **{key: json.dumps(value) for key, value in case.parameters.items()},
               "status": record["status"], "error": record["error"] or "; ".join(record["errors"])}
        for name in run.spec.formulations:
            numbers = record["formulations"].get(name, {})
            for key in ("psi_tf_deg", "psi_tf_simulated_deg", "psi_tf_nonlinear_deg", "phi_tf_nonlinear_deg",
                        "status", "gap", "dual_bound_deg", "solve_time_s", "limit_hit", "clock_stops", "work", "replay",
                        *OBJECTIVE_KEYS, *criteria, *refined):
                value = numbers.get(key)
                # a phase -> count table (clock_stops) in one cell, as JSON like the varied values
                row[f"{name}_{key}"] = json.dumps(value) if isinstance(value, dict) else value
        for entry, columns in _entry_columns(run):
            numbers = record["formulations"].get(entry, {})
            row.update({f"{entry}_{key}": numbers.get(key) for key in (*columns, *OBJECTIVE_KEYS, *criteria)})
        row["task_time_s"] = record.get("task", {}).get("task_s")
        rows.append(row)
    return rows


def draw_rows(run: SweepRun) -> list[dict]:
    """One row per draw and formulation for draws.csv: the conditions and what was flown."""
    rows = []
    for case_index in sorted(run.draws):
        for d in run.draws[case_index]:
            base = {"case": case_index, "draw": d["draw"], **d.get("perturbation", {}), "error": d.get("error")}
            for name, flight in d.get("flights", {"-": {}}).items():
                rows.append({**base, "formulation": name, **flight})
    return rows


def _write_csv(path: Path, rows: list[dict]) -> None:
    """``rows`` as a table of every key any row has (a missing or None value is empty), floats at full precision."""
    header = list(dict.fromkeys(key for row in rows for key in row))
    write_table(path, header, [[row.get(key) for key in header] for row in rows])


def sweep_caption(run: SweepRun) -> str:
    """What a sweep's figures say of it: the sweep, its scenario, aircraft and flight condition, and what varies.

    A value of the flight condition that the grid varies is named among the varied keys, not given.
    """
    base = run.cases[0].scenario if run.cases else run.spec.base
    varied = [key for key, values in run.spec.vary.items() if len(values) > 1]
    condition = [f"{getattr(base.flight_condition, field):g} {unit}"
                 for field, unit in (("altitude_m", "m"), ("airspeed_mps", "m/s"))
                 if not any(key.endswith(field) for key in varied)]
    where = ", ".join([base.aircraft, *condition])
    # two lines: on one, the varied keys ran under the legend outside the axes
    return f"{run.spec.name}: scenario {base.name}, {where}\nvaried: {', '.join(varied) or 'nothing'}"


def write_outputs(run: SweepRun) -> None:
    """cases.csv, draws.csv and its percentiles, the figures and summary.json of a finished sweep."""
    from flightval import sweep_plots

    rows = case_rows(run)
    _write_csv(run.folder / "cases.csv", rows)
    keys = [key for key, values in run.spec.vary.items() if len(values) > 1] or list(run.spec.vary)
    done = [row for row in rows if row["status"] == "done"]
    objective = sweep_objective(run.cases)
    y_label = objective.axis_label if objective else MIXED_OBJECTIVES
    caption = sweep_caption(run)
    figures = sweep_plots.plot_envelope(done, keys, run.spec.formulations, y_label, caption) if done and keys else {}
    percentiles = monte_carlo_percentiles(run)
    if run.spec.monte_carlo is not None and run.draws:
        _write_csv(run.folder / "draws.csv", draw_rows(run))
        _write_csv(run.folder / "draws_percentiles.csv", percentiles)
        nominal = {(i, name): f.get("objective_nonlinear") for i, r in run.records.items()
                   for name, f in r["formulations"].items()}
        figures.update(sweep_plots.plot_monte_carlo(draw_rows(run), run.cases, nominal, y_label, caption))
    criteria = sweep_criteria(run)
    if criteria and done and keys:  # a map over the varied keys: a sweep that varies nothing has its table
        entries = [*run.spec.formulations, *(entry for entry, _ in _entry_columns(run))]
        figures.update(sweep_plots.plot_criteria_map(done, keys, entries,
                                                     criteria, caption))
    written = write_figures(run.folder, "sweep", figures)
    worst = [run.worst[key] for key in sorted(run.worst)]
    if run.spec.worst_case is not None:
        _write_csv(run.folder / "worst_case.csv", [result_row(result) for result in worst])
    write_json(run.folder / "summary.json", {
        "sweep_dir": str(run.folder), "sweep": run.spec.to_dict(),
        "versions": {**versions(), "dask": importlib.metadata.version("dask"),
                     "distributed": run.engine.get("version")},
        "engine": run.engine, "workers": run.engine.get("workers"), "wall_time_s": run.wall_time_s,
        "cases": {"total": len(run.cases), "computed": sum(1 for t in run.tasks if t["kind"] == "case"
                                                            and t["error"] is None),
                  "reused": run.reused, "failed": [{"case": r["index"], "error": r["error"]} for r in run.failed
                                                   if "index" in r]},
        "draws_failed": [{"case": d["case"], "draw": d["draw"], "error": d["error"]} for d in run.failed
                         if "draw" in d],
        "monte_carlo": percentiles,
        "criteria": criteria_summary(criteria, sweep_flights(run)), "tasks": run.tasks,
        **({} if run.spec.worst_case is None else {"worst_case": worst}),
        "figures": [p.name for p in written],
        "notes": {"psi": "psi_tf_*_deg: heading change at tf; JSBSim heading is clockwise positive, so a turn "
                         "to the left is negative",
                  "objective": "objective_*: the objective each case asked for (objective_state, objective_sense) "
                               "and its state at tf, in objective_unit: objective_p<k> are the percentiles of "
                               "draws.csv's objective_nonlinear",
                  "threads": f"every case ran {CASE_THREADS} HiGHS thread",
                  "criteria": "per criterion over every flight (each case's nominal flight per formulation, each "
                              "draw's): margins in the criterion's unit, positive inside the limit; a flight that "
                              "left the envelope fails every criterion, with no margin",
                  "statements": "monte_carlo: the k-th worst of n draws bounds the coverage-quantile with the "
                                "confidence stated (order statistics, non-parametric; README, \"Sweep\")",
                  "tasks": "task_time_s: on the worker; wall_time_s: from submission to the result on the client, "
                           "queueing behind other tasks included; attempts: 2 when the first one failed"}})


def summary_for_json(run: SweepRun) -> dict:
    """What ``sweep --json`` prints: the folder, the engine and each case's numbers by formulation, refined and
    re-planned entry; where the cases refine, each formulation's :data:`REFINE_KEYS`; where they re-plan, each
    re-planned entry's :data:`REPLAN_KEYS`; with ``[worst_case]``, every worst case found, as summary.json has
    them."""
    cases = []
    for case in run.cases:
        record = run.records.get(case.index, {"status": "not run", "formulations": {}, "error": None})
        numbers = record["formulations"]
        cases.append({"index": case.index, "folder": f"cases/{case.folder_name}", "parameters": case.parameters,
                      "status": record["status"], "error": record.get("error"),
                      **{key: {name: numbers[name].get(key) for name in numbers}
                         for key in ("psi_tf_deg", "psi_tf_simulated_deg", "psi_tf_nonlinear_deg", *OBJECTIVE_KEYS)},
                      # each refined formulation's refinement, where the cases refine
                      **{key: {name: numbers[name][key] for name in numbers if key in numbers[name]}
                         for key in REFINE_KEYS if refines(run)},
                      **{key: {name: numbers[name][key] for name in numbers if key in numbers[name]}
                         for key in REPLAN_KEYS if run.spec.replan is not None}})
    worst = {} if run.spec.worst_case is None else {"worst_case": [run.worst[key] for key in sorted(run.worst)]}
    return {"sweep_dir": str(run.folder), "engine": run.engine, "cases": cases,
            "wall_time_s": run.wall_time_s, "reused": run.reused, **worst}


def sweep_objective(cases: list[Case]) -> Objective | None:
    """The objective every case asks for; None when a ``[vary]`` key makes it differ between cases."""
    objectives = {case.scenario.objective for case in cases}
    return objectives.pop() if len(objectives) == 1 else None


#: What the table and the envelope figure name where the cases' objectives differ.
MIXED_OBJECTIVES = "each case's objective at tf, in its unit"


def format_table(run: SweepRun) -> list[str]:
    """The sweep as text: one line per case with the objective predicted and flown per formulation (and where the
    cases refine, per formulation its refined command's, the open loop's where no refined one flew better; where
    they re-plan, each re-planned entry's flight, with no prediction), then the folder."""
    objective = sweep_objective(run.cases)
    # (column, formulation, its predicted and flown key)
    columns = [(name, name, "objective_value", "objective_nonlinear") for name in run.spec.formulations]
    columns += [(refined_name(name), name, "objective_refined", "objective_refined_nonlinear")
                for name in run.spec.formulations if refines(run)]
    columns += [(entry, entry, None, "objective_nonlinear") for entry in replanned_entries(run)]
    lines = [f"Sweep '{run.spec.name}': {len(run.cases)} cases of scenario '{run.spec.base.name}' on "
             f"{run.engine['name']} {run.engine['version']} ({run.engine['workers']} workers), "
             f"{run.wall_time_s:.1f} s; {objective.label if objective else MIXED_OBJECTIVES}, predicted / flown "
             "in JSBSim",
             "  case  " + "".join(f"{column:>22s}" for column, *_ in columns) + "  status  parameters"]
    for case in run.cases:
        record = run.records.get(case.index, {"status": "not run", "formulations": {}})
        cells = "".join(f"{_deg(f.get(predicted)):>11s} /{_deg(f.get(flown)):>8s}  "
                        for f, predicted, flown in ((record["formulations"].get(name, {}), predicted, flown)
                                                    for _, name, predicted, flown in columns))
        lines.append(f"  {case.index:4d}  {cells}  {record['status']:<6s}  {case.label}")
    for row in monte_carlo_percentiles(run):
        objective = Objective.of(row)
        # the bank angle at tf tells how far a draw is from the wings-level end the reference asks for
        bank = "" if objective.state == "phi" else (f", phi(tf) p5 {_deg(row['phi_tf_p5_deg'])} "
                                                     f"p95 {_deg(row['phi_tf_p95_deg'])} deg")
        lines.append(f"  Monte Carlo case {row['case']}, {row['formulation']}: {row['flown']} of {row['draws']} draws "
                     f"flown, {_objective_spread(row, objective)}{bank}")
        stated = row["statement_order"] is not None  # too few draws: one line says how many it needs
        lines += [f"    {row[key]}" for key in row if key.endswith("statement")][:None if stated else 1]
    criteria = criteria_summary(sweep_criteria(run), sweep_flights(run))
    lines += ["  criteria over every flight:"] * bool(criteria) + [f"    {summary_line(entry)}" for entry in criteria]
    by_index = {case.index: case for case in run.cases}
    for (index, _), result in sorted(run.worst.items()):
        record = run.records[index]
        lines += result_lines(result, by_index[index].scenario, TrimPoint.from_dict(record["trim"]))
    lines.append(f"  wrote {run.folder} (cases.csv, summary.json, figures, one run folder per case in cases/)")
    return lines


def errors_of(run: SweepRun) -> list[str]:
    """One line per problem: the failed cases together, then each problem a finished case reported."""
    lines = []
    failed = [r for r in run.records.values() if r["status"] == "failed"]
    if failed:
        lines.append(f"{len(failed)} of {len(run.cases)} cases failed: " + "; ".join(
            f"case {r['index']} ({r['label']}): {r['error']}" for r in failed)
            + f"; {run.folder / 'summary.json'} lists them, a rerun tries them again")
    draws = [d for d in run.failed if "draw" in d]
    if draws:
        lines.append(f"{len(draws)} Monte Carlo draws failed: " + "; ".join(
            f"case {d['case']} draw {d['draw']}: {d['error']}" for d in draws))
    for record in run.records.values():
        lines += [f"case {record['index']}: {message}" for message in record["errors"]]
    for (index, name), result in sorted(run.worst.items()):
        problems = [result["error"]] if result["status"] == "failed" else result["errors"]
        lines += [f"case {index}, worst case of {name}: {message}" for message in problems]
    return lines
