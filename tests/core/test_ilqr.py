"""iLQR on the analytic pendulum and over Python dynamics: Jacobians, monotone cost, swing-up
share, TI gains, errors and pickling."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import mbilqr
from mbilqr import errors
from tests.pendulum import GOAL, QF, Q, R, features


class Wrapped:
    """A Python model delegating to the analytic pendulum (the batched protocol only)."""

    def __init__(self) -> None:
        self.inner = mbilqr.AnalyticPendulum()
        self.lower, self.upper = self.inner.lower, self.inner.upper
        self.calls = 0

    def rollout(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        self.calls += 1
        return self.inner.rollout(x0, u)

    def linearize(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.inner.linearize(x, u)


def test_pendulum_jacobians_match_finite_differences(pendulum: mbilqr.AnalyticPendulum) -> None:
    rng = np.random.default_rng(3)
    eps = 1e-6
    for _ in range(20):
        x = features(rng.uniform(-np.pi, np.pi), rng.uniform(-6, 6))
        u = rng.uniform(-0.4, 0.4, size=(1, 1))
        a, b = pendulum.linearize(np.stack([x, x]), u)
        for j in range(3):
            dx = np.zeros(3)
            dx[j] = eps
            fd = (pendulum.rollout(x + dx, u)[1] - pendulum.rollout(x - dx, u)[1]) / (2 * eps)
            np.testing.assert_allclose(a[0][:, j], fd, atol=1e-6)
        fd_u = (pendulum.rollout(x, u + eps)[1] - pendulum.rollout(x, u - eps)[1]) / (2 * eps)
        np.testing.assert_allclose(b[0][:, 0], fd_u, atol=1e-6)


def test_swing_up_share_and_monotone_cost(solver: mbilqr.ILQR) -> None:
    """The paper's costs, dt = 0.02, H = 200, random initial controls: about a quarter to a
    third of random starts reach the goal within 0.2 (a NumPy reference: 28-37 %)."""
    rng = np.random.default_rng(11)
    kept = 0
    trials = 80
    for _ in range(trials):
        x0 = features(rng.uniform(-np.pi / 2, np.pi / 2), rng.uniform(-3, 3))
        sol = solver.solve(x0, rng.uniform(-0.4, 0.4, size=(200, 1)))
        assert np.all(np.diff(sol.cost_history) <= 0.0)
        assert np.all(np.abs(sol.U) <= 0.4)
        assert sol.cost == sol.cost_history[-1]
        np.testing.assert_array_equal(solver.dynamics.rollout(x0, sol.U), sol.X)
        assert sol.terminal_distance == pytest.approx(np.linalg.norm(sol.X[-1] - GOAL))
        kept += sol.terminal_distance <= 0.2
    share = kept / trials
    print(f"swing-up share {share:.2f} over {trials} starts")
    assert 0.15 <= share <= 0.6


def test_python_dynamics_equal_the_builtin_with_the_linear_forward_pass() -> None:
    builtin = mbilqr.ILQR(mbilqr.AnalyticPendulum(), Q, R, QF, GOAL, forward="linear")
    model = Wrapped()
    python = mbilqr.ILQR(model, Q, R, QF, GOAL, forward="linear")
    rng = np.random.default_rng(4)
    x0, u0 = features(0.3, -1.0), rng.uniform(-0.4, 0.4, size=(200, 1))
    a = builtin.solve(x0, u0, time_independent=True)
    b = python.solve(x0, u0, time_independent=True)
    assert model.calls > a.iterations
    for name in ["X", "U", "K", "K_ti"]:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(python.lower, [-0.4])


def test_time_independent_gains_end_at_the_goal_lqr_gain(solver: mbilqr.ILQR) -> None:
    """With V_H = P_G the last TI gain is the infinite-horizon LQR gain at x_H ~ x_G."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        sol = solver.solve(
            features(rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)),
            rng.uniform(-0.4, 0.4, (200, 1)),
            time_independent=True,
        )
        if sol.terminal_distance < 0.05:
            break
    else:
        pytest.fail("no solution reached the goal")
    a, b = solver.dynamics.linearize(np.stack([GOAL, GOAL]), np.zeros((1, 1)))
    p = solve_discrete_are(a[0], b[0], Q, R)
    np.testing.assert_allclose(solver.goal_riccati(), p, rtol=1e-8, atol=1e-8)
    a_h, b_h = solver.dynamics.linearize(sol.X[-2:], sol.U[-1:])
    k_last = -np.linalg.solve(2 * R + b_h[0].T @ (2 * p) @ b_h[0], b_h[0].T @ (2 * p) @ a_h[0])
    np.testing.assert_allclose(sol.K_ti[-1], k_last, rtol=1e-8, atol=1e-10)
    assert sol.K_ti.shape == sol.K.shape == (200, 1, 3)


