"""mbilqr.System against MuJoCo itself: feature maps, rollouts, Jacobians, pickling, errors."""

from __future__ import annotations

import pickle
from pathlib import Path
from typing import Any

import mujoco  # type: ignore[import-untyped]
import numpy as np
import pytest

import mbilqr
from mbilqr.errors import (
    InvalidArgumentError,
    MbilqrError,
    ModelError,
    NotPositiveDefiniteError,
    ShapeError,
)

# A cart (slide) carrying a hinged pole: features [cart, sin pole, cos pole, cart_vel, pole_vel].
CART_POLE = """
<mujoco model="cartpole-test">
  <option timestep="0.01"><flag contact="disable"/></option>
  <worldbody>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0" damping="0.1"/>
      <geom type="box" size="0.1 0.1 0.05" mass="1"/>
      <body name="pole">
        <joint name="pole" type="hinge" axis="0 1 0" damping="0.01"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="0.2"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="slider" gear="5" ctrlrange="-1 1"/></actuator>
</mujoco>
"""


def cart_pole(**overrides: Any) -> mbilqr.System:
    """The test cart-pole with a plain task; keyword arguments replace task entries."""
    task: dict[str, Any] = {
        "angle_joints": ["pole"],
        "goal": [0.0, 0.0, 1.0, 0.0, 0.0],
        "Q": [1.0, 1.0, 1.0, 0.1, 0.1],
        "R": [0.1],
        "Qf": [10.0, 10.0, 10.0, 1.0, 1.0],
        "horizon": 20,
        "eps": 0.1,
        "start_low": [-0.5, -3.0, -1.0, -2.0],
        "start_high": [0.5, 3.0, 1.0, 2.0],
    }
    task.update(overrides)
    return mbilqr.System(CART_POLE, **task)


def task_args() -> dict[str, Any]:
    """The test cart-pole's task, without the model."""
    return {k: v for k, v in cart_pole().__getstate__().items() if k != "model"}


