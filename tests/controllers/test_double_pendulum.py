"""DoublePendulumController: the benchmark's interface over a feature-space law, checked against
the law applied by hand; the goal switch in wrapped angle coordinates against its formula; the
energy brake's energy against the work done on the benchmark's NumPy plant."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mbilqr import systems
from mbilqr.controllers import BatchController, DoublePendulumController, GoalLqr
from mbilqr.controllers.double_pendulum import AngleBasinSwitch, EnergyBrake, consulted
from mbilqr.errors import InvalidArgumentError, NonFiniteError, ShapeError
from mbilqr.systems import realaigym as rg


class Linear(BatchController):
    """``u = w'x`` on features, a law whose every output is known."""

    def __init__(self, w: np.ndarray) -> None:
        self.w = w

    def batch(self, X: np.ndarray, /) -> np.ndarray:
        return np.asarray(X) @ self.w[:, None]


def _features(x: np.ndarray) -> np.ndarray:
    return np.array([math.sin(x[0]), math.cos(x[0]), math.sin(x[1]), math.cos(x[1]), x[2], x[3]])


W = np.array([0.5, -1.0, 2.0, 0.3, -0.2, 0.1])


@pytest.mark.parametrize(("robot", "driven"), [("acrobot", 1), ("pendubot", 0)])
def test_the_torques_are_the_law_on_the_features_with_the_passive_joint_at_zero(
    robot: str, driven: int
) -> None:
    system = systems.BUILTIN[f"realaigym-{robot}"]()
    ctrl = DoublePendulumController(Linear(W), system)
    assert ctrl.robot == robot
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.uniform(-4, 4, 4)
        u = ctrl.get_control_output(x=x, t=0.3)
        assert u.shape == (2,)
        assert u[1 - driven] == 0.0
        assert u[driven] == pytest.approx(float(_features(x) @ W), rel=1e-14)
        np.testing.assert_array_equal(ctrl.get_control_output_(x, 0.3), u)


def test_the_filter_is_first_order_from_the_laws_first_output_and_forgotten_by_reset() -> None:
    """``u_0 = law(x_0)``, then ``u_n = u_{n-1} + a (law(x_n) - u_{n-1})``, by hand; a reset
    starts it again; the batch path is the same recursion run by run."""
    system = systems.BUILTIN["realaigym-acrobot"]()
    ctrl = DoublePendulumController(Linear(W), system, filter=0.25)
    xs = np.random.default_rng(2).uniform(-2, 2, (6, 4))
    wanted = np.array([_features(x) @ W for x in xs])
    expected = [float(wanted[0])]
    for w in wanted[1:]:
        expected.append(expected[-1] + 0.25 * (float(w) - expected[-1]))
    for x, last in zip(xs, expected, strict=True):
        assert ctrl.get_control_output(x, 0.0)[1] == pytest.approx(last, rel=1e-12)
    ctrl.reset_()
    assert ctrl.get_control_output(xs[3], 0.0)[1] == pytest.approx(wanted[3], rel=1e-12)
    batch = DoublePendulumController(Linear(W), system, filter=0.25)
    batch.start(2)
    rows = [batch.act(np.stack((x, -x)))[:, 1] for x in xs]
    np.testing.assert_allclose(np.array(rows)[:, 0], expected, rtol=1e-12)
    batch.start(6)
    np.testing.assert_allclose(batch.act(xs)[:, 1], wanted, rtol=1e-12)


