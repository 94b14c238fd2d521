"""fwformation.analysis.stats: the order-statistic bounds on a quantile, against closed forms and their coverage."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fwformation.analysis.stats import cases_for_upper_bound, goal_verdict, order_statistic_ranks, quantile_bounds


def _binom_cdf(k, n, q):
    """P(Binomial(n, q) <= k), summed term by term (no scipy)."""
    return sum(math.comb(n, i) * q ** i * (1 - q) ** (n - i) for i in range(0, k + 1))


def _ranks_by_hand(n, q, c):
    s = next((s for s in range(1, n + 1) if _binom_cdf(s - 1, n, q) >= c), None)
    r = next((r for r in range(n, 0, -1) if 1 - _binom_cdf(r - 1, n, q) >= c), None)
    return r, s


@pytest.mark.parametrize("n", [1, 5, 12, 28, 29, 36, 48, 84, 100])
@pytest.mark.parametrize("q,c", [(0.9, 0.95), (0.5, 0.9), (0.9, 0.8)])
def test_ranks_match_the_binomial_sums(n, q, c):
    assert order_statistic_ranks(n, q, c) == _ranks_by_hand(n, q, c)


def test_the_p90s_upper_bound_needs_29_cases_at_95_percent():
    # 1 - 0.9**n >= 0.95 first at n = 29 (0.9529; n = 28: 0.9477): below it even the largest value is no bound
    assert cases_for_upper_bound(0.9, 0.95) == 29
    assert order_statistic_ranks(28, 0.9, 0.95)[1] is None
    assert order_statistic_ranks(29, 0.9, 0.95)[1] == 29
    # 36 cases: P(B <= 34) = 1 - 0.9**36 - 36 * 0.1 * 0.9**35 = 0.887 < 0.95, so the bound is still the largest
    assert order_statistic_ranks(36, 0.9, 0.95)[1] == 36
    assert order_statistic_ranks(48, 0.9, 0.95)[1] == 47
    for q, c in ((0.5, 0.95), (0.99, 0.9), (0.9, 0.5)):
        n = cases_for_upper_bound(q, c)
        assert 1 - q ** n >= c > 1 - q ** (n - 1)


def test_the_bounds_cover_the_true_quantile_as_often_as_the_binomial_says():
    # an exponential's 0.9-quantile is ln 10; the bounds' coverage over many samples is the binomial probability the
    # ranks were chosen by (exact for a continuous distribution), not merely at least the confidence
    rng = np.random.default_rng(7)
    xi = math.log(10.0)
    for n in (30, 50):
        r, s = order_statistic_ranks(n, 0.9, 0.95)
        trials = 4000
        x = np.sort(rng.exponential(size=(trials, n)), axis=1)
        up_cov = np.mean(x[:, s - 1] >= xi)
        lo_cov = np.mean(x[:, r - 1] <= xi)
        want_up = _binom_cdf(s - 1, n, 0.9)
        want_lo = 1 - _binom_cdf(r - 1, n, 0.9)
        tol = 4 * math.sqrt(0.05 * 0.95 / trials)
        assert abs(up_cov - want_up) < tol and want_up >= 0.95
        assert abs(lo_cov - want_lo) < tol and want_lo >= 0.95


def test_the_verdicts():
    rng = np.random.default_rng(3)
    small = rng.uniform(0.0, 1.0, size=60)  # p90 0.9: within 1.5 for sure, beyond 0.5 for sure
    assert goal_verdict(small, 1.5) == "holds"
    assert goal_verdict(small, 0.5) == "fails"
    assert goal_verdict(small, 0.9) == "open"
    # twelve values can never show that a p90 holds, however small they are, but can show it fails
    assert goal_verdict(np.full(12, 0.01) + np.arange(12) * 1e-3, 1.5) == "open"
    assert goal_verdict(np.full(12, 3.0) + np.arange(12) * 1e-3, 1.5) == "fails"


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.0, 100.0, allow_nan=False), min_size=1, max_size=120), st.sampled_from([0.8, 0.9, 0.95]))
def test_bounds_are_ordered_the_upper_above_the_sample_quantile_and_widen_with_confidence(values, c):
    # (the lower bound may sit above the interpolated sample p90 for a handful of values: two values at c 0.8 give
    # the larger one, and np.percentile interpolates below it; the upper bound's rank is at least the binomial's
    # median, floor(0.9 n), which is at least np.percentile's position 0.9 (n - 1))
    b = quantile_bounds(values, 0.9, c)
    p = float(np.percentile(values, 90))
    if b.lower is not None and b.upper is not None:
        assert b.lower <= b.upper
    if b.upper is not None:
        assert b.upper >= p - 1e-9
    wider = quantile_bounds(values, 0.9, min(c + 0.04, 0.99))
    if wider.lower is not None:
        assert b.lower is not None and wider.lower <= b.lower
    if b.upper is not None and wider.upper is not None:
        assert wider.upper >= b.upper
    assert quantile_bounds(list(reversed(values)), 0.9, c) == b


@pytest.mark.parametrize("args", [(10, 1.0, 0.95), (10, 0.9, 1.0), (-1, 0.9, 0.95)])
def test_bad_arguments_raise(args):
    with pytest.raises(ValueError):
        order_statistic_ranks(*args)
    with pytest.raises(ValueError, match="finite"):
        quantile_bounds([1.0, float("nan")])


def test_the_robustness_table_states_the_verdicts():
    import helpers  # noqa: F401  - puts tools/ on sys.path
    import robustness

    def rows(weather, values, status="ok"):
        return [{"airframe": "J3Cub", "weather": weather, "inner_loop": "energy", "kind": "helix", "case": i,
                 "status": status, "worst_rms_2nd_half_m": v, "worst_time_to_1m_s": 10.0} for i, v in enumerate(values)]

    lines = robustness.table(rows("moderate", np.linspace(0.1, 1.2, 36)) + rows("light", np.linspace(0.1, 0.4, 12))
                             + rows("calm", np.r_[np.linspace(0.01, 0.05, 47), 0.31]), ["energy"]).splitlines()
    mod = next(x for x in lines if "| moderate |" in x)
    light = next(x for x in lines if "| light |" in x)
    calm = next(x for x in lines if "| calm |" in x)
    assert "p90 <= 1.5 m: **holds**; max <= 3 m: met" in mod
    assert "1.20 m |" in mod.split("**1.200 m**")[0]  # the upper bound at 36 cases is the largest value
    assert "p90 <= 0.5 m: **open**" in light and ".. ? m" in light
    # 48 cases: the upper bound is the 47th value, 0.05 m; the one 0.31 m case misses the max goal
    assert "p90 <= 0.1 m: **holds**; max <= 0.3 m: **not met**" in calm
    # a fault fails the goal whatever the other runs say (the goals: "no fault in any run")
    faulty = rows("moderate", np.linspace(0.1, 1.2, 36)) + rows("moderate", [None], status="fault")
    row = next(x for x in robustness.table(faulty, ["energy"]).splitlines() if "| moderate |" in x)
    assert "p90 <= 1.5 m: **fails** (1 fault)" in row and "| 37 |" in row, row
