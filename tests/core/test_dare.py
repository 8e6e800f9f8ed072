"""The DARE against scipy.linalg.solve_discrete_are, its residual and its error cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import mbilqr
from mbilqr import errors
from tests.pendulum import GOAL, Q, R


def random_system(rng: np.random.Generator, n: int, m: int) -> tuple[np.ndarray, ...]:
    """A random (generically stabilizable) system with some unstable modes and PD weights."""
    a = rng.normal(size=(n, n)) * rng.uniform(0.3, 1.2) / np.sqrt(n) * 1.5
    b = rng.normal(size=(n, m))
    lq = rng.normal(size=(n, n))
    lr = rng.normal(size=(m, m))
    return a, b, lq @ lq.T + 0.1 * np.eye(n), lr @ lr.T + 0.1 * np.eye(m)


def riccati_residual(a, b, q, r, p) -> float:
    """||Q + A'PA - A'PB (R + B'PB)^-1 B'PA - P||_F / ||P||_F."""
    s = r + b.T @ p @ b
    rhs = q + a.T @ p @ a - a.T @ p @ b @ np.linalg.solve(s, b.T @ p @ a)
    return float(np.linalg.norm(rhs - p) / max(1.0, np.linalg.norm(p)))


def test_matches_scipy_on_200_random_systems() -> None:
    rng = np.random.default_rng(2024)
    count = 0
    for n in range(1, 9):
        for m in range(1, 5):
            for _ in range(7):
                a, b, q, r = random_system(rng, n, m)
                expected = solve_discrete_are(a, b, q, r)
                p, k = mbilqr.solve_dare(a, b, q, r)
                rel = np.linalg.norm(p - expected) / np.linalg.norm(expected)
                assert rel <= 1e-8, (n, m, rel)
                k_expected = np.linalg.solve(r + b.T @ expected @ b, b.T @ expected @ a)
                np.testing.assert_allclose(k, k_expected, rtol=1e-7, atol=1e-9)
                assert riccati_residual(a, b, q, r, p) < 1e-10
                assert max(abs(np.linalg.eigvals(a - b @ k))) < 1.0
                count += 1
    assert count >= 200


def test_unstabilizable_pair_raises() -> None:
    a = np.diag([1.5, 0.5])
    b = np.array([[0.0], [1.0]])
    with pytest.raises(errors.UnstabilizableError):
        mbilqr.solve_dare(a, b, np.eye(2), np.eye(1))
    with pytest.raises(mbilqr.RiccatiError):
        mbilqr.solve_dare(a, b, np.diag([0.0, 1.0]), np.eye(1))


@pytest.mark.parametrize("where", ["A", "B", "Q", "R"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_input_raises(where: str, bad: float) -> None:
    args = {"A": np.eye(2), "B": np.ones((2, 1)), "Q": np.eye(2), "R": np.eye(1)}
    args["A"][0, 1] = 0.3
    args[where] = args[where].copy()
    args[where][0, 0] = bad
    with pytest.raises(errors.NonFiniteError):
        mbilqr.solve_dare(args["A"], args["B"], args["Q"], args["R"])


def test_bad_shapes_and_definiteness_raise() -> None:
    a, b = np.eye(2), np.ones((2, 1))
    with pytest.raises(mbilqr.ShapeError):
        mbilqr.solve_dare(a, b, np.eye(3), np.eye(1))
    with pytest.raises(ValueError):
        mbilqr.solve_dare(a, np.ones(2), np.eye(2), np.eye(1))
    with pytest.raises(errors.NotPositiveDefiniteError):
        mbilqr.solve_dare(a, b, np.eye(2), -np.eye(1))
    with pytest.raises(errors.NotPositiveDefiniteError):
        mbilqr.solve_dare(a, b, -np.eye(2), np.eye(1))
    with pytest.raises(errors.InvalidArgumentError):
        mbilqr.solve_dare(a, b, np.array([[1.0, 0.5], [0.0, 1.0]]), np.eye(1))


def test_rank_two_pendulum_goal_linearization() -> None:
    """The paper's C-TI case: [sin, cos, thdot] linearized at the upright goal has rank 2."""
    pendulum = mbilqr.AnalyticPendulum()
    a, b = pendulum.linearize(np.stack([GOAL, GOAL]), np.zeros((1, 1)))
    a, b = a[0], b[0]
    assert np.linalg.matrix_rank(a) == 2
    assert np.min(np.abs(np.linalg.eigvals(a))) < 1e-12
    p, k = mbilqr.solve_dare(a, b, Q, R)
    expected = solve_discrete_are(a, b, Q, R)
    np.testing.assert_allclose(p, expected, rtol=1e-9, atol=1e-9 * np.linalg.norm(expected))
    assert max(abs(np.linalg.eigvals(a - b @ k))) < 1.0
    assert abs(k[0, 1]) < 1e-9  # the cos (radial) direction carries no gain
