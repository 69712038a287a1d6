"""The wheel on its own: built from the checkout, installed in a fresh virtualenv, run outside the checkout."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from flightval.runfolder import SUMMARY_FILE, file_digests
from flightval.scenario import load_scenario

CHECKOUT = Path(__file__).resolve().parent.parent
#: What the build reads. It builds a copy: setuptools leaves build/ and an egg-info in the folder it
#: builds, and a stale build/lib would ship files the checkout no longer has.
BUILD_INPUTS = ("pyproject.toml", "README.md", "flightval", "aircraft")


def run(*args, cwd: Path) -> str:
    done = subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=300, cwd=cwd)
    assert done.returncode == 0, f"{' '.join(map(str, args))}\n{done.stdout}\n{done.stderr}"
    return done.stdout


def test_an_installed_wheel_flies_the_shipped_aircraft_outside_the_checkout(tmp_path, reference_trim, monkeypatch):
    # without these the venv would import the checkout's flightval or fly other aircraft
    monkeypatch.delenv("PYTHONPATH", raising=False)
    monkeypatch.delenv("FLIGHTVAL_AIRCRAFT_DIR", raising=False)
    # no look-up of pip's own latest version (--no-index keeps the rest offline); temporary folders in tmp_path
    monkeypatch.setenv("PIP_DISABLE_PIP_VERSION_CHECK", "1")
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    source = tmp_path / "source"
    source.mkdir()
    for name in BUILD_INPUTS:
        if (CHECKOUT / name).is_dir():
            # symlinks kept: flightval/shipped_aircraft is one, to ../aircraft, and the build must follow it
            shutil.copytree(CHECKOUT / name, source / name, symlinks=True,
                            ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(CHECKOUT / name, source / name)
    run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", ".",
        "-w", tmp_path / "dist", cwd=source)
    wheel, = (tmp_path / "dist").glob("flightval-*.whl")

    venv = tmp_path / "venv"
    # numpy, jsbsim, casadi, highspy... and pip itself come from this environment: nothing is downloaded
    run(sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", venv, cwd=tmp_path)
    python = venv / "bin" / "python"
    run(python, "-m", "pip", "install", "--no-deps", "--no-index", wheel, cwd=tmp_path)

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    # CI installs the checkout editable into this environment, which the venv sees: this proves the wheel is used
    imported = Path(run(python, "-c", "import flightval; print(flightval.__file__)", cwd=elsewhere).strip())
    assert imported.is_relative_to(venv), imported

    trimmed = json.loads(run(python, "-m", "flightval", "trim", "--json", cwd=elsewhere))
    expected = reference_trim.to_dict()
    assert trimmed["aircraft"] == "twin_turboprop" and trimmed["airspeed_mps"] == 67.0
    for key in ("alpha_deg", "throttle", "elevator_deg", "mass_kg"):
        assert trimmed[key] == pytest.approx(expected[key], rel=1e-9), key

    scenario = tmp_path / "short.toml"
    scenario.write_text(load_scenario().with_overrides(final_time_s=1.0, samples=50).to_toml())
    result = json.loads(run(python, "-m", "flightval", "optimize", "--scenario", scenario, "--work-limit", "2000",
                            "--out", elsewhere / "runs", "--json", "--quiet", "--no-validate", cwd=elsewhere))
    assert result["errors"] == []
    for formulation in ("constraints", "mld-paper"):
        assert math.isfinite(result[formulation]["psi_tf_deg"]), formulation
    summary = json.loads((Path(result["run_dir"]) / SUMMARY_FILE).read_text())
    assert summary["complete"] is True
    # the run's copy of the aircraft it trimmed is the checkout's aircraft/, file for file
    assert summary["aircraft"]["sha256"] == file_digests(CHECKOUT / "aircraft" / "twin_turboprop")
