"""The run folder: every file a run writes is written and read here, completely or not at all.

``optimize`` writes a new folder ``runs/<UTC time>-optimize/`` (never an
earlier one), ``validate`` adds its files to it:

=================================  ==========  ===============================================================
file                               written by  content
=================================  ==========  ===============================================================
``scenario.toml``                  optimize    the scenario as solved
``trim.json``                      optimize    the trim (SI, the unit in every key)
``linear_model.npz`` / ``.json``   optimize    the closed-loop model at the trim (matrices; names, units, trim)
``problem_model.npz`` / ``.json``  optimize    the discrete lateral model and the problem statement solved on it
``aircraft/<name>/``               optimize    a copy of the aircraft trimmed (model, systems, manifest): what
                                               validate flies
``<formulation>.csv``              optimize    time history of each solved formulation (columns below)
``optimal_*.png`` / ``.pdf``       optimize    figures (:data:`FIGURES`)
``<formulation>_refine.csv``       optimize    with refinement: one row per iteration (:func:`write_refinement`)
``<formulation>_refine_commands``  optimize    with refinement: every iteration's command, one column each
``<formulation>-refined.csv``      optimize    with refinement: the kept refined command's time history, an entry
                                               of its own (:func:`refined_name`) that validate replays too
``refine_convergence.png`` / .pdf  optimize    with refinement: predicted and flown objective per iteration
``summary.json``                   optimize    solver results, the aircraft copy's SHA-256; written last,
                                               ``"complete": true``
``<formulation>_nonlinear.csv``    validate    the same command flown in JSBSim (columns below)
``validation_*.png`` / ``.pdf``    validate    figures (:data:`FIGURES`)
``jsbsim/``                        validate    a JSBSim root that flies each replay alone
                                               (:mod:`flightval.jsbsim_script`)
``validation.json``                validate    the comparison; written last, with ``"complete": true``
``validation-<n>/``                validate    each later validation (n = 2, 3, ...), the four lines above in it
=================================  ==========  ===============================================================

**Validations.** A validation never writes over an earlier one: the first
goes into the run folder itself, every later one into a new
``validation-<n>/`` (:func:`new_validation_dir`); the highest n is the
newest, and :meth:`RunFolder.validation` reads the newest finished one.

**Time-history CSVs.** One row per sample, one column per signal, named
``<signal>_<unit>`` with the unit suffix of :data:`flightval.units.FILE_UNITS`
(``deg``, ``deg_s``, ``m``, ``mps``, ``g``, ``s``). Every number is an
absolute value, never a deviation from the trim: ``psi`` is the heading from
north, unwrapped; surface positions are deflections; ``altitude`` is above
sea level. The heading change the optimizer minimizes is ``psi`` minus the
trim's heading (``trim.json``: ``rigid_body.psi_rad``). ``<state>_simulated``
is the same command through the exact discrete actuator rule; text columns
``<actuator>[_<group>]_mode`` hold the optimizer's mode of each actuator
(the group named where its logic has more than one).
Row k's command is the one held from sample k on; the last row, at tf,
repeats it. A column's unit is the longest suffix of FILE_UNITS its name
ends with, and the writer refuses a signal name that would read back
otherwise, so every header says exactly what it holds.

**Precision.** Every float is written as its shortest repr, which reads back
as the same float, in CSV and JSON. A value in a unit other than SI
(degrees) is ``value_si * factor`` exactly as written; reading it back
divides by the factor, which can differ from the SI value by one unit in the
last place.

**Completeness.** Every file is written under a temporary name in its folder
and renamed into place (:func:`write_bytes`), so a file is whole or absent;
a write that fails (disk full, no permission) is one line naming the folder
(:func:`unwritable`) and leaves nothing marked complete.
``summary.json`` is the last file optimize writes and carries ``"complete":
true``; :func:`read_run` refuses a folder without it, in one line. It also
says per formulation whether it was ``solved``: that, not the presence of a
CSV, decides what validate replays, and a solved formulation without its CSV
is refused too.

**What stopped a search.** Each formulation's summary has ``"limit_hit"``:
``"work"`` (its work limit, ``solver.work_limit``: the same scenario,
versions and thread count give the same answer on any machine), ``"time"``
(the clock stopped a phase, the time limit being the budget or its safety
cap: that answer is not reproducible) or null (every phase ended by itself),
with ``"clock_stops"`` (which phases the clock stopped and how often, by the
part of the budget each was drawn from, e.g. ``{"native search: pattern": 2,
"branch and bound root": 1}``; empty where none), ``"work"`` (work units
spent) and ``"work_limit"`` (null: the budget was counted in seconds). A
branch and bound stopped by its work (its nodes, or its root node's
callbacks) ends with status ``"work_limit"``.

**Interrupted runs.** Ctrl-C, SIGTERM or SIGHUP (:mod:`flightval.interrupt`)
stops a run, which then still writes summary.json last, every file it lists
whole, but with ``"complete": false``, ``"interrupted": true``,
``"interrupted_during"`` (the formulation being solved) and
``"interrupted_by"`` (the signal: ``"SIGINT"`` for Ctrl-C, ``"SIGTERM"``, ...).
Its formulations say what became of them: finished (``"optimal"``, ``"time_limit"``, ...), ``"interrupted"`` (stopped
with its incumbent, bound and gap as they were: ``solved`` when it had an
incumbent, and then a CSV, a bound only where HiGHS had one), or ``"not
run"``. :func:`read_run` accepts such a folder when at least one formulation
was solved (:attr:`RunFolder.interrupted` is then True, and validate replays
what was solved) and refuses it in one line otherwise. A validation stopped by
Ctrl-C writes validation.json the same way (``"complete": false``,
``"interrupted": true``; the replay stopped is ``"interrupted"``, the ones not
started ``"not flown"``); it never counts as a finished validation, and the next
validation goes into a new folder. A second Ctrl-C ends the process before
any of this: the folder then has no completion mark at all.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import datetime as _dt
import errno
import hashlib
import importlib.metadata
import io
import json
import os
import platform
import re
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightval import __version__, interrupt
from flightval.actuator_logic import Limits
from flightval.errors import FlightvalError
from flightval.linearize import LinearModel, Signal
from flightval.problem import ActuatorSpec, OptimalControlProblem
from flightval.scenario import Scenario, load_scenario
from flightval.trim import TrimPoint
from flightval.units import FILE_UNITS, file_unit

#: Where run folders and sweep folders go by default: ``runs/`` of the working directory (the CLI's).
DEFAULT_RUNS_DIR = Path("runs")
#: ``runs/`` of the repository flightval runs from, beside its ``aircraft/`` (git ignores it).
REPOSITORY_RUNS_DIR = Path(__file__).resolve().parent.parent / "runs"

SCENARIO_FILE = "scenario.toml"
TRIM_FILE = "trim.json"
LINEAR_MODEL = "linear_model"
#: The lateral subsystem ``linearize`` writes beside the linear model.
LATERAL_MODEL = "lateral_model"
PROBLEM_MODEL = "problem_model"
SUMMARY_FILE = "summary.json"
VALIDATION_FILE = "validation.json"
JSBSIM_ROOT = "jsbsim"
AIRCRAFT_COPY = "aircraft"
#: Figure file stems per stage and figure; each is written as PNG (200 dpi) and PDF.
FIGURES = {
    "optimize": {"attitude": "optimal_attitude", "actuators": "optimal_actuators"},
    "validate": {"attitude": "validation_attitude", "actuators": "validation_actuators", "flight": "validation_flight"},
    "refine": {"convergence": "refine_convergence"},
    "notebook": {"heading": "linear_vs_nonlinear_heading"},
    "sweep": {"envelope": "envelope", "monte_carlo": "monte_carlo", "criteria_map": "criteria_map"},
    "worst_case": {"flight": "worst_case_flight"},
    "replan": {"flight": "replan_flight"},
}
_FIGURE_FORMATS = (("png", 200), ("pdf", None))

_UNIT_SUFFIXES = ", ".join(suffix for suffix, _ in FILE_UNITS.values())
_CSV_COLUMNS = (f"one row per sample; columns <signal>_<unit> ({_UNIT_SUFFIXES}); every value absolute, "
                "not a deviation from the trim: psi is the heading from north, unwrapped (psi minus "
                "trim.json's rigid_body.psi_rad is the heading change), surface positions are deflections, "
                "altitude is above sea level; row k's command is held from sample k on, the last row repeats "
                "it; floats read back exactly as written (shortest repr)")
#: What summary.json says about the files of an optimize run.
OPTIMIZE_FILES = {
    SCENARIO_FILE: "the scenario as solved",
    TRIM_FILE: "the trim, SI units, the unit in every key",
    f"{LINEAR_MODEL}.npz/.json": "closed-loop model at the trim (deviations from it): matrices; names, units, trim",
    f"{PROBLEM_MODEL}.npz/.json": "the discrete lateral model the problem was solved on, and the problem "
                                  "statement (deviations from the trim, SI)",
    "<formulation>.csv": f"time history of each solved formulation: {_CSV_COLUMNS}; <state>_simulated_<unit>: "
                         "the same command through the exact discrete actuator rule; <actuator>[_<group>]_mode: "
                         "the optimizer's mode of each actuator",
    "figures": ", ".join(f"{stem}.png/.pdf" for stem in FIGURES["optimize"].values()),
    f"{AIRCRAFT_COPY}/<name>/": "a copy of the aircraft trimmed (model, systems, manifest); validate flies it",
    "<formulation>_refine.csv": "with refinement on the nonlinear aircraft: one row per iteration (0: the "
                                "open-loop command), trust radius, predicted and flown heading change at tf, "
                                "whether it was accepted and kept, terminal errors predicted and flown, the "
                                "objective's state at tf predicted and flown (objective_*_<unit>), by which "
                                "an iteration is accepted",
    "<formulation>_refine_commands.csv": f"with refinement: every iteration's command, one column each "
                                         f"(<control>_cmd_iteration_<k>_deg); {_CSV_COLUMNS}",
    "<formulation>-refined.csv": "with refinement: the kept refined command's time history on the model "
                                 "linearized along the flight it was refined around (every state); an entry of "
                                 "its own in \"formulations\", replayed by validate",
    f"{FIGURES['refine']['convergence']}.png/.pdf": "with refinement: predicted and flown objective per iteration",
    SUMMARY_FILE: "written last: \"complete\": true marks a finished run, \"interrupted\": true one Ctrl-C "
                  "or another stop signal (\"interrupted_by\") stopped (its formulations then \"interrupted\" or "
                  "\"not run\" where they were); per formulation \"solved\" says whether it has a solution (then "
                  "\"time_history\" names its CSV); \"aircraft\" the SHA-256 of each file of the aircraft copy",
}
#: What validation.json says about the files validate adds.
VALIDATION_FILES = {
    "<formulation>_nonlinear.csv": f"the command flown in JSBSim: {_CSV_COLUMNS}",
    "figures": ", ".join(f"{stem}.png/.pdf" for stem in FIGURES["validate"].values()),
    JSBSIM_ROOT: "a JSBSim root: each script in jsbsim/scripts flies its formulation's command with JSBSim alone "
                 "(see the comment at the top of the script)",
    VALIDATION_FILE: "written last: \"complete\": true marks a finished validation (\"interrupted\": true one "
                     "Ctrl-C or another stop signal, \"interrupted_by\", stopped); the first validation of a run is "
                     "in the run folder, each later one in a new validation-<n>/ (n = 2, 3, ...)",
}
_PACKAGES = ("jsbsim", "numpy", "scipy", "casadi", "highspy", "matplotlib")
#: Folder names of runs (see :func:`new_run_dir`): time stamp, stage, a counter within one second.
_RUN_NAME = re.compile(r"(\d{8}-\d{6})-(\w+?)(?:-(\d+))?")


# --- folders and provenance ------------------------------------------------------

def versions() -> dict[str, str]:
    """Versions of flightval, Python and every package a result depends on."""
    found = {"flightval": __version__, "python": platform.python_version()}
    for name in _PACKAGES:
        try:
            found[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            found[name] = "not installed"
    return found


def new_run_dir(parent: str | Path | None, command: str) -> Path:
    """Create and return a fresh folder ``parent/<UTC time>-<command>``; never reuses one.

    Parameters
    ----------
    parent : path or None
        Folder that collects runs (:data:`DEFAULT_RUNS_DIR` when None); created if missing.
    command : str
        The stage that writes into it, e.g. ``"optimize"``.

    Raises
    ------
    FlightvalError
        ``parent`` cannot be written (see :func:`unwritable`).
    """
    root = make_folder(Path(parent) if parent is not None else DEFAULT_RUNS_DIR)
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y%m%d-%H%M%S")
    with writing_into(root):
        return _new_folder(root, f"{stamp}-{command}", first=0)


def make_folder(folder: Path) -> Path:
    """Create ``folder`` and its parents unless they exist: where a command writes (``--out``); returns it.

    Raises
    ------
    FlightvalError
        One line: a file is in the way, or the folder cannot be written (see :func:`unwritable`).
    """
    try:
        with writing_into(folder):
            folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        in_the_way = next(path for path in (folder, *folder.parents) if path.exists() and not path.is_dir())
        raise FlightvalError(f"cannot create the folder {folder}: "
                             + ("it" if in_the_way == folder else str(in_the_way))
                             + " is a file; give --out a folder, new or existing") from None
    return folder


def _new_folder(parent: Path, stem: str, first: int) -> Path:
    """Create the first free of ``parent/stem-<n>``, n = ``first``, ``first`` + 1, ...; n = 0 is ``parent/stem``."""
    for attempt in range(first, first + 1000):
        candidate = parent / (stem if attempt == 0 else f"{stem}-{attempt}")
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            continue
    raise FlightvalError(f"cannot create a new folder {stem} in {parent}: a thousand of them exist already")


def newest_run_folder(runs_dir: str | Path | None = None, command: str = "optimize") -> Path:
    """The newest run folder of ``command`` in ``runs_dir`` (:data:`DEFAULT_RUNS_DIR` when None), by its name.

    It may be incomplete: :func:`read_run` says so.

    Raises
    ------
    FlightvalError
        No such folder there.
    """
    root = Path(runs_dir) if runs_dir is not None else DEFAULT_RUNS_DIR
    found = []
    for child in (root.iterdir() if root.is_dir() else ()):
        match = _RUN_NAME.fullmatch(child.name)
        if match and match[2] == command and child.is_dir():
            found.append(((match[1], int(match[3] or 0)), child))
    if not found:
        raise FlightvalError(f"no {command} run folder in {root}; run `python -m flightval {command}` first, "
                             "or name a run folder (or --runs-dir)")
    return max(found)[1]


# --- writing: whole files only ---------------------------------------------------

_FULL = "free some space, then run the command again (what it wrote is not marked complete)"
_LOCKED = "make it writable, or write elsewhere (--out; for validate, into a copy of the run folder)"
#: What an OSError of a write means to the user, and what to do, by errno.
_CANNOT_WRITE = {errno.ENOSPC: ("no space left on the device", _FULL),
                 errno.EDQUOT: ("disk quota exceeded", _FULL),
                 errno.EACCES: ("permission denied", _LOCKED), errno.EPERM: ("permission denied", _LOCKED),
                 errno.EROFS: ("read-only file system", _LOCKED)}


def unwritable(folder: str | Path, error: OSError) -> FlightvalError:
    """The one-line error for a write into ``folder`` that failed with ``error``: the folder, why, what to do.

    Nothing written so far is marked complete (each stage writes its mark
    last), so the folder reads as incomplete, never as finished.
    """
    reason, advice = _CANNOT_WRITE.get(error.errno, (error.strerror or str(error), "check the folder"))
    return FlightvalError(f"cannot write into {folder} ({reason}); {advice}")


@contextlib.contextmanager
def writing_into(folder: str | Path) -> Iterator[None]:
    """Turn an OSError of a write in the block into :func:`unwritable`, naming the folder written into.

    That is the folder of the file or folder the failed call named, else
    ``folder``. Errors that are not about writing (a file not found) pass.
    """
    try:
        yield
    except OSError as error:
        if error.errno not in _CANNOT_WRITE:
            raise
        where = Path(error.filename).parent if error.filename else folder
        raise unwritable(where, error) from None


def write_bytes(path: Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically: a temporary name in the same folder, then :func:`os.replace`.

    An interrupted write leaves the previous file (or none), never part of one.

    Raises
    ------
    FlightvalError
        The folder cannot be written (full, read-only, no permission: :func:`unwritable`).
    """
    path = Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        with writing_into(path.parent):
            try:
                with temporary.open("wb") as f:
                    f.write(data)
                os.replace(temporary, path)
            finally:
                if temporary.exists():
                    temporary.unlink()
    except FileNotFoundError:
        raise FlightvalError(f"cannot write {path.name}: its folder {path.parent} does not exist") from None
    return path


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`write_bytes`)."""
    return write_bytes(path, text.encode("utf-8"))


def copy_file(source: str | Path, target: str | Path) -> Path:
    """Copy the file ``source`` to ``target`` atomically; a ``copy_function`` for :func:`shutil.copytree`."""
    return write_bytes(Path(target), Path(source).read_bytes())


def copy_tree(source: Path, target: Path) -> Path:
    """Copy the folder ``source`` into ``target`` (merged with what is there), each file atomically."""
    with writing_into(target.parent):
        shutil.copytree(source, target, dirs_exist_ok=True, copy_function=copy_file)
    return target


def file_digests(folder: Path) -> dict[str, str]:
    """SHA-256 of every file under ``folder``, by its path relative to ``folder`` (``/``-separated), sorted."""
    folder = Path(folder)
    return {path.relative_to(folder).as_posix(): hashlib.sha256(path.read_bytes()).hexdigest()
            for path in sorted(folder.rglob("*")) if path.is_file()}


def differing_files(recorded: dict[str, str], folder: Path, *, missing: str = "only in the run's copy",
                    added: str = "only in the files flown") -> list[str]:
    """The files in which ``folder`` differs from ``recorded`` (:func:`file_digests` of another folder).

    Each entry is a relative path; one that is in ``recorded`` only is
    followed by ``(missing)``, one in ``folder`` only by ``(added)``.
    """
    found = file_digests(folder)
    changed = [name for name in sorted(set(recorded) | set(found)) if recorded.get(name) != found.get(name)]
    return [name if name in recorded and name in found else
            f"{name} ({added if name in found else missing})" for name in changed]


def write_json(path: Path, data: dict) -> Path:
    """Write ``data`` as indented JSON, atomically; floats read back exactly, NaN is refused (JSON has none)."""
    return write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def write_table(path: Path, header: list[str], rows: list[list]) -> Path:
    """Write a CSV table (``str`` of each value, so floats at full precision), atomically."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows([header, *rows])
    return write_text(path, buffer.getvalue())


