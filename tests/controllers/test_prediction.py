"""The delay prediction against RK4 of the manipulator equations written out in NumPy: the
measured state carried forward over the last outputs, each held for its call interval; the
history starts again after a gap, a clock that goes back or none; the adapter hands the law
the prediction only below its level of the switch's cost-to-go, on both of its paths."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mbilqr import systems
from mbilqr.controllers import DoublePendulumController, GoalLqr
from mbilqr.controllers.double_pendulum import AngleBasinSwitch
from mbilqr.controllers.prediction import DelayPrediction
from mbilqr.errors import InvalidArgumentError
from mbilqr.systems import realaigym as rg
from tests.controllers.test_double_pendulum import Linear, W
from tests.systems.test_realaigym import _acceleration


def _rk4(robot: str, x: np.ndarray, torques: np.ndarray, dt: float) -> np.ndarray:
    """One classical RK4 step of the nominal plant in NumPy, the torques (2,) held."""

    def f(s: np.ndarray) -> np.ndarray:
        return np.concatenate((s[2:], _acceleration(rg.NOMINAL, robot, s, torques)))

    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    return np.asarray(x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4))


def _oracle(robot: str, y: np.ndarray, outputs: list[np.ndarray], times: list[float]) -> np.ndarray:
    """``y`` carried over each output in turn, output j held from ``times[j]`` to
    ``times[j + 1]``."""
    x = y.copy()
    for u, t0, t1 in zip(outputs, times[:-1], times[1:], strict=True):
        x = _rk4(robot, x, u, t1 - t0)
    return x


@pytest.mark.parametrize("robot", rg.ROBOTS)
def test_the_prediction_replays_the_last_outputs_on_the_plant(robot: str) -> None:
    """Three runs in lockstep; calls 2-3 ms apart; the last 3 outputs (fewer at the start)."""
    rng = np.random.default_rng(7)
    prediction = DelayPrediction(robot, 3)
    prediction.start(3)
    times = np.cumsum([0.0, 0.002, 0.003, 0.002, 0.002, 0.0025, 0.002])
    outputs: list[np.ndarray] = []
    for n, t in enumerate(times):
        y = np.column_stack((rng.uniform(-3, 3, (3, 2)), rng.uniform(-4, 4, (3, 2))))
        got = prediction.states(y, float(t))
        first = max(0, n - 3)
        for b in range(3):
            expected = _oracle(
                robot, y[b], [u[b] for u in outputs[first:n]], [*times[first:n].tolist(), t]
            )
            np.testing.assert_allclose(got[b], expected, rtol=1e-12, atol=1e-12)
        u = rng.uniform(-6, 6, (3, 2))
        prediction.record(u)
        outputs.append(u)
    assert n >= 3 and first >= 1


def test_a_gap_a_clock_that_goes_back_or_none_start_the_history_again() -> None:
    prediction = DelayPrediction("pendubot", 4)
    y = np.array([[3.0, 0.1, 0.5, -0.5]])
    u = np.array([[2.0, 0.0]])
    for t in (0.0, 0.002):
        prediction.states(y, t)
        prediction.record(u)
    assert not np.array_equal(prediction.states(y, 0.004), y)
    prediction.record(u)
    np.testing.assert_array_equal(prediction.states(y, 0.2), y)  # a reset's gap
    prediction.record(u)
    step = _rk4("pendubot", y[0], u[0], 0.002)
    np.testing.assert_allclose(prediction.states(y, 0.202)[0], step, rtol=1e-12, atol=1e-12)
    prediction.record(u)
    np.testing.assert_array_equal(prediction.states(y, 0.1), y)  # the clock went back
    prediction.record(u)
    np.testing.assert_array_equal(prediction.states(y, None), y)
    prediction.record(u)  # not recorded: no clock
    np.testing.assert_array_equal(prediction.states(y, 0.102), y)
    for bad in (0, -1, 2.5, True):
        with pytest.raises(InvalidArgumentError):
            DelayPrediction("pendubot", bad)  # type: ignore[arg-type]


def test_the_adapter_predicts_only_below_its_level_on_both_paths() -> None:
    """``predict = 2, predict_below = L``: the torque is the law on the features of the
    prediction over the adapter's own last two outputs where the switch's V of the measured
    state is at most L, on the measured features elsewhere; the lockstep path gives each run
    the same."""
    system = systems.BUILTIN["realaigym-pendubot"]()

    def make() -> DoublePendulumController:
        switch = AngleBasinSwitch(GoalLqr(system), 20.0, Linear(W))
        return DoublePendulumController(switch, system, predict=2, predict_below=60.0)

    single, batch, law = make(), make(), make().law
    assert isinstance(law, AngleBasinSwitch)
    batch.start(2)
    rng = np.random.default_rng(5)
    outputs: list[np.ndarray] = []
    times: list[float] = []
    near_seen = far_seen = 0
    for n in range(30):
        t = 0.002 * n
        angles = [math.pi + rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)]
        x = np.array([*angles, *rng.uniform(-2, 2, 2)])
        features = DoublePendulumController.features(x[None])
        near = bool(law.values(features)[0] <= 60.0)
        near_seen, far_seen = near_seen + near, far_seen + (not near)
        first = max(0, n - 2)
        seen = _oracle("pendubot", x, outputs[first:n], [*times[first:n], t]) if near else x
        expected = float(law.batch(DoublePendulumController.features(seen[None]))[0, 0])
        u = single.get_control_output(x, t)
        assert u[0] == pytest.approx(expected, rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(batch.act(np.stack((x, x)), t)[:, 0], u[0], rtol=1e-12)
        outputs.append(u)
        times.append(t)
    assert near_seen >= 5 and far_seen >= 5
    with pytest.raises(InvalidArgumentError):  # the level is the goal switch's
        DoublePendulumController(Linear(W), system, predict=2, predict_below=10.0)
    with pytest.raises(InvalidArgumentError):
        DoublePendulumController(Linear(W), system, predict=-1)
