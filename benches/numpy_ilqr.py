"""A plain NumPy iLQR with one MuJoCo call per step: the reference of benches/ilqr_mujoco.py.

It is the algorithm of ``mbilqr.ILQR`` (crates/mbilqr-core/src/ilqr.rs) for one control,
written the way a Python implementation of the paper would be:

- the cost ``J = sum_k (x_k - x_G)'Q(x_k - x_G) + u_k'R u_k + (x_H - x_G)'Qf(x_H - x_G)``;
- linearization by ``mujoco.mjd_transitionFD`` (forward differences, eps 1e-6) at every step,
  mapped to the features ``[sin th, cos th, thdot]`` by the chain rule;
- the backward pass ``Q_x = l_x + A'V_x``, ``Q_u = l_u + B'V_x``, ``Q_xx = l_xx + A'V_xx A``,
  ``Q_uu = l_uu + B'V_xx B``, ``Q_ux = B'V_xx A``; the box-QP of one control is the Newton step
  ``k = -Q_u / (Q_uu + mu)`` clipped to ``[lower - u, upper - u]``, with ``K = 0`` when it is
  clipped and ``K = -Q_ux / (Q_uu + mu)`` otherwise; ``V_x = Q_x + K'Q_uu k + K'Q_u + Q_ux'k``,
  ``V_xx = Q_xx + K'Q_uu K + K'Q_ux + Q_ux'K``;
- the line search over ``alpha = 10^(-0.3 i)``, i = 0..10: controls of the update law
  ``u_k = clip(u_k + alpha k_k + K_k dx_k)`` propagated through ``dx_{k+1} = A dx + B du``, then
  replayed open-loop with ``mj_step``; a step is accepted when it lowers the cost;
- Tassa's regularization schedule (mu_init 1, factor 1.6, mu_min 1e-6, mu_max 1e10) and the
  stopping tests ``improvement < tol |J|`` and ``mean_k |k_k| / (|u_k| + 1) < grad_tol``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


class MujocoPendulum:
    """A one-hinge MuJoCo model in features ``[sin th, cos th, thdot]``, stepped call by call."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.lower = float(model.actuator_ctrlrange[0, 0])
        self.upper = float(model.actuator_ctrlrange[0, 1])

    def _set(self, x: FloatArray, u: float) -> None:
        """Loads the state of features x and the control u into the MjData."""
        self.data.qpos[0] = np.arctan2(x[0], x[1])
        self.data.qvel[0] = x[2]
        self.data.ctrl[0] = u

    def rollout(self, x0: FloatArray, U: FloatArray) -> FloatArray:
        """X (H+1, 3) of x0 under U (H,), one ``mj_step`` per control."""
        X = np.empty((U.size + 1, 3))
        X[0] = x0
        self._set(x0, 0.0)
        for k, u in enumerate(U):
            self.data.ctrl[0] = u
            mujoco.mj_step(self.model, self.data)
            th = self.data.qpos[0]
            X[k + 1] = np.sin(th), np.cos(th), self.data.qvel[0]
        return X

    def linearize(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        """A (H, 3, 3), B (H, 3) by ``mjd_transitionFD`` per step and the chain rule."""
        H = U.size
        A, B = np.empty((H, 3, 3)), np.empty((H, 3))
        a_mj, b_mj = np.zeros((2, 2)), np.zeros((2, 1))
        for k in range(H):
            s, c = X[k, 0], X[k, 1]
            self._set(X[k], U[k])
            mujoco.mjd_transitionFD(self.model, self.data, 1e-6, False, a_mj, b_mj, None, None)
            th_next = np.arctan2(X[k + 1, 0], X[k + 1, 1])
            T = np.array([[np.cos(th_next), 0.0], [-np.sin(th_next), 0.0], [0.0, 1.0]])
            r2 = s * s + c * c
            P = np.array([[c / r2, -s / r2, 0.0], [0.0, 0.0, 1.0]])
            A[k] = T @ a_mj @ P
            B[k] = (T @ b_mj)[:, 0]
        return A, B


@dataclass
class Result:
    """The outcome of :func:`solve` (the fields of ``mbilqr.Solution`` that are compared)."""

    X: FloatArray
    U: FloatArray
    cost: float
    iterations: int
    converged: bool
    terminal_distance: float
    cost_history: list[float] = field(default_factory=list)


@dataclass
class Problem:
    """The quadratic cost and the solver options of ``mbilqr.ILQR``'s defaults."""

    Q: FloatArray
    R: float
    Qf: FloatArray
    goal: FloatArray
    max_iter: int = 100
    tol: float = 1e-9
    grad_tol: float = 1e-6
    mu_min: float = 1e-6
    mu_max: float = 1e10
    mu_factor: float = 1.6
    alphas: FloatArray = field(default_factory=lambda: np.power(10.0, -0.3 * np.arange(11.0)))

    def cost(self, X: FloatArray, U: FloatArray) -> float:
        """J of a trajectory X (H+1, 3) under U (H,)."""
        dx = X - self.goal
        running = np.einsum("ki,ij,kj->", dx[:-1], self.Q, dx[:-1]) + self.R * float(U @ U)
        return float(running + dx[-1] @ self.Qf @ dx[-1])


def backward(
    p: Problem,
    X: FloatArray,
    U: FloatArray,
    A: FloatArray,
    B: FloatArray,
    mu: float,
    lower: float,
    upper: float,
) -> tuple[FloatArray, FloatArray] | None:
    """Feed-forward k (H,) and gains K (H, 3), or None when some ``Q_uu + mu <= 0``."""
    H = U.size
    kff, K = np.empty(H), np.empty((H, 3))
    Vx = 2.0 * p.Qf @ (X[-1] - p.goal)
    Vxx = 2.0 * p.Qf
    for k in range(H - 1, -1, -1):
        a, b = A[k], B[k]
        Qx = 2.0 * p.Q @ (X[k] - p.goal) + a.T @ Vx
        Qu = 2.0 * p.R * U[k] + b @ Vx
        Vxx_a = Vxx @ a
        Qxx = 2.0 * p.Q + a.T @ Vxx_a
        Quu = 2.0 * p.R + b @ Vxx @ b
        Qux = b @ Vxx_a
        reg = Quu + mu
        if reg <= 0.0:
            return None
        newton = -Qu / reg
        step = min(max(newton, lower - U[k]), upper - U[k])
        gain = np.zeros(3) if step != newton else -Qux / reg
        kff[k], K[k] = step, gain
        Vx = Qx + gain * Quu * step + gain * Qu + Qux * step
        Vxx = Qxx + Quu * np.outer(gain, gain) + np.outer(gain, Qux) + np.outer(Qux, gain)
    return kff, K


def line_controls(
    X: FloatArray,
    U: FloatArray,
    A: FloatArray,
    B: FloatArray,
    kff: FloatArray,
    K: FloatArray,
    alpha: float,
    lower: float,
    upper: float,
) -> FloatArray:
    """Controls of the update law along the linearized model (dx_0 = 0)."""
    dx = np.zeros(3)
    out = np.empty_like(U)
    for k in range(U.size):
        out[k] = min(max(U[k] + alpha * kff[k] + K[k] @ dx, lower), upper)
        dx = A[k] @ dx + B[k] * (out[k] - U[k])
    return out


def solve(p: Problem, dyn: MujocoPendulum, x0: FloatArray, U0: FloatArray) -> Result:
    """Runs the iLQR loop from x0 with initial controls U0 (H,), clipped to the bounds."""
    U = np.clip(U0, dyn.lower, dyn.upper)
    X = dyn.rollout(x0, U)
    J = p.cost(X, U)
    history, mu, dmu = [J], 1.0, 1.0
    converged, iterations = False, 0

    def increase() -> bool:
        nonlocal mu, dmu
        dmu = max(p.mu_factor, dmu * p.mu_factor)
        mu = max(p.mu_min, mu * dmu)
        return mu <= p.mu_max

    def decrease() -> None:
        nonlocal mu, dmu
        dmu = min(1.0 / p.mu_factor, dmu / p.mu_factor)
        mu = mu * dmu if mu * dmu >= p.mu_min else 0.0

    while iterations < p.max_iter and not converged:
        iterations += 1
        A, B = dyn.linearize(X, U)
        gains = backward(p, X, U, A, B, mu, dyn.lower, dyn.upper)
        while gains is None:
            if not increase():
                break
            gains = backward(p, X, U, A, B, mu, dyn.lower, dyn.upper)
        if gains is None:
            break
        kff, K = gains
        if np.mean(np.abs(kff) / (np.abs(U) + 1.0)) < p.grad_tol and mu < 1e-5:
            decrease()
            converged = True
            break
        for alpha in p.alphas:
            U_new = line_controls(X, U, A, B, kff, K, alpha, dyn.lower, dyn.upper)
            X_new = dyn.rollout(x0, U_new)
            J_new = p.cost(X_new, U_new) if np.all(np.isfinite(X_new)) else np.inf
            if J - J_new > 0.0:
                break
        else:
            if not increase():
                break
            continue
        decrease()
        improvement = J - J_new
        X, U, J = X_new, U_new, J_new
        history.append(J)
        converged = improvement < p.tol * abs(J)
    distance = float(np.linalg.norm(X[-1] - p.goal))
    return Result(X, U, J, iterations, converged, distance, history)
