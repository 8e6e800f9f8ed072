"""The RealAIGym double pendulum: the MuJoCo models of the acrobot and the pendubot against the
NumPy plant of the benchmark's manipulator equations, and that plant against a per-run solve of
the same equations written out here with the friction and motor-inertia terms."""

from __future__ import annotations

import math

import mujoco  # type: ignore[import-untyped]
import numpy as np
import pytest

from mbilqr import systems
from mbilqr.errors import InvalidArgumentError, ShapeError
from mbilqr.systems import realaigym as rg


def _mj_run(robot: str, x0: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """The (qpos, qvel) after each step of plain ``mj_step`` on the robot's MJCF (RK4, 2 ms)."""
    model = mujoco.MjModel.from_xml_path(str(systems.ASSETS / f"realaigym_{robot}.xml"))
    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = x0[:2], x0[2:]
    out = []
    for u in torques:
        data.ctrl[0] = u
        mujoco.mj_step(model, data)
        out.append(np.concatenate((data.qpos, data.qvel)))
    return np.array(out)


@pytest.mark.parametrize("robot", rg.ROBOTS)
def test_the_mjcf_is_the_benchmark_plant_to_1e_9_over_a_second(robot: str) -> None:
    rng = np.random.default_rng(20261223)
    starts = np.column_stack((rng.uniform(-math.pi, math.pi, (20, 2)), rng.uniform(-5, 5, (20, 2))))
    torques = rng.uniform(-rg.TORQUE_LIMIT, rg.TORQUE_LIMIT, (20, 500))
    plant = rg.Plant(robot, batch=20)
    x = starts.copy()
    worst = 0.0
    mj = np.array([_mj_run(robot, starts[i], torques[i]) for i in range(20)])
    for n in range(500):
        # the passive joint's torque is given as well: the actuation matrix must drop it
        x = plant.step(x, np.column_stack((torques[:, n], torques[:, n])))
        worst = max(worst, float(np.abs(x - mj[:, n]).max()))
    assert worst <= 1e-9


def _acceleration(p: rg.Parameters, robot: str, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """qdd of one state from ``M qdd = G + D tau - C qd - F``, M, C, G, F written entry by
    entry and solved with numpy.linalg.solve."""
    q1, q2, v1, v2 = x
    h = p.m2 * p.l1 * p.r2
    M = np.array(
        [
            [
                p.I1 + p.I2 + p.m2 * p.l1**2 + 2 * h * math.cos(q2) + p.gr**2 * p.Ir + p.Ir,
                p.I2 + h * math.cos(q2) - p.gr * p.Ir,
            ],
            [p.I2 + h * math.cos(q2) - p.gr * p.Ir, p.I2 + p.gr**2 * p.Ir],
        ]
    )
    C = np.array([[-2 * h * math.sin(q2) * v2, -h * math.sin(q2) * v2], [h * math.sin(q2) * v1, 0]])
    G = np.array(
        [
            -p.m1 * p.g * p.r1 * math.sin(q1)
            - p.m2 * p.g * (p.l1 * math.sin(q1) + p.r2 * math.sin(q1 + q2)),
            -p.m2 * p.g * p.r2 * math.sin(q1 + q2),
        ]
    )
    F = np.array([p.b1 * v1 + p.cf1 * math.atan(100 * v1), p.b2 * v2 + p.cf2 * math.atan(100 * v2)])
    D = np.diag([0.0, 1.0]) if robot == "acrobot" else np.diag([1.0, 0.0])
    return np.asarray(np.linalg.solve(M, G + D @ tau - C @ np.array([v1, v2]) - F))


def _perturbed(rng: np.random.Generator) -> rg.Parameters:
    """Nominal parameters with friction, motor inertia and another m2 (the robustness grid's
    ranges)."""
    return rg.Parameters(
        **{
            **rg.NOMINAL.to_dict(),
            "b1": rng.uniform(-0.1, 0.1),
            "b2": rng.uniform(-0.1, 0.1),
            "cf1": rng.uniform(-0.2, 0.2),
            "cf2": rng.uniform(-0.2, 0.2),
            "Ir": rng.uniform(0, 1e-4),
            "m2": rg.NOMINAL.m2 * rng.uniform(0.75, 1.25),
        }
    )


@pytest.mark.parametrize("robot", rg.ROBOTS)
def test_the_plant_solves_the_manipulator_equations_with_friction_and_motor_inertia(
    robot: str,
) -> None:
    rng = np.random.default_rng(7)
    params = [_perturbed(rng) for _ in range(8)]
    plant = rg.Plant(robot, params)
    X = np.column_stack((rng.uniform(-4, 4, (8, 2)), rng.uniform(-8, 8, (8, 2))))
    tau = rng.uniform(-6, 6, (8, 2))
    expected = np.array([_acceleration(params[i], robot, X[i], tau[i]) for i in range(8)])
    np.testing.assert_allclose(plant.acceleration(X, tau), expected, rtol=1e-12, atol=1e-12)


def test_rk4_of_the_plant_is_the_classical_scheme() -> None:
    """The plant's step (the core's RK4) against classical RK4 of the per-state NumPy solve
    above, with friction and motor inertia."""
    params = rg.Parameters(**{**rg.NOMINAL.to_dict(), "b2": 0.05, "cf1": -0.1, "Ir": 5e-5})
    plant = rg.Plant("acrobot", params)
    x = np.array([0.3, -0.2, 1.0, -2.0])
    tau = np.array([0.0, 2.5])
    dt = 0.002

    def f(s: np.ndarray) -> np.ndarray:
        return np.concatenate((s[2:], _acceleration(params, "acrobot", s, tau)))

    k1 = f(x)
    k2 = f(x + dt / 2 * k1)
    k3 = f(x + dt / 2 * k2)
    k4 = f(x + dt * k3)
    expected = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(plant.step(x[None], tau[None])[0], expected, rtol=0, atol=1e-13)


def test_the_height_is_the_end_effectors() -> None:
    q = np.array([[math.pi, 0.0], [0.0, 0.0], [math.pi / 2, -math.pi / 2]])
    np.testing.assert_allclose(rg.end_effector_height(q), [0.5, -0.5, -0.3], atol=1e-15)
    np.testing.assert_allclose(
        rg.Plant("pendubot", batch=3).height(np.column_stack((q, np.zeros((3, 2))))),
        [0.5, -0.5, -0.3],
        atol=1e-15,
    )


@pytest.mark.parametrize("robot", rg.ROBOTS)
def test_the_builtin_systems_plan_on_the_same_model(robot: str) -> None:
    system = systems.BUILTIN[f"realaigym-{robot}"]()
    assert system.timestep == rg.PLANNING_DT
    assert system.origin == f"builtin:realaigym-{robot}"
    assert system.control_dim == 1
    assert system.lower.tolist() == [-6.0] and system.upper.tolist() == [6.0]
    names = system.joint_names
    driven = int(system.model.actuator_trnid[0, 0])
    assert names[driven] == ("elbow" if robot == "acrobot" else "shoulder")
    np.testing.assert_allclose(
        system.to_features(np.array([math.pi, 0.0]), np.zeros(2)), system.goal, atol=1e-15
    )


def test_bad_parameters_and_shapes_are_refused() -> None:
    with pytest.raises(InvalidArgumentError):
        rg.Parameters(**{**rg.NOMINAL.to_dict(), "m1": -1.0})
    with pytest.raises(InvalidArgumentError):
        rg.Parameters(**{**rg.NOMINAL.to_dict(), "b1": float("nan")})
    with pytest.raises(InvalidArgumentError):
        rg.Plant("cartpole")
    with pytest.raises(ShapeError):
        rg.Plant("acrobot", batch=2).step(np.zeros((3, 4)), np.zeros((3, 2)))
    with pytest.raises(InvalidArgumentError):
        rg.NOMINAL.scaled("mass", 1.1)


@pytest.mark.parametrize("robot", rg.ROBOTS)
def test_the_analytic_model_is_the_mjcf_at_the_planning_step(robot: str) -> None:
    """What iLQR plans on (the core's model) against MuJoCo's RK4 at 0.01 s through the
    System, over a second of random torques from 20 random states."""
    system = rg.robot_system(robot)
    rng = np.random.default_rng(20261224)
    worst = 0.0
    for _ in range(20):
        x0 = system.to_features(rng.uniform(-math.pi, math.pi, 2), rng.uniform(-5, 5, 2))
        U = rng.uniform(-rg.TORQUE_LIMIT, rg.TORQUE_LIMIT, (100, 1))
        worst = max(
            worst, float(np.abs(system.analytic.rollout(x0, U) - system.rollout(x0, U)).max())
        )
    assert worst <= 1e-9


@pytest.mark.parametrize("robot", rg.ROBOTS)
def test_the_analytic_model_is_the_numpy_plant_with_friction_and_motor_inertia(
    robot: str,
) -> None:
    rng = np.random.default_rng(11)
    for _ in range(4):
        params = _perturbed(rng)
        model = rg.analytic_model(robot, params, dt=0.002)
        plant = rg.Plant(robot, params)
        x = np.concatenate((rng.uniform(-math.pi, math.pi, 2), rng.uniform(-5, 5, 2)))[None]
        U = rng.uniform(-6, 6, (500, 1))
        q1, q2, v1, v2 = x[0]
        X = model.rollout([math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2), v1, v2], U)
        for k in range(500):
            x = plant.step(x, np.column_stack((U[k], U[k])))
        q = np.arctan2(X[-1, [0, 2]], X[-1, [1, 3]])
        np.testing.assert_allclose(rg.wrap_angles(q - x[0, :2]), 0.0, atol=1e-9)
        np.testing.assert_allclose(X[-1, 4:], x[0, 2:], atol=1e-9)


@pytest.mark.parametrize("robot", rg.ROBOTS)
def test_the_analytic_linearization_is_mujocos(robot: str) -> None:
    """Its Jacobians (central differences in Rust) against MuJoCo's forward differences
    through the System's chain rule, along a random trajectory."""
    system = rg.robot_system(robot)
    rng = np.random.default_rng(3)
    x0 = system.to_features(rng.uniform(-math.pi, math.pi, 2), rng.uniform(-3, 3, 2))
    U = rng.uniform(-5.0, 5.0, (50, 1))
    X = system.rollout(x0, U)
    A, B = system.analytic.linearize(X, U)
    A_mj, B_mj = system.linearize(X, U)
    np.testing.assert_allclose(A, A_mj, atol=2e-4)
    np.testing.assert_allclose(B, B_mj, atol=2e-4)


def test_the_analytic_model_pickles_and_refuses_bad_input() -> None:
    import pickle

    model = rg.analytic_model("acrobot")
    copy = pickle.loads(pickle.dumps(model))
    assert repr(copy) == repr(model) and (copy.driven, copy.dt) == (1, rg.PLANNING_DT)
    system = pickle.loads(pickle.dumps(rg.realaigym_pendubot()))
    assert system.analytic.driven == 0
    with pytest.raises(InvalidArgumentError):
        rg.analytic_model("acrobot", dt=0.0)
    with pytest.raises(InvalidArgumentError):
        # I2 far below m2 l1 r2: the mass matrix is singular near q2 = 0
        rg.analytic_model(
            "acrobot", rg.Parameters(**{**rg.NOMINAL.to_dict(), "I1": 1e-4, "I2": 1e-4})
        )
    with pytest.raises(ShapeError):
        model.rollout(np.zeros(4), np.zeros((3, 1)))
    with pytest.raises(InvalidArgumentError):
        # a model at another step than the system's
        systems.System(
            systems.ASSETS / "realaigym_acrobot.xml",
            **{**_task(), "analytic": rg.analytic_model("acrobot", dt=0.002)},
            timestep=rg.PLANNING_DT,
        )


def _task() -> dict[str, object]:
    """The built-ins' task, for a System made by hand."""
    system = rg.realaigym_acrobot()
    return {
        "angle_joints": list(system.angle_joints),
        "goal": system.goal,
        "Q": system.Q,
        "R": system.R,
        "Qf": system.Qf,
        "horizon": system.horizon,
        "eps": system.eps,
        "start_low": system.start_low,
        "start_high": system.start_high,
    }


def test_the_plants_batch_refuses_bad_input() -> None:
    from mbilqr._core import DoublePendulumBatch

    with pytest.raises(InvalidArgumentError):
        DoublePendulumBatch([])
    batch = DoublePendulumBatch([rg.analytic_model("acrobot"), rg.analytic_model("pendubot")])
    assert len(batch) == 2
    with pytest.raises(InvalidArgumentError):
        batch.step(np.zeros((2, 4)), np.zeros((2, 2)), 0.0)
    with pytest.raises(ShapeError):
        batch.step(np.zeros((3, 4)), np.zeros((2, 2)), 0.002)
    with pytest.raises(ShapeError):
        rg.Plant("acrobot", batch=2).step(np.zeros((2, 4)), np.zeros((2, 3)))
