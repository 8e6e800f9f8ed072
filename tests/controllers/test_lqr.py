"""LQR at the goal against scipy's DARE, and the basin and upright switches against their two
controllers."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

import mbilqr
from mbilqr.controllers import BasinSwitch, GoalLqr, UprightSwitch, goal_linearization, swing_up
from mbilqr.errors import InvalidArgumentError


@pytest.mark.parametrize("name", ["pendulum", "cartpole", "acrobot"])
def test_the_goal_gain_is_scipys(name: str) -> None:
    system = mbilqr.systems.BUILTIN[name]()
    A, B, P, K = goal_linearization(system)
    expected = scipy.linalg.solve_discrete_are(A, B, system.Q, system.R)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(P, expected, rtol=1e-7, atol=1e-9 * scale)
    gain = np.linalg.solve(system.R + B.T @ expected @ B, B.T @ expected @ A)
    np.testing.assert_allclose(K, gain, rtol=1e-7, atol=1e-9 * np.abs(gain).max())


def test_the_law_is_the_clipped_linear_feedback() -> None:
    system = mbilqr.systems.cartpole()
    lqr = GoalLqr(system)
    X = system.goal + np.random.default_rng(0).normal(0, 0.3, (50, system.state_dim))
    dx = X - system.goal
    # the products summed exactly (math.fsum), then clipped
    exact = [[-math.fsum(dx[b] * k) for k in lqr.K] for b in range(len(X))]
    expected = np.clip(np.array(exact), system.lower, system.upper)
    np.testing.assert_allclose(lqr.batch(X), expected, rtol=1e-14, atol=1e-15)
    # a single step is its batch's row, bit for bit, at any batch size
    for b in (3, 0, 49):
        np.testing.assert_array_equal(lqr(X[b]), lqr.batch(X)[b])
        np.testing.assert_array_equal(lqr.batch(X[b : b + 2])[0], lqr.batch(X)[b])
    np.testing.assert_allclose(lqr.value(X[3]), (X[3] - system.goal) @ lqr.P @ (X[3] - system.goal))


def test_the_switch_uses_lqr_inside_and_the_memory_outside(
    pendulum_memory: mbilqr.Memory,
) -> None:
    system, memory = mbilqr.systems.pendulum(), pendulum_memory
    lqr, outer = GoalLqr(system), memory.controller("C-TI")
    X = np.vstack([system.goal + np.array([0.01, 0.0, 0.05]), system.sample_starts(20, 1)])
    rho = float(lqr.value(X[0])) * 1.01
    switch = BasinSwitch(lqr, rho, outer)
    inside = lqr.value(X) <= rho
    assert inside[0] and not inside[1:].all()
    U = switch.batch(X)
    for i, x in enumerate(X):
        expected = lqr(x) if inside[i] else outer(x)
        np.testing.assert_array_equal(U[i], expected)
        np.testing.assert_array_equal(switch(x), expected)
    assert not switch.stateful
    single = BasinSwitch(lqr, rho, memory.controller("C-TI", single_use=True))
    assert single.stateful and single.fresh().outer is not single.outer


def test_the_upright_switch_catches_by_the_poles_angle_and_rate() -> None:
    system = mbilqr.systems.cartpole()
    lqr, outer = GoalLqr(system), swing_up(system)
    switch = UprightSwitch(lqr, outer, system, "pole", angle=0.5, rate=2.0)
    rng = np.random.default_rng(0)
    # poles near upright (pi) and elsewhere, wrapped either way, the cart anywhere
    th = np.concatenate((np.pi + rng.uniform(-0.8, 0.8, 30), rng.uniform(-np.pi, np.pi, 10)))
    th = th + 2 * np.pi * rng.integers(-1, 2, th.size)
    thd = rng.uniform(-3, 3, th.size)
    qpos = np.column_stack((rng.uniform(-2, 2, th.size), th))
    qvel = np.column_stack((rng.uniform(-3, 3, th.size), thd))
    X = system.to_features(qpos, qvel)
    off = (th - np.pi + np.pi) % (2 * np.pi) - np.pi
    inside = (np.abs(off) <= 0.5) & (np.abs(thd) <= 2.0)
    assert inside.any() and not inside.all()
    U = switch.batch(X)
    for i, x in enumerate(X):
        expected = lqr(x) if inside[i] else outer(x)
        np.testing.assert_array_equal(U[i], expected)
        np.testing.assert_array_equal(switch(x), expected)
    with pytest.raises(InvalidArgumentError):
        UprightSwitch(lqr, outer, system, "elbow", angle=0.5, rate=2.0)
    with pytest.raises(InvalidArgumentError):
        UprightSwitch(lqr, outer, system, "pole", angle=0.0, rate=2.0)