def test_the_filter_acts_only_where_the_switchs_value_is_above_its_level() -> None:
    """``u_n = law(x_n)`` where ``V(x_n) <= filter_above``, ``u_{n-1} + a (law(x_n) - u_{n-1})``
    elsewhere, by hand along a sequence that goes in and out; the batch path is the same
    recursion run by run."""
    system = systems.BUILTIN["realaigym-pendubot"]()
    switch = AngleBasinSwitch(GoalLqr(system), 20.0, Linear(W))
    ctrl = DoublePendulumController(switch, system, filter=0.25, filter_above=60.0)
    rng = np.random.default_rng(4)
    xs = np.column_stack((math.pi + rng.uniform(-0.4, 0.4, 40), rng.uniform(-0.4, 0.4, 40)))
    xs = np.column_stack((xs, rng.uniform(-2, 2, (40, 2))))
    X = np.array([_features(x) for x in xs])
    V, wanted = switch.values(X), switch.batch(X)[:, 0]
    near = V <= 60.0
    assert near.sum() > 5 and (~near).sum() > 5
    last, expected = 0.0, []
    for i in range(40):
        start = near[i] or i == 0
        last = float(wanted[i]) if start else last + 0.25 * (float(wanted[i]) - last)
        expected.append(last)
        assert ctrl.get_control_output(xs[i])[0] == pytest.approx(last, rel=1e-12, abs=1e-12)
    batch = DoublePendulumController(switch, system, filter=0.25, filter_above=60.0)
    batch.start(2)
    rows = [batch.act(np.stack((x, x)))[:, 0] for x in xs]
    np.testing.assert_allclose(np.array(rows), np.tile(expected, (2, 1)).T, rtol=1e-12, atol=1e-12)


def test_the_goal_switch_measures_the_wrapped_angles() -> None:
    system = systems.BUILTIN["realaigym-pendubot"]()
    lqr = GoalLqr(system)
    switch = AngleBasinSwitch(lqr, 20.0, Linear(W))
    states = np.array(
        [[math.pi + 0.05, -0.03, 0.2, -0.1], [3 * math.pi - 0.05, 2 * math.pi, 0, 0], [0, 0, 0, 0]]
    )
    X = np.array([_features(x) for x in states])
    d = np.column_stack(
        (
            np.angle(np.exp(1j * (states[:, 0] - math.pi))),
            np.angle(np.exp(1j * states[:, 1])),
            states[:, 2:],
        )
    )
    T = np.zeros((6, 4))
    T[0, 0], T[2, 1], T[4, 2], T[5, 3] = -1, 1, 1, 1
    V = np.einsum("bi,ij,bj->b", d, T.T @ lqr.P @ T, d)
    assert switch.inside(X).tolist() == (V <= 20.0).tolist() == [True, True, False]
    # the feature form sees the hanging state as close: the reason for the angle form
    assert lqr.value(X[2:]) < 20.0
    np.testing.assert_array_equal(switch.batch(X)[:2], lqr.batch(X[:2]))
    np.testing.assert_array_equal(switch.batch(X)[2:], Linear(W).batch(X[2:]))
    for i in range(3):  # the single-state path is the batch's row
        np.testing.assert_allclose(switch(X[i]), switch.batch(X)[i], rtol=1e-14, atol=1e-14)


def test_the_blended_switch_ramps_from_the_outer_law_to_the_lqr() -> None:
    """With blend 0.5 and rho 20: the outer law above V = 20, the LQR below V = 10, and the
    weight (20 - V) / 10 between; so the torque is continuous where the switch takes over."""
    system = systems.BUILTIN["realaigym-pendubot"]()
    lqr = GoalLqr(system)
    plain = AngleBasinSwitch(lqr, 20.0, Linear(W))
    blended = AngleBasinSwitch(lqr, 20.0, Linear(W), blend=0.5)
    rng = np.random.default_rng(8)
    states = np.column_stack((math.pi + rng.uniform(-0.5, 0.5, 400), rng.uniform(-0.5, 0.5, 400)))
    X = np.array([_features(x) for x in np.column_stack((states, rng.uniform(-2, 2, (400, 2))))])
    V = blended.values(X)
    assert (V < 10).sum() > 5 and ((V > 10) & (V < 20)).sum() > 5 and (V > 20).sum() > 5
    U = blended.batch(X)
    outer, near = Linear(W).batch(X)[:, 0], lqr.batch(X)[:, 0]
    weight = np.clip((20.0 - V) / 10.0, 0.0, 1.0)
    np.testing.assert_allclose(
        U[:, 0], weight * near + (1 - weight) * outer, rtol=1e-12, atol=1e-12
    )
    np.testing.assert_array_equal(U[V <= 10], plain.batch(X[V <= 10]))
    for i in range(0, 400, 23):
        np.testing.assert_allclose(blended(X[i]), U[i], rtol=1e-12, atol=1e-12)
    with pytest.raises(InvalidArgumentError):
        AngleBasinSwitch(lqr, 20.0, Linear(W), blend=1.5)


