"""The MLP policy against scikit-learn's own prediction, its save/load round trip, and one
DAgger round against a direct MuJoCo simulation of the first policy."""

from __future__ import annotations

from pathlib import Path

import mujoco  # type: ignore[import-untyped]
import numpy as np
import pytest
import sklearn.neural_network as sklearn_nn  # a test dependency (pyproject's test extra)

import mbilqr
from mbilqr.controllers import MlpPolicy, dagger, fit_mlp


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
