"""The built-in systems: the paper's pendulum against mbilqr.AnalyticPendulum and the paper's
Table I, and kept iLQR solutions replayed open-loop in plain MuJoCo."""

from __future__ import annotations

import math
import pickle
from collections.abc import Callable

import mujoco  # type: ignore[import-untyped]
import numpy as np
import pytest

import mbilqr
from mbilqr import systems
from mbilqr.memory.assemble import assemble
from mbilqr.memory.attempt import Trajectory


def replay(system: mbilqr.System, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
    """The features after each control of U applied open-loop with plain ``mj_step``."""
    data = mujoco.MjData(system.model)
    data.qpos[:], data.qvel[:] = system.from_features(x0)
    states = [x0]
    for u in U:
        data.ctrl[:] = u
        mujoco.mj_step(system.model, data)
        states.append(system.to_features(data.qpos, data.qvel))
    return np.array(states)


def kept_solution(
    system: mbilqr.System, tries: int, first: int = 0
) -> tuple[np.ndarray, mbilqr.Solution]:
    """The first of ``tries`` seeded random problems (seeds ``first``, ``first + 1``, ...) whose
    iLQR solution ends within eps."""
    for seed in range(first, first + tries):
        x0 = system.sample_starts(1, seed)[0]
        solution = system.solve(x0, seed=10_000 + seed)
        if solution.terminal_distance <= system.eps:
            return x0, solution
    pytest.fail(f"none of {tries} iLQR solutions of {system.name} reached the goal")


def test_pendulum_is_the_papers_task() -> None:
    system = systems.pendulum()
    assert system.feature_names == ("sin(hinge)", "cos(hinge)", "hinge_vel")
    np.testing.assert_array_equal(system.goal, [0.0, -1.0, 0.0])
    np.testing.assert_array_equal(system.Q, np.diag([10.0, 100.0, 1.0]))
    np.testing.assert_array_equal(system.R, [[0.01]])
    np.testing.assert_array_equal(system.Qf, np.diag([10.0, 1000.0, 1000.0]))
    assert (system.horizon, system.iterations, system.eps, system.timestep) == (200, 100, 0.2, 0.02)
    np.testing.assert_allclose(system.start_low, [-math.pi / 2, -3.0])
    np.testing.assert_allclose(system.start_high, [math.pi / 2, 3.0])
    np.testing.assert_array_equal(system.lower, [-0.4])
    np.testing.assert_array_equal(system.upper, [0.4])


def test_pendulum_model_has_the_papers_physics() -> None:
    model = systems.pendulum().model
    analytic = mbilqr.AnalyticPendulum()
    assert model.body_mass[1] == analytic.mass
    np.testing.assert_allclose(model.body_ipos[1], [0.0, 0.0, -analytic.length])
    assert model.dof_damping[0] == analytic.damping
    assert -model.opt.gravity[2] == analytic.gravity
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert model.actuator_gear[0, 0] == 1.0
    # the bob's own inertia about the hinge is negligible next to m L^2
    assert model.body_inertia[1, 1] < 1e-12 * analytic.mass * analytic.length**2


def test_pendulum_agrees_with_analytic_pendulum() -> None:
    system = systems.pendulum()
    analytic = mbilqr.AnalyticPendulum(dt=system.timestep)
    rng = np.random.default_rng(0)
    for x0 in system.sample_starts(5, rng):
        U = rng.uniform(-0.6, 0.6, size=(system.horizon, 1))  # clipped to +-0.4 by both
        X = system.rollout(x0, U)
        np.testing.assert_allclose(X, analytic.rollout(x0, np.clip(U, -0.4, 0.4)), atol=1e-9)
        A, B = system.linearize(X, U)
        A_ref, B_ref = analytic.linearize(X, np.clip(U, -0.4, 0.4))
        np.testing.assert_allclose(A, A_ref, atol=1e-6)
        np.testing.assert_allclose(B, B_ref, atol=1e-8)


def test_pendulum_ilqr_step_matches_the_analytic_pendulum() -> None:
    """One iLQR iteration (same line search) lowers the cost the same on both models."""
    system = systems.pendulum()
    analytic = mbilqr.AnalyticPendulum(dt=system.timestep)
    reference = mbilqr.ILQR(
        analytic, system.Q, system.R, system.Qf, system.goal, max_iter=1, forward="linear"
    )
    for seed in range(4):
        x0, U0 = system.sample_starts(1, seed)[0], system.random_controls(100 + seed)
        ours = system.ilqr(max_iter=1, forward="linear").solve(x0, U0)
        theirs = reference.solve(x0, U0)
        np.testing.assert_allclose(ours.cost_history, theirs.cost_history, rtol=1e-6)


# The search for a kept solution starts at the first seed whose solution is kept (the
# pendulum's seeds 0-5 and the acrobot's 0-6 end outside eps; a rejected solve of theirs costs
# 0.5 s and 1.5 s), so each case solves once; from there it may try as many seeds as before.
@pytest.mark.parametrize(
    ("make", "first", "tries"),
    [
        (systems.pendulum, 6, 12),
        (systems.cartpole, 0, 20),
        (systems.acrobot, 7, 30),
        (systems.arm, 0, 6),
    ],
)
def test_kept_solution_replays_within_eps(
    make: Callable[[], mbilqr.System], first: int, tries: int
) -> None:
    """A kept iLQR solution, replayed open-loop with plain ``mj_step``, gives the solution's
    states (to 1e-9) and ends within eps of the goal; its controls lie within the bounds."""
    system = make()
    x0, solution = kept_solution(system, tries, first)
    X = replay(system, x0, solution.U)
    np.testing.assert_allclose(X, solution.X, atol=1e-9)
    assert np.linalg.norm(X[-1] - system.goal) <= system.eps
    assert np.all((solution.U >= system.lower) & (solution.U <= system.upper))


@pytest.mark.parametrize("make", list(systems.BUILTIN.values()))
def test_builtin_systems_pickle(make: Callable[[], mbilqr.System]) -> None:
    system = make()
    clone = pickle.loads(pickle.dumps(system))
    x0, U = system.sample_starts(1, 0)[0], system.random_controls(0)
    np.testing.assert_array_equal(clone.rollout(x0, U), system.rollout(x0, U))


@pytest.mark.parametrize("make", list(systems.BUILTIN.values()))
def test_builtin_goals_are_upright_equilibria(make: Callable[[], mbilqr.System]) -> None:
    """At the goal with zero control the model stays put: the goal is an equilibrium."""
    system = make()
    X = system.rollout(system.goal, np.zeros((5, system.control_dim)))
    np.testing.assert_allclose(X, np.tile(system.goal, (6, 1)), atol=1e-12)


def test_arm_is_the_acrobot_with_both_joints_driven() -> None:
    arm, acrobot = systems.arm(), systems.acrobot()
    assert arm.feature_names == acrobot.feature_names and arm.control_dim == 2
    np.testing.assert_array_equal(arm.model.body_mass, acrobot.model.body_mass)
    np.testing.assert_array_equal(arm.model.body_inertia, acrobot.model.body_inertia)
    np.testing.assert_array_equal(arm.model.dof_damping, acrobot.model.dof_damping)
    np.testing.assert_array_equal(arm.lower, [-10.0, -5.0])
    np.testing.assert_array_equal(arm.upper, [10.0, 5.0])
    np.testing.assert_array_equal(arm.model.actuator_trnid[:, 0], [0, 1])
    # 10 N m cannot hold the arm out horizontally: m g (0.5 + 1.5) = 19.6 N m at the shoulder.
    data = mujoco.MjData(arm.model)
    data.qpos[:] = [math.pi / 2, 0.0]
    mujoco.mj_forward(arm.model, data)
    assert abs(data.qfrc_bias[0]) > 2 * arm.upper[0] * 0.95


def test_a_tiny_arm_memory_controls_with_the_exact_law() -> None:
    """One kept solution's memory: its C-TI controller applies the exact law (C-TD clips); C-TD
    from the solution's start and C-TI from it and from starts near it (simulated here with
    plain ``mj_step``) end the horizon within eps of the goal, with controls inside the torque
    limits."""
    system = systems.arm()
    x0, solution = kept_solution(system, 6)
    trajectory = Trajectory.of(solution)
    assert trajectory is not None
    memory = assemble(mbilqr.Memory, system, None, [trajectory], {})
    assert memory.ti_quu is not None
    assert np.all(np.linalg.eigvalsh(memory.ti_quu) > 0)
    rng = np.random.default_rng(3)
    near = [x0 + rng.normal(scale=0.01, size=x0.shape) for _ in range(2)]
    for variant, starts in (("C-TD", [x0]), ("C-TI", [x0, *near])):
        ctrl = memory.controller(variant)
        assert ctrl.exact == (variant == "C-TI"), "C-TD clips: its gains are the clamped law"
        for start in starts:
            data = mujoco.MjData(system.model)
            data.qpos[:], data.qvel[:] = system.from_features(start)
            for _ in range(system.horizon):
                u = ctrl(system.to_features(data.qpos, data.qvel))
                assert np.all((u >= system.lower) & (u <= system.upper))
                data.ctrl[:] = u
                mujoco.mj_step(system.model, data)
            final = system.to_features(data.qpos, data.qvel)
            assert np.linalg.norm(final - system.goal) <= system.eps, variant
