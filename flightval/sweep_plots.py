"""Figures of a sweep: the envelope of the objective over the grid, the Monte Carlo spread of the flown objective,
and the map of which cases pass their clearance criteria.

Drawn with matplotlib's object-oriented :class:`~matplotlib.figure.Figure`
(no pyplot, no global state) and returned by name;
:func:`flightval.runfolder.write_figures` writes them as every other figure
(stage ``"sweep"``: PNG at 200 dpi and PDF, atomically).
"""

from __future__ import annotations

import itertools
import json

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from flightval.criteria import ALL_PASSED, tightest
from flightval.plots import style
from flightval.runfolder import refined_name, replanned_name

_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
#: The envelope's two line styles: what the optimizer predicted and what JSBSim flew, by cases.csv's column.
ENVELOPE_STYLES = (("objective_value", "-", "predicted by the optimizer"),
                   ("objective_nonlinear", "--", "flown in JSBSim"))
#: A refined command's line in the envelope: its flight (cases.csv's column), dashed as every flight, in the
#: formulation's colour darkened (:func:`flightval.plots.style`); its prediction, on a model along an earlier
#: flight, is left out.
REFINED_ENVELOPE_STYLES = (("objective_refined_nonlinear", "--", "flown in JSBSim"),)
#: A re-planned entry's line in the envelope: its flight (its own cases.csv column), dashed, in the formulation's
#: colour lightened; it has no prediction.
REPLANNED_ENVELOPE_STYLES = (("objective_nonlinear", "--", "flown in JSBSim"),)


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
    """The objective against the first varied key: per formulation predicted (solid) and flown (dashed), where
    the cases refine, its refined command flown (dashed, darker), and where they re-plan, it re-planned in flight
    (dashed, lighter).

    Parameters
    ----------
    rows : list of dict
        The rows of cases.csv (:func:`flightval.sweep.case_rows`): the varied
        values as JSON text, ``<formulation>_objective_value`` and
        ``<formulation>_objective_nonlinear``, where the cases refine
        ``<formulation>_objective_refined_nonlinear``, where they re-plan
        ``<formulation>-replanned_objective_nonlinear``.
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
    refined = bool(rows) and all(f"{name}_{REFINED_ENVELOPE_STYLES[0][0]}" in rows[0] for name in formulations)
    traced = [(name, name, ENVELOPE_STYLES) for name in formulations]
    traced += [(refined_name(name), name, REFINED_ENVELOPE_STYLES) for name in formulations] if refined else []
    replanned = [entry for entry in map(replanned_name, formulations)
                 if rows and f"{entry}_{REPLANNED_ENVELOPE_STYLES[0][0]}" in rows[0]]
    traced += [(entry, entry, REPLANNED_ENVELOPE_STYLES) for entry in replanned]
    for (group, marker), (entry, name, styles) in itertools.product(zip(groups, itertools.cycle(_MARKERS)), traced):
        members = [(i, row) for i, row in enumerate(rows) if tuple(row[k] for k in others) == group]
        xs = [axis_value(values[i]) if numeric else i for i, _ in members]
        suffix = ", ".join(f"{k.rsplit('.', 1)[-1]} {row_value}" for k, row_value in zip(others, group))
        color = style(entry)["color"]
        for column, line_style, _ in styles:
            points = [(x, row[f"{name}_{column}"]) for x, (_, row) in zip(xs, members)
                      if row[f"{name}_{column}"] is not None]
            if points:
                ax.plot(*zip(*points), line_style, marker=marker, color=color, ms=5, label=entry)
        entries.append(Line2D([], [], linestyle="none", marker=marker, color=color, ms=5,
                              label=entry + (f" ({suffix})" if suffix else "")))
    _envelope_x_axis(ax, x_key, values, numeric)
    ax.set_ylabel(y_label)
    fig.suptitle(caption, fontsize=9)
    ax.set_title("Sweep envelope: predicted by the optimizer (solid) and flown in JSBSim (dashed)"
                 + ("\neach formulation's command refined on JSBSim, flown (dashed, darker)" if refined else "")
                 + ("\nre-planned in flight, flown (dashed, lighter)" if replanned else ""),
                 fontsize=9)
    ax.grid(True, alpha=0.3, which="both")
    _envelope_legends(fig, entries)
    return {"envelope": fig}


def _envelope_x_axis(ax, x_key: str, values: list, numeric: bool) -> None:
    """The envelope's x axis: the varied values by :func:`axis_value` (logarithmic over a decade or more of
    positive ones), else one tick per case labelled with its value."""
    if numeric:
        if _spans_decades([axis_value(v) for v in values]):
            ax.set_xscale("log")
        is_range = isinstance(values[0], list)
        ax.set_xlabel(f"{x_key}" + (" (half width of the range)" if is_range else ""))
    else:
        ax.set_xticks(range(len(values)), [json.dumps(v) for v in values], rotation=30, fontsize=7)
        ax.set_xlabel(x_key)


def _spans_decades(positions: list[float]) -> bool:
    """Whether ``positions`` are all positive and span a decade or more: an axis to draw logarithmic (a jam's
    0.5 to 20 deg), on which neighbouring small values do not crowd together."""
    return bool(positions) and min(positions) > 0 and max(positions) >= 10 * min(positions)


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
        color = style(name)["color"]
        # the box and whiskers drawn from the percentiles draws_percentiles.csv holds (matplotlib's own whiskers
        # end on a draw, which with a few draws is the box's edge), and every draw as a dot: none is an outlier
        ax.bxp([box_statistics(d) for _, d in kept], positions=[p for p, _ in kept], widths=0.9 * width,
               patch_artist=True, showfliers=False, boxprops={"facecolor": color, "alpha": 0.4},
               medianprops={"color": color})
        for p, d in kept:
            ax.plot([p] * len(d), d, ".", color=color, ms=4, label="_draws")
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
    ax.set_title(f"Monte Carlo: {draws} draws per case, a dot each\nbox 25-75 %, whiskers 5-95 % (interpolated, as "
                 "draws_percentiles.csv has them)", fontsize=9)
    ax.grid(True, alpha=0.3, axis="y")
    ax.legend(fontsize=8, loc="best")
    return {"monte_carlo": fig}


def box_statistics(values) -> dict:
    """A box of :meth:`~matplotlib.axes.Axes.bxp` from ``values``: median, quartiles and whiskers at their 5 and
    95 % percentiles, interpolated (:func:`numpy.percentile`, as draws_percentiles.csv), no outliers."""
    p5, q1, median, q3, p95 = np.percentile(np.asarray(values, dtype=float), (5, 25, 50, 75, 95))
    return {"whislo": p5, "q1": q1, "med": median, "q3": q3, "whishi": p95, "fliers": []}


#: Colour and marker of a case that passed every criterion, failed one, or was not flown to tf.
_VERDICTS = {True: ("tab:green", "o", "passes every criterion"), False: ("tab:red", "X", "fails a criterion")}


def _grid_positions(values: list) -> tuple[list[float], list[float] | None, list[str] | None]:
    """Where each varied value sits on its axis: by :func:`axis_value`, or (not numbers) by the order of first
    appearance with those values as tick labels; (positions, ticks or None, labels or None)."""
    if all(axis_value(v) is not None for v in values):
        return [axis_value(v) for v in values], None, None
    distinct = list(dict.fromkeys(json.dumps(v) for v in values))
    return [float(distinct.index(json.dumps(v))) for v in values], list(map(float, range(len(distinct)))), distinct


def plot_criteria_map(rows: list[dict], keys: list[str], formulations, criteria, caption: str) -> dict[str, Figure]:
    """Which cases' nominal flights pass every criterion, over the first two varied keys: one panel per formulation.

    Parameters
    ----------
    rows : list of dict
        The done rows of cases.csv (:func:`flightval.sweep.case_rows`): the varied values as JSON text and, per
        formulation, ``<formulation>_criteria_passed`` and each criterion's margin.
    keys : list of str
        The varied keys: the first is the x axis, the second (if any) the y axis.
    formulations : sequence of str
        One panel each.
    criteria : sequence of Criterion
        The sweep's (:func:`flightval.sweep.sweep_criteria`).
    caption : str
        The figure's title line (:func:`flightval.sweep.sweep_caption`).

    Returns
    -------
    dict
        ``{"criteria_map": Figure}``: a green dot per case that passes, a red cross per case that fails, and
        beside each the criterion nearest to failing (or furthest past it) with its margin (a flight that
        left the envelope fails every criterion, with no margin); a case whose formulation was not flown
        (no solution) is a grey cross.
    """
    two_keys = len(keys) > 1  # then a row of upright labels stands below the next row's points: room for it
    xs, x_ticks, x_labels = _grid_positions([json.loads(row[keys[0]]) for row in rows])
    ys, y_ticks, y_labels = _grid_positions([json.loads(row[keys[1]]) for row in rows] if two_keys
                                            else [0.0] * len(rows))
    fig = Figure(figsize=(4.6 * len(formulations) + 1.0, 6.0 if two_keys else 4.4), layout="constrained")
    axes = fig.subplots(1, len(formulations), sharey=True, squeeze=False)[0]
    for ax, name in zip(axes, formulations):
        for x, y, row in zip(xs, ys, rows):
            columns = {c.column("margin"): row.get(f"{name}_{c.column('margin')}") for c in criteria}
            color, marker, _ = _VERDICTS.get(row.get(f"{name}_{ALL_PASSED}") if columns else None,
                                             ("tab:gray", "x", "not flown"))
            ax.plot([x], [y], marker, color=color, ms=8, linestyle="none")
            nearest = tightest(criteria, columns)
            if nearest is not None:
                # upright above its point, so that neighbouring jams' labels do not overlap
                ax.annotate(f"{nearest.name}\n{columns[nearest.column('margin')]:+.3g} {nearest.displayed_unit}",
                            (x, y), textcoords="offset points", fontsize=6, xytext=(0, 8), rotation=90,
                            ha="center", va="bottom")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel(keys[0])
        if x_ticks is not None:
            ax.set_xticks(x_ticks, x_labels, rotation=30, fontsize=7)
        elif _spans_decades(xs):
            ax.set_xscale("log")
        ax.grid(True, alpha=0.3)
        ax.margins(x=0.2, y=0.6 if two_keys else 0.2)
    axes[0].set_ylabel(keys[1] if two_keys else "")
    if y_ticks is not None:
        axes[0].set_yticks(y_ticks, y_labels, fontsize=7)
    if not two_keys:
        axes[0].set_yticks([])
    fig.legend(handles=[Line2D([], [], marker=m, color=c, linestyle="none", label=what)
                        for c, m, what in (*_VERDICTS.values(), ("tab:gray", "x", "not flown"))],
               fontsize=7, loc="outside right upper")
    fig.suptitle(caption + "\nclearance criteria of each case's nominal flight; beside it the criterion nearest "
                 "to failing and its margin", fontsize=9)
    return {"criteria_map": fig}