def features(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """The test's own feature map for CART_POLE."""
    return np.array([qpos[0], np.sin(qpos[1]), np.cos(qpos[1]), qvel[0], qvel[1]])


def step(model: mujoco.MjModel, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """One plain mj_step of CART_POLE in features (angle = atan2(s, c)), for oracles."""
    data = mujoco.MjData(model)
    data.qpos[:] = [x[0], np.arctan2(x[1], x[2])]
    data.qvel[:] = x[3:]
    data.ctrl[:] = u
    mujoco.mj_step(model, data)
    return features(data.qpos, data.qvel)


def test_feature_layout_and_dimensions() -> None:
    system = cart_pole()
    assert system.feature_names == ("slider", "sin(pole)", "cos(pole)", "slider_vel", "pole_vel")
    assert (system.state_dim, system.control_dim) == (5, 1)
    np.testing.assert_array_equal(system.lower, [-1.0])
    np.testing.assert_array_equal(system.upper, [1.0])


def test_features_state_round_trip() -> None:
    system = cart_pole()
    rng = np.random.default_rng(0)
    qpos = np.column_stack([rng.uniform(-2, 2, 50), rng.uniform(-np.pi, np.pi, 50)])
    qvel = rng.normal(size=(50, 2))
    x = system.to_features(qpos, qvel)
    np.testing.assert_allclose(x, [features(q, v) for q, v in zip(qpos, qvel, strict=True)], atol=0)
    q_back, v_back = system.from_features(x)
    np.testing.assert_allclose(q_back, qpos, atol=1e-14)
    np.testing.assert_array_equal(v_back, qvel)
    np.testing.assert_allclose(system.to_features(q_back, v_back), x, atol=1e-15)


def test_angles_come_back_wrapped() -> None:
    system = cart_pole()
    q, _ = system.from_features(system.to_features([0.3, 2 * np.pi + 1.0], [0.0, 0.0]))
    np.testing.assert_allclose(q, [0.3, 1.0], atol=1e-14)


def test_rollout_matches_plain_mj_step() -> None:
    system = cart_pole(horizon=50)
    rng = np.random.default_rng(1)
    x0 = system.sample_starts(1, rng)[0]
    U = rng.uniform(-1.5, 1.5, size=(50, 1))  # partly outside ctrlrange: clipped like MuJoCo
    X = system.rollout(x0, U)
    data = mujoco.MjData(system.model)
    data.qpos[:] = [x0[0], np.arctan2(x0[1], x0[2])]
    data.qvel[:] = x0[3:]
    expected = [x0]
    for u in U:
        data.ctrl[:] = u
        mujoco.mj_step(system.model, data)
        expected.append(features(data.qpos, data.qvel))
    np.testing.assert_allclose(X, expected, rtol=0, atol=1e-12)


def chain_rule_oracle(system: mbilqr.System, X: np.ndarray, U: np.ndarray) -> tuple[Any, Any]:
    """Feature Jacobians from mjd_transitionFD (forward, eps 1e-6) at every step, by hand."""
    data = mujoco.MjData(system.model)
    A, B = [], []
    for x, u in zip(X[:-1], np.clip(U, system.lower, system.upper), strict=True):
        s, c = x[1], x[2]
        data.qpos[:] = [x[0], np.arctan2(s, c)]
        data.qvel[:] = x[3:]
        data.ctrl[:] = u
        a_mj, b_mj = np.zeros((4, 4)), np.zeros((4, 1))
        mujoco.mjd_transitionFD(system.model, data, 1e-6, False, a_mj, b_mj, None, None)
        mujoco.mj_step(system.model, data)
        th = data.qpos[1]
        T = np.zeros((5, 4))
        T[0, 0], T[1, 1], T[2, 1], T[3, 2], T[4, 3] = 1, np.cos(th), -np.sin(th), 1, 1
        P = np.zeros((4, 5))
        r2 = s * s + c * c
        P[0, 0], P[1, 1], P[1, 2], P[2, 3], P[3, 4] = 1, c / r2, -s / r2, 1, 1
        A.append(T @ a_mj @ P)
        B.append(T @ b_mj)
    return np.array(A), np.array(B)


@pytest.mark.parametrize("after_rollout", [True, False])
def test_linearize_equals_mjd_transition_fd_chain_rule(after_rollout: bool) -> None:
    system = cart_pole()
    rng = np.random.default_rng(2)
    U = rng.uniform(-1.2, 1.2, size=(20, 1))
    U[3] = 1.0  # exactly at the upper limit: one-sided difference
    X = system.rollout(system.sample_starts(1, rng)[0], U)
    if not after_rollout:
        system.rollout(X[0], np.zeros_like(U))  # forget the trajectory of U
    A, B = system.linearize(X, U)
    A_ref, B_ref = chain_rule_oracle(system, X, U)
    np.testing.assert_allclose(A, A_ref, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(B, B_ref, rtol=1e-7, atol=1e-9)
    assert np.all(np.abs(B[:, 3, 0]) > 1e-3), "B must not vanish at or beyond the control limits"


def test_linearize_matches_central_differences_of_rollouts() -> None:
    system = cart_pole()
    rng = np.random.default_rng(3)
    U = rng.uniform(-0.9, 0.9, size=(20, 1))
    X = system.rollout(system.sample_starts(1, rng)[0], U)
    # off the unit circle too: the feature Jacobian includes the radial direction
    X_off = X.copy()
    X_off[:, 1:3] *= 1.1
    A, B = system.linearize(X_off, U)
    h = 1e-5
    for k in (0, 7, 19):
        for i in range(5):
            e = np.zeros(5)
            e[i] = h
            fd = (
                step(system.model, X_off[k] + e, U[k]) - step(system.model, X_off[k] - e, U[k])
            ) / (2 * h)
            np.testing.assert_allclose(A[k, :, i], fd, rtol=1e-4, atol=1e-5)
        fd_u = (step(system.model, X_off[k], U[k] + h) - step(system.model, X_off[k], U[k] - h)) / (
            2 * h
        )
        np.testing.assert_allclose(B[k, :, 0], fd_u, rtol=1e-4, atol=1e-6)


def test_linearize_clips_controls_first() -> None:
    system = cart_pole()
    U = np.full((20, 1), 3.0)
    X = system.rollout(np.array([0.0, 0.0, 1.0, 0.0, 0.0]), U)
    A, B = system.linearize(X, U)
    A_clip, B_clip = system.linearize(X, np.ones_like(U))
    np.testing.assert_array_equal(A, A_clip)
    np.testing.assert_array_equal(B, B_clip)


def test_pickle_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "cartpole.xml"
    path.write_text(CART_POLE)
    rng = np.random.default_rng(4)
    for system in (cart_pole(), mbilqr.System(path, **task_args())):
        clone = pickle.loads(pickle.dumps(system))
        assert clone.timestep == system.timestep == 0.01
        np.testing.assert_array_equal(clone.Q, system.Q)
        x0, U = system.sample_starts(1, rng)[0], system.random_controls(rng)
        np.testing.assert_array_equal(clone.rollout(x0, U), system.rollout(x0, U))


def test_timestep_override() -> None:
    assert cart_pole().timestep == 0.01
    system = cart_pole(timestep=0.02)
    assert system.timestep == 0.02
    assert pickle.loads(pickle.dumps(system)).timestep == 0.02


def test_sampling_is_seeded_and_inside_the_region() -> None:
    system = cart_pole()
    starts = system.sample_starts(200, 7)
    np.testing.assert_array_equal(starts, system.sample_starts(200, np.random.default_rng(7)))
    qpos, qvel = system.from_features(starts)
    coords = np.hstack([qpos, qvel])
    assert np.all(coords >= system.start_low - 1e-12) and np.all(
        coords <= system.start_high + 1e-12
    )
    U = system.random_controls(8)
    assert U.shape == (system.horizon, 1)
    np.testing.assert_array_equal(U, system.random_controls(8))
    assert np.all((U >= -1) & (U <= 1)) and U.std() > 0.3


def test_ilqr_uses_the_task() -> None:
    system = cart_pole()
    solver = system.ilqr(tol=1e-6)
    np.testing.assert_array_equal(solver.goal, system.goal)
    np.testing.assert_array_equal(solver.Qf, system.Qf)
    np.testing.assert_array_equal(solver.lower, system.lower)
    x0 = system.sample_starts(1, 0)[0]
    first = system.solve(x0, seed=1)
    second = system.solve(x0, seed=1)
    np.testing.assert_array_equal(first.U, second.U)
    assert first.K_ti is not None
    assert first.cost <= first.cost_history[0]
    assert np.all(np.abs(first.U) <= 1.0)


BAD_MODELS = {
    "does not parse": "<mujoco><worldbody><body></mujoco>",
    "no actuator": "<mujoco><worldbody><body><joint type='hinge'/>"
    "<geom size='0.1' mass='1'/></body></worldbody></mujoco>",
    "ball joint": "<mujoco><worldbody><body><joint name='j' type='ball'/>"
    "<geom size='0.1' mass='1'/></body></worldbody>"
    "<actuator><motor joint='j' ctrlrange='-1 1'/></actuator></mujoco>",
    "no ctrlrange": "<mujoco><worldbody><body><joint name='j' type='hinge'/>"
    "<geom size='0.1' mass='1'/></body></worldbody>"
    "<actuator><motor joint='j'/></actuator></mujoco>",
}


@pytest.mark.parametrize("case", sorted(BAD_MODELS))
def test_bad_models_raise_model_error(case: str) -> None:
    with pytest.raises(ModelError):
        mbilqr.System(BAD_MODELS[case], **task_args())


def test_missing_model_file(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        mbilqr.System(tmp_path / "nope.xml", **task_args())


def test_numpy_scalars_are_numbers() -> None:
    system = cart_pole(
        timestep=np.float32(0.02), horizon=np.int64(20), iterations=np.int32(5), eps=np.float64(0.1)
    )
    assert (system.horizon, system.iterations) == (20, 5)
    assert system.timestep == float(np.float32(0.02)) and system.eps == 0.1
    assert type(system.horizon) is int and type(system.timestep) is float


@pytest.mark.parametrize(
    ("overrides", "error"),
    [
        ({"angle_joints": ["elbow"]}, InvalidArgumentError),
        ({"angle_joints": ["slider"]}, InvalidArgumentError),
        ({"goal": [0.0, 0.0, 1.0]}, ShapeError),
        ({"Q": np.eye(4)}, ShapeError),
        ({"R": [0.0]}, NotPositiveDefiniteError),
        ({"Qf": [-1.0, 1, 1, 1, 1]}, NotPositiveDefiniteError),
        ({"start_low": [0.0, 0.0]}, ShapeError),
        (
            {"start_low": [1.0, 0.0, 0.0, 0.0], "start_high": [0.0, 1.0, 1.0, 1.0]},
            InvalidArgumentError,
        ),
        ({"horizon": 0}, InvalidArgumentError),
        ({"eps": -0.1}, InvalidArgumentError),
        ({"timestep": 0.0}, InvalidArgumentError),
        ({"timestep": np.float32("nan")}, InvalidArgumentError),
        ({"timestep": True}, InvalidArgumentError),
        ({"horizon": 20.0}, InvalidArgumentError),
        ({"goal": [0.0, 0.0, 1.0j, 0.0, 0.0]}, InvalidArgumentError),
    ],
)
def test_bad_tasks(overrides: dict[str, Any], error: type[Exception]) -> None:
    with pytest.raises(error) as info:
        cart_pole(**overrides)
    assert isinstance(info.value, MbilqrError) and isinstance(info.value, ValueError)


def test_bad_dynamics_inputs() -> None:
    system = cart_pole()
    with pytest.raises(ShapeError):
        system.rollout(np.zeros(4), np.zeros((20, 1)))
    with pytest.raises(ShapeError):
        system.rollout(np.zeros(5), np.zeros((20, 2)))
    with pytest.raises(ShapeError):
        system.linearize(np.zeros((20, 5)), np.zeros((20, 1)))
