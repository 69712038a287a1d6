"""Figures for reports: time histories of the optimal commands, in degrees, with limits drawn.

Figures are drawn with matplotlib's object-oriented API (a
:class:`matplotlib.figure.Figure`, no pyplot), so drawing them neither needs
a display nor changes the backend of a notebook. Each function returns its
figures by name; :func:`flightval.runfolder.write_figures` writes them as PNG
and PDF, sized for one column of a paper or a slide. The signals drawn are a
run's time histories (:class:`flightval.runfolder.TimeHistory`): absolute
values, SI units and radians; the heading is drawn as its change from the trim.
"""

from __future__ import annotations

from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter

from flightval.formulations import formulation, label
from flightval.runfolder import refined_from, replanned_from
from flightval.scenario import Scenario
from flightval.trim import TrimPoint
from flightval.units import RAD_TO_DEG

#: The validation's flight figure: what explains the loss between predicted and flown (JSBSim only: the
#: lateral model holds none of these).
_FLIGHT = (("altitude", "altitude (m)"), ("airspeed", "airspeed (m/s)"), ("nz", "normal load factor nz (g)"))
_ATTITUDE = (("psi", "heading change Ψ (deg)"), ("phi", "roll angle Φ (deg)"), ("beta", "sideslip β (deg)"))
#: The objective's other states: drawn below the attitude when the objective is one of them.
_RATES = {"p": "roll rate p (deg/s)", "r": "yaw rate r (deg/s)"}


def style(name: str) -> dict:
    """Line style of formulation ``name`` in every figure: its colour, darker for its refined command, lighter
    for it re-planned in flight."""
    refined, replanned = refined_from(name), replanned_from(name)
    if replanned is not None:
        # halfway to white: told apart from the darkened refined command and the formulation's own colour
        return {"color": tuple(1.0 - 0.5 * (1.0 - channel) for channel in to_rgb(formulation(replanned).color))}
    if refined is None:
        return {"color": formulation(name).color}
    return {"color": tuple(0.55 * channel for channel in to_rgb(formulation(refined).color))}


def caption(scenario: Scenario, trim: TrimPoint) -> str:
    """What a figure of a run says of it: the scenario, its aircraft and flight condition."""
    return f"{scenario.name}: {scenario.aircraft}, {trim.altitude_m:g} m, {trim.airspeed_mps:g} m/s"


def _legend_below(fig: Figure, ax) -> None:
    """The legend of ``ax``'s lines under the panels, where it covers no trace (inside, it hid the left
    aileron's)."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 3), fontsize=7)


def entry_label(name: str) -> str:
    """How a figure names entry ``name``: the formulation's label, or it refined on JSBSim."""
    base = refined_from(name)
    return label(name) if base is None else f"{label(base)}, refined on JSBSim"


def _attitude_panels(objective) -> list[tuple[str, str]]:
    """(state, axis label) of the attitude figure's panels: Ψ, Φ, β and the objective's state if another, the
    objective's label saying it is the objective and its sense."""
    panels = list(_ATTITUDE) + ([(objective.state, _RATES[objective.state])] if objective.state in _RATES else [])
    return [(state, f"{text}\n{objective.sense}d at tf" if state == objective.state else text)
            for state, text in panels]