def write_figures(folder: Path, stage: str, figures: dict) -> list[Path]:
    """Write each matplotlib figure of ``figures`` (name -> Figure) as PNG and PDF under its :data:`FIGURES` stem.

    Returns the paths written.
    """
    stems = FIGURES[stage]
    paths = []
    for name, figure in figures.items():
        for suffix, dpi in _FIGURE_FORMATS:
            buffer = io.BytesIO()
            figure.savefig(buffer, format=suffix, dpi=dpi)
            paths.append(write_bytes(folder / f"{stems[name]}.{suffix}", buffer.getvalue()))
    return paths


# --- models ------------------------------------------------------------------------

def _signals(signals: tuple[Signal, ...]) -> list[dict]:
    return [{"name": s.name, "unit": s.unit} for s in signals]


def save_model(model: LinearModel, folder: Path, stem: str = LINEAR_MODEL,
               extra: dict | None = None) -> tuple[Path, Path]:
    """Write ``model`` as ``stem.npz`` (matrices) and ``stem.json`` (names, units, trim, versions, ``extra``)."""
    buffer = io.BytesIO()
    np.savez(buffer, A=model.A, B=model.B, C=model.C, D=model.D)
    npz = write_bytes(folder / f"{stem}.npz", buffer.getvalue())
    meta = write_json(folder / f"{stem}.json", {
        "states": _signals(model.states), "inputs": _signals(model.inputs), "outputs": _signals(model.outputs),
        "dt_s": model.dt_s, "discretization": model.discretization,
        "trim": model.trim.to_dict() if model.trim is not None else None,
        "notes": model.notes, "versions": versions(),
        "convention": "x' = A x + B u, y = C x + D u in deviations from the trim (x+ = A x + B u when dt_s is set)",
        **(extra or {}),
    })
    return npz, meta


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except OSError as error:
        raise FlightvalError(f"{path}: cannot read ({error.strerror})") from None
    except ValueError as error:
        raise FlightvalError(f"{path}: not valid JSON ({error})") from None


