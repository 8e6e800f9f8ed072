"""Omitted (or None) options of the binding take the core's defaults, bit for bit the same as
passing those defaults explicitly."""

from __future__ import annotations

import numpy as np

import mbilqr
from mbilqr import _core

from .test_backward import random_lq


def test_backward_pass_defaults_are_mu_zero_and_clamped_only() -> None:
    d = random_lq(np.random.default_rng(7), 4, 3, 2)
    args = [d[k] for k in ("A", "B", "lx", "lu", "lxx", "luu", "lux", "Vx", "Vxx", "U")]
    bounds = (-0.3 * np.ones(2), 0.3 * np.ones(2))
    explicit = mbilqr.backward_pass(*args, *bounds, mu=0.0, unclamped=False)
    for omitted in (
        mbilqr.backward_pass(*args, *bounds),
        mbilqr.backward_pass(*args, *bounds, mu=None, unclamped=None),
    ):
        assert len(omitted) == len(explicit) == 3
        for a, b in zip(omitted, explicit, strict=True):
            np.testing.assert_array_equal(a, b)
    assert len(mbilqr.backward_pass(*args, *bounds, mu=None, unclamped=True)) == 5


def test_box_qp_starts_from_zeros_by_default() -> None:
    hess, g = np.array([[2.0, 0.5], [0.5, 1.0]]), np.array([-1.0, 3.0])
    lower, upper = -np.ones(2), np.ones(2)
    x, free = mbilqr.box_qp(hess, g, lower, upper)
    x_zeros, free_zeros = mbilqr.box_qp(hess, g, lower, upper, np.zeros(2))
    np.testing.assert_array_equal(x, x_zeros)
    assert free == free_zeros


class Integrator:
    """x' = x + u, with no bounds of its own."""

    def rollout(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.vstack([x0, x0 + np.cumsum(u, axis=0)])

    def linearize(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = len(u)
        return np.ones((h, 1, 1)), np.ones((h, 1, 1))


def test_ilqr_is_unbounded_with_u_goal_zero_by_default() -> None:
    eye = np.eye(1)
    default = _core.ILQR(Integrator(), eye, eye, eye, np.zeros(1))
    explicit = _core.ILQR(
        Integrator(), eye, eye, eye, np.zeros(1), lower=[-np.inf], upper=[np.inf], u_goal=[0.0]
    )
    assert default.lower.tolist() == [-np.inf] and default.upper.tolist() == [np.inf]
    a, b = (s.solve(np.ones(1), np.zeros((3, 1))) for s in (default, explicit))
    np.testing.assert_array_equal(a.U, b.U)
    assert a.cost == b.cost
    # An AnalyticPendulum brings its own torque bounds.
    pendulum = _core.ILQR(
        _core.AnalyticPendulum(), np.eye(3), 0.1 * eye, np.eye(3), np.array([0.0, -1.0, 0.0])
    )
    assert pendulum.lower.tolist() == [-0.4] and pendulum.upper.tolist() == [0.4]
