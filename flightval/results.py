"""Run folders and provenance: every result says what produced it and none is overwritten."""

from __future__ import annotations

import datetime as _dt
import importlib.metadata
import json
import platform
from pathlib import Path

import numpy as np

from flightval import __version__
from flightval.errors import FlightvalError
from flightval.linearize import LinearModel, Signal
from flightval.trim import TrimPoint

DEFAULT_RUNS_DIR = Path("runs")
_PACKAGES = ("jsbsim", "numpy", "scipy", "casadi", "highspy", "matplotlib")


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
        Folder that collects runs (``runs/`` by default); created if missing.
    command : str
        The stage that writes into it, e.g. ``"optimize"``.
    """
    root = Path(parent) if parent is not None else DEFAULT_RUNS_DIR
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    try:
        root.mkdir(parents=True, exist_ok=True)
        for attempt in range(1000):
            candidate = root / (f"{stamp}-{command}" if attempt == 0 else f"{stamp}-{command}-{attempt}")
            try:
                candidate.mkdir()
                return candidate
            except FileExistsError:
                continue
    except OSError as error:
        raise FlightvalError(f"cannot create a run folder in {root}: {error.strerror}") from None
    raise FlightvalError(f"cannot create a new run folder in {root}: too many runs this second")


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` as indented JSON, refusing NaN, which JSON cannot hold."""
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")


def _signals(signals: tuple[Signal, ...]) -> list[dict]:
    return [{"name": s.name, "unit": s.unit} for s in signals]


def save_model(model: LinearModel, folder: Path, stem: str = "linear_model") -> tuple[Path, Path]:
    """Write ``model`` as ``stem.npz`` (matrices) and ``stem.json`` (names, units, trim, versions)."""
    npz, meta = folder / f"{stem}.npz", folder / f"{stem}.json"
    np.savez(npz, A=model.A, B=model.B, C=model.C, D=model.D)
    write_json(meta, {
        "states": _signals(model.states), "inputs": _signals(model.inputs), "outputs": _signals(model.outputs),
        "dt_s": model.dt_s, "discretization": model.discretization,
        "trim": model.trim.to_dict() if model.trim is not None else None,
        "notes": model.notes, "versions": versions(),
        "convention": "x' = A x + B u, y = C x + D u in deviations from the trim (x+ = A x + B u when dt_s is set)",
    })
    return npz, meta


def load_model(folder: str | Path, stem: str = "linear_model") -> LinearModel:
    """Read a model written by :func:`save_model`."""
    folder = Path(folder)
    try:
        meta = json.loads((folder / f"{stem}.json").read_text())
        matrices = np.load(folder / f"{stem}.npz")
    except (OSError, ValueError) as error:
        raise FlightvalError(f"cannot read the linear model in {folder}: {error}") from None

    def signals(key):
        return tuple(Signal(s["name"], s["unit"]) for s in meta[key])

    return LinearModel(A=matrices["A"], B=matrices["B"], C=matrices["C"], D=matrices["D"],
                       states=signals("states"), inputs=signals("inputs"), outputs=signals("outputs"),
                       trim=TrimPoint.from_dict(meta["trim"]) if meta["trim"] else None,
                       dt_s=meta["dt_s"], discretization=meta["discretization"], notes=meta["notes"])
