"""Figures for reports: time histories of the optimal commands, in degrees, with limits drawn.

Each figure is written as PNG (200 dpi) and PDF (vector), sized for one
column of a paper or a slide.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

LABELS = {"constraints": "saturation as constraints (LP)", "mld-paper": "MLD, Algorithm 1 (MILP)",
          "mld-exact": "MLD, exact rule (MILP)"}
STYLES = {"constraints": {"color": "tab:blue"}, "mld-paper": {"color": "tab:red"},
          "mld-exact": {"color": "tab:green"}}


def _save(fig, folder: Path, stem: str) -> list[Path]:
    fig.tight_layout()
    paths = [folder / f"{stem}.png", folder / f"{stem}.pdf"]
    fig.savefig(paths[0], dpi=200)
    fig.savefig(paths[1])
    plt.close(fig)
    return paths


def _label(name: str) -> str:
    return LABELS.get(name, name)


def plot_optimize(folder: Path, problem, results: dict) -> list[Path]:
    """Figure 1 and 2 in the paper's spirit: attitude and command; actuator positions and rates.

    ``results`` maps formulation names to solved
    :class:`flightval.optimize.FormulationResult` objects.
    """
    deg = 180.0 / math.pi
    offsets = problem.trim_offsets
    fig, axes = plt.subplots(4, 1, figsize=(7, 8.5), sharex=True)
    for name, r in results.items():
        style = STYLES.get(name, {})
        for ax, state in zip(axes[:3], ("psi", "phi", "beta")):
            ax.plot(r.time_s, r.value(state) * deg, label=_label(name), **style)
        axes[3].step(r.time_s[:-1], (r.control + offsets.get(problem.control, 0.0)) * deg, where="post",
                     label=_label(name), **style)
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
            style = STYLES.get(name, {})
            axes[row, 0].plot(r.time_s, r.value(a.position_state) * deg, label=_label(name), **style)
            axes[row, 1].plot(r.time_s, r.value(a.rate_state) * deg, label=_label(name), **style)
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
