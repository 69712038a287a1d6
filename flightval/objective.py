"""The objective a scenario asks for, and how the solver's numbers read in its sense and unit.

The transcription always minimizes ``sign`` times the state's final
deviation, scaled to the state's file unit (deg or deg/s). Everything shown
or written (tables, progress lines, JSON, CSVs, figures) goes through
:class:`Objective` to read those numbers as the scenario asked: a maximum
is reported as a maximum, and its bound lies above its incumbent.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightval.linearize import LATERAL_STATES, RIGID_BODY_UNITS
from flightval.units import displayed_unit, file_unit

SENSES = ("minimize", "maximize")
#: States the objective may name: the lateral problem's rigid-body states (the model has no others).
OBJECTIVE_STATES = LATERAL_STATES


@dataclass(frozen=True)
class Objective:
    """Minimize or maximize the final value of one state (one of :data:`OBJECTIVE_STATES`)."""

    sense: str
    state: str

    @property
    def sign(self) -> float:
        """+1 or -1: the solver minimizes ``sign`` times the state's final value."""
        return 1.0 if self.sense == "minimize" else -1.0

    @property
    def si_unit(self) -> str:
        return RIGID_BODY_UNITS[self.state]

    @property
    def unit(self) -> str:
        """The suffix of the objective's keys and columns: ``"deg"`` or ``"deg_s"``."""
        return file_unit(self.si_unit)[0]

    @property
    def factor(self) -> float:
        """From the state's SI unit to :attr:`unit`."""
        return file_unit(self.si_unit)[1]

    @property
    def displayed_unit(self) -> str:
        """:attr:`unit` as a table, a progress line or a figure's axis writes it: ``"deg"`` or ``"deg/s"``."""
        return displayed_unit(self.unit)

    @property
    def label(self) -> str:
        """The objective as a table header or a figure axis names it, e.g. ``"phi(tf) deg"``."""
        return f"{self.state}(tf) {self.displayed_unit}"

    @property
    def axis_label(self) -> str:
        """The objective as a figure's axis names it, e.g. ``"phi(tf) (deg), maximized"``."""
        return f"{self.state}(tf) ({self.displayed_unit}), {self.sense}d"

    @property
    def words(self) -> str:
        """E.g. ``"maximize phi(tf)"``."""
        return f"{self.sense} {self.state}(tf)"

    def as_asked(self, minimized: float | None, trim_si: float = 0.0) -> float | None:
        """A value or bound the solver minimized (a deviation, in :attr:`unit`) as the state's value in the
        sense asked, the trim's value ``trim_si`` (SI) added; None stays None."""
        if minimized is None:
            return None
        # a problem with no trim offset needs no unit (the toy problems' states have none)
        return self.sign * minimized + (trim_si * self.factor if trim_si else 0.0)

    def final_value(self, signals: dict) -> float:
        """The state's last sample in ``signals`` (SI, as a flight records it) in :attr:`unit`."""
        return float(signals[self.state][-1]) * self.factor

    @classmethod
    def of(cls, summary: dict) -> Objective:
        """The objective a summary's :meth:`summary_keys` name."""
        return cls(summary["objective_sense"], summary["objective_state"])

    def summary_keys(self) -> dict:
        """What a summary says of the objective asked for; its values are in ``objective_unit``."""
        return {"objective_state": self.state, "objective_sense": self.sense, "objective_unit": self.unit}
