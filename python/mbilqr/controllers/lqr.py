"""LQR at the goal: the DARE's gain on the goal linearization, and the switch that uses it
only inside a region where it is known to work.

The goal linearization is ``x_{k+1} - x_G ~ A (x_k - x_G) + B u_k`` (at ``u = 0``); the DARE
``P = Q + A'PA - A'PB (R + B'PB)^{-1} B'PA`` gives ``K = (R + B'PB)^{-1} B'PA`` and the law
``u = clip(-K (x - x_G))``. Its cost-to-go ``V(x) = (x - x_G)' P (x - x_G)`` measures how far
a state is from the goal; :class:`BasinSwitch` applies the LQR where ``V(x) <= rho`` and another
controller elsewhere (the region is found by simulation: :func:`mbilqr.evaluation.verify_basin`).
:class:`UprightSwitch` catches by the pole alone (Astrom & Furuta 2000): the LQR where one
hinge is within ``angle`` of its goal angle and turns slower than ``rate``, whatever the other
joints do, a region that is larger than the verified basin but not verified.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr._core import solve_dare
from mbilqr.checks import positive
from mbilqr.controllers.base import BaseController, BatchController, ControllerProtocol, rows_times
from mbilqr.errors import InvalidArgumentError
from mbilqr.systems import System

__all__ = ["BasinSwitch", "GoalLqr", "UprightSwitch", "goal_linearization"]

FloatArray = npt.NDArray[np.float64]


def goal_linearization(
    system: System, R: npt.ArrayLike | None = None
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(A, B, P, K)``: the one-step Jacobians of ``system`` at its goal with zero control,
    the stabilizing DARE solution for its ``Q`` and ``R`` (or the ``R`` given), and the LQR
    gain."""
    X = np.array([system.goal, system.goal])
    A, B = system.linearize(X, np.zeros((1, system.control_dim)))
    weight = system.R if R is None else np.atleast_2d(np.asarray(R, dtype=np.float64))
    P, K = solve_dare(A[0], B[0], system.Q, weight)
    return A[0], B[0], np.asarray(P), np.asarray(K)


class GoalLqr(BatchController):
    """``u = clip(-K (x - x_G), lower, upper)`` with the DARE gain at the goal, for the
    system's ``R`` or the ``R`` given (a larger one gives a gentler, less noise-sensitive
    law)."""

    def __init__(self, system: System, R: npt.ArrayLike | None = None) -> None:
        _, _, self.P, self.K = goal_linearization(system, R)
        self._gains_t = np.ascontiguousarray(self.K.T)  # K' for rows_times, laid out once
        self.goal = system.goal.copy()
        self.lower, self.upper = system.lower.copy(), system.upper.copy()

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, m) for states (B, n)."""
        dx = np.asarray(X, dtype=np.float64) - self.goal
        U: FloatArray = np.clip(-rows_times(dx, self._gains_t), self.lower, self.upper)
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
        if self.inside(state[None])[0]:
            return self.lqr(state)
        return np.asarray(self.outer(state), dtype=np.float64)

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, m) for independent states (B, n)."""
        states = np.ascontiguousarray(X, dtype=np.float64)
        U = np.asarray(self.outer.batch(states), dtype=np.float64).reshape(len(states), -1)
        inside = self.inside(states)
        U[inside] = self.lqr.batch(states[inside])
        return U

    def inside(self, X: FloatArray) -> npt.NDArray[np.bool_]:
        """Where the LQR applies: ``V(x) <= rho`` for states (B, n)."""
        inside: npt.NDArray[np.bool_] = self.lqr.value(X) <= self.rho
        return inside

    def reset(self) -> None:
        """Resets the outer controller."""
        self.outer.reset()

    def fresh(self) -> BasinSwitch:
        """The same switch over a fresh copy of the outer controller."""
        outer: Any = self.outer.fresh()
        return BasinSwitch(self.lqr, self.rho, outer)


class UprightSwitch(BasinSwitch):
    """``lqr(x)`` where hinge ``joint`` of ``system`` is within ``angle`` (rad) of its goal angle
    and turns slower than ``rate`` (rad/s), ``outer(x)`` elsewhere (module docs)."""

    def __init__(
        self,
        lqr: GoalLqr,
        outer: ControllerProtocol,
        system: System,
        joint: str,
        angle: float,
        rate: float,
    ) -> None:
        super().__init__(lqr, float("nan"), outer)
        self.system, self.joint = system, joint
        self.angle, self.rate = positive("angle", angle), positive("rate", rate)
        names = list(system.joint_names)
        if joint not in names:
            raise InvalidArgumentError(f"unknown joint {joint!r}; the joints are {names}")
        self._q = int(system.model.jnt_qposadr[names.index(joint)])
        self._v = int(system.model.jnt_dofadr[names.index(joint)])
        self._goal = float(system.features.from_features(system.goal)[0][self._q])

    def inside(self, X: FloatArray) -> npt.NDArray[np.bool_]:
        """Where the LQR applies: ``|wrap(q - q_G)| <= angle`` and ``|qdot| <= rate``."""
        qpos, qvel = self.system.features.from_features(X)
        off = np.angle(np.exp(1j * (qpos[:, self._q] - self._goal)))
        inside: npt.NDArray[np.bool_] = (np.abs(off) <= self.angle) & (
            np.abs(qvel[:, self._v]) <= self.rate
        )
        return inside

    def fresh(self) -> UprightSwitch:
        """The same switch over a fresh copy of the outer controller."""
        outer: Any = self.outer.fresh()
        return UprightSwitch(self.lqr, outer, self.system, self.joint, self.angle, self.rate)
