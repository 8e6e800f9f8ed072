"""The TI pass's value terms on a linear-quadratic problem against NumPy oracles: the exact
LQ value function of a backward Riccati recursion (V_x, V_xx, and V when the nominal is
optimal) and the cost summed along the trajectory (V)."""

from __future__ import annotations

import pickle

import numpy as np
import numpy.typing as npt
import pytest

import mbilqr

FloatArray = npt.NDArray[np.float64]

# x' = A x + B u + c: three states, two controls, an offset so that the goal is no equilibrium.
A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.05, -0.1, 0.98]])
B = np.array([[0.0, 0.0], [0.1, 0.0], [0.02, 0.1]])
C = np.array([0.01, -0.02, 0.03])
Q = np.diag([1.0, 0.5, 0.2])
R = np.diag([0.1, 0.3])
GOAL = np.array([0.5, -0.2, 0.1])
H = 40


class Affine:
    """``x' = A x + B u + c`` as a Python BatchedDynamics."""

    def rollout(self, x0: FloatArray, U: FloatArray) -> FloatArray:
        X = np.empty((len(U) + 1, 3))
        X[0] = x0
        for k, u in enumerate(U):
            X[k + 1] = A @ X[k] + B @ u + C
        return X

    def linearize(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.repeat(A[None], len(U), axis=0), np.repeat(B[None], len(U), axis=0)


def riccati_fixed_point() -> FloatArray:
    """P_G by iterating the Riccati step to convergence (NumPy, independent of the core's DARE)."""
    P = Q.copy()
    for _ in range(20_000):
        G = R + B.T @ P @ B
        P_next = Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(G, B.T @ P @ A)
        if np.max(np.abs(P_next - P)) < 1e-14 * np.max(np.abs(P)):
            return P_next
        P = P_next
    raise AssertionError("the Riccati iteration did not converge")


def lq_value(P_H: FloatArray) -> list[tuple[FloatArray, FloatArray, float]]:
    """The exact optimal cost-to-go ``V_k(x) = e'P_k e + 2 s_k'e + r_k`` (``e = x - x_G``) of
    ``sum (x-g)'Q(x-g) + u'Ru + (x_H-g)'P_H(x_H-g)`` for ``e' = A e + B u + d``,
    ``d = A g + c - g``, by the backward Riccati recursion with its affine terms; the list is
    ``k = 0..H-1``."""
    d = A @ GOAL + C - GOAL
    P, s, r = P_H, np.zeros(3), 0.0
    out = []
    for _ in range(H):
        G = R + B.T @ P @ B
        w = P @ d + s
        P, s, r = (
            Q + A.T @ P @ A - A.T @ P @ B @ np.linalg.solve(G, B.T @ P @ A),
            A.T @ (w - P @ B @ np.linalg.solve(G, B.T @ w)),
            r + d @ P @ d + 2 * s @ d - w @ B @ np.linalg.solve(G, B.T @ w),
        )
        out.append((P, s, r))
    return out[::-1]


def summed_cost(sol: mbilqr.Solution, P_G: FloatArray) -> FloatArray:
    """``V_i``: the stage costs from step i on plus ``(x_H - g)'P_G(x_H - g)``, summed directly."""
    e, U = sol.X - GOAL, sol.U
    stage = np.einsum("ki,ij,kj->k", e[:-1], Q, e[:-1]) + np.einsum("ki,ij,kj->k", U, R, U)
    return np.cumsum(stage[::-1])[::-1] + e[-1] @ P_G @ e[-1]


def solve(Qf: FloatArray, seed: int) -> mbilqr.Solution:
    rng = np.random.default_rng(seed)
    solver = mbilqr.ILQR(Affine(), Q, R, Qf, GOAL)
    return solver.solve(rng.normal(size=3), rng.normal(size=(H, 2)), time_independent=True)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_value_derivatives_are_the_lq_value_function_and_v_the_summed_cost(seed: int) -> None:
    P_G = riccati_fixed_point()
    sol = solve(10 * np.eye(3), seed)  # Qf != P_G: the nominal is not optimal for the TI pass
    assert sol.V_ti is not None and sol.Vx_ti is not None and sol.Vxx_ti is not None
    assert (sol.V_ti.shape, sol.Vx_ti.shape, sol.Vxx_ti.shape) == ((H,), (H, 3), (H, 3, 3))
    for k, (P, s, _) in enumerate(lq_value(P_G)):
        e = sol.X[k] - GOAL
        np.testing.assert_allclose(sol.Vxx_ti[k], 2 * P, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(sol.Vx_ti[k], 2 * P @ e + 2 * s, rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(sol.V_ti, summed_cost(sol, P_G), rtol=1e-12)


def test_v_is_the_optimal_cost_to_go_when_the_nominal_is_optimal() -> None:
    P_G = riccati_fixed_point()
    sol = solve(P_G, 3)  # Qf = P_G: the iLQR solution is the TI pass's own optimum
    assert sol.V_ti is not None
    for k, (P, s, r) in enumerate(lq_value(P_G)):
        e = sol.X[k] - GOAL
        assert sol.V_ti[k] == pytest.approx(e @ P @ e + 2 * s @ e + r, rel=1e-8)


def test_value_terms_are_none_without_the_ti_pass_and_survive_pickling() -> None:
    rng = np.random.default_rng(5)
    plain = mbilqr.ILQR(Affine(), Q, R, Q, GOAL).solve(rng.normal(size=3), np.zeros((5, 2)))
    assert plain.V_ti is None and plain.Vx_ti is None and plain.Vxx_ti is None
    sol = solve(Q, 4)
    back = pickle.loads(pickle.dumps(sol))
    for name in ("V_ti", "Vx_ti", "Vxx_ti", "k_ti", "K_ti", "X"):
        np.testing.assert_array_equal(getattr(back, name), getattr(sol, name))
    with pytest.raises(mbilqr.ShapeError):
        mbilqr.Solution(sol.X, sol.U, sol.K, None, 0.0, [0.0], 1, True, 0.0, V_ti=np.zeros(H + 1))
