"""The Wilson interval against scipy's binomial test (its 'wilson' confidence interval)."""

from __future__ import annotations

import pytest
import scipy.stats

from mbilqr.evaluation import wilson


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (987, 1000), (1999, 2000)])
def test_wilson_matches_scipy(k: int, n: int) -> None:
    expected = scipy.stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
    low, high = wilson(k, n)
    assert low == pytest.approx(expected.low, abs=1e-12)
    assert high == pytest.approx(expected.high, abs=1e-12)


def test_no_tests_is_the_whole_interval() -> None:
    assert wilson(0, 0) == (0.0, 1.0)
