"""What a solve may spend, shared by every phase: work counted by the solver, or seconds on the clock.

A :class:`Budget` is counted in one of two currencies:

- **work** (``work_limit`` given): the solver's own count of what it did,
  in *work units* (:data:`WORK_UNIT`). Every phase gets a share of the work
  that is left and charges what it used (:meth:`Budget.charge`), so the same
  problem, versions and thread count give the same phases, the same solves
  and the same answer on an idle machine and on a loaded one. The clock is
  then only a safety cap: every phase may use what is left of ``limit_s``,
  and where the cap stops one, :attr:`Budget.limit_hit` says ``"time"``
  (that answer is not reproducible);
- **seconds** (no ``work_limit``): as before, a phase is given a share of the
  seconds left; the answer depends on the machine's speed and load.

A phase is given its allowance with :meth:`Budget.grant` (the limits of one
solve) or a part of the budget with :meth:`Budget.phase` (a Budget of its
own that ends no later than this one). Neither ever gives more than is left,
so a sequence of phases, each solving within its grant, ends within the
limits by construction. Every grant is recorded, in order, in ``grants``
(shared by a budget and all its parts), which is what the tests check; the
clock is injectable for that. Where the clock stops a phase, the phase is
counted in :attr:`Budget.clock_stops`, named by the part it was drawn from
(``"native search: pattern"``, ``"pattern: branch and bound root"``), since
"time" alone does not say which solve made the answer depend on the machine.
"""

from __future__ import annotations

import collections
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from flightval import interrupt
from flightval.errors import FlightvalError

#: What one work unit is (README, "Same inputs, same answer").
WORK_UNIT = ("one simplex or crossover iteration of HiGHS, IPM_ITERATION_WORK per interior-point iteration "
             "(flightval.solve); branch and bound is granted BRANCH_AND_BOUND_NODE_WORK per node")
#: A solve given less than this many seconds is not worth starting (about one warm pattern LP of
#: the reference, README "Solving"); see :attr:`Budget.exhausted`.
MINIMUM_SOLVE_S = 0.1
#: A solve given fewer work units than this is not worth starting (a warm pattern LP that improved
#: took 150 to 1100 iterations on the reference).
MINIMUM_SOLVE_WORK = 100
#: How :attr:`Budget.clock_stops` names a part whose clock ran out before its next solve could start.
NO_TIME_LEFT = "no time left"


@dataclass(frozen=True)
class Allowance:
    """What one solve may spend: ``seconds`` on the clock and ``work`` units (None: not counted in work)."""

    seconds: float
    work: int | None = None


@dataclass(frozen=True)
class Grant:
    """What one phase was given: ``seconds`` and ``work``, at ``elapsed_s`` and ``spent_work`` since the
    budget began, with ``left_s`` and ``work_left`` left (work fields None for a budget in seconds)."""

    phase: str
    seconds: float
    elapsed_s: float
    left_s: float
    work: int | None = None
    spent_work: int | None = None
    work_left: float | None = None


@dataclass
class _Ledger:
    """What a budget and all its parts share: the grants, the work spent, which limits stopped a phase, and
    how often the clock stopped each phase."""

    grants: list = field(default_factory=list)
    work_spent: int = 0
    hits: set = field(default_factory=set)
    clock_stops: collections.Counter = field(default_factory=collections.Counter)


