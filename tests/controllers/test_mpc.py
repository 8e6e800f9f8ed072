"""Online iLQR MPC against offline iLQR solves from the same states, and the memory-warm-started
MPC's first plan against a direct MuJoCo rollout of the memory's controller."""

from __future__ import annotations

import mujoco  # type: ignore[import-untyped]
import numpy as np
import pytest

import mbilqr
from mbilqr.controllers import IlqrMpc, MemoryWarmMpc, memory_rollout
from mbilqr.errors import InvalidArgumentError
from tests.pendulum import features


@pytest.fixture(scope="module")
def system() -> mbilqr.System:
    """The paper's pendulum."""
    return mbilqr.systems.pendulum()


def test_many_iterations_give_the_offline_solves_first_control(system: mbilqr.System) -> None:
    x0 = features(np.pi - 0.4, 0.5)
    mpc = IlqrMpc(system, horizon=60, iterations=100)
    offline = system.solve(x0, system.random_controls(1)[:60], max_iter=100)
    assert offline.converged
    np.testing.assert_allclose(mpc(x0), offline.U[0], atol=1e-5)


@pytest.mark.parametrize("carry_mu", [True, False])
@pytest.mark.parametrize("final_gains", [True, False])
def test_each_step_solves_from_the_shifted_plan(
    system: mbilqr.System, carry_mu: bool, final_gains: bool
) -> None:
    mpc = IlqrMpc(system, horizon=30, iterations=2, final_gains=final_gains, carry_mu=carry_mu)
    x0 = features(np.pi - 0.4, 0.5)
    u0 = mpc(x0)
    ilqr = system.ilqr(max_iter=2)
    first = ilqr.solve(x0, np.zeros((30, 1)), final_gains=final_gains)
    np.testing.assert_array_equal(u0, first.U[0])
    x1 = system.rollout(x0, u0[None])[1]
    shifted = np.vstack((first.U[1:], np.zeros((1, 1))))
    mu = first.mu if carry_mu else None
    second = ilqr.solve(x1, shifted, final_gains=final_gains, mu_init=mu)
    np.testing.assert_array_equal(mpc.plan, shifted)
    np.testing.assert_array_equal(mpc(x1), second.U[0])
    np.testing.assert_array_equal(mpc.plan[:-1], second.U[1:])


def test_the_carried_regularization_changes_the_next_solve(system: mbilqr.System) -> None:
    # the oracle the carry test above relies on: the first solve ends with another mu than
    # the solver's initial one, and the second solve's plan depends on it
    ilqr = system.ilqr(max_iter=2)
    x0 = features(np.pi - 0.4, 0.5)
    first = ilqr.solve(x0, np.zeros((30, 1)), final_gains=False)
    assert first.mu != 1.0
    x1 = system.rollout(x0, first.U[:1])[1]
    shifted = np.vstack((first.U[1:], np.zeros((1, 1))))
    carried = ilqr.solve(x1, shifted, final_gains=False, mu_init=first.mu)
    reset = ilqr.solve(x1, shifted, final_gains=False)
    assert np.abs(carried.U - reset.U).max() > 1e-9


def test_fresh_and_reset_forget_the_plan(system: mbilqr.System) -> None:
    mpc = IlqrMpc(system, horizon=20, iterations=1, first_iterations=5)
    x0 = features(0.2, 0.0)
    u = mpc(x0)
    assert mpc.stateful and mpc.plan is not None
    twin = mpc.fresh()
    assert twin.plan is None and (twin.horizon, twin.first_iterations) == (20, 5)
    np.testing.assert_array_equal(twin(x0), u)
    mpc.reset()
    np.testing.assert_array_equal(mpc(x0), u)


def test_the_warm_plan_is_the_memorys_rollout(
    system: mbilqr.System, pendulum_memory: mbilqr.Memory
) -> None:
    law = pendulum_memory.controller("C-TI-FF")
    x0 = system.sample_starts(1, 4)[0]
    # the memory's closed loop over 25 steps, simulated step by step in plain MuJoCo
    data = mujoco.MjData(system.model)
    data.qpos[:], data.qvel[:] = system.from_features(x0)
    plan = []
    for _ in range(25):
        x = system.to_features(data.qpos, data.qvel)
        plan.append(np.clip(law(x), system.lower, system.upper))
        data.ctrl[:] = plan[-1]
        mujoco.mj_step(system.model, data)
    warm = MemoryWarmMpc(system, law, horizon=25, iterations=1)
    expected = system.solve(x0, np.array(plan), max_iter=1, time_independent=False)
    np.testing.assert_array_equal(warm(x0), expected.U[0])
    assert warm.fresh().plan is None and warm.fresh().memory_controller is law


def test_bad_settings(system: mbilqr.System) -> None:
    with pytest.raises(InvalidArgumentError):
        IlqrMpc(system, horizon=0)
    with pytest.raises(InvalidArgumentError):
        IlqrMpc(system, horizon=10, iterations=0)