def test_ti_law_is_the_unclamped_minimizer_of_the_ti_pass(solver: mbilqr.ILQR) -> None:
    """k_ti = -Q_uu^-1 Q_u and K_ti = -Q_uu^-1 Q_ux of the backward pass with V_H = P_G (the DARE
    at the goal), and that pass's Q_uu (Quu_ti), recomputed here in NumPy. The value recursion
    takes the box-QP law, which is checked step by step against the separately tested
    ``backward_pass``: clip(U + k_ti) is its step, and its gain equals K_ti where the control is
    free and is zero where it is clamped.
    ``backward_pass(..., unclamped=True)`` returns the same pass and the same unclamped law."""
    rng = np.random.default_rng(5)
    sol = solver.solve(features(0.4, 1.0), rng.uniform(-0.4, 0.4, (200, 1)), time_independent=True)
    a, b = solver.dynamics.linearize(sol.X, sol.U)
    p = solver.goal_riccati()
    h = len(sol.U)
    args = (
        a, b, 2 * (sol.X[:-1] - GOAL) @ Q, 2 * sol.U @ R, np.repeat(2 * Q[None], h, 0),
        np.repeat(2 * R[None], h, 0), np.zeros((h, 1, 3)), 2 * p @ (sol.X[-1] - GOAL), 2 * p,
        sol.U, solver.lower, solver.upper,
    )  # fmt: skip
    k_box, gains_box, dv_box = mbilqr.backward_pass(*args)
    vx, vxx = 2 * p @ (sol.X[-1] - GOAL), 2 * p
    clamped = 0
    for t in reversed(range(h)):
        qx = 2 * Q @ (sol.X[t] - GOAL) + a[t].T @ vx
        qu = 2 * R @ sol.U[t] + b[t].T @ vx
        qxx = 2 * Q + a[t].T @ vxx @ a[t]
        quu = 2 * R + b[t].T @ vxx @ b[t]
        qux = b[t].T @ vxx @ a[t]
        k_free, gain_free = -np.linalg.solve(quu, qu), -np.linalg.solve(quu, qux)
        np.testing.assert_allclose(sol.k_ti[t], k_free, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(sol.K_ti[t], gain_free, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(sol.Quu_ti[t], quu, rtol=1e-7, atol=1e-9)
        step = np.clip(sol.U[t] + k_free, -0.4, 0.4) - sol.U[t]
        free = bool(np.all(np.abs(sol.U[t] + k_free) < 0.4))
        gain = gain_free if free else np.zeros_like(gain_free)
        clamped += not free
        np.testing.assert_allclose(k_box[t], step, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(gains_box[t], gain, rtol=1e-7, atol=1e-9)
        vx = qx + gain.T @ quu @ step + gain.T @ qu + qux.T @ step
        vxx = qxx + gain.T @ quu @ gain + gain.T @ qux + qux.T @ gain
        vxx = 0.5 * (vxx + vxx.T)
    assert 0 < clamped < h, "the solution must have saturated steps for the test to bite"
    *box, k_free, gains_free = mbilqr.backward_pass(*args, unclamped=True)
    for got, want in zip(box, (k_box, gains_box, dv_box), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(k_free, sol.k_ti)
    np.testing.assert_array_equal(gains_free, sol.K_ti)
    plain = solver.solve(features(0.4, 1.0), np.zeros((200, 1)))
    assert plain.k_ti is None and plain.K_ti is None and plain.Quu_ti is None


def test_solutions_and_pendulums_pickle(solver: mbilqr.ILQR) -> None:
    sol = solver.solve(features(0.1, 0.0), np.zeros((50, 1)), time_independent=True)
    back = pickle.loads(pickle.dumps(sol))
    for name in ["X", "U", "K", "K_ti", "k_ti", "Quu_ti", "cost_history"]:
        np.testing.assert_array_equal(getattr(back, name), getattr(sol, name))
    assert (back.cost, back.iterations, back.converged) == (sol.cost, sol.iterations, sol.converged)
    assert back.mu == sol.mu
    p = pickle.loads(pickle.dumps(mbilqr.AnalyticPendulum(dt=0.03, damping=0.1)))
    assert (p.dt, p.damping) == (0.03, 0.1)


class Broken(Wrapped):
    def __init__(self, mode: str) -> None:
        super().__init__()
        self.mode = mode

    def rollout(self, x0: np.ndarray, u: np.ndarray) -> Any:
        if self.mode == "raise":
            raise RuntimeError("simulator exploded")
        if self.mode == "shape":
            return np.zeros((3, 3))
        if self.mode == "nan":
            return np.full((len(u) + 1, 3), np.nan)
        return super().rollout(x0, u)

    def linearize(self, x: np.ndarray, u: np.ndarray) -> Any:
        if self.mode == "tuple":
            return np.zeros((len(u), 3, 3))
        return super().linearize(x, u)


def test_dynamics_failures_are_dynamics_errors_with_the_cause() -> None:
    x0, u0 = features(0.0, 0.0), np.zeros((10, 1))
    with pytest.raises(errors.DynamicsError) as info:
        mbilqr.ILQR(Broken("raise"), Q, R, QF, GOAL).solve(x0, u0)
    assert isinstance(info.value.__cause__, RuntimeError)
    with pytest.raises(errors.DynamicsError) as info:
        mbilqr.ILQR(Broken("shape"), Q, R, QF, GOAL).solve(x0, u0)
    assert isinstance(info.value.__cause__, errors.ShapeError)
    with pytest.raises(errors.DynamicsError):
        mbilqr.ILQR(Broken("tuple"), Q, R, QF, GOAL).solve(x0, u0)
    with pytest.raises(errors.NonFiniteError):
        mbilqr.ILQR(Broken("nan"), Q, R, QF, GOAL).solve(x0, u0)
    with pytest.raises(errors.InvalidArgumentError):
        mbilqr.ILQR(object(), Q, R, QF, GOAL)  # type: ignore[arg-type]


def test_bad_problem_data_are_typed_errors(solver: mbilqr.ILQR) -> None:
    p = mbilqr.AnalyticPendulum()
    with pytest.raises(mbilqr.ShapeError):
        solver.solve([0.0, 1.0], np.zeros((5, 1)))
    with pytest.raises(mbilqr.ShapeError):
        solver.solve(features(0, 0), np.zeros((5, 2)))
    with pytest.raises(mbilqr.ShapeError):
        solver.solve(features(0, 0), np.zeros((0, 1)))
    with pytest.raises(mbilqr.NonFiniteError):
        solver.solve([np.nan, 1.0, 0.0], np.zeros((5, 1)))
    with pytest.raises(mbilqr.NonFiniteError):
        solver.solve(features(0, 0), np.full((5, 1), np.inf))
    with pytest.raises(mbilqr.ShapeError):
        mbilqr.ILQR(p, np.eye(2), R, np.eye(2), [0.0, 1.0])
    with pytest.raises(errors.NotPositiveDefiniteError):
        mbilqr.ILQR(p, Q, [[0.0]], QF, GOAL)
    with pytest.raises(errors.InvalidArgumentError):
        mbilqr.ILQR(p, Q, R, QF, GOAL, lower=[1.0], upper=[-1.0])
    with pytest.raises(errors.InvalidArgumentError):
        mbilqr.ILQR(p, Q, R, QF, GOAL, alphas=[2.0])
    with pytest.raises(errors.InvalidArgumentError):
        mbilqr.ILQR(p, Q, R, QF, GOAL, forward="sideways")  # type: ignore[arg-type]
    with pytest.raises(errors.InvalidArgumentError):
        mbilqr.AnalyticPendulum(dt=-1.0)


def test_without_final_gains_k_iterations_linearize_k_times() -> None:
    class Counting(Wrapped):
        def __init__(self) -> None:
            super().__init__()
            self.linearizations = 0

        def linearize(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            self.linearizations += 1
            return super().linearize(x, u)

    x0, u0 = features(0.4, 0.5), np.zeros((40, 1))
    for k in (1, 3):
        full, short = Counting(), Counting()
        opts: dict[str, Any] = {"max_iter": k, "tol": 0.0, "grad_tol": 0.0}
        a = mbilqr.ILQR(full, Q, R, QF, GOAL, **opts).solve(x0, u0)
        b = mbilqr.ILQR(short, Q, R, QF, GOAL, **opts).solve(x0, u0, final_gains=False)
        assert (full.linearizations, short.linearizations) == (k + 1, k)
        np.testing.assert_array_equal(a.U, b.U)
        assert a.iterations == b.iterations == k


def test_a_solves_mu_init_equals_the_solvers_option(pendulum: mbilqr.AnalyticPendulum) -> None:
    x0, u0 = features(2.5, 0.5), np.zeros((40, 1))
    for mu in (0.0, 0.01, np.float32(3.0)):
        a = mbilqr.ILQR(pendulum, Q, R, QF, GOAL, max_iter=3, mu_init=float(mu)).solve(x0, u0)
        b = mbilqr.ILQR(pendulum, Q, R, QF, GOAL, max_iter=3).solve(x0, u0, mu_init=mu)
        np.testing.assert_array_equal(a.U, b.U)
        np.testing.assert_array_equal(a.K, b.K)
        assert a.mu == b.mu and np.isfinite(b.mu) and b.mu >= 0


def test_bad_solve_options_are_invalid_arguments(solver: mbilqr.ILQR) -> None:
    x0, u0 = features(0.0, 0.0), np.zeros((5, 1))
    with pytest.raises(errors.InvalidArgumentError, match="final_gains"):
        solver.solve(x0, u0, time_independent=True, final_gains=False)
    for mu in (-1.0, np.nan, np.inf):
        with pytest.raises(errors.InvalidArgumentError, match="mu_init"):
            solver.solve(x0, u0, mu_init=mu)
    with pytest.raises(TypeError, match="real number"):
        solver.solve(x0, u0, mu_init="1")  # type: ignore[arg-type]