def load_model(folder: str | Path, stem: str = LINEAR_MODEL) -> LinearModel:
    """Read a model written by :func:`save_model`."""
    folder = Path(folder)
    meta = _read_json(folder / f"{stem}.json")
    try:
        with np.load(folder / f"{stem}.npz") as matrices:
            A, B, C, D = (matrices[key] for key in "ABCD")
    except (OSError, ValueError, KeyError) as error:
        raise FlightvalError(f"cannot read the model {stem}.npz in {folder}: {error}") from None

    def signals(key):
        return tuple(Signal(s["name"], s["unit"]) for s in meta[key])

    return LinearModel(A=A, B=B, C=C, D=D, states=signals("states"), inputs=signals("inputs"),
                       outputs=signals("outputs"), trim=TrimPoint.from_dict(meta["trim"]) if meta["trim"] else None,
                       dt_s=meta["dt_s"], discretization=meta["discretization"], notes=meta["notes"])


def save_problem(problem: OptimalControlProblem, folder: Path) -> tuple[Path, Path]:
    """Write ``problem``'s model as ``problem_model.npz/.json``, its statement under the JSON's ``problem`` key."""
    statement = {f.name: getattr(problem, f.name) for f in dataclasses.fields(problem) if f.name != "model"}
    statement["actuators"] = [dataclasses.asdict(a) for a in problem.actuators]
    return save_model(problem.model, folder, PROBLEM_MODEL, extra={"problem": statement})


