"""One-sided tolerance bounds by order statistics (Wilks): what n random flights say of all flights.

Draw n flights independently from the same distribution of conditions and
sort a flown quantity from worst to best. The k-th worst value is beyond the
quantity's p-quantile (the value a fraction ``coverage`` = p of all flights
is better than) unless fewer than k of the n flights fall beyond that
quantile; the number that do is binomial with n trials and probability 1 - p.
So the k-th worst bounds the p-quantile with confidence

    c = P(Bin(n, 1 - p) >= k) = 1 - sum_{i < k} C(n, i) (1 - p)^i p^(n - i),

which for k = 1 is 1 - p^n: 59 draws give 1 - 0.95^59 = 0.9515, the
95 %/95 % statement with the worst draw. Nothing is assumed about the
distribution of the quantity (it is non-parametric): only that the draws are
independent and come from the distribution the statement is about.
"""

from __future__ import annotations

from dataclasses import dataclass

from scipy.stats import binom

#: The statement a Monte Carlo table asks for when it names none: 95 % of flights with 95 % confidence.
DEFAULT_COVERAGE = 0.95
DEFAULT_CONFIDENCE = 0.95
#: Draws beyond which :func:`draws_needed` stops looking (99.99 % / 99.99 % needs about 92 000).
MAX_DRAWS = 10**7


def confidence_of(draws: int, order: int, coverage: float) -> float:
    """Confidence that the ``order``-th worst of ``draws`` independent draws bounds the ``coverage``-quantile.

    Parameters
    ----------
    draws : int
        n, the number of draws (at least 1).
    order : int
        k, which worst value bounds (1: the worst, 2: the second worst, ...).
    coverage : float
        p, the fraction of all flights the bound is to hold for, in (0, 1).

    Returns
    -------
    float
        P(Bin(n, 1 - p) >= k), in [0, 1].
    """
    return float(binom.sf(order - 1, draws, 1.0 - coverage))


def order_for(draws: int, coverage: float, confidence: float) -> int | None:
    """The largest k whose k-th worst of ``draws`` draws bounds the ``coverage``-quantile with ``confidence``.

    The confidence falls as k grows, so the largest such k gives the tightest
    bound that still holds. None when even the worst draw does not (too few
    draws: :func:`draws_needed` says how many).
    """
    order = 0
    while order < draws and confidence_of(draws, order + 1, coverage) >= confidence:
        order += 1
    return order or None


def draws_needed(coverage: float, confidence: float, order: int = 1) -> int:
    """The fewest draws whose ``order``-th worst bounds the ``coverage``-quantile with ``confidence``.

    The confidence grows with the draws: found by doubling, then bisection,
    on :func:`confidence_of`. 95 %/95 % with the worst draw: 59.

    Raises
    ------
    ValueError
        More than :data:`MAX_DRAWS` would be needed.
    """
    low, high = order - 1, order  # confidence_of(low) < confidence is taken for granted: fewer draws than k say nothing
    while confidence_of(high, order, coverage) < confidence:
        low, high = high, 2 * high
        if high > MAX_DRAWS:
            raise ValueError(f"more than {MAX_DRAWS} draws for {percent(coverage)} % coverage with "
                             f"{percent(confidence)} % confidence")
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (low, middle) if confidence_of(middle, order, coverage) >= confidence else (middle, high)
    return high


def percent(fraction: float) -> str:
    """A fraction as a statement writes it in percent: 0.95 -> ``"95"``, 0.999 -> ``"99.9"``."""
    return f"{100.0 * fraction:.10g}"


@dataclass(frozen=True)
class ToleranceBound:
    """What ``draws`` flights say of the ``coverage``-quantile with ``confidence``: the ``order``-th worst
    flown value bounds it (None when the draws are too few: ``needed`` draws would be)."""

    coverage: float
    confidence: float
    draws: int
    order: int | None
    needed: int

    @classmethod
    def of(cls, draws: int, coverage: float, confidence: float) -> ToleranceBound:
        """The bound ``draws`` flights give for the statement (``coverage``, ``confidence``)."""
        return cls(coverage, confidence, draws, order_for(draws, coverage, confidence),
                   draws_needed(coverage, confidence))

    @property
    def stated(self) -> bool:
        """Whether the draws are enough for the statement."""
        return self.order is not None

    def worst(self, values: list[float | None], larger_is_worse: bool) -> float | None:
        """The :attr:`order`-th worst of ``values`` (None: a flight that diverged, worse than any value);
        None when the draws are too few, or that flight diverged."""
        if self.order is None:
            return None
        flown = sorted((v for v in values if v is not None), reverse=larger_is_worse)
        position = self.order - 1 - (len(values) - len(flown))  # the diverged flights are the worst ones
        return flown[position] if 0 <= position < len(flown) else None

    def words(self, claim: str | None) -> str:
        """The statement in words: ``"95 % of flights <claim> with 95 % confidence (the worst of 59 draws)"``,
        or why it cannot be made: too few draws (how many it needs), or ``claim`` None: the flight that
        bounds it did not reach tf."""
        asked = f"{percent(self.coverage)} % of flights with {percent(self.confidence)} % confidence"
        if self.order is None:
            return f"the statement on {asked} needs {self.needed} draws, {self.draws} flown"
        rank = "the worst" if self.order == 1 else f"the {_ordinal(self.order)} worst"
        if claim is None:
            return f"no statement on {asked}: {rank} of {self.draws} draws did not reach tf"
        return (f"{percent(self.coverage)} % of flights {claim} with {percent(self.confidence)} % confidence "
                f"({rank} of {self.draws} draws)")

    def to_dict(self) -> dict:
        return {"coverage": self.coverage, "confidence": self.confidence, "draws": self.draws,
                "order": self.order, "draws_needed": self.needed}


def _ordinal(number: int) -> str:
    """``2`` -> ``"2nd"``, ``11`` -> ``"11th"``, ``23`` -> ``"23rd"``."""
    suffix = "th" if 10 <= number % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(number % 10, "th")
    return f"{number}{suffix}"