def _attitude_figure(lines: list, commands: list, scenario: Scenario, trim: TrimPoint) -> Figure:
    """Ψ, Φ, β (and the objective's state, :func:`_attitude_panels`) of every line and the command of every entry
    of ``commands``, with the command's limits.

    ``lines`` and ``commands`` hold (signals, legend label, line style); the
    heading is drawn relative to the trim's.
    """
    (control, limits), = scenario.controls.items()
    panels = _attitude_panels(scenario.objective)
    fig = Figure(figsize=(7, 2.1 * (len(panels) + 1)), layout="constrained")
    axes = fig.subplots(len(panels) + 1, 1, sharex=True)
    fig.suptitle(f"{caption(scenario, trim)}; objective: {scenario.objective.words}", fontsize=9)
    for signals, text, line in lines:
        for ax, (state, _) in zip(axes, panels):
            values = trim.heading_change_rad(signals[state]) if state == "psi" else signals[state]
            ax.plot(signals["time"], values * RAD_TO_DEG, label=text, **line)
    for signals, text, line in commands:
        axes[-1].step(signals["time"], signals[f"{control}_cmd"] * RAD_TO_DEG, where="post", label=text, **line)
    for bound in (limits.min_rad, limits.max_rad):
        axes[-1].axhline(bound * RAD_TO_DEG, color="k", lw=0.8, ls="--")
    for ax, text in zip(axes, [text for _, text in panels] + ["roll command Φc (deg)"]):
        ax.set_ylabel(text)
        ax.grid(True, alpha=0.3)
    _legend_below(fig, axes[0])
    axes[-1].set_xlabel("time (s)")
    return fig


def _actuator_figure(lines: list, scenario: Scenario, trim: TrimPoint) -> Figure:
    """Position and rate of every actuator of the scenario that a line holds, with the scenario's limits.

    A line without an actuator (the lateral model has no elevator) is left
    out of its panels.
    """
    actuators = {name: lim for name, lim in scenario.actuators.items()
                 if any(f"{name}_position" in signals for signals, _, _ in lines)}
    fig = Figure(figsize=(9, 2.4 * len(actuators)), layout="constrained")
    axes = fig.subplots(len(actuators), 2, sharex=True, squeeze=False)
    fig.suptitle(caption(scenario, trim), fontsize=9)
    for row, (surface, lim) in enumerate(actuators.items()):
        for col, (what, lo, hi, unit) in enumerate((("position", lim.position_min_rad, lim.position_max_rad, "deg"),
                                                    ("rate", lim.rate_min_rad_s, lim.rate_max_rad_s, "deg/s"))):
            ax = axes[row, col]
            for signals, text, line in lines:
                if f"{surface}_{what}" in signals:
                    ax.plot(signals["time"], signals[f"{surface}_{what}"] * RAD_TO_DEG, label=text, **line)
            for bound in (lo, hi):
                ax.axhline(bound * RAD_TO_DEG, color="k", lw=0.8, ls="--")
            ax.set_ylabel(f"{surface.replace('_', ' ')}\n{what} ({unit})")
            ax.grid(True, alpha=0.3)
    _legend_below(fig, axes[0, 0])
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return fig


def _flight_figure(replays: dict, scenario: Scenario, trim: TrimPoint) -> Figure:
    """Altitude, airspeed and nz of every JSBSim replay (formulation name -> its time history, SI)."""
    fig = Figure(figsize=(7, 2.1 * len(_FLIGHT)), layout="constrained")
    axes = fig.subplots(len(_FLIGHT), 1, sharex=True)
    fig.suptitle(caption(scenario, trim), fontsize=9)
    for name, replay in replays.items():
        for ax, (signal, _) in zip(axes, _FLIGHT):
            ax.plot(replay["time"], replay[signal], label=f"{entry_label(name)}, JSBSim", **style(name))
    for ax, (_, text) in zip(axes, _FLIGHT):
        ax.set_ylabel(text)
        ax.grid(True, alpha=0.3)
    _legend_below(fig, axes[0])
    axes[-1].set_xlabel("time (s)")
    return fig


