"""Figures of a sweep: the envelope of the objective over the grid, and the Monte Carlo spread of the flown objective.

Drawn with matplotlib's object-oriented :class:`~matplotlib.figure.Figure`
(no pyplot, no global state) and returned by name;
:func:`flightval.runfolder.write_figures` writes them as every other figure
(stage ``"sweep"``: PNG at 200 dpi and PDF, atomically).
"""

from __future__ import annotations

import itertools
import json

from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from flightval.formulations import formulation

_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
#: The envelope's two line styles: what the optimizer predicted and what JSBSim flew, by cases.csv's column.
ENVELOPE_STYLES = (("objective_value", "-", "predicted by the optimizer"),
                   ("objective_nonlinear", "--", "flown in JSBSim"))


def axis_value(value) -> float | None:
    """Where a varied value sits on the x axis: a number as it is, a range ``[lower, upper]`` by its half width.

    A jam of ±2° is ``[-2.0, 2.0]`` in a scenario file and 2 on the axis;
    None for a value that is neither (the axis is then the case order).
    """
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, list) and len(value) == 2 and all(isinstance(v, (int, float)) for v in value):
        return (value[1] - value[0]) / 2.0
    return None


def plot_envelope(rows: list[dict], keys: list[str], formulations, y_label: str,
                  caption: str) -> dict[str, Figure]:
    """The objective against the first varied key: per formulation predicted (solid) and flown (dashed).

    Parameters
    ----------
    rows : list of dict
        The rows of cases.csv (:func:`flightval.sweep.case_rows`): the varied
        values as JSON text, ``<formulation>_objective_value`` and
        ``<formulation>_objective_nonlinear``.
    keys : list of str
        The varied keys; the first is the x axis, each combination of the
        others is one line (one marker).
    formulations : sequence of str
        Formulation names (colours of :mod:`flightval.formulations`).
    y_label : str
        The objective, as the y axis names it (:attr:`flightval.objective.Objective.axis_label`).
    caption : str
        The figure's title line: the sweep, its scenario and aircraft, what varies
        (:func:`flightval.sweep.sweep_caption`).

    Returns
    -------
    dict
        ``{"envelope": Figure}``, for :func:`flightval.runfolder.write_figures`.
    """
    x_key, others = keys[0], keys[1:]
    values = [json.loads(row[x_key]) for row in rows]
    numeric = all(axis_value(v) is not None for v in values)
    fig = Figure(figsize=(9.0, 4.8), layout="constrained")
    ax = fig.subplots()
    groups = list(dict.fromkeys(tuple(row[k] for k in others) for row in rows))
    entries = []
    for (group, marker), name in itertools.product(zip(groups, itertools.cycle(_MARKERS)), formulations):
        members = [(i, row) for i, row in enumerate(rows) if tuple(row[k] for k in others) == group]
        xs = [axis_value(values[i]) if numeric else i for i, _ in members]
        suffix = ", ".join(f"{k.rsplit('.', 1)[-1]} {row_value}" for k, row_value in zip(others, group))
        color = formulation(name).color
        for column, style, _ in ENVELOPE_STYLES:
            points = [(x, row[f"{name}_{column}"]) for x, (_, row) in zip(xs, members)
                      if row[f"{name}_{column}"] is not None]
            if points:
                ax.plot(*zip(*points), style, marker=marker, color=color, ms=5)
        entries.append(Line2D([], [], linestyle="none", marker=marker, color=color, ms=5,
                              label=name + (f" ({suffix})" if suffix else "")))
    if numeric:
        positive = [axis_value(v) for v in values if axis_value(v) > 0]
        if positive and len(positive) == len(values) and max(positive) >= 10 * min(positive):
            ax.set_xscale("log")
        is_range = isinstance(values[0], list)
        ax.set_xlabel(f"{x_key}" + (" (half width of the range)" if is_range else ""))
    else:
        ax.set_xticks(range(len(rows)), [json.dumps(v) for v in values], rotation=30, fontsize=7)
        ax.set_xlabel(x_key)
    ax.set_ylabel(y_label)
    fig.suptitle(caption, fontsize=9)
    ax.set_title("Sweep envelope: predicted by the optimizer (solid) and flown in JSBSim (dashed)", fontsize=9)
    ax.grid(True, alpha=0.3, which="both")
    _envelope_legends(fig, entries)
    return {"envelope": fig}


