"""Which terminal conditions and limits make a problem infeasible: each relaxed in turn, the rest kept.

When HiGHS finds an optimize problem infeasible, flightval says which of the
scenario's conditions take part. It drops each terminal condition in turn,
and removes in turn the command's bounds and each actuator's position limits
and rate limits, and asks whether the linear model with the limits as
constraints (the ``constraints`` LP) then has any solution: a feasibility LP
(no objective), solved by HiGHS's interior point method, which settles these
LPs where its dual simplex, on an infeasible one, can end in "Solve error"
(README, "When something goes wrong"). In the LP every one of these
conditions is a column bound, so each variant is the same LP with other
column bounds.

What the LP says carries over to Algorithm 1 (``mld-paper``) in one
direction: an LP trajectory with every binary 0 ("free") is one of its
trajectories, so a relaxation that makes the LP feasible makes Algorithm 1
feasible too.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from flightval.budget import Budget
from flightval.formulations import LP_FORMULATION
from flightval.options import SolverOptions
from flightval.problem import OptimalControlProblem
from flightval.scenario import Scenario
from flightval.solve import solve
from flightval.transcription import Transcription, transcribe
from flightval.transcription.bounds import state_columns

#: Time for the whole analysis, s (about 2 s per variant on the reference, 10 s horizon, one core).
ANALYSIS_TIME_LIMIT_S = 120.0
#: At most this long for one variant, s.
VARIANT_TIME_LIMIT_S = 30.0


@dataclass(frozen=True)
class Relaxation:
    """One condition of the scenario relaxed: ``what`` names it as the file does, ``problem`` is without it."""

    what: str
    problem: OptimalControlProblem


def relaxations(problem: OptimalControlProblem, scenario: Scenario) -> list[Relaxation]:
    """Each terminal condition dropped, then the command's bounds and each actuator's position and rate limits removed.

    Parameters
    ----------
    problem : OptimalControlProblem
        The scenario's problem (deviations, SI).
    scenario : Scenario
        Where the conditions come from: ``what`` uses its file keys and values.
    """
    terminal = scenario.to_dict()["terminal"]
    found = []
    for state in problem.terminal:
        key = next(k for k in terminal if k.partition("_")[0] == state)
        kept = {s: v for s, v in problem.terminal.items() if s != state}
        found.append(Relaxation(f"without terminal.{key} = {terminal[key]:g}",
                                dataclasses.replace(problem, terminal=kept)))
    found.append(Relaxation(f"with controls.{problem.control}.limit_deg removed",
                            dataclasses.replace(problem, control_bounds=(-math.inf, math.inf))))
    for i, actuator in enumerate(problem.actuators):
        for key, fields in (("position_limit_deg", ("position_min", "position_max")),
                            ("rate_limit_deg_s", ("rate_min", "rate_max"))):
            limits = dataclasses.replace(actuator.limits, **{fields[0]: -math.inf, fields[1]: math.inf})
            actuators = list(problem.actuators)
            actuators[i] = dataclasses.replace(actuator, limits=limits)
            found.append(Relaxation(f"with actuators.{actuator.name}.{key} removed",
                                    dataclasses.replace(problem, actuators=tuple(actuators))))
    return found


def with_conditions_of(lp: Transcription, problem: OptimalControlProblem) -> Transcription:
    """The feasibility LP of ``lp`` (no objective) with the terminal conditions and limits of ``problem``.

    ``lp`` is the ``constraints`` transcription of a problem that differs
    from ``problem`` at most in terminal conditions, command bounds and actuator limits.
    """
    lower, upper = lp.col_lower.copy(), lp.col_upper.copy()
    x_lower, x_upper = state_columns(problem)
    lower[lp.x_index], upper[lp.x_index] = x_lower.T, x_upper.T
    lower[lp.u_index], upper[lp.u_index] = problem.control_bounds
    return dataclasses.replace(lp, c=np.zeros_like(lp.c), offset=0.0, col_lower=lower, col_upper=upper)


def feasibility(lp: Transcription, options: SolverOptions, time_limit_s: float) -> str:
    """"feasible", "infeasible" or "undecided" (no verdict within ``time_limit_s``, s, or interrupted) for ``lp``.

    ``lp`` is a feasibility LP (:func:`with_conditions_of`), solved by HiGHS's interior point method.
    """
    result = solve(lp, "highspy", dataclasses.replace(options, time_limit_s=time_limit_s).with_interior_point())
    return {"optimal": "feasible", "infeasible": "infeasible"}.get(result.status, "undecided")


@dataclass(frozen=True)
class Diagnosis:
    """Which relaxations make the LP feasible (``feasible``), which do not, which were not decided."""

    feasible: tuple[str, ...]
    infeasible: tuple[str, ...]
    undecided: tuple[str, ...]

    def sentence(self) -> str:
        """The analysis in one clause, for an error line."""
        if self.feasible:
            text = "it becomes feasible " + " or ".join(self.feasible)
            if self.infeasible:
                text += "; relaxing any other one terminal condition or limit alone does not make it feasible"
        elif self.infeasible:
            text = ("no one terminal condition dropped or limit removed makes it feasible: several take part "
                    "together, or the horizon is too short for them")
        else:
            text = "which conditions take part was not decided"
        if self.undecided:
            text += (" (not decided before the analysis stopped, at its time limit or Ctrl-C: "
                     f"{', '.join(self.undecided)})")
        return text


def diagnose(problem: OptimalControlProblem, scenario: Scenario, options: SolverOptions,
             time_limit_s: float = ANALYSIS_TIME_LIMIT_S) -> Diagnosis:
    """Each of :func:`relaxations` of ``problem`` tried on the LP within ``time_limit_s`` (s) in all.

    Parameters
    ----------
    options : SolverOptions
        Threads (the time limits are this function's).

    Returns
    -------
    Diagnosis
        A relaxation left when the time is up (or Ctrl-C was pressed) is undecided.
    """
    budget = Budget(time_limit_s)
    lp = transcribe(problem, LP_FORMULATION)
    verdicts = {"feasible": [], "infeasible": [], "undecided": []}
    for relaxation in relaxations(problem, scenario):
        verdict = "undecided" if budget.exhausted else feasibility(
            with_conditions_of(lp, relaxation.problem), options,
            budget.grant("relaxation", at_most_s=VARIANT_TIME_LIMIT_S).seconds)
        verdicts[verdict].append(relaxation.what)
    return Diagnosis(*(tuple(verdicts[v]) for v in ("feasible", "infeasible", "undecided")))
