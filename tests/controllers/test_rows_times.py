"""mbilqr.controllers.base.rows_times: X W against exactly rounded sums (math.fsum), and each
row's bits the same whatever the batch around it and whatever W's layout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mbilqr.controllers.base import rows_times


@pytest.mark.parametrize(("k", "c"), [(3, 1), (6, 2), (12, 1), (8, 64), (64, 64), (30, 8)])
def test_rows_are_the_batch_independent_product(k: int, c: int) -> None:
    rng = np.random.default_rng([k, c])
    X, W = rng.normal(size=(1000, k)), rng.normal(size=(k, c))
    full = rows_times(X, W)
    exact = np.array([[math.fsum(X[b] * W[:, j]) for j in range(c)] for b in range(40)])
    np.testing.assert_allclose(full[:40], exact, rtol=1e-13, atol=1e-13)
    for size in (1, 2, 3, 7, 50, 999):
        for first in (0, 1, 5):
            rows = np.ascontiguousarray(X[first : first + size])
            np.testing.assert_array_equal(rows_times(rows, W), full[first : first + size])
    # W stored transposed (Fortran order) gives the same bits as W in C order
    np.testing.assert_array_equal(rows_times(X, np.asfortranarray(W)), full)
