"""The transcription of an :class:`flightval.problem.OptimalControlProblem` into a MILP in matrix form.

rockit's separation: the problem statement (:mod:`flightval.problem`) knows
nothing of this, and this knows nothing of the solver
(:mod:`flightval.solve`). :func:`transcribe` composes small builders, each
with its own module: the variable layout (:mod:`.layout`), the dynamics rows
per sample model (:mod:`.dynamics`), the logic's disjunctions and linking
rows (:mod:`.logic`), the valid inequalities (:mod:`.tighten`), the command
rate limit (:mod:`.command_rate`), the bounds every M comes from
(:mod:`.bounds`) and an encoder from the registry (:mod:`.encoders`: big-M,
hull) that turns the disjunctions into rows.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from flightval.actuator_logic import Margins
from flightval.formulations import formulation as find_formulation
from flightval.transcription.bounds import encoding_box, state_columns
from flightval.transcription.command_rate import add_command_rate_rows
from flightval.transcription.dynamics import add_dynamics_rows, predictions
from flightval.transcription.encoders import ENCODERS, find_encoder, register, unregister
from flightval.transcription.encoding import EncodedRows, Encoder, EncodingInput
from flightval.transcription.layout import Layout
from flightval.transcription.logic import add_logic_rows, allocate_logic, block_disjunctions, logic_actuators
from flightval.transcription.milp import Transcription
from flightval.transcription.rows import Rows
from flightval.transcription.tighten import add_position_step_rows
from flightval.units import RAD_TO_DEG

if TYPE_CHECKING:
    from flightval.problem import OptimalControlProblem

__all__ = ["ENCODERS", "EncodedRows", "Encoder", "EncodingInput", "Transcription", "find_encoder", "register",
           "transcribe", "unregister"]

def transcribe(problem: OptimalControlProblem, formulation: str, *, m_scale: float = 1.0,
               per_sample_bounds: bool | None = None, valid_inequalities: bool = False,
               encoding: str = "big-m", hull_dynamics: bool = False, margins: Margins | None = None) -> Transcription:
    """Transcribe ``problem`` for ``formulation`` (:mod:`flightval.formulations`) into a MILP (an LP without logic).

    ``m_scale`` multiplies every big-M (validity tests). ``per_sample_bounds``:
    M and hull boxes from state bounds per sample rather than one per state
    (default: the logic's or the encoder's ``per_sample_bounds``, per sample
    for the exact logic and the hull). ``valid_inequalities`` adds |p(k+1) - p(k)| <= dt max|v|
    (:mod:`.tighten`). ``encoding`` names the encoder (:data:`ENCODERS`).
    ``hull_dynamics`` gives the hull its basic step, each block's dynamics
    in every disjunct: tighter, but its LP took about 90 s by interior point
    on fault-logic-only (README), so it is off unless asked for.
    ``margins`` are the margin δ of the logic's regions (rad on p~, rad/s
    on v~; docs/design.md, "The margin δ"), by default the logic's own
    (``Logic.margins``); ``Margins()`` states the closed regions, which meet
    on their boundaries (for measuring what δ costs). A logic without
    margins ignores them. A command rate limit in ``problem`` adds its rows
    to every formulation.

    Raises FlightvalError for an unknown formulation or encoding.
    """
    encoder, found = find_encoder(encoding), find_formulation(formulation)
    model, N, n = problem.model, problem.samples, len(problem.model.states)
    actuators = logic_actuators(problem, found.logic)
    logic = found.logic if actuators else None
    if margins is None:
        margins = found.logic.margins if found.logic is not None else Margins()
    layout, rows = Layout(), Rows()
    X, U = layout.add("x", (n, N + 1), *state_columns(problem)), layout.add("u", (1, N), *problem.control_bounds)
    variables = allocate_logic(layout, logic, actuators, problem)
    fixed = problem.input_sequence(np.zeros(N))[0]
    predicted = predictions(X.symbol, U.symbol, model.input_index(problem.control), fixed, **problem.dynamics())
    free = [i for i in range(n) if i not in variables.owned_states]
    dynamics = add_dynamics_rows(rows, X.symbol, predicted, free)
    rate_rows = add_command_rate_rows(rows, problem, U.symbol)
    stats = {"formulation": found.name, "samples": N, "states": n,
             "logic_actuators": [a.name for a in actuators], "logic": logic.name if logic else None, "binaries": 0,
             "command_rate_limit_rad_s": problem.command_rate_limit_rad_s, "command_rate_rows": rate_rows}
    encoded = None
    if logic is not None:
        if logic.margins != Margins():  # a logic with margins says which it was stated with
            stats.update(margin_position_rad=margins.position, margin_rate_rad_s=margins.rate)
        add_logic_rows(rows, variables)
        if valid_inequalities:
            stats["valid_inequality_rows"] = add_position_step_rows(rows, problem, actuators, X.symbol)
        per_sample = per_sample_bounds if per_sample_bounds is not None else (
            logic.per_sample_bounds or encoder.per_sample_bounds)
        lower, upper = encoding_box(layout.lower, layout.upper, X.index.T, problem, per_sample)
        given = EncodingInput(layout.z, lower, upper, layout, problem, dynamics, free,
                              sorted(variables.owned_states), m_scale=m_scale, hull_dynamics=hull_dynamics)
        encoded = encoder.encode(block_disjunctions(variables, X.symbol, predicted, problem, margins), given)
        stats.update(encoded.stats, binaries=int(layout.integer.sum()), encoding=encoding,
                     bounds="per sample" if per_sample else "global")
    objective = np.zeros(layout.size)
    objective[X.index[model.state_index(problem.objective_state), N]] = problem.objective.sign * RAD_TO_DEG
    return _assembled(problem, found.name, logic, layout, rows, encoded, variables,
                      objective, X.index.T, U.index[0], stats, margins)


def _assembled(problem, formulation, logic, layout, rows, encoded, variables, c, x_index, u_index,
               stats, margins) -> Transcription:
    """The Transcription of the symbolic rows and the encoder's, over every column of ``layout``."""
    A, row_lower, row_upper = rows.matrix(layout.z)
    A.resize(A.shape[0], layout.size)
    if encoded is not None:
        A = sp.vstack([A, encoded.A]).tocsr()
        row_lower = np.concatenate([row_lower, encoded.row_lower])
        row_upper = np.concatenate([row_upper, encoded.row_upper])
    stats.update(variables=int(A.shape[1]), rows=int(A.shape[0]), nonzeros=int(A.nnz))
    hull = encoded if encoded is not None and layout.size > layout.symbolic_size else None
    return Transcription(formulation=formulation, problem=problem, logic=logic, c=c, offset=0.0, A=A,
                         row_lower=row_lower, row_upper=row_upper, col_lower=layout.lower, col_upper=layout.upper,
                         integer=layout.integer, x_index=x_index, u_index=u_index, d_index=variables.d_index,
                         aux_index=variables.aux_index, hull=hull, stats=stats, margins=margins)