def load_problem(folder: str | Path) -> OptimalControlProblem:
    """The optimal control problem a run solved, from ``problem_model.npz/.json`` (deviations from the trim, SI)."""
    folder = Path(folder)
    try:
        statement = dict(_read_json(folder / f"{PROBLEM_MODEL}.json")["problem"])
        statement["actuators"] = tuple(ActuatorSpec(**{**a, "limits": Limits(**a["limits"])})
                                       for a in statement["actuators"])
        statement["control_bounds"] = tuple(statement["control_bounds"])
        return OptimalControlProblem(model=load_model(folder, PROBLEM_MODEL), **statement)
    except (KeyError, TypeError) as error:
        raise FlightvalError(f"{folder / PROBLEM_MODEL}.json: no problem statement ({error!r}); it was written "
                             "by another version of flightval; rerun `python -m flightval optimize`") from None


# --- time histories ----------------------------------------------------------------

@dataclass(frozen=True)
class TimeHistory:
    """What a time-history CSV holds: signals over the samples, absolute values in SI units and radians.

    ``signals`` maps names (``time``, ``roll_angle_cmd``, ``psi``, ...) to
    arrays of one value per row; ``units`` gives each one's SI unit (a key
    of :data:`flightval.units.FILE_UNITS`); ``modes`` maps mode columns'
    names (``aileron_left`` or ``aileron_left_stop``) to one mode name per row.
    """

    signals: dict[str, np.ndarray]
    units: dict[str, str]
    modes: dict[str, list[str]] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def __contains__(self, name: str) -> bool:
        return name in self.signals

    @property
    def rows(self) -> int:
        return len(self.signals["time"])


