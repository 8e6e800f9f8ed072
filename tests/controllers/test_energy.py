"""The energy swing-up against MuJoCo: its energy is MuJoCo's own (mj_energyPos + Vel), its law
raises that energy in a simulated step, and with the LQR catch it swings the pendulum up."""

from __future__ import annotations

import mujoco  # type: ignore[import-untyped]
import numpy as np
import pytest

import mbilqr
from mbilqr.controllers import BasinSwitch, CartPoleSwingUp, GoalLqr, PendulumSwingUp, swing_up
from mbilqr.errors import InvalidArgumentError
from mbilqr.evaluation import verify_basin


def mujoco_energy(system: mbilqr.System, qpos: np.ndarray, qvel: np.ndarray) -> float:
    """Potential plus kinetic energy as MuJoCo computes it (mjENBL_ENERGY)."""
    model = system.model
    data = mujoco.MjData(model)
    flags = model.opt.enableflags
    model.opt.enableflags = flags | int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(model, data)
    model.opt.enableflags = flags
    return float(data.energy.sum())


def test_the_pendulums_energy_is_mujocos() -> None:
    system = mbilqr.systems.pendulum()
    law = PendulumSwingUp(system)
    X = system.sample_starts(20, 0)
    qpos, qvel = system.from_features(X)
    expected = [mujoco_energy(system, q, v) for q, v in zip(qpos, qvel, strict=True)]
    np.testing.assert_allclose(law.energy(X), expected, rtol=1e-12, atol=1e-12)
    goal_q, goal_v = system.from_features(system.goal)
    assert law.target == pytest.approx(mujoco_energy(system, goal_q, goal_v), abs=1e-12)


def test_the_poles_energy_is_mujocos_with_the_cart_at_rest() -> None:
    system = mbilqr.systems.cartpole()
    law = CartPoleSwingUp(system)
    X = system.sample_starts(20, 1)
    qpos, qvel = system.from_features(X)
    qvel[:, 0] = 0.0  # the pole's energy in the cart's frame is the energy with the cart at rest
    expected = [mujoco_energy(system, q, v) for q, v in zip(qpos, qvel, strict=True)]
    np.testing.assert_allclose(law.energy(X), expected, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["pendulum", "cartpole"])
def test_the_law_pumps_energy_towards_the_goals(name: str) -> None:
    # From states with less energy than the goal, one simulated step under the law's push
    # gains more energy than a step under the opposite push.
    system = mbilqr.systems.BUILTIN[name]()
    law = swing_up(system, **({"centring": 1e-9, "damping": 1e-9} if name == "cartpole" else {}))
    X = system.sample_starts(40, 2)
    X = X[law.energy(X) < law.target - 0.1]
    U = law.batch(X)
    pushed = np.array([system.rollout(x, u[None])[1] for x, u in zip(X, U, strict=True)])
    pulled = np.array([system.rollout(x, -u[None])[1] for x, u in zip(X, U, strict=True)])
    moving = np.abs(system.from_features(X)[1][:, -1]) > 0.1
    assert moving.sum() > 10
    assert np.all(law.energy(pushed)[moving] > law.energy(pulled)[moving])


def test_the_pendulum_swings_up_and_is_caught() -> None:
    system = mbilqr.systems.pendulum()
    basin = verify_basin(system, samples=100, seed=0)
    controller = BasinSwitch(GoalLqr(system), basin.rho, PendulumSwingUp(system))
    result = mbilqr.evaluate(system, controller, n_tests=10, seed=3, latency_calls=0)
    assert result.held.all()
    assert not mbilqr.evaluate(
        system, GoalLqr(system), n_tests=10, seed=3, latency_calls=0
    ).held.all()


def test_no_energy_law_for_other_shapes() -> None:
    with pytest.raises(InvalidArgumentError, match="hand-derived"):
        swing_up(mbilqr.systems.acrobot())
    with pytest.raises(InvalidArgumentError):
        PendulumSwingUp(mbilqr.systems.cartpole())
    with pytest.raises(InvalidArgumentError):
        PendulumSwingUp(mbilqr.systems.pendulum(), gain=-1.0)
    with pytest.raises(InvalidArgumentError, match="no gain"):
        swing_up(mbilqr.systems.cartpole(), gain=3.0)
