"""One formulation's solve and what its command does: the record the optimize stage and refinement share.

:class:`FormulationResult` lives below both (:mod:`flightval.optimize`,
:mod:`flightval.refine`) so that neither imports the other for it; the
post-solve checks that fill its ``checks`` are :mod:`flightval.solution_checks`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flightval.formulations import CONSTRAINT_SATURATION
from flightval.objective import Objective
from flightval.search import Guide
from flightval.solve import SolveResult
from flightval.transcription import Transcription
from flightval.units import degrees


@dataclass
class FormulationResult:
    """One formulation's solve and what its command does."""

    name: str
    transcription: Transcription
    solve: SolveResult
    time_s: np.ndarray
    states: np.ndarray | None = None          # (N+1) x n, deviations (SI)
    control: np.ndarray | None = None         # N, deviation (rad)
    modes: dict | None = None
    simulated_states: np.ndarray | None = None
    checks: dict = field(default_factory=dict)
    heuristic: dict | None = None
    total_time_s: float = 0.0
    timeline: list = field(default_factory=list)
    guide: Guide | None = None  # its points, for another formulation's heuristic
    #: what stopped the search: "time" (the clock: not reproducible), "work" (its work limit), None (it ended)
    limit_hit: str | None = None
    #: which phases the clock stopped, and how often (flightval.budget.Budget.clock_stops); empty: none
    clock_stops: dict = field(default_factory=dict)
    work: int = 0               # work units spent (flightval.budget.WORK_UNIT)
    work_limit: int | None = None  # the work it could spend (None: counted in seconds)

    def value(self, state: str, simulated: bool = False) -> np.ndarray:
        """The deviation of ``state`` (SI) at every sample, predicted or (``simulated``) by the exact rule."""
        X = self.simulated_states if simulated else self.states
        return X[:, self.transcription.problem.model.state_index(state)]

    @property
    def psi_tf_deg(self) -> float | None:
        """The predicted heading change at tf, deg; None without a solution."""
        return None if self.states is None else degrees(self.value("psi")[-1])

    @property
    def psi_tf_simulated_deg(self) -> float | None:
        """The heading change at tf by the exact rule, deg; None without a solution."""
        return None if self.simulated_states is None else degrees(self.value("psi", True)[-1])

    @property
    def objective(self) -> Objective:
        """What the problem solved asked for."""
        return self.transcription.problem.objective

    def objective_tf(self, simulated: bool = False) -> float | None:
        """The objective's state at tf as the CSV holds it (the trim's value plus the deviation), in the
        objective's unit; None without a solution."""
        X = self.simulated_states if simulated else self.states
        if X is None:
            return None
        problem = self.transcription.problem
        state = problem.objective_state
        return float(X[-1, problem.model.state_index(state)] + problem.trim_offsets.get(state, 0.0)) * \
            self.objective.factor

    def as_asked(self, minimized: float | None) -> float | None:
        """A value or bound the solver minimized (deg or deg/s) as the objective's state in the sense asked."""
        return self.transcription.problem.as_asked(minimized)

    def objective_summary(self) -> dict:
        """The objective's keys of :meth:`summary`: what was asked, and the values and bound in its unit and sense."""
        return {**self.objective.summary_keys(), "objective_value": self.objective_tf(),
                "objective_simulated": self.objective_tf(simulated=True),
                "dual_bound": self.as_asked(self.solve.dual_bound)}

    def actuator_models(self) -> dict[str, str]:
        """How each actuator's saturation was modelled: "logic" or "constraints" (must never saturate).

        An MLD result with any "constraints" actuator solved a restricted
        problem: its command is feasible for the full one, its bound is not.
        """
        logic = set(self.transcription.stats.get("logic_actuators", []))
        return {a.name: "logic" if a.name in logic else CONSTRAINT_SATURATION
                for a in self.transcription.problem.actuators}

    def summary(self) -> dict:
        """The formulation's entry of summary.json (degrees; the objective's keys in its unit)."""
        return {"formulation": self.name, "psi_tf_deg": self.psi_tf_deg,
                "psi_tf_simulated_deg": self.psi_tf_simulated_deg, "status": self.solve.status,
                "solve_time_s": self.total_time_s, "gap": self.solve.gap, "limit_hit": self.limit_hit,
                "clock_stops": self.clock_stops, "work": self.work, "work_limit": self.work_limit,
                "objective_deg": self.solve.objective, "dual_bound_deg": self.solve.dual_bound,
                "solver": self.solve.to_dict(), "size": self.transcription.stats,
                "actuator_models": self.actuator_models(),
                "checks": self.checks, "heuristic": self.heuristic, **self.objective_summary()}
