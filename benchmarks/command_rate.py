"""Benchmark: what a command rate limit costs on the reference, predicted, simulated and flown in JSBSim.

    python benchmarks/command_rate.py [--rate 30] [--time-limit 30] [--formulation all] [--out runs]
                                      [--figure docs/figures/command_rate.png]

Runs ``python -m flightval optimize`` (validation on: JSBSim flies every
optimum) twice on the reference scenario: as shipped, and a copy with
``[controls.roll_angle] rate_limit_deg_s = RATE``. Prints one row per run and
formulation (Ψ(tf) predicted, through the exact rule, flown; the fastest change
of the command) and draws the roll-command profiles of both runs, one panel
per formulation, into one figure, whose path it prints.
"""

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

from matplotlib.figure import Figure

from flightval.formulations import expand, label
from flightval.plots import style
from flightval.runfolder import read_run
from flightval.scenario import SHIPPED_SCENARIO_DIR
from flightval.units import RAD_TO_DEG

CONTROLS = "[controls.roll_angle]\nlimit_deg = [-45.0, 45.0]\n"


def limited_scenario(rate_deg_s: float, folder: Path) -> Path:
    """A copy of the reference scenario file with the roll command limited to ``rate_deg_s``, in ``folder``."""
    text = (SHIPPED_SCENARIO_DIR / "reference.toml").read_text()
    if text.count(CONTROLS) != 1:
        sys.exit("benchmarks/command_rate.py: the reference scenario's [controls.roll_angle] table has changed; "
                 "update CONTROLS")
    path = folder / f"reference-rate-{rate_deg_s:g}.toml"
    path.write_text(text.replace('name = "reference"', f'name = "reference-rate-{rate_deg_s:g}"')
                    .replace(CONTROLS, CONTROLS + f"rate_limit_deg_s = {rate_deg_s!r}\n"))
    return path


def optimize(scenario: str, formulation: str, time_limit_s: float, out: Path) -> dict:
    """``python -m flightval optimize --json`` on ``scenario``: its JSON (the run folder and Ψ(tf) per formulation)."""
    command = [sys.executable, "-m", "flightval", "optimize", "--scenario", scenario, "--formulation", formulation,
               "--time-limit", f"{time_limit_s:g}", "--out", str(out), "--json"]
    print("$", " ".join(["python"] + command[1:]), flush=True)
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0 and not done.stdout.strip():
        sys.exit(f"benchmarks/command_rate.py: optimize failed: {done.stderr.strip().splitlines()[-1]}")
    return json.loads(done.stdout)


def profile_figure(runs: dict, formulations: list[str], rate_deg_s: float) -> Figure:
    """Φc over time per formulation (one panel each): unlimited thin, rate-limited thick, the bounds dashed."""
    fig = Figure(figsize=(7, 2.3 * len(formulations)), layout="tight")
    axes = fig.subplots(len(formulations), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, formulations):
        for (title, run), width in zip(runs.items(), (0.8, 1.8)):
            history = run.time_history(name)
            ax.step(history["time"], history["roll_angle_cmd"] * RAD_TO_DEG, where="post", lw=width,
                    alpha=0.5 if width < 1 else 1.0, label=f"{label(name)}, {title}", **style(name))
        limits = next(iter(runs.values())).scenario.controls["roll_angle"]
        for bound in (limits.min_rad, limits.max_rad):
            ax.axhline(bound * RAD_TO_DEG, color="k", lw=0.8, ls="--")
        ax.set_ylabel("roll command Φc (deg)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axes[0].set_title(f"reference: the optimal roll command without and with a {rate_deg_s:g} deg/s rate limit",
                      fontsize=9)
    axes[-1].set_xlabel("time (s)")
    return fig


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=30.0, help="command rate limit, deg/s")
    parser.add_argument("--time-limit", type=float, default=30.0, help="per formulation, s")
    parser.add_argument("--formulation", default="all", help="as optimize's --formulation")
    parser.add_argument("--out", type=Path, default=Path("runs"), help="folder of the run folders")
    parser.add_argument("--figure", type=Path, default=Path("docs/figures/command_rate.png"))
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    scenarios = {"no limit": "reference", f"{args.rate:g} deg/s": str(limited_scenario(args.rate, args.out))}
    runs = {}
    print(f"{'run':<12} {'formulation':<12} {'psi(tf)':>9} {'simulated':>10} {'nonlinear':>10} "
          f"{'max rate deg/s':>15} status")
    rows = []
    for title, scenario in scenarios.items():
        found = optimize(scenario, args.formulation, args.time_limit, args.out)
        runs[title] = read_run(found["run_dir"])
        for name in expand([args.formulation]):
            summary = runs[title].summary["formulations"][name]
            rows.append(f"{title:<12} {name:<12} {found[name]['psi_tf_deg']:9.3f} "
                        f"{found[name]['psi_tf_simulated_deg']:10.3f} {_num(found[name]['psi_tf_nonlinear_deg'])} "
                        f"{summary['checks']['command_rate_max_deg_s']:15.1f} {found[name]['status']}  "
                        f"{found['run_dir']}")
    print("\n".join(rows))
    figure = profile_figure(runs, list(expand([args.formulation])), args.rate)
    args.figure.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.figure, dpi=150)
    print(f"wrote {args.figure}")


def _num(value) -> str:
    return f"{value:10.3f}" if value is not None and not math.isnan(value) else f"{'-':>10}"


if __name__ == "__main__":
    main()