def test_the_feedback_warm_start_rolls_out_the_shifted_law(system: mbilqr.System) -> None:
    mpc = IlqrMpc(system, horizon=30, iterations=1, feedback=True)
    x0 = features(np.pi - 0.3, 0.2)
    u0 = mpc(x0)
    ilqr = system.ilqr(max_iter=1)
    first = ilqr.solve(x0, np.zeros((30, 1)), final_gains=False)
    x1 = system.rollout(x0, (u0 + 0.05)[None])[1]  # a disturbed step
    # the shifted law u_{k+1} + K_{k+1} (x^_k - x*_{k+1}) rolled out from x1 in plain MuJoCo
    data = mujoco.MjData(system.model)
    data.qpos[:], data.qvel[:] = system.from_features(x1)
    U0 = np.zeros((30, 1))
    for k in range(29):
        dx = system.to_features(data.qpos, data.qvel) - first.X[k + 1]
        U0[k] = np.clip(first.U[k + 1] + first.K[k + 1] @ dx, system.lower, system.upper)
        data.ctrl[:] = U0[k]
        mujoco.mj_step(system.model, data)
    expected = ilqr.solve(x1, U0, final_gains=False, mu_init=first.mu)
    np.testing.assert_allclose(mpc(x1), expected.U[0], atol=1e-12)
    assert mpc.fresh().feedback
    # without a disturbance the law's rollout is the shifted plan itself (to rounding)
    plain = IlqrMpc(system, horizon=30, iterations=1)
    plain(x0)
    exact = system.rollout(x0, u0[None])[1]
    np.testing.assert_allclose(mpc.fresh()(x0), u0)
    twin = IlqrMpc(system, horizon=30, iterations=1, feedback=True)
    twin(x0)
    np.testing.assert_allclose(twin(exact), plain(exact), atol=1e-9)


@pytest.fixture(scope="module")
def valued_memory(system: mbilqr.System) -> mbilqr.Memory:
    """A memory of one pendulum solution (ending anywhere) with the TI pass's value terms."""
    sol = system.solve(system.sample_starts(1, 9)[0], seed=9, max_iter=10)
    H = system.horizon
    assert sol.K_ti is not None and sol.k_ti is not None and sol.V_ti is not None
    return mbilqr.Memory.from_arrays(
        sol.X[:H],
        sol.U,
        sol.K,
        ti_gains=sol.K_ti,
        ti_controls=sol.U + sol.k_ti,
        values=sol.V_ti,
        value_gradients=sol.Vx_ti,
        value_hessians=sol.Vxx_ti,
        lower=system.lower,
        upper=system.upper,
        goal=system.goal,
    )


def test_the_value_terminal_is_the_nearest_exemplars_local_value(
    system: mbilqr.System, valued_memory: mbilqr.Memory
) -> None:
    law = valued_memory.controller("C-TI")
    assert valued_memory.values is not None and valued_memory.value_gradients is not None
    assert valued_memory.value_hessians is not None
    warm = MemoryWarmMpc(
        system, law, horizon=20, iterations=2, terminal="value", memory=valued_memory
    )
    x = features(np.pi - 0.5, 0.3)
    U0, mu = memory_rollout(system, law, x, 20)[1], None
    solver = system.ilqr(max_iter=2)
    for _ in range(2):  # the first plan, then the shifted one
        # the plan's end simulated in plain MuJoCo, the nearest exemplar by brute force
        data = mujoco.MjData(system.model)
        data.qpos[:], data.qvel[:] = system.from_features(x)
        for u in U0:
            data.ctrl[:] = np.clip(u, system.lower, system.upper)
            mujoco.mj_step(system.model, data)
        end = system.to_features(data.qpos, data.qvel)
        d2 = ((valued_memory.states - end) ** 2 * valued_memory.weights).sum(axis=1)
        i = int(np.argmin(d2))
        terminal = (
            float(valued_memory.values[i]),
            valued_memory.value_gradients[i],
            valued_memory.value_hessians[i],
            valued_memory.states[i],
        )
        expected = solver.solve(x, U0, final_gains=False, mu_init=mu, terminal=terminal)
        u = warm(x)
        np.testing.assert_array_equal(u, expected.U[0])
        plain = solver.solve(x, U0, final_gains=False, mu_init=mu)
        assert np.abs(plain.U - expected.U).max() > 1e-9  # the terminal changes the solve
        U0 = np.vstack((expected.U[1:], law(expected.X[-1])[None]))
        np.testing.assert_array_equal(warm.plan, U0)
        x, mu = system.rollout(x, u[None])[1], expected.mu
    twin = warm.fresh()
    assert twin.plan is None and twin.terminal == "value" and twin.memory is valued_memory


def test_the_value_terminal_needs_value_terms(
    system: mbilqr.System, pendulum_memory: mbilqr.Memory, valued_memory: mbilqr.Memory
) -> None:
    law = pendulum_memory.controller("C-TI")
    assert pendulum_memory.values is None
    with pytest.raises(InvalidArgumentError, match="value terms"):
        MemoryWarmMpc(system, law, horizon=10, terminal="value", memory=pendulum_memory)
    with pytest.raises(InvalidArgumentError, match="memory"):
        MemoryWarmMpc(system, law, horizon=10, terminal="value")
    with pytest.raises(InvalidArgumentError, match="terminal"):
        MemoryWarmMpc(system, law, horizon=10, terminal="goal", memory=valued_memory)
