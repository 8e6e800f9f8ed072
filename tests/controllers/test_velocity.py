"""The velocity estimate from the measured angles against the derivative of a known smooth
path: second order after two calls within reach, first order after one, the measured
velocities at the first call and after a gap; wrapped angles; the adapter hands the law the
estimate, not the noisy measurement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mbilqr import systems
from mbilqr.controllers import DoublePendulumController
from mbilqr.controllers.velocity import PositionDifference
from mbilqr.errors import InvalidArgumentError
from tests.controllers.test_double_pendulum import Linear, W, _features

H = 0.002


def _path(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Angles, velocities and third derivatives of ``q = (sin 3t + 2t, cos 2t - t)``."""
    q = np.array([math.sin(3 * t) + 2 * t, math.cos(2 * t) - t])
    qd = np.array([3 * math.cos(3 * t) + 2, -2 * math.sin(2 * t) - 1])
    jerk = np.array([-27 * math.cos(3 * t), 8 * math.sin(2 * t)])
    return q, qd, jerk


def test_the_estimate_is_the_paths_derivative_and_ignores_the_measured_velocity() -> None:
    estimate = PositionDifference()
    rng = np.random.default_rng(1)
    for n in range(50):
        t = 0.3 + n * H
        q, qd, jerk = _path(t)
        noisy = qd + rng.normal(0, 0.5, 2)
        got = estimate.states(np.concatenate((q, noisy))[None], t)[0]
        np.testing.assert_array_equal(got[:2], q)
        if n == 0:
            np.testing.assert_array_equal(got[2:], noisy)  # nothing before: the measured
        elif n == 1:
            # first order: off by h q''/2 (|q''| <= 9 + 4)
            assert np.abs(got[2:] - qd).max() <= H * 13 / 2
        else:
            # second order: off by h^2 q'''/3 to leading order
            assert np.abs(got[2:] - qd).max() <= 1.1 * H * H * np.abs(jerk).max() / 3 + 1e-9


def test_a_gap_or_a_missing_clock_falls_back_to_the_measured_velocities() -> None:
    estimate = PositionDifference(max_gap=0.005)
    for t in (0.0, H):
        q, qd, _ = _path(t)
        estimate.states(np.concatenate((q, qd))[None], t)
    q, qd, _ = _path(0.2)  # the controller was not called for 0.2 s (a reset)
    measured = np.concatenate((q, qd + 1.0))[None]
    np.testing.assert_array_equal(estimate.states(measured, 0.2), measured)
    q2, qd2, _ = _path(0.2 + H)
    got = estimate.states(np.concatenate((q2, qd2 + 1.0))[None], 0.2 + H)[0]
    assert np.abs(got[2:] - qd2).max() <= H * 13 / 2  # first order again
    np.testing.assert_array_equal(estimate.states(measured, None), measured)
    with pytest.raises(InvalidArgumentError):
        PositionDifference(max_gap=0.0)


def test_wrapped_angles_give_the_same_estimate() -> None:
    plain, wrapped = PositionDifference(), PositionDifference()
    for n in range(6):
        t = 1.5 + n * H
        q, qd, _ = _path(t)
        a = plain.states(np.concatenate((q, qd))[None], t)
        b = wrapped.states(np.concatenate((np.angle(np.exp(1j * q)), qd))[None], t)
        np.testing.assert_allclose(a[0, 2:], b[0, 2:], rtol=1e-9, atol=1e-9)


def test_the_adapter_hands_the_law_the_estimate() -> None:
    """``velocity="differenced"``: the torque is the law on the features of the estimate,
    whatever the measured velocities; the lockstep path gives each run the same."""
    system = systems.BUILTIN["realaigym-pendubot"]()
    single = DoublePendulumController(Linear(W), system, velocity="differenced")
    batch = DoublePendulumController(Linear(W), system, velocity="differenced")
    oracle = PositionDifference()
    batch.start(2)
    rng = np.random.default_rng(2)
    for n in range(8):
        t = n * H
        q, qd, _ = _path(t)
        x = np.concatenate((q, qd + rng.normal(0, 0.5, 2)))
        clean = oracle.states(x[None], t)[0]
        u = single.get_control_output(x, t)
        assert u[0] == pytest.approx(float(_features(clean) @ W), rel=1e-12)
        np.testing.assert_allclose(batch.act(np.stack((x, x)), t)[:, 0], u[0], rtol=1e-12)
    with pytest.raises(InvalidArgumentError):
        DoublePendulumController(Linear(W), system, velocity="filtered")
