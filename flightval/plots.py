"""Figures for reports: time histories of the optimal commands, in degrees, with limits drawn.

Each figure is written as PNG (200 dpi) and PDF (vector), sized for one
column of a paper or a slide.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from flightval.formulations import formulation, label  # noqa: E402
from flightval.units import RAD_TO_DEG  # noqa: E402



def style(name: str) -> dict:
    """Line style of formulation ``name`` in every figure (its colour)."""
    return {"color": formulation(name).color}


def _save(fig, folder: Path, stem: str) -> list[Path]:
    fig.tight_layout()
    paths = [folder / f"{stem}.png", folder / f"{stem}.pdf"]
    fig.savefig(paths[0], dpi=200)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths


def plot_optimize(folder: Path, problem, results: dict) -> list[Path]:
    """Figure 1 and 2 in the paper's spirit: attitude and command; actuator positions and rates.

    ``results`` maps formulation names to solved
    :class:`flightval.optimize.FormulationResult` objects.
    """
    deg = RAD_TO_DEG
    offsets = problem.trim_offsets
    fig, axes = plt.subplots(4, 1, figsize=(7, 8.5), sharex=True)
    for name, r in results.items():
        line = style(name)
        for ax, state in zip(axes[:3], ("psi", "phi", "beta")):
            ax.plot(r.time_s, r.value(state) * deg, label=label(name), **line)
        axes[3].step(r.time_s[:-1], (r.control + offsets.get(problem.control, 0.0)) * deg, where="post",
                     label=label(name), **line)
    for ax, text in zip(axes, ("heading Ψ (deg)", "roll angle Φ (deg)", "sideslip β (deg)",
                               "roll command Φc (deg)")):
        ax.set_ylabel(text)
        ax.grid(True, alpha=0.3)
    lo, hi = problem.control_bounds
    for bound in (lo, hi):
        axes[3].axhline((bound + offsets.get(problem.control, 0.0)) * deg, color="k", lw=0.8, ls="--")
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time (s)")
    paths = _save(fig, folder, "optimal_attitude")

    actuators = problem.actuators
    fig, axes = plt.subplots(len(actuators), 2, figsize=(9, 2.4 * len(actuators)), sharex=True, squeeze=False)
    for row, a in enumerate(actuators):
        for name, r in results.items():
            line = style(name)
            axes[row, 0].plot(r.time_s, r.value(a.position_state) * deg, label=label(name), **line)
            axes[row, 1].plot(r.time_s, r.value(a.rate_state) * deg, label=label(name), **line)
        for col, (lo, hi, unit) in enumerate(((a.limits.position_min, a.limits.position_max, "deg"),
                                              (a.limits.rate_min, a.limits.rate_max, "deg/s"))):
            for bound in (lo, hi):
                axes[row, col].axhline(bound * deg, color="k", lw=0.8, ls="--")
            what = "position" if col == 0 else "rate"
            axes[row, col].set_ylabel(f"{a.name.replace('_', ' ')}\n{what} ({unit})")
            axes[row, col].grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return paths + _save(fig, folder, "optimal_actuators")


def _linear_and_nonlinear(ax, name: str, linear: dict, nonlinear: dict, key: str, factor: float) -> None:
    """One formulation's signal ``key``: the linear prediction dashed, the JSBSim replay solid."""
    line = style(name)
    if key in linear:
        ax.plot(linear["time"], linear[key] * factor, ls="--", lw=1.0, label=f"{label(name)}, linear", **line)
    ax.plot(nonlinear["time"], nonlinear[key] * factor, lw=1.4, label=f"{label(name)}, JSBSim", **line)


def plot_validation(folder: Path, linear: dict, nonlinear: dict, scenario) -> list[Path]:
    """Figures 3 and 4 in the paper's spirit: linear prediction against the nonlinear replay.

    ``validation_attitude``: Ψ, Φ, β and the command Φc; ``validation_actuators``:
    every actuator's deflection and rate with the scenario's limits.

    Parameters
    ----------
    folder : Path
        Where the PNG (200 dpi) and PDF files go.
    linear, nonlinear : dict
        Formulation name -> signals by name (``time``, ``psi`` as the heading
        change from the trim, ``phi``, ``beta``, ``<control>_cmd``,
        ``<surface>_position``, ``<surface>_rate``), SI units and radians,
        surface deflections absolute. An actuator missing from a linear
        history (the elevator, for the lateral model) is drawn for JSBSim only.
    scenario : flightval.scenario.Scenario
        Command and actuator limits.
    """
    deg = RAD_TO_DEG
    (control, limits), = scenario.controls.items()
    fig, axes = plt.subplots(4, 1, figsize=(7, 8.5), sharex=True)
    for name, replay in nonlinear.items():
        for ax, state in zip(axes[:3], ("psi", "phi", "beta")):
            _linear_and_nonlinear(ax, name, linear[name], replay, state, deg)
        axes[3].step(replay["time"], replay[f"{control}_cmd"] * deg, where="post", label=label(name),
                     **style(name))
    for bound in (limits.min_rad, limits.max_rad):
        axes[3].axhline(bound * deg, color="k", lw=0.8, ls="--")
    for ax, text in zip(axes, ("heading change Ψ (deg)", "roll angle Φ (deg)", "sideslip β (deg)",
                               "roll command Φc (deg)")):
        ax.set_ylabel(text)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("time (s)")
    paths = _save(fig, folder, "validation_attitude")

    actuators = scenario.actuators
    fig, axes = plt.subplots(len(actuators), 2, figsize=(9, 2.4 * len(actuators)), sharex=True, squeeze=False)
    for row, (surface, lim) in enumerate(actuators.items()):
        for col, (what, lo, hi, unit) in enumerate((("position", lim.position_min_rad, lim.position_max_rad, "deg"),
                                                    ("rate", lim.rate_min_rad_s, lim.rate_max_rad_s, "deg/s"))):
            ax = axes[row, col]
            for name, replay in nonlinear.items():
                _linear_and_nonlinear(ax, name, linear[name], replay, f"{surface}_{what}", deg)
            for bound in (lo, hi):
                ax.axhline(bound * deg, color="k", lw=0.8, ls="--")
            ax.set_ylabel(f"{surface.replace('_', ' ')}\n{what} ({unit})")
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(loc="best", fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return paths + _save(fig, folder, "validation_actuators")
