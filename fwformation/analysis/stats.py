"""How far a sample's quantile can be trusted: distribution-free confidence bounds and goal verdicts.

A benchmark that draws ``n`` random formations and reports the 90th percentile of their errors
is estimating a quantile of an unknown distribution. With few cases that estimate is close to
the sample's second largest value, and a goal such as "p90 <= 1.5 m" can look met by luck.

The bounds here are the classical order-statistic ones, which need no assumption on the
distribution (W. J. Conover, *Practical Nonparametric Statistics*, 3rd ed., 1999, section 3.2;
G. J. Hahn and W. Q. Meeker, *Statistical Intervals*, 1991, chapter 5). For a continuous
distribution with ``q``-quantile ``xi`` and the sorted sample ``x_(1) <= ... <= x_(n)``, the
number of values at or below ``xi`` is ``Binomial(n, q)``, so

* ``P(xi <= x_(s)) = P(Binomial(n, q) <= s - 1)``: the upper bound at confidence ``c`` is
  ``x_(s)`` with the smallest ``s`` for which this is at least ``c`` (none when even
  ``s = n`` falls short: ``1 - q**n < c``);
* ``P(x_(r) <= xi) = P(Binomial(n, q) >= r)``: the lower bound is ``x_(r)`` with the largest
  such ``r`` (none when even ``r = 1`` falls short: ``1 - (1 - q)**n < c``).

A goal ``quantile <= goal`` then *holds* at confidence ``c`` when the upper bound is at or below
the goal, *fails* when the lower bound is above it, and is *open* otherwise (more cases would
decide it). The number of cases a bound needs at all is :func:`cases_for_upper_bound`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import binom

__all__ = ["QuantileBounds", "order_statistic_ranks", "quantile_bounds", "cases_for_upper_bound", "goal_verdict"]


@dataclass(frozen=True)
class QuantileBounds:
    """One-sided confidence bounds on a quantile (``None``: the sample is too small for that side)."""

    n: int
    q: float
    confidence: float
    lower: float | None
    upper: float | None


def order_statistic_ranks(n: int, q: float, confidence: float) -> tuple[int | None, int | None]:
    """The 1-based ranks ``(r, s)`` of the one-sided lower and upper confidence bounds on the
    ``q``-quantile from ``n`` values (``None`` where no rank reaches ``confidence``)."""
    if n < 0 or not 0.0 < q < 1.0 or not 0.0 < confidence < 1.0:
        raise ValueError(f"need n >= 0, 0 < q < 1 and 0 < confidence < 1, got n={n}, q={q}, confidence={confidence}")
    if n == 0:
        return None, None
    k = np.arange(1, n + 1)
    # P(xi <= x_(s)) = P(B <= s - 1); P(x_(r) <= xi) = P(B >= r) = 1 - P(B <= r - 1)
    up = binom.cdf(k - 1, n, q)
    lo = 1.0 - binom.cdf(k - 1, n, q)
    s_ok = np.nonzero(up >= confidence)[0]
    r_ok = np.nonzero(lo >= confidence)[0]
    s = int(k[s_ok[0]]) if len(s_ok) else None
    r = int(k[r_ok[-1]]) if len(r_ok) else None
    return r, s


def quantile_bounds(values, q: float = 0.9, confidence: float = 0.95) -> QuantileBounds:
    """One-sided ``confidence`` bounds on the ``q``-quantile of the distribution ``values`` were drawn from."""
    x = np.sort(np.asarray(values, dtype=float).ravel())
    if not np.all(np.isfinite(x)):
        raise ValueError("the values must be finite")
    r, s = order_statistic_ranks(len(x), q, confidence)
    return QuantileBounds(len(x), q, confidence, None if r is None else float(x[r - 1]),
                          None if s is None else float(x[s - 1]))


def cases_for_upper_bound(q: float = 0.9, confidence: float = 0.95) -> int:
    """The fewest values with which an upper bound exists at all: the smallest ``n`` with ``1 - q**n >= confidence``."""
    if not 0.0 < q < 1.0 or not 0.0 < confidence < 1.0:
        raise ValueError(f"need 0 < q < 1 and 0 < confidence < 1, got q={q}, confidence={confidence}")
    n = max(1, math.ceil(math.log1p(-confidence) / math.log(q)))
    while 1.0 - q ** n < confidence:  # the float log can land one short
        n += 1
    return n


def goal_verdict(values, goal: float, q: float = 0.9, confidence: float = 0.95) -> str:
    """``"holds"``, ``"fails"`` or ``"open"``: whether the ``q``-quantile is at most ``goal`` at ``confidence``."""
    b = quantile_bounds(values, q, confidence)
    if b.upper is not None and b.upper <= goal:
        return "holds"
    if b.lower is not None and b.lower > goal:
        return "fails"
    return "open"