def optimize_figures(histories: dict, scenario: Scenario, trim: TrimPoint) -> dict[str, Figure]:
    """Figures 1 and 2 in the paper's spirit: attitude and command; actuator positions and rates.

    Parameters
    ----------
    histories : dict
        Formulation name -> its time history (``time``, ``psi``, ``phi``,
        ``beta``, ``<control>_cmd``, ``<surface>_position``, ``<surface>_rate``;
        absolute, SI, rad).
    scenario : Scenario
        Command and actuator limits (absolute).
    trim : TrimPoint
        The trim; its heading is the zero of the heading change.

    Returns
    -------
    dict
        ``attitude`` and ``actuators`` figures.
    """
    lines = [(history, entry_label(name), style(name)) for name, history in histories.items()]
    return {"attitude": _attitude_figure(lines, lines, scenario, trim),
            "actuators": _actuator_figure(lines, scenario, trim)}


def validation_figures(linear: dict, nonlinear: dict, scenario: Scenario, trim: TrimPoint) -> dict[str, Figure]:
    """Figures 3 and 4 in the paper's spirit: the linear prediction (dashed) against the JSBSim replay (solid).

    Parameters
    ----------
    linear, nonlinear : dict
        Formulation name -> time history (as for :func:`optimize_figures`):
        the optimizer's, and the JSBSim replay's of the same command. An
        actuator missing from a linear history (the elevator, for the
        lateral model) is drawn for JSBSim only.
    scenario : Scenario
        Command and actuator limits (absolute).
    trim : TrimPoint
        The trim both start from.

    Returns
    -------
    dict
        ``attitude`` (Ψ, Φ, β and the command), ``actuators`` (every
        actuator's deflection and rate) and ``flight`` (the replays'
        altitude, airspeed and nz, which explain what the linear model misses)
        figures.
    """
    lines, commands = [], []
    for name, replay in nonlinear.items():
        predicted = "linear" if refined_from(name) is None else "predicted"
        lines.append((linear[name], f"{entry_label(name)}, {predicted}", {**style(name), "ls": "--", "lw": 1.0}))
        lines.append((replay, f"{entry_label(name)}, JSBSim", {**style(name), "lw": 1.4}))
        commands.append((replay, entry_label(name), style(name)))
    return {"attitude": _attitude_figure(lines, commands, scenario, trim),
            "actuators": _actuator_figure(lines, scenario, trim), "flight": _flight_figure(nonlinear, scenario, trim)}


def refine_figures(refinements: dict) -> dict[str, Figure]:
    """The convergence of refinement on the nonlinear aircraft: per formulation and iteration, the predicted
    and the flown objective (its state at tf, in its unit), how far apart they are, and the trust radius.

    Parameters
    ----------
    refinements : dict
        Formulation name -> :class:`flightval.refine.Refinement` (``objective``;
        ``iterations``, each with ``number``, ``predicted_objective``,
        ``flown_objective``, ``accepted``, ``disagreement``,
        ``agreement_tolerance``, ``radius_rad``; ``kept``; ``min_radius_rad``).

    Returns
    -------
    dict
        ``convergence``: the objective against iteration (predicted
        dashed, flown solid; a filled marker where an iteration was
        accepted, a ring around the kept one, the best flown so far as a
        thin staircase), below it |flown - predicted| on a log scale with
        the agreement each step needed to be accepted (dotted), and the
        trust radius of each iteration with the smallest one (at which
        refinement stops when no step improves).
    """
    fig = Figure(figsize=(7, 8), layout="tight")
    heading, difference, radius = fig.subplots(3, 1, sharex=True, height_ratios=(2, 1.2, 1))
    objective, smallest = None, None
    for name, refinement in refinements.items():
        line, objective, smallest = style(name), refinement.objective, refinement.min_radius_rad
        _refine_objective(heading, name, refinement, line)
        apart = [(i.number, max(i.disagreement, 1e-6), i.agreement_tolerance) for i in refinement.iterations
                 if i.disagreement is not None]
        difference.semilogy([k for k, _, _ in apart], [d for _, d, _ in apart], marker="o", label=label(name),
                            **line)
        difference.plot([k for k, _, _ in apart], [t for _, _, t in apart], ls=":", drawstyle="steps-mid",
                        color=line["color"], lw=1.0, label=f"{label(name)}, accepted below")
        radii = [(i.number, i.radius_rad * RAD_TO_DEG) for i in refinement.iterations if i.radius_rad is not None]
        if radii:
            radius.semilogy(*zip(*radii), marker="o", drawstyle="steps-mid", label=label(name), **line)
    if objective is not None:
        heading.set_ylabel(objective.axis_label)
        difference.set_ylabel(f"|JSBSim − predicted| ({objective.displayed_unit})")
        radius.axhline(smallest * RAD_TO_DEG, color="k", lw=0.8, ls="--", label="smallest radius")
    radius.set_ylabel("trust radius (deg)")
    # ticks at the radii flown and the smallest one, as a report writes them (5, 0.625), not 5×10⁰
    radius.minorticks_off()
    radius.set_yticks(sorted({round(line, 9) for ax_line in radius.get_lines() for line in ax_line.get_ydata()}))
    radius.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
    radius.set_xlabel("iteration (0: the linear optimum, open loop)")
    for ax in (heading, difference, radius):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    heading.xaxis.get_major_locator().set_params(integer=True)
    return {"convergence": fig}


