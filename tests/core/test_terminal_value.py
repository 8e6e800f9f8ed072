"""``ILQR.solve(terminal=(v, g, H, c))`` on a linear-quadratic problem against scipy: with the
infinite-horizon value ``x'Px`` (scipy's DARE) as the terminal value, a short-horizon solve
gives the infinite-horizon LQR control ``-K x`` at every step; the solution's cost is the
stage costs plus ``V_T(x_H)`` summed in NumPy; bad terminal values are typed errors."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
import scipy.linalg

import mbilqr
from mbilqr.errors import InvalidArgumentError, ShapeError

FloatArray = npt.NDArray[np.float64]

A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.05, -0.1, 0.98]])
B = np.array([[0.0, 0.0], [0.1, 0.0], [0.02, 0.1]])
Q = np.diag([1.0, 0.5, 0.2])
R = np.diag([0.1, 0.3])
X0 = np.array([1.0, -0.5, 0.3])


class Linear:
    """``x' = A x + B u`` as a Python BatchedDynamics."""

    def rollout(self, x0: FloatArray, U: FloatArray) -> FloatArray:
        X = np.empty((len(U) + 1, 3))
        X[0] = x0
        for k, u in enumerate(U):
            X[k + 1] = A @ X[k] + B @ u
        return X

    def linearize(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.repeat(A[None], len(U), axis=0), np.repeat(B[None], len(U), axis=0)


def lqr() -> tuple[FloatArray, FloatArray]:
    """scipy's DARE solution P of ``sum x'Qx + u'Ru`` and the LQR gain ``K``."""
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return P, K


def solver() -> mbilqr.ILQR:
    """Unbounded iLQR with a terminal weight (the identity) far from P, no regularization."""
    return mbilqr.ILQR(Linear(), Q, R, np.eye(3), np.zeros(3), mu_init=0.0, max_iter=5)


@pytest.mark.parametrize("centre", [np.zeros(3), np.array([0.4, 0.2, -0.7])])
def test_the_dare_value_as_terminal_gives_the_lqr_control(centre: FloatArray) -> None:
    P, K = lqr()
    # V_T(x) = x'Px written around the centre c: v = c'Pc, g = 2Pc, H = 2P
    terminal = (float(centre @ P @ centre), 2 * P @ centre, 2 * P, centre)
    sol = solver().solve(X0, np.zeros((3, 2)), terminal=terminal)
    np.testing.assert_allclose(sol.U, -sol.X[:-1] @ K.T, atol=1e-9)
    np.testing.assert_allclose(sol.U[0], -K @ X0, atol=1e-9)
    # the oracle can fail: the task's own terminal weight gives another first control
    plain = solver().solve(X0, np.zeros((3, 2)))
    assert np.abs(plain.U[0] + K @ X0).max() > 1e-3


def test_the_cost_is_the_stage_costs_plus_the_terminal_value() -> None:
    rng = np.random.default_rng(5)
    M = rng.normal(size=(3, 3))
    terminal = (0.7, rng.normal(size=3), M @ M.T, rng.normal(size=3))
    sol = solver().solve(X0, rng.normal(size=(6, 2)), terminal=terminal)
    v, g, H, c = terminal
    d = sol.X[-1] - c
    stage = np.einsum("ki,ij,kj->", sol.X[:-1], Q, sol.X[:-1]) + np.einsum(
        "ki,ij,kj->", sol.U, R, sol.U
    )
    np.testing.assert_allclose(sol.cost, stage + v + g @ d + 0.5 * d @ H @ d, rtol=1e-12)


def test_bad_terminal_values_are_typed_errors() -> None:
    ilqr, U0 = solver(), np.zeros((3, 2))
    good = (0.0, np.zeros(3), np.eye(3), np.zeros(3))
    asymmetric = np.eye(3)
    asymmetric[0, 1] = 0.5
    for bad in (
        (float("nan"), *good[1:]),
        (0.0, np.array([0.0, np.inf, 0.0]), *good[2:]),
        (0.0, np.zeros(3), asymmetric, np.zeros(3)),
        (*good[:3], np.array([0.0, 0.0, np.nan])),
    ):
        with pytest.raises(InvalidArgumentError):
            ilqr.solve(X0, U0, terminal=bad)
    with pytest.raises(ShapeError):
        ilqr.solve(X0, U0, terminal=(0.0, np.zeros(2), np.eye(3), np.zeros(3)))
    with pytest.raises(ShapeError):
        ilqr.solve(X0, U0, terminal=(0.0, np.zeros(3), np.eye(2), np.zeros(3)))