def column_name(signal: str, si_unit: str) -> str:
    """The CSV column of ``signal`` in ``si_unit``: ``<signal>_<unit suffix>`` (``p`` in rad/s: ``p_deg_s``)."""
    column = f"{signal}_{file_unit(si_unit)[0]}"
    if _parse_column(column) != (signal, si_unit):
        raise ValueError(f"signal '{signal}' in {si_unit} would be written as column {column}, which reads back "
                         "as another signal or unit; rename the signal")
    return column


def _parse_column(column: str) -> tuple[str, str | None]:
    """(signal, SI unit) of a column; SI unit None for a mode column; ValueError for a column without a unit."""
    if column.endswith("_mode"):
        return column[: -len("_mode")], None
    # the longest suffix first: p_deg_s is p in deg/s, not a signal p_deg in s
    for si_unit, (suffix, _) in sorted(FILE_UNITS.items(), key=lambda item: -len(item[1][0])):
        if column.endswith(f"_{suffix}") and len(column) > len(suffix) + 1:
            return column[: -len(suffix) - 1], si_unit
    raise ValueError(column)


def _number(value: float) -> str:
    """A float as the shortest text that reads back as the same float."""
    return repr(float(value))


def write_time_history(path: Path, history: TimeHistory) -> Path:
    """Write ``history`` as a CSV in the scheme of this module's docstring, atomically."""
    numeric = [(column_name(name, history.units[name]), values, file_unit(history.units[name])[1])
               for name, values in history.signals.items()]
    header = [column for column, _, _ in numeric] + [f"{name}_mode" for name in history.modes]
    rows = [header]
    for k in range(history.rows):
        rows.append([_number(values[k] * factor) for _, values, factor in numeric]
                    + [modes[k] for modes in history.modes.values()])
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerows(rows)
    return write_text(path, buffer.getvalue())


def read_time_history(path: str | Path) -> TimeHistory:
    """Read a time-history CSV written by :func:`write_time_history` into SI, absolute values.

    Raises
    ------
    FlightvalError
        File missing or unreadable, a column without a unit suffix, a value
        that is not a number, or a short row.
    """
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as error:
        raise FlightvalError(f"{path}: cannot read the time history ({error.strerror}); "
                             "rerun `python -m flightval optimize`") from None
    if len(rows) < 2:
        raise FlightvalError(f"{path}: no time history in the file (a header and at least one row are needed)")
    header, data = rows[0], rows[1:]
    signals, units, modes = {}, {}, {}
    if any(len(row) != len(header) for row in data):
        raise FlightvalError(f"{path}: a row has not as many values as the header has columns; the file is not "
                             "a whole time history")
    for i, column in enumerate(header):
        try:
            name, si_unit = _parse_column(column)
        except ValueError:
            raise FlightvalError(f"{path}: column {column} names no unit (<signal>_<unit> with unit one of "
                                 f"{_UNIT_SUFFIXES}, or <name>_mode); "
                                 "the file is not a flightval time history") from None
        values = [row[i] for row in data]
        if si_unit is None:
            modes[name] = values
            continue
        try:
            signals[name] = np.array([float(v) for v in values]) / file_unit(si_unit)[1]
        except ValueError:
            raise FlightvalError(f"{path}: column {column} holds a value that is not a number") from None
        units[name] = si_unit
    if "time" not in signals:
        raise FlightvalError(f"{path}: no column time_s; the file is not a flightval time history")
    return TimeHistory(signals, units, modes)


# --- optimize --------------------------------------------------------------------

def history_file(formulation: str) -> str:
    """The file name of ``formulation``'s optimize time history."""
    return f"{formulation}.csv"


#: A formulation's command refined on the nonlinear aircraft is an entry of its own, ``<formulation>-refined``.
REFINED_SUFFIX = "-refined"


def refined_name(formulation: str) -> str:
    """The entry of ``formulation``'s refined command (its CSVs, its JSBSim script, its lines in the figures)."""
    return formulation + REFINED_SUFFIX


def refined_from(name: str) -> str | None:
    """The formulation entry ``name`` is the refined command of, or None for a formulation's own entry."""
    return name[: -len(REFINED_SUFFIX)] if name.endswith(REFINED_SUFFIX) else None


#: A formulation re-planned in flight (:mod:`flightval.replan`) in a sweep is an entry of its own,
#: ``<formulation>-replanned``: a flight, not a command (each flight of it flies its own).
REPLANNED_SUFFIX = "-replanned"


def replanned_name(formulation: str) -> str:
    """The entry of ``formulation`` re-planned in flight (its columns, rows and lines in a sweep's outputs)."""
    return formulation + REPLANNED_SUFFIX


def replanned_from(name: str) -> str | None:
    """The formulation entry ``name`` re-plans, or None for any other entry."""
    return name[: -len(REPLANNED_SUFFIX)] if name.endswith(REPLANNED_SUFFIX) else None


def nonlinear_file(formulation: str) -> str:
    """The file name of ``formulation``'s JSBSim replay."""
    return f"{formulation}_nonlinear.csv"


def refine_file(formulation: str) -> str:
    """The file name of ``formulation``'s refinement table, one row per iteration."""
    return f"{formulation}_refine.csv"


def refine_commands_file(formulation: str) -> str:
    """The file name of every refinement iteration's command of ``formulation``."""
    return f"{formulation}_refine_commands.csv"