def _refine_objective(ax, name: str, refinement, line: dict) -> None:
    """The predicted and flown objective of every iteration of ``refinement``, the accepted ones filled, the
    kept one ringed, and the best flown so far."""
    flown = [(i.number, i.flown_objective, i.accepted) for i in refinement.iterations if i.flown_objective is not None]
    predicted = [(i.number, i.predicted_objective) for i in refinement.iterations if i.predicted_objective is not None]
    ax.plot(*zip(*predicted), ls="--", marker="o", mfc="none", label=f"{label(name)}, predicted", **line)
    ax.plot([k for k, _, _ in flown], [v for _, v, _ in flown], marker="s", mfc="none", label=f"{label(name)}, JSBSim",
            **line)
    accepted = [(k, v) for k, v, ok in flown if ok]
    ax.plot(*zip(*accepted), ls="none", marker="s", **line)
    best, staircase = None, []
    for number, value, ok in flown:
        best = value if ok else best
        staircase.append((number, best))
    ax.plot(*zip(*staircase), drawstyle="steps-post", color=line["color"], lw=0.6, alpha=0.6,
            label=f"{label(name)}, best flown so far")
    kept = refinement.iterations[refinement.kept]
    ax.plot([kept.number], [kept.flown_objective], ls="none", marker="o", ms=14, mfc="none", mew=1.5, **line)


#: The worst-case figure's panels: (signal, axis label, factor from SI); the heading is drawn as its change.
_WORST_CASE = (("psi", "heading change Ψ (deg)", RAD_TO_DEG), ("phi", "roll angle Φ (deg)", RAD_TO_DEG),
               ("beta", "sideslip β (deg)", RAD_TO_DEG), ("alpha", "angle of attack α (deg)", RAD_TO_DEG),
               ("nz", "normal load factor nz (g)", 1.0))
_WINDS = (("wind_north", "north"), ("wind_east", "east"), ("wind_down", "down"))


