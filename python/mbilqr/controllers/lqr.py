"""LQR at the goal: the DARE's gain on the goal linearization, and the switch that uses it
only inside a region where it is known to work.

The goal linearization is ``x_{k+1} - x_G ~ A (x_k - x_G) + B u_k`` (at ``u = 0``); the DARE
``P = Q + A'PA - A'PB (R + B'PB)^{-1} B'PA`` gives ``K = (R + B'PB)^{-1} B'PA`` and the law
``u = clip(-K (x - x_G))``. Its cost-to-go ``V(x) = (x - x_G)' P (x - x_G)`` measures how far
a state is from the goal; :class:`BasinSwitch` applies the LQR where ``V(x) <= rho`` and another
controller elsewhere (the region is found by simulation: :func:`mbilqr.evaluation.verify_basin`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr._core import solve_dare
from mbilqr.controllers.base import BaseController, BatchController, ControllerProtocol
from mbilqr.systems import System

__all__ = ["BasinSwitch", "GoalLqr", "goal_linearization"]

FloatArray = npt.NDArray[np.float64]


def goal_linearization(system: System) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(A, B, P, K)``: the one-step Jacobians of ``system`` at its goal with zero control,
    the stabilizing DARE solution for its ``Q`` and ``R``, and the LQR gain."""
    X = np.array([system.goal, system.goal])
    A, B = system.linearize(X, np.zeros((1, system.control_dim)))
    P, K = solve_dare(A[0], B[0], system.Q, system.R)
    return A[0], B[0], np.asarray(P), np.asarray(K)


class GoalLqr(BatchController):
    """``u = clip(-K (x - x_G), lower, upper)`` with the DARE gain at the goal."""

    def __init__(self, system: System) -> None:
        _, _, self.P, self.K = goal_linearization(system)
        self.goal = system.goal.copy()
        self.lower, self.upper = system.lower.copy(), system.upper.copy()

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, m) for states (B, n)."""
        dx = np.asarray(X, dtype=np.float64) - self.goal
        U: FloatArray = np.clip(-dx @ self.K.T, self.lower, self.upper)
        return U

    def value(self, X: npt.ArrayLike) -> FloatArray:
        """``V(x) = (x - x_G)' P (x - x_G)`` of states (..., n)."""
        dx = np.asarray(X, dtype=np.float64) - self.goal
        V: FloatArray = np.einsum("...i,ij,...j->...", dx, self.P, dx)
        return V


class BasinSwitch(BaseController):
    """``lqr(x)`` where ``lqr.value(x) <= rho``, ``outer(x)`` elsewhere.

    Stateful exactly when ``outer`` is; :meth:`fresh` copies ``outer`` with its own
    :meth:`~mbilqr.controllers.ControllerProtocol.fresh`.
    """

    def __init__(self, lqr: GoalLqr, rho: float, outer: ControllerProtocol) -> None:
        self.lqr, self.rho, self.outer = lqr, float(rho), outer

    @property
    def stateful(self) -> bool:  # type: ignore[override]
        """Whether the outer controller is."""
        return bool(self.outer.stateful)

    def __call__(self, x: npt.ArrayLike, /) -> FloatArray:
        """The control for one state (n,)."""
        state = np.asarray(x, dtype=np.float64)
        if self.lqr.value(state) <= self.rho:
            return self.lqr(state)
        return np.asarray(self.outer(state), dtype=np.float64)

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, m) for independent states (B, n)."""
        states = np.ascontiguousarray(X, dtype=np.float64)
        U = np.asarray(self.outer.batch(states), dtype=np.float64).reshape(len(states), -1)
        inside = self.lqr.value(states) <= self.rho
        U[inside] = self.lqr.batch(states[inside])
        return U

    def reset(self) -> None:
        """Resets the outer controller."""
        self.outer.reset()

    def fresh(self) -> BasinSwitch:
        """The same switch over a fresh copy of the outer controller."""
        outer: Any = self.outer.fresh()
        return BasinSwitch(self.lqr, self.rho, outer)