def write_refinement(run_dir: Path, formulation: str, refinement, control: str, time_s: np.ndarray,
                     state_units: dict[str, str]) -> tuple[Path, Path]:
    """Write ``<formulation>_refine.csv`` and ``<formulation>_refine_commands.csv``; returns their paths.

    Parameters
    ----------
    refinement : flightval.refine.Refinement
        ``objective``, ``iterations`` (each with number, status, radius_rad,
        predicted and flown psi_tf_rad, accepted, step_rad, terminal errors
        in SI, time_s, diverged, command_rad; predicted and flown objective
        and their disagreement, the agreement a step needed and its improvement
        on the best before it, in the objective's unit, in the columns
        ``objective_{predicted,flown,difference,agreement_tolerance,improvement}_<unit>``;
        whether it was accepted for restoring the terminal tolerance; its
        work units) and ``kept``.
    control : str
        The command's name (its column ``<control>_cmd_iteration_<k>_deg``).
    time_s : ndarray
        The samples' times (N+1), s.
    state_units : dict
        SI unit of each terminal state (its error columns' unit).
    """
    terminal = list(state_units)
    suffix = {state: file_unit(unit) for state, unit in state_units.items()}
    header = (["iteration", "status", "radius_deg", "psi_tf_predicted_deg", "psi_tf_flown_deg", "difference_deg",
               "step_deg", "accepted", "rejected", "kept", "time_s", "diverged"]
              + [f"{state}_tf_{what}_error_{suffix[state][0]}" for what in ("predicted", "flown") for state in terminal]
              + [f"objective_{what}_{refinement.objective.unit}"
                 for what in ("predicted", "flown", "difference", "agreement_tolerance", "improvement")]
              + ["restored", "work"])

    def cell(value, factor=FILE_UNITS["rad"][1]):
        return "" if value is None else _number(value * factor)

    rows = []
    for it in refinement.iterations:
        rows.append([it.number, it.status, cell(it.radius_rad), cell(it.predicted_psi_tf_rad),
                     cell(it.flown_psi_tf_rad), cell(it.disagreement_rad), cell(it.step_rad), it.accepted,
                     it.rejected or "", it.number == refinement.kept, _number(it.time_s), it.diverged or ""]
                    + [cell(errors.get(state), suffix[state][1])
                       for errors in (it.predicted_terminal_error, it.flown_terminal_error) for state in terminal]
                    + [cell(value, 1.0) for value in (it.predicted_objective, it.flown_objective, it.disagreement,
                                                      it.agreement_tolerance, it.improvement)]
                    + [it.restored, "" if it.work is None else it.work])
    table = write_table(Path(run_dir) / refine_file(formulation), header, rows)
    held = np.minimum(np.arange(len(time_s)), len(time_s) - 2)
    signals, units = {"time": np.asarray(time_s, dtype=float)}, {"time": "s"}
    for it in refinement.iterations:
        if it.command_rad is not None:
            signals[f"{control}_cmd_iteration_{it.number}"] = np.asarray(it.command_rad)[held]
            units[f"{control}_cmd_iteration_{it.number}"] = "rad"
    commands = write_time_history(Path(run_dir) / refine_commands_file(formulation), TimeHistory(signals, units))
    return table, commands


