"""What an encoder is: the transformation of disjunctions into mixed-integer rows, as a swappable step.

In the spirit of Pyomo.GDP's transformations, the logic states disjunctions
(:class:`flightval.actuator_logic.Disjunction`) and an :class:`Encoder` turns
them into rows, knowing nothing of the logic. It gets the disjunctions and an
:class:`EncodingInput` (the variables, the box every M and hull box comes
from, the layout for any columns it adds, the dynamics rows) and returns
:class:`EncodedRows`. The registry of encoders is
:mod:`flightval.transcription.encoders`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
import scipy.sparse as sp

from flightval.actuator_logic import Disjunction
from flightval.transcription.layout import Layout

if TYPE_CHECKING:
    from flightval.problem import OptimalControlProblem


@dataclass(frozen=True)
class EncodingInput:
    """What an encoder may use besides the disjunctions.

    ``z`` are the symbolic columns, ``lower``/``upper`` their box (column
    bounds, states without finite ones bounded by
    :func:`flightval.transcription.bounds.state_bounds`). ``layout`` takes
    any columns the encoder adds. ``dynamics`` are the rows x_{k+1} -
    (A_k x_k + B_k u_k + c_k) of the states ``dynamics_states`` (rows)
    over the samples (columns); ``logic_states`` are the states the logic
    owns. ``m_scale`` multiplies every big-M (validity tests);
    ``hull_dynamics`` asks the hull for its basic step.
    """

    z: ca.SX
    lower: np.ndarray
    upper: np.ndarray
    layout: Layout
    problem: OptimalControlProblem
    dynamics: ca.SX
    dynamics_states: list[int]
    logic_states: list[int]
    m_scale: float = 1.0
    hull_dynamics: bool = False


@dataclass
class EncodedRows:
    """Rows ``row_lower <= A [z; y] <= row_upper`` of an encoding, over every column of the layout
    when it returned (y: the columns it added, if any), and what it reports in ``stats``."""

    A: sp.csr_matrix
    row_lower: np.ndarray
    row_upper: np.ndarray
    stats: dict = field(default_factory=dict)

    def fill_columns(self, z: np.ndarray) -> None:
        """Set the columns the encoding added in the full ``z`` from the others (a MIP start); none here."""


@dataclass(frozen=True)
class Encoder:
    """A named transformation of disjunctions into rows.

    ``encode(disjunctions, encoding_input)`` returns :class:`EncodedRows`;
    ``per_sample_bounds`` is whether its box comes from per-sample state
    bounds unless the caller or the logic says otherwise.
    """

    name: str
    encode: Callable[[list[Disjunction], EncodingInput], EncodedRows]
    per_sample_bounds: bool = False