def _envelope_legends(fig: Figure, entries: list[Line2D]) -> None:
    """Two legends right of the axes, off the traces: which formulation (colour, marker) and, apart, which line
    style is predicted and which flown.

    With a marker on every entry, a short solid and a short dashed line
    looked alike; black lines on a longer handle, without markers, do not.
    """
    fig.legend(handles=entries, fontsize=7, loc="outside right upper", title="formulation", title_fontsize=7)
    styles = [Line2D([], [], linestyle=style, color="black", label=what) for _, style, what in ENVELOPE_STYLES]
    fig.legend(handles=styles, fontsize=7, loc="outside right lower", handlelength=3.5)


def plot_monte_carlo(rows: list[dict], cases, nominal: dict, y_label: str, caption: str) -> dict[str, Figure]:
    """Spread of the flown objective over the draws: one box per case and formulation (5 to 95 % whiskers).

    ``rows`` are the rows of draws.csv (:func:`flightval.sweep.draw_rows`),
    whose ``objective_nonlinear`` is each draw's objective at tf flown (in its
    ``objective_unit``); ``cases`` the sweep's cases, for their labels;
    ``nominal`` maps (case, formulation) to the objective flown without
    perturbation (a black cross); ``y_label`` names the objective
    (:attr:`flightval.objective.Objective.axis_label`); ``caption`` the title
    line (:func:`flightval.sweep.sweep_caption`). Returns
    ``{"monte_carlo": Figure}``, for :func:`flightval.runfolder.write_figures`.
    """
    labels = {case.index: case.label for case in cases}
    names = list(dict.fromkeys(row["formulation"] for row in rows if row.get("status") == "ok"))
    indices = sorted({row["case"] for row in rows})
    fig = Figure(figsize=(max(6.0, 1.2 * len(indices) * max(len(names), 1)), 4.8), layout="tight")
    ax = fig.subplots()
    width = 0.8 / max(len(names), 1)
    for j, name in enumerate(names):
        data = [[row["objective_nonlinear"] for row in rows if row["case"] == i and row["formulation"] == name
                 and row.get("status") == "ok"] for i in indices]
        positions = [i + (j - (len(names) - 1) / 2) * width for i in range(len(indices))]
        kept = [(p, d) for p, d in zip(positions, data) if d]
        if not kept:
            continue
        color = formulation(name).color
        ax.boxplot([d for _, d in kept], positions=[p for p, _ in kept], widths=0.9 * width, whis=(5, 95),
                   patch_artist=True, boxprops={"facecolor": color, "alpha": 0.4}, medianprops={"color": color},
                   flierprops={"markersize": 3})
        ax.plot([], [], "s", color=color, alpha=0.6, label=name)
        crosses = [(p, nominal[i, name]) for p, i in zip(positions, indices) if nominal.get((i, name)) is not None]
        if crosses:
            ax.plot([p for p, _ in crosses], [v for _, v in crosses], "kx", ms=6)
    ax.plot([], [], "kx", label="flown without perturbation")
    ticks = [f"case {i}" + ("" if labels[i] == "-" else f": {labels[i]}") for i in indices]
    ax.set_xticks(range(len(indices)), ticks, rotation=20 if len(indices) > 1 else 0, fontsize=7,
                  ha="right" if len(indices) > 1 else "center")
    ax.set_ylabel(f"{y_label}, flown in JSBSim")
    draws = max((row["draw"] for row in rows), default=-1) + 1
    fig.suptitle(caption, fontsize=9)
    ax.set_title(f"Monte Carlo: {draws} draws per case (box 25-75 %, whiskers 5-95 %)", fontsize=9)
    ax.grid(True, alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="best")
    return {"monte_carlo": fig}