def worst_case_figures(worst, nominal, scenario: Scenario, trim: TrimPoint, title: str) -> dict[str, Figure]:
    """The worst case's flight against the same command flown in still air: attitude, α, nz and the wind.

    Parameters
    ----------
    worst, nominal : TimeHistory
        The worst case's flight (with the wind it flew in, ``wind_*``, m/s
        north-east-down) and the case's own replay (None when it has none).
    scenario, trim : Scenario, TrimPoint
        The case's; the trim's heading is the zero of the heading change.
    title : str
        What the worst case is (the quantity's value and the parameters).

    Returns
    -------
    dict
        ``flight``: one panel per signal of :data:`_WORST_CASE` and the wind.
    """
    fig = Figure(figsize=(7, 1.8 * (len(_WORST_CASE) + 1)), layout="constrained")
    axes = fig.subplots(len(_WORST_CASE) + 1, 1, sharex=True)
    fig.suptitle(f"{caption(scenario, trim)}\n{title}", fontsize=8)
    flights = [(worst, "worst case, JSBSim", {"color": "C3", "lw": 1.4})]
    flights += [(nominal, "still air, JSBSim", {"color": "0.4", "lw": 1.0, "ls": "--"})] if nominal is not None else []
    for history, text, line in flights:
        for ax, (signal, _, factor) in zip(axes, _WORST_CASE):
            values = trim.heading_change_rad(history[signal]) if signal == "psi" else history[signal]
            ax.plot(history["time"], values * factor, label=text, **line)
    for (signal, direction), colour in zip(_WINDS, ("C0", "C1", "C2")):
        axes[-1].plot(worst["time"], worst[signal], color=colour, lw=1.2, label=direction)
    axes[-1].legend(fontsize=7, loc="upper right")
    for ax, text in zip(axes, [text for _, text, _ in _WORST_CASE] + ["wind flown (m/s)"]):
        ax.set_ylabel(text, fontsize=8)
        ax.grid(True, alpha=0.3)
    _legend_below(fig, axes[0])
    axes[-1].set_xlabel("time (s)")
    return {"flight": fig}


def replan_figures(replanned, trim: TrimPoint, scenario: Scenario) -> dict[str, Figure]:
    """The re-planned flight: Ψ, Φ, β, the command and every surface flown, beside the start plan flown open
    loop; each plan's predicted continuation as a thin line from its time on.

    Parameters
    ----------
    replanned : flightval.replan.Replanned
        ``flight`` and ``open_loop`` (replays), ``plans`` (each with ``predicted``, a replay from its time).
    trim : TrimPoint
        Its heading is the zero of the heading change.
    scenario : Scenario
        Its name and the command's limits, in the caption.

    Returns
    -------
    dict
        ``flight``: one figure of five panels.
    """
    (control,) = scenario.controls
    surfaces = [name[: -len("_position")] for name in replanned.flight.signals if name.endswith("_position")]
    panels = [*_ATTITUDE, (f"{control}_cmd", "command (deg)"), ("surfaces", "surfaces (deg)")]
    fig = Figure(figsize=(6.5, 9.0), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True)
    colours = dict(zip(surfaces, ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")))

    def values(replay, name):
        signal = replay.signals[name]
        return (signal - trim.rigid_body.psi_rad if name == "psi" else signal) * RAD_TO_DEG

    for ax, (name, ylabel) in zip(axes, panels):
        if name == "surfaces":
            for surface, colour in colours.items():
                ax.plot(replanned.flight.time_s, values(replanned.flight, f"{surface}_position"), color=colour,
                        lw=1.2, label=surface.replace("_", " "))
            ax.legend(fontsize=7, ncols=2)
        else:
            for plan in replanned.plans:
                if plan.predicted is not None:
                    ax.plot(plan.predicted.time_s, values(plan.predicted, name), color="0.6", lw=0.6)
            if replanned.open_loop is not None:
                ax.plot(replanned.open_loop.time_s, values(replanned.open_loop, name), color="tab:gray", ls="--",
                        lw=1.0, label="start plan, open loop")
            ax.plot(replanned.flight.time_s, values(replanned.flight, name), color="black", lw=1.4,
                    label="re-planned")
        for plan in replanned.plans:
            ax.axvline(plan.time_s, color="0.85", lw=0.5, zorder=0)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(True, lw=0.3)
    axes[0].plot([], [], color="0.6", lw=0.6, label="each plan's prediction")
    axes[0].legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"{caption(scenario, trim)}: {replanned.formulation} re-planned every "
                 f"{replanned.settings.interval_s:g} s on a {replanned.grid.plan_dt_s:g} s grid", fontsize=9)
    return {"flight": fig}