class Spy(Linear):
    """:class:`Linear` that records the rows it is asked for."""

    def __init__(self, w: np.ndarray) -> None:
        super().__init__(w)
        self.seen: list[np.ndarray] = []

    def batch(self, X: np.ndarray, /) -> np.ndarray:
        self.seen.append(np.array(X))
        return super().batch(X)


def test_the_law_asks_the_memory_only_where_it_takes_part() -> None:
    """Around a spy, the blended switch over the brake asks the spy exactly for the rows
    with ``V > blend rho`` (by the formula's own values) and energy at most the brake's
    level, which is what :func:`consulted` says; the controls are those of the same chain
    around the plain law, row by row."""
    system = systems.BUILTIN["realaigym-pendubot"]()
    lqr = GoalLqr(system)
    spy = Spy(W)
    switch = AngleBasinSwitch(lqr, 20.0, EnergyBrake(spy, 0, 1.0, 2.0, (-6, 6)), blend=0.5)
    rng = np.random.default_rng(9)
    states = np.column_stack(
        (
            math.pi + rng.uniform(-0.3, 0.3, 600),
            rng.uniform(-0.3, 0.3, 600),
            rng.uniform(-3, 3, (600, 2)),
        )
    )
    X = np.array([_features(x) for x in states])
    U = switch.batch(X)
    V, E = switch.values(X), switch.outer.energy(X)
    expected = (V > 10.0) & (E <= switch.outer._limit)
    assert (
        20 < expected.sum() < 580 and (V <= 10).sum() > 20 and (E > switch.outer._limit).sum() > 20
    )
    assert len(spy.seen) == 1
    np.testing.assert_array_equal(spy.seen[0], X[expected])
    np.testing.assert_array_equal(consulted(switch, X), expected)
    for i in range(0, 600, 29):
        np.testing.assert_allclose(switch(X[i]), U[i], rtol=1e-12, atol=1e-12)


def test_the_interface_refuses_what_it_cannot_serve(tmp_path: Path) -> None:
    system = systems.BUILTIN["realaigym-acrobot"]()
    ctrl = DoublePendulumController(Linear(W), system, settings={"variant": "C-TI-FF"})
    ctrl.set_goal([3 * math.pi, 0, 0, 0])
    ctrl.set_start([0, 0, 0, 0])
    ctrl.set_parameters(1, 2, three=3)
    with pytest.raises(InvalidArgumentError):
        ctrl.set_goal([0, 0, 0, 0])
    with pytest.raises(ShapeError):
        ctrl.get_control_output([0.0, 0.0, 0.0])
    with pytest.raises(NonFiniteError):
        ctrl.get_control_output([math.nan, 0, 0, 0])
    nan_law = Linear(W)
    nan_law.batch = lambda X: np.full((len(X), 1), math.nan)  # type: ignore[method-assign]
    with pytest.raises(NonFiniteError):
        DoublePendulumController(nan_law, system).get_control_output([1.0, 0, 0, 0])
    with pytest.raises(InvalidArgumentError):
        DoublePendulumController(Linear(W), systems.pendulum())
    with pytest.raises(InvalidArgumentError):
        DoublePendulumController(Linear(W), system, filter=1.5)
    ctrl.save_(tmp_path / "run")
    record = json.loads((tmp_path / "run" / "mbilqr_controller.json").read_text())
    assert record == {
        "robot": "acrobot",
        "variant": "C-TI-FF",
        "filter": 1.0,
        "filter_above": None,
        "velocity": "measured",
        "predict": 0,
        "predict_below": None,
    }
    with pytest.raises(InvalidArgumentError):  # the level is the goal switch's
        DoublePendulumController(Linear(W), system, filter=0.5, filter_above=10.0)


