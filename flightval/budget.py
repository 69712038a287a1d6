"""One time limit shared by every phase of a solve: each phase draws from what is left.

A :class:`Budget` starts when it is made and ends ``limit_s`` seconds later
on its clock. A phase is given seconds with :meth:`Budget.grant` (the time
limit of one solve) or a part of the budget with :meth:`Budget.phase` (a
Budget of its own that ends no later than this one). Neither ever gives more
than is left, so a sequence of phases, each solving within its grant, ends
within the limit by construction. Every grant is recorded, in order, in
``grants`` (shared by a budget and all its parts), which is what the tests
check; the clock is injectable for that.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from flightval import interrupt
from flightval.errors import FlightvalError

#: A solve given less than this many seconds is not worth starting (about one warm pattern LP of
#: the reference, README "Solving"); see :attr:`Budget.exhausted`.
MINIMUM_SOLVE_S = 0.1


@dataclass(frozen=True)
class Grant:
    """What one phase was given: ``seconds``, at ``elapsed_s`` since the budget began, with ``left_s`` left."""

    phase: str
    seconds: float
    elapsed_s: float
    left_s: float


class Budget:
    """Seconds a solve may spend, counted from now on ``clock``, handed out phase by phase.

    Parameters
    ----------
    limit_s : float
        The whole budget, s (not negative; ``math.inf`` for no limit).
    clock : callable, optional
        Returns the time in seconds (``time.perf_counter`` by default; a
        test passes a clock it moves itself).

    Raises
    ------
    FlightvalError
        A negative or NaN limit.
    """

    def __init__(self, limit_s: float, clock: Callable[[], float] = time.perf_counter):
        if not limit_s >= 0.0:  # NaN fails too
            raise FlightvalError(f"a time budget must be a number of seconds >= 0, got {limit_s}")
        self.clock = clock
        self.limit_s = float(limit_s)
        self.origin_s = self.started_s = clock()
        self.deadline_s = self.origin_s + self.limit_s
        self.grants: list[Grant] = []

    def elapsed_s(self) -> float:
        """Seconds since the outermost budget began (a phase's part counts from the same origin)."""
        return self.clock() - self.origin_s

    def spent_s(self) -> float:
        """Seconds since this budget (or this part of one) began."""
        return self.clock() - self.started_s

    def left_s(self) -> float:
        """Seconds left before this budget's deadline (never negative)."""
        return max(self.deadline_s - self.clock(), 0.0)

    @property
    def exhausted(self) -> bool:
        """True when less than :data:`MINIMUM_SOLVE_S` is left, or Ctrl-C was pressed: no further solve should start."""
        return self.left_s() < MINIMUM_SOLVE_S or interrupt.requested()

    def _allow(self, phase: str, share: float, at_most_s: float) -> tuple[float, float]:
        if not 0.0 <= share <= 1.0:
            raise FlightvalError(f"a budget share must be in [0, 1], got {share} for '{phase}'")
        now = self.clock()
        left = max(self.deadline_s - now, 0.0)
        seconds = max(min(share * left, at_most_s), 0.0)
        self.grants.append(Grant(phase, seconds, now - self.origin_s, left))
        return now, seconds

    def grant(self, phase: str, *, share: float = 1.0, at_most_s: float = math.inf) -> float:
        """Seconds ``phase`` may spend from now: ``share`` of what is left, at most ``at_most_s``.

        Returns
        -------
        float
            The allowance, s; never more than :meth:`left_s` (0 when nothing is left).
        """
        return self._allow(phase, share, at_most_s)[1]

    def phase(self, phase: str, *, share: float = 1.0, at_most_s: float = math.inf) -> Budget:
        """A part of this budget for ``phase``: a Budget ending at now + :meth:`grant`'s allowance.

        The part shares this budget's clock, origin and ``grants``, and
        ends no later than this budget does.
        """
        now, seconds = self._allow(phase, share, at_most_s)
        part = copy.copy(self)  # shallow: the grants list stays the one of the whole budget
        part.started_s, part.deadline_s, part.limit_s = now, now + seconds, seconds
        return part