class Budget:
    """Seconds (a safety cap, or the currency) and work units a solve may spend, handed out phase by phase.

    Parameters
    ----------
    limit_s : float
        The clock's limit, s (not negative; ``math.inf`` for none).
    clock : callable, optional
        Returns the time in seconds (``time.perf_counter`` by default; a
        test passes a clock it moves itself).
    work_limit : int, optional
        The work the solve may spend, in work units (:data:`WORK_UNIT`); None
        counts the budget in seconds.

    A part (:meth:`phase`) has the ``name`` of its phase; the outermost
    budget has none.

    Raises
    ------
    FlightvalError
        A negative or NaN limit.
    """

    def __init__(self, limit_s: float, clock: Callable[[], float] = time.perf_counter, *,
                 work_limit: int | None = None):
        if not limit_s >= 0.0:  # NaN fails too
            raise FlightvalError(f"a time budget must be a number of seconds >= 0, got {limit_s}")
        if work_limit is not None and not (isinstance(work_limit, int) and work_limit >= 0):
            raise FlightvalError(f"a work budget must be a whole number of work units >= 0, got {work_limit!r}")
        self.clock = clock
        self.limit_s = float(limit_s)
        self.origin_s = self.started_s = clock()
        self.deadline_s = self.origin_s + self.limit_s
        self.work_limit = work_limit
        self._ledger = _Ledger()
        self.work_started = 0
        self.work_end = math.inf if work_limit is None else work_limit
        self.name: str | None = None
        self._ran_out_of_time = False

    @property
    def grants(self) -> list[Grant]:
        """Every grant of this budget and its parts, in order."""
        return self._ledger.grants

    @property
    def in_work(self) -> bool:
        """Whether this budget is counted in work (True) or in seconds."""
        return self.work_limit is not None

    def elapsed_s(self) -> float:
        """Seconds since the outermost budget began (a phase's part counts from the same origin)."""
        return self.clock() - self.origin_s

    def spent_s(self) -> float:
        """Seconds since this budget (or this part of one) began."""
        return self.clock() - self.started_s

    def left_s(self) -> float:
        """Seconds left before this budget's deadline (never negative)."""
        return max(self.deadline_s - self.clock(), 0.0)

    def work_spent(self) -> int:
        """Work units charged since the outermost budget began."""
        return self._ledger.work_spent

    def work_left(self) -> float:
        """Work units left in this budget (or part), never negative; ``math.inf`` for a budget in seconds."""
        return max(self.work_end - self._ledger.work_spent, 0.0)

    @property
    def exhausted(self) -> bool:
        """True when no further solve should start: Ctrl-C, less than :data:`MINIMUM_SOLVE_S` left on the
        clock, or (counted in work) less than :data:`MINIMUM_SOLVE_WORK` work left. Which limit it was is
        recorded for :attr:`limit_hit`."""
        if interrupt.requested():
            return True
        if self.left_s() < MINIMUM_SOLVE_S:
            if not self._ran_out_of_time:  # a search loop asks again and again: one stop per part
                self._ran_out_of_time = True
                self.charge(0, stopped_by="time", phase=NO_TIME_LEFT)
            return True
        if self.work_left() < MINIMUM_SOLVE_WORK:
            self._ledger.hits.add("work")
            return True
        return False

    @property
    def limit_hit(self) -> str | None:
        """``"time"`` if the clock stopped any phase (its answer is not reproducible), else ``"work"`` if a
        work allowance did, else None (every phase ended by itself)."""
        hits = self._ledger.hits
        return "time" if "time" in hits else "work" if "work" in hits else None

    @property
    def clock_stops(self) -> dict[str, int]:
        """How often the clock stopped each phase (:meth:`charge`), by phase, in the order they first
        stopped; empty where no clock decided anything."""
        return dict(self._ledger.clock_stops)

    def charge(self, work: int, *, stopped_by: str | None = None, phase: str | None = None) -> None:
        """Record ``work`` units spent by a solve, and the limit that stopped it (``"time"``, ``"work"`` or
        None). A stop by ``"time"`` is counted in :attr:`clock_stops` under ``phase`` (the name the
        solve's allowance was granted under), prefixed by this part's name; without a ``phase``, under the
        part's name."""
        self._ledger.work_spent += int(work)
        if stopped_by is not None:
            self._ledger.hits.add(stopped_by)
        if stopped_by == "time":
            named = [name for name in (self.name, phase) if name is not None]
            self._ledger.clock_stops[": ".join(named) or "unnamed phase"] += 1

    def _allow(self, phase: str, share: float, at_most_s: float, at_most_work: int | None) -> Allowance:
        if not 0.0 <= share <= 1.0:
            raise FlightvalError(f"a budget share must be in [0, 1], got {share} for '{phase}'")
        now = self.clock()
        left = max(self.deadline_s - now, 0.0)
        cap = math.inf if at_most_work is None else at_most_work
        if self.in_work:
            # the clock is a cap: a phase's share is of the work, and it may use what is left of the clock,
            # at most at_most_s (a solve's own safety cap: a solve it stops says so, see charge)
            work_left = self.work_left()
            allowance = Allowance(min(left, at_most_s), int(max(min(share * work_left, cap), 0.0)))
            record = (allowance.work, self._ledger.work_spent, work_left)
        else:
            allowance = Allowance(max(min(share * left, at_most_s), 0.0), at_most_work)
            record = (at_most_work, None, None)
        self._ledger.grants.append(Grant(phase, allowance.seconds, now - self.origin_s, left, *record))
        return allowance

    def grant(self, phase: str, *, share: float = 1.0, at_most_s: float = math.inf,
              at_most_work: int | None = None) -> Allowance:
        """What ``phase`` may spend from now: ``share`` of what is left (of the work, counted in work; else
        of the seconds), at most ``at_most_work`` work units and ``at_most_s`` seconds (counted in work, a
        cap for one solve that the clock may impose, recorded as ``"time"`` where it stops one).

        Returns
        -------
        Allowance
            Seconds (never more than :meth:`left_s`) and work units (never more than :meth:`work_left`;
            counted in seconds, ``at_most_work`` as given).
        """
        return self._allow(phase, share, at_most_s, at_most_work)

    def phase(self, phase: str, *, share: float = 1.0, at_most_s: float = math.inf,
              at_most_work: int | None = None) -> Budget:
        """A part of this budget for ``phase``, ending where :meth:`grant`'s allowance ends.

        The part shares this budget's clock, origin, ledger (grants, work,
        limits hit) and currency, and ends no later than this budget does.
        """
        allowance = self._allow(phase, share, at_most_s, at_most_work)
        part = object.__new__(Budget)
        part.__dict__.update(self.__dict__)
        part.name, part._ran_out_of_time = phase, False
        part.started_s = self.clock()
        part.deadline_s = part.started_s + allowance.seconds
        part.limit_s = allowance.seconds
        if self.in_work:
            part.work_started = self._ledger.work_spent
            part.work_end = part.work_started + allowance.work
        return part