def read_refinement(run_dir: str | Path, formulation: str) -> list[dict]:
    """The rows of ``<formulation>_refine.csv`` as dicts (numbers as floats, degrees as written; '' as None)."""
    path = Path(run_dir) / refine_file(formulation)
    try:
        with path.open(newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError as error:
        raise FlightvalError(f"{path}: cannot read the refinement table ({error.strerror})") from None
    text = {"status", "rejected", "diverged"}

    def value(key, raw):
        if key in text:
            return raw or None
        if raw in ("True", "False"):
            return raw == "True"
        return None if raw == "" else float(raw)

    return [{key: value(key, raw) for key, raw in row.items()} for row in rows]


def aircraft_copy(run_dir: Path, name: str) -> Path:
    """The folder of the copy of aircraft ``name`` in a run folder: ``aircraft/<name>/``."""
    return Path(run_dir) / AIRCRAFT_COPY / name


def write_optimize_inputs(run_dir: Path, scenario: Scenario, trim: TrimPoint, model: LinearModel,
                          problem: OptimalControlProblem, aircraft: Path) -> None:
    """Write what an optimize run solves: scenario.toml, trim.json, linear_model.*, problem_model.*, aircraft/.

    ``aircraft`` is the folder of the aircraft trimmed (its model, systems
    and manifest, as :func:`flightval.aircraft.load_spec` found it); it is
    copied whole to ``aircraft/<its name>/``, which validate flies.
    """
    write_text(run_dir / SCENARIO_FILE, scenario.to_toml())
    write_json(run_dir / TRIM_FILE, trim.to_dict())
    save_model(model, run_dir)
    save_problem(problem, run_dir)
    copy_tree(Path(aircraft), aircraft_copy(run_dir, Path(aircraft).name))


def formulation_history(problem: OptimalControlProblem, trim: TrimPoint, result) -> TimeHistory:
    """A solved formulation as its CSV holds it: absolute values (the deviations plus the trim).

    Parameters
    ----------
    problem : OptimalControlProblem
        The problem solved.
    trim : TrimPoint
        Its trim.
    result : flightval.optimize.FormulationResult
        Solved: ``time_s`` (N+1), ``control`` (N), ``states`` and
        ``simulated_states`` ((N+1) x n, deviations, SI), ``modes``
        (actuator -> group -> mode per sample, or None).
    """
    model, N = problem.model, problem.samples
    held = np.minimum(np.arange(N + 1), N - 1)  # row k holds the command from sample k on; row N repeats it
    signals = {"time": np.asarray(result.time_s, dtype=float),
               f"{problem.control}_cmd": np.asarray(result.control)[held] + trim.value(problem.control)}
    units = {"time": "s", f"{problem.control}_cmd": model.inputs[model.input_index(problem.control)].unit}
    for label, states in (("", result.states), ("_simulated", result.simulated_states)):
        for i, state in enumerate(model.states):
            signals[f"{state.name}{label}"] = states[:, i] + trim.value(state.name)
            units[f"{state.name}{label}"] = state.unit
    # a logic of one group (Algorithm 1's) needs no group in the column's name
    modes = {name if len(groups) == 1 else f"{name}_{group}": [per_sample[k] for k in held]
             for name, groups in (result.modes or {}).items() for group, per_sample in groups.items()}
    return TimeHistory(signals, units, modes)


def write_formulation(run_dir: Path, formulation: str, problem: OptimalControlProblem, trim: TrimPoint,
                      result) -> TimeHistory:
    """Write ``<formulation>.csv`` of a solved formulation (see :func:`formulation_history`); returns its history."""
    history = formulation_history(problem, trim, result)
    write_time_history(run_dir / history_file(formulation), history)
    return history


def write_summary(run_dir: Path, summary: dict, solved: Iterable[str], interrupted: str | None = None) -> Path:
    """Write summary.json, the last file of an optimize run: ``summary`` marked complete, or interrupted.

    Each entry of ``summary["formulations"]`` gets ``solved`` (its name is
    in ``solved``: it has a solution) and ``time_history`` (its CSV, or None);
    ``aircraft`` records the copy of the aircraft (:func:`write_optimize_inputs`):
    its name, folder and the SHA-256 of each of its files. ``interrupted``,
    if given, names the formulation Ctrl-C stopped the run in: the summary
    then says ``"complete": false, "interrupted": true`` (module docstring).
    """
    solved = set(solved)
    formulations = {name: {**entry, "solved": name in solved,
                           "time_history": history_file(name) if name in solved else None}
                    for name, entry in summary["formulations"].items()}
    (copy,) = (Path(run_dir) / AIRCRAFT_COPY).iterdir()
    aircraft = {"name": copy.name, "copy": copy.relative_to(run_dir).as_posix(), "sha256": file_digests(copy)}
    marks = {"complete": interrupted is None, "interrupted": interrupted is not None,
             "interrupted_during": interrupted, "interrupted_by": interrupt.signal_name() if interrupted else None}
    return write_json(run_dir / SUMMARY_FILE, {**summary, "formulations": formulations, "aircraft": aircraft,
                                               "files": OPTIMIZE_FILES, **marks})


# --- validate --------------------------------------------------------------------

#: Sub-folders of the validations after the first: ``validation-2/``, ``validation-3/``, ...
_VALIDATION_FOLDER = re.compile(r"validation-(\d+)")


def _validation_number(folder: Path, run_dir: Path) -> int:
    """1 for the run folder itself, n for its ``validation-<n>/``."""
    return 1 if folder == run_dir else int(_VALIDATION_FOLDER.fullmatch(folder.name)[1])


def _validation_folders(run_dir: Path) -> list[Path]:
    """The run folder, when it holds a validation.json, and every ``validation-<n>/``, finished or not, by number."""
    folders = [child for child in run_dir.iterdir() if child.is_dir() and _VALIDATION_FOLDER.fullmatch(child.name)]
    if (run_dir / VALIDATION_FILE).exists():
        folders.append(run_dir)
    return sorted(folders, key=lambda folder: _validation_number(folder, run_dir))


def new_validation_dir(run_dir: Path) -> Path:
    """Where a new validation of ``run_dir`` goes; an earlier validation is never written over.

    The first validation (the one optimize makes, or the first validate)
    goes into the run folder itself; every later one into a new
    ``validation-<n>/`` sub-folder, n = 2, 3, ..., the next number after the
    highest there: the highest number is the newest.

    Raises
    ------
    FlightvalError
        The run folder cannot be written.
    """
    run_dir = Path(run_dir)
    earlier = _validation_folders(run_dir)
    if not earlier:
        return run_dir
    with writing_into(run_dir):
        return _new_folder(run_dir, "validation", first=max(2, _validation_number(earlier[-1], run_dir) + 1))


def jsbsim_root(validation_dir: Path) -> Path:
    """The folder of the standalone JSBSim root of a validation."""
    return Path(validation_dir) / JSBSIM_ROOT


def write_nonlinear(validation_dir: Path, formulation: str, history: TimeHistory) -> Path:
    """Write ``<formulation>_nonlinear.csv``, the JSBSim replay, into a validation's folder; returns its path."""
    return write_time_history(Path(validation_dir) / nonlinear_file(formulation), history)


def write_validation(validation_dir: Path, validation: dict, interrupted: bool = False) -> Path:
    """Write validation.json, validate's last file: ``validation`` marked complete (or interrupted), with the notes."""
    return write_json(Path(validation_dir) / VALIDATION_FILE, {
        **validation, "files": VALIDATION_FILES, "complete": not interrupted, "interrupted": interrupted,
        "interrupted_by": interrupt.signal_name() if interrupted else None})


# --- reading a run ---------------------------------------------------------------

@dataclass(frozen=True)
class RunFolder:
    """A complete optimize run folder, or an interrupted one with a solved formulation, read by :func:`read_run`.

    ``solved`` lists the formulations summary.json says have a solution, in
    its order; each has its time history. ``interrupted`` says Ctrl-C
    stopped the run (module docstring, "Interrupted runs").
    """

    path: Path
    scenario: Scenario
    trim: TrimPoint
    summary: dict
    solved: tuple[str, ...]
    interrupted: bool = False

    def time_history(self, formulation: str) -> TimeHistory:
        """The optimizer's time history of ``formulation`` (absolute, SI)."""
        return read_time_history(self.path / history_file(formulation))

    def nonlinear_history(self, formulation: str) -> TimeHistory:
        """The JSBSim replay of ``formulation`` in the newest finished validation (absolute, SI)."""
        return read_time_history(self.validation_dir() / nonlinear_file(formulation))

    def heading_change_rad(self, history: TimeHistory) -> np.ndarray:
        """``psi`` of ``history`` minus the trim's heading: the heading change the optimizer minimizes, rad."""
        return self.trim.heading_change_rad(history["psi"])

    def problem(self) -> OptimalControlProblem:
        """The problem solved (see :func:`load_problem`)."""
        return load_problem(self.path)

    def validation_dirs(self) -> list[Path]:
        """The folders of every finished validation, oldest first (see :func:`new_validation_dir`)."""
        return [folder for folder in _validation_folders(self.path) if _is_complete(folder / VALIDATION_FILE)]

    def validation_dir(self) -> Path:
        """The folder of the newest finished validation.

        Raises
        ------
        FlightvalError
            No finished validation: validate was not run, is running or was interrupted.
        """
        finished = self.validation_dirs()
        if not finished:
            raise FlightvalError(f"{self.path}: not validated (no {VALIDATION_FILE} marked \"complete\": true: "
                                 "validate was not run, is running or was interrupted); run "
                                 f"`python -m flightval validate {self.path}`")
        return finished[-1]

    def validation(self) -> dict:
        """validation.json of the newest finished validation (see :meth:`validation_dir`)."""
        return _read_json(self.validation_dir() / VALIDATION_FILE)


def _is_complete(path: Path) -> bool:
    """Whether the JSON file ``path`` exists and says ``"complete": true``."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("complete") is True


def _completed(folder: Path, name: str, why_missing: str, stage: str) -> dict:
    """The JSON completion mark ``name`` of ``folder`` (complete or interrupted); else one line on what is missing."""
    path = folder / name
    if not path.is_file():
        raise FlightvalError(f"{folder}: incomplete run folder (no {name}: {why_missing}); "
                             f"rerun `python -m flightval {stage}`")
    data = _read_json(path)
    if isinstance(data, dict) and data.get("interrupted") is True:
        return data
    if not isinstance(data, dict) or data.get("complete") is not True:
        raise FlightvalError(f"{folder}: incomplete run folder ({name} does not say \"complete\": true; it was "
                             f"written by another version of flightval); rerun `python -m flightval {stage}`")
    return data


def read_run(path: str | Path) -> RunFolder:
    """Read a complete optimize run folder: scenario, trim, summary and which formulations were solved.

    Raises
    ------
    FlightvalError
        One line: not a folder, incomplete (no summary.json marked complete,
        or one marked interrupted before any formulation was solved), a file
        unreadable, or a formulation summary.json says was solved without its
        time history.
    """
    folder = Path(path)
    if not folder.is_dir():
        what = "a file, not a run folder" if folder.exists() else "no such run folder"
        run = next((parent for parent in folder.parents if (parent / SCENARIO_FILE).is_file()), None)
        raise FlightvalError(f"{folder}: {what} (give a folder written by `python -m flightval optimize`"
                             + (f", such as {run}" if run is not None else "") + ")")
    summary = _completed(folder, SUMMARY_FILE, "the run is still going, was interrupted or failed", "optimize")
    if "formulations" not in summary and "eigenvalues" in summary:
        raise FlightvalError(f"{folder}: this is a linearize run folder, not an optimize one: it holds a linear "
                             "model, no commands to fly; give a folder written by `python -m flightval optimize`")
    try:
        solved = tuple(name for name, entry in summary["formulations"].items() if entry["solved"])
    except (KeyError, TypeError, AttributeError):
        raise FlightvalError(f"{folder}: {SUMMARY_FILE} has no \"formulations\" with \"solved\" each; "
                             "rerun `python -m flightval optimize`") from None
    interrupted = summary.get("interrupted") is True
    if interrupted and not solved:
        stopped_by = interrupt.describe(summary.get("interrupted_by"))
        raise FlightvalError(f"{folder}: interrupted run folder ({stopped_by} during "
                             f"{summary.get('interrupted_during')}, before any formulation had a solution: nothing to "
                             "replay); rerun `python -m flightval optimize`")
    for name in solved:
        if not (folder / history_file(name)).is_file():
            raise FlightvalError(f"{folder}: {SUMMARY_FILE} says {name} was solved, but {history_file(name)} is "
                                 "missing; the folder was changed after the run; rerun `python -m flightval optimize`")
    try:
        trim = TrimPoint.from_dict(_read_json(folder / TRIM_FILE))
    except (KeyError, TypeError) as error:
        raise FlightvalError(f"{folder / TRIM_FILE}: malformed ({error!r}); rerun `python -m flightval optimize`") \
            from None
    return RunFolder(folder, load_scenario(folder / SCENARIO_FILE), trim, summary, solved, interrupted)


# --- replan ---------------------------------------------------------------------

#: What ``replan`` writes into its run folder besides the inputs of :func:`write_optimize_inputs`.
REPLAN_FILES = {
    "<formulation>.csv": "the start plan: the open-loop optimum's time history on the trim's model",
    "flown.csv": "the re-planned flight in JSBSim (columns as <formulation>_nonlinear.csv of validate)",
    "open_loop.csv": "the start plan flown open loop in the same conditions",
    "plans.csv": "one row per plan: time, status, accepted and why, objectives of the plan in force and the new "
                 "plan in the predictor, gain, work, limit hit, plan time and its ratio to the interval, terminal "
                 "errors (SI), the state measured at the next re-plan minus the plan's prediction (SI)",
    "plans/plan_<n>.csv": "each plan's predicted continuation: the plan kept, flown in the predictor to tf",
    "replan_flight.png/.pdf": "heading change, bank, sideslip, command and surfaces flown, plans as thin lines",
    "summary.json": "scenario, settings, versions, the flights' results, every plan; written last, complete or not",
}


def write_replan(run_dir: Path, replanned, summary: dict, figures: dict | None) -> Path:
    """Write a replan run's flights, plans, figures and, last, summary.json (complete, or marked interrupted).

    ``replanned`` is a :class:`flightval.replan.Replanned`; ``summary`` what
    summary.json says besides the completion marks and the plans.
    """
    write_time_history(run_dir / "flown.csv", replanned.flight.history)
    if replanned.open_loop is not None:
        write_time_history(run_dir / "open_loop.csv", replanned.open_loop.history)
    rows = [plan.to_dict(replanned.settings.interval_s) for plan in replanned.plans]
    header = list(dict.fromkeys(key for row in rows for key in row))
    write_table(run_dir / "plans.csv", header, [[row.get(key) for key in header] for row in rows])
    make_folder(run_dir / "plans")
    for plan in replanned.plans:
        if plan.predicted is not None:
            write_time_history(run_dir / "plans" / f"plan_{plan.number}.csv", plan.predicted.history)
    if figures:
        write_figures(run_dir, "replan", figures)
    interrupted = replanned.interrupted
    marks = {"complete": not interrupted, "interrupted": interrupted,
             "interrupted_by": interrupt.signal_name() if interrupted else None}
    return write_json(run_dir / SUMMARY_FILE, {**summary, "plans": rows, "files": REPLAN_FILES, **marks})
