"""The MLP policy against scikit-learn's own prediction, its save/load round trip, one DAgger
round against a direct MuJoCo simulation of the first policy, and the iLQR expert's labels
against explicit iLQR solves from the same states."""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import mujoco  # type: ignore[import-untyped]
import numpy as np
import pytest
import sklearn.neural_network as sklearn_nn  # a test dependency (pyproject's test extra)

import mbilqr
from mbilqr.controllers import MlpPolicy, dagger, fit_mlp, memory_rollout
from mbilqr.controllers.neural import IlqrExpert


@pytest.fixture(scope="module")
def system() -> mbilqr.System:
    """The paper's pendulum."""
    return mbilqr.systems.pendulum()


@pytest.fixture(scope="module")
def memory(pendulum_memory: mbilqr.Memory) -> mbilqr.Memory:
    """Two pendulum solutions (the session's)."""
    return pendulum_memory


def test_the_policy_is_sklearns_prediction(system: mbilqr.System, memory: mbilqr.Memory) -> None:
    X, U = memory.states, memory.controller("C-TI").batch(memory.states)
    policy = fit_mlp(X, U, system.lower, system.upper, hidden=(8,), max_iter=30, seed=3)
    reference = sklearn_nn.MLPRegressor(
        hidden_layer_sizes=(8,), activation="tanh", max_iter=30, random_state=3
    )
    mean, std = X.mean(axis=0), X.std(axis=0) + 1e-12
    with pytest.warns(Warning, match="Maximum iterations"):
        reference.fit((X - mean) / std, (2 * (U - system.lower) / 0.8 - 1)[:, 0])
    probe = system.sample_starts(50, 1)
    y = reference.predict((probe - mean) / std)[:, None]
    expected = np.clip(system.lower + 0.4 * (1 + y), system.lower, system.upper)
    np.testing.assert_allclose(policy.batch(probe), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(policy(probe[4]), policy.batch(probe)[4])


def test_save_and_load_round_trip(
    tmp_path: Path, system: mbilqr.System, memory: mbilqr.Memory
) -> None:
    X = memory.states
    policy = fit_mlp(
        X, memory.controller().batch(X), system.lower, system.upper, hidden=(6, 5), max_iter=5
    )
    policy.save(tmp_path / "mlp.npz")
    again = MlpPolicy.load(tmp_path / "mlp.npz")
    probe = system.sample_starts(30, 2)
    np.testing.assert_array_equal(again.batch(probe), policy.batch(probe))
    np.savez(tmp_path / "other.npz", w0=np.ones((3, 1)))
    with pytest.raises(mbilqr.errors.CorruptFileError):
        MlpPolicy.load(tmp_path / "other.npz")


def test_one_dagger_round_refits_on_the_visited_states(
    system: mbilqr.System, memory: mbilqr.Memory
) -> None:
    expert = memory.controller("C-TI")
    X = memory.states
    options = {"hidden": (6,), "max_iter": 5, "seed": 1}
    first = fit_mlp(X, expert.batch(X), system.lower, system.upper, **options)
    starts = system.sample_starts(2, 5)
    visited = []
    for x0 in starts:  # the first policy's closed loop, in plain MuJoCo
        data = mujoco.MjData(system.model)
        data.qpos[:], data.qvel[:] = system.from_features(x0)
        for _ in range(7):
            visited.append(system.to_features(data.qpos, data.qvel))
            data.ctrl[:] = first(visited[-1])
            mujoco.mj_step(system.model, data)
    order = np.arange(14).reshape(2, 7).T.ravel()  # the rounds visit the starts in lockstep
    both = np.concatenate((X, np.array(visited)[order]))
    expected = fit_mlp(both, expert.batch(both), system.lower, system.upper, **options)
    refit = dagger(system, expert, X, starts, steps=7, **options)
    probe = system.sample_starts(20, 9)
    np.testing.assert_allclose(refit.batch(probe), expected.batch(probe), rtol=1e-10, atol=1e-12)


def test_the_ilqr_experts_label_is_the_first_control_of_a_solve(
    system: mbilqr.System, memory: mbilqr.Memory
) -> None:
    states = system.sample_starts(3, 11)
    guide = memory.controller("C-TI")
    solver = system.ilqr(max_iter=3)
    zeros = np.zeros((system.horizon, 1))
    from_zeros = [solver.solve(x, zeros).U[0] for x in states]
    guided = [
        solver.solve(x, memory_rollout(system, guide, x, system.horizon)[1]).U[0] for x in states
    ]
    np.testing.assert_array_equal(IlqrExpert(system, iterations=3).batch(states), from_zeros)
    expert = IlqrExpert(system, guide=guide, iterations=3)
    np.testing.assert_array_equal(expert.batch(states), guided)
    np.testing.assert_array_equal(expert(states[1]), guided[1])
    assert np.abs(np.array(guided) - np.array(from_zeros)).max() > 1e-6  # the guide matters
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=spawn) as pool:
        remote = IlqrExpert(system, guide=guide, iterations=3, executor=pool)
        np.testing.assert_array_equal(remote.batch(states), guided)


def test_a_dagger_round_with_the_ilqr_expert(system: mbilqr.System, memory: mbilqr.Memory) -> None:
    law = memory.controller("C-TI")
    X, U = memory.states, law.batch(memory.states)
    options = {"hidden": (6,), "max_iter": 5, "seed": 2}
    first = fit_mlp(X, U, system.lower, system.upper, **options)
    start = system.sample_starts(1, 6)
    data = mujoco.MjData(system.model)  # the first policy's closed loop, in plain MuJoCo
    data.qpos[:], data.qvel[:] = system.from_features(start[0])
    visited = []
    for step in range(5):
        x = system.to_features(data.qpos, data.qvel)
        if step % 2 == 0:
            visited.append(x)
        data.ctrl[:] = first(x)
        mujoco.mj_step(system.model, data)
    solver = system.ilqr(max_iter=2)
    labels = [solver.solve(x, np.zeros((system.horizon, 1))).U[0] for x in visited]
    expected = fit_mlp(
        np.concatenate((X, visited)),
        np.concatenate((U, labels)),
        system.lower,
        system.upper,
        **options,
    )
    expert = IlqrExpert(system, iterations=2)
    refit = dagger(system, expert, X, start, labels=U, steps=5, every=2, **options)
    with pytest.raises(mbilqr.errors.ShapeError):
        dagger(system, expert, X, start, labels=U[:-1], steps=5)
    probe = system.sample_starts(20, 9)
    np.testing.assert_allclose(refit.batch(probe), expected.batch(probe), rtol=1e-10, atol=1e-12)
