"""What many flights say of a clearance question: the criteria over all of them, and the statistical statements.

Works on flights as a sweep records them (plain dicts of
:func:`flightval.criteria.flight_columns` and the objective flown), each with
where it was flown (case, draw or None for a case's nominal flight,
formulation), so a sweep's cases and draws, a refined formulation and a
worst-case search's flights are summarized the same way.

- :func:`criteria_summary`: per criterion, how many flights passed and the
  worst margin, with where it was flown.
- :func:`statements`: for the draws of one case and formulation, the
  one-sided tolerance bound by order statistics
  (:mod:`flightval.order_statistics`) of the objective and of every
  criterion, in numbers and in words.
"""

from __future__ import annotations

from flightval.criteria import Criterion
from flightval.objective import Objective
from flightval.order_statistics import ToleranceBound


def criteria_summary(criteria, flights: list[tuple[dict, dict]]) -> list[dict]:
    """Per criterion, over ``flights``: how many were judged and passed, nominal and drawn, and the worst margin.

    Parameters
    ----------
    criteria : sequence of Criterion
    flights : list of (where, numbers)
        ``where`` holds ``case``, ``draw`` (None: the case's nominal flight) and
        ``formulation``; ``numbers`` a flight's columns (:func:`flightval.criteria.flight_columns`).
        A flight without a criterion's columns (its case did not ask it) is not judged by it.

    Returns
    -------
    list of dict
        :meth:`Criterion.to_dict` with ``flights`` and ``passed`` (all, ``nominal``, ``draws``),
        ``not_flown_to_tf`` (failed: they left the envelope) and ``worst``: ``where`` and the
        flight's ``value`` and ``margin`` in the criterion's unit (None when no flight reached tf).
    """
    summary = []
    for criterion in criteria:
        judged = [(where, numbers) for where, numbers in flights if criterion.column("passed") in numbers]
        margins = [(numbers[criterion.column("margin")], numbers[criterion.column("value")], where)
                   for where, numbers in judged if numbers[criterion.column("margin")] is not None]
        worst = min(margins, key=lambda flown: flown[0], default=None)
        counts = {kind: _counts(criterion, [(w, n) for w, n in judged if (w["draw"] is None) == (kind == "nominal")])
                  for kind in ("nominal", "draws")}
        summary.append({**criterion.to_dict(), **_counts(criterion, judged), **counts,
                        "not_flown_to_tf": len(judged) - len(margins),
                        "worst": None if worst is None else {**worst[2], "value": worst[1], "margin": worst[0]}})
    return summary


def _counts(criterion: Criterion, judged: list[tuple[dict, dict]]) -> dict:
    return {"flights": len(judged), "passed": sum(1 for _, numbers in judged if numbers[criterion.column("passed")])}


def summary_line(entry: dict) -> str:
    """One entry of :func:`criteria_summary` for a person: ``"|phi(tf)| <= 5 deg: 14 of 16 flights pass ..."``."""
    worst = entry["worst"]
    where = "no flight reached tf" if worst is None else (
        f"worst margin {worst['margin']:.4g} {entry['displayed_unit']} (flown {worst['value']:.4g}): case "
        f"{worst['case']}{'' if worst['draw'] is None else ', draw ' + str(worst['draw'])}, {worst['formulation']}")
    return (f"{entry['words']}: {entry['passed']} of {entry['flights']} flights pass (nominal "
            f"{entry['nominal']['passed']} of {entry['nominal']['flights']}, draws {entry['draws']['passed']} of "
            f"{entry['draws']['flights']}); {where}")


def objective_claim(objective: Objective, value: float) -> str:
    """What a bound on the objective's state at tf claims of a flight: ``"turn at least -33.1 deg (psi(tf) <=
    -33.1 deg)"`` for the heading, ``"reach phi(tf) >= 12.3 deg"`` for another state."""
    condition = f"{objective.state}(tf) {'<=' if objective.sense == 'minimize' else '>='} {value:.4g} " \
                f"{objective.displayed_unit}"
    return f"turn at least {value:.4g} deg ({condition})" if objective.state == "psi" else f"reach {condition}"


def statements(bound: ToleranceBound, objective: Objective, criteria, flights: list[dict]) -> dict:
    """The order-statistics statement on the draws of one case and formulation, as columns.

    Parameters
    ----------
    bound : ToleranceBound
        The statement asked and what ``len(flights)`` draws make of it (:attr:`MonteCarlo.bound`).
    objective : Objective
        The case's: a minimized state is worse the larger it is.
    criteria : sequence of Criterion
        The case's.
    flights : list of dict
        Every draw's flight of this formulation (diverged ones too: the worst of all), as
        :func:`flightval.sweep.flight_numbers` gives them.

    Returns
    -------
    dict
        ``statement_*`` (coverage, confidence, order k of the k-th worst, draws needed),
        ``objective_bound`` (the k-th worst objective flown, in its unit; None when not stated) and
        ``objective_statement`` (words); per criterion ``<name>_passed_draws``, ``<name>_bound_<unit>``
        (the k-th worst value), ``<name>_bound_margin_<unit>`` and ``<name>_statement``.
    """
    value = bound.worst([f["objective_nonlinear"] for f in flights], larger_is_worse=objective.sense == "minimize")
    columns = {**{f"statement_{key}": item for key, item in bound.to_dict().items() if key != "draws"},
               "objective_bound": value,
               "objective_statement": bound.words(None if value is None else objective_claim(objective, value))}
    for criterion in criteria:
        worst = bound.worst([f.get(criterion.column("value")) for f in flights], criterion.larger_is_worse)
        columns[f"{criterion.name}_passed_draws"] = sum(1 for f in flights if f.get(criterion.column("passed")))
        columns[criterion.column("bound")] = worst
        columns[criterion.column("bound_margin")] = None if worst is None else criterion.margin(worst)
        claim = None if worst is None else f"keep {criterion.words(worst)}"
        columns[f"{criterion.name}_statement"] = bound.words(claim) + ("" if worst is None else (
            f": {'inside' if criterion.margin(worst) >= 0.0 else 'beyond'} its limit {criterion.symbol} "
            f"{criterion.limit:.4g} {criterion.displayed_unit}"))
    return columns