def _brake(robot: str, level: float = 1.0, gain: float = 2.0) -> tuple[EnergyBrake, int]:
    """An energy brake around :class:`Linear` and its driven joint."""
    driven = 1 if robot == "acrobot" else 0
    return EnergyBrake(Linear(W), driven, level, gain, (-6.0, 6.0)), driven


@pytest.mark.parametrize("robot", ["acrobot", "pendubot"])
def test_the_brakes_energy_is_the_plants(robot: str) -> None:
    """Along the benchmark's NumPy plant (RK4 at 0.2 ms), E changes by the work of the
    driven torque alone, ``E(t + dt) - E(t) = tau (qd_d(t) + qd_d(t + dt)) dt / 2`` to the
    trapezoid's error; without torque it is conserved."""
    brake, driven = _brake(robot)
    plant = rg.Plant(robot, batch=1)
    rng = np.random.default_rng(5)
    x = np.array([[0.4, -2.0, 3.0, -5.0]])
    dt = 0.0002
    for tau_scale in (0.0, 4.0):
        worst = 0.0
        for _ in range(2000):
            tau = np.full((1, 2), tau_scale * rng.uniform(-1, 1))
            nxt = plant.step(x, tau, dt=dt)
            gained = np.diff(brake.energy(np.stack((_features(x[0]), _features(nxt[0])))))[0]
            work = tau[0, driven] * 0.5 * (x[0, 2 + driven] + nxt[0, 2 + driven]) * dt
            worst = max(worst, abs(gained - work))
            x = nxt
        assert worst < 1e-7


@pytest.mark.parametrize("robot", ["acrobot", "pendubot"])
def test_the_brake_acts_only_above_its_level_and_then_the_energy_falls(robot: str) -> None:
    brake, driven = _brake(robot, level=1.0, gain=2.0)
    p = rg.NOMINAL
    upright = (p.m1 * p.r1 + p.m2 * p.l1) * p.g + p.m2 * p.r2 * p.g
    rng = np.random.default_rng(6)
    X = np.array(
        [
            _features(np.concatenate((rng.uniform(-3, 3, 2), rng.uniform(-9, 9, 2))))
            for _ in range(200)
        ]
    )
    E = brake.energy(X)
    U = brake.batch(X)
    hot = E > upright + 1.0
    assert 20 < hot.sum() < 200
    np.testing.assert_array_equal(U[~hot, 0], (X[~hot] @ W))
    np.testing.assert_array_equal(U[hot, 0], np.clip(-2.0 * X[hot, 4 + driven], -6, 6))
    for i in range(0, 200, 17):
        # the outer law's single row may differ from its batch's in the last bit (BLAS)
        np.testing.assert_allclose(brake(X[i]), U[i], rtol=1e-14, atol=1e-15)
    # braking from a fast state on the plant: a step that starts above the level does not
    # raise the energy (the torque held over 2 ms may see qd_d change sign: allow 1e-4 J),
    # and the energy comes down to the level
    plant = rg.Plant(robot, batch=1)
    start = np.array([2.0, 1.0, 12.0, -15.0])
    x = start[None].copy()
    rises = []
    for _ in range(1500):
        f = _features(x[0])
        tau = np.zeros((1, 2))
        tau[0, driven] = brake(f)[0]
        nxt = plant.step(x, tau)
        before, after = brake.energy(np.stack((f, _features(nxt[0]))))
        if before > upright + 1.0:
            rises.append(after - before)
        x = nxt
    assert len(rises) > 10
    assert max(rises) <= 1e-4
    assert sum(rises) < 0.9 * (upright + 1.0 - brake.energy(_features(start)[None])[0])


def test_the_brake_refuses_bad_settings() -> None:
    with pytest.raises(InvalidArgumentError):
        EnergyBrake(Linear(W), 2, 1.0, 1.0, (-6.0, 6.0))
    with pytest.raises(InvalidArgumentError):
        EnergyBrake(Linear(W), 0, 1.0, 0.0, (-6.0, 6.0))
    with pytest.raises(NonFiniteError):
        EnergyBrake(Linear(W), 0, float("nan"), 1.0, (-6.0, 6.0))
