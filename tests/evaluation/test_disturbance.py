"""Disturbed closed loops against direct simulation: zero-size disturbances change nothing, a
wrong model is the analytic pendulum with the changed physics, noise and pushes are the sizes
asked for, the cost is the task's, and stateful controllers are reset per run and left alone
by the latency probe."""

from __future__ import annotations

import itertools
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
import pytest

import mbilqr
from mbilqr.controllers import BaseController, GoalLqr, IlqrMpc
from mbilqr.errors import InvalidArgumentError
from mbilqr.evaluation import Disturbance, evaluate, perturbed
from mbilqr.memory.executors import local_pool


@pytest.fixture(scope="module")
def system() -> mbilqr.System:
    """The paper's pendulum."""
    return mbilqr.systems.pendulum()


class Counting(BaseController):
    """A stateful controller u = -0.1 * (calls since reset) that logs every call it gets."""

    stateful = True
    serials = itertools.count()

    def __init__(self, log: list[tuple[int, int]]) -> None:
        self.log, self.calls, self.serial = log, 0, next(Counting.serials)

    def __call__(self, x: npt.ArrayLike, /) -> np.ndarray:
        self.calls += 1
        self.log.append((self.serial, self.calls))
        return np.array([-0.1 * self.calls])

    def reset(self) -> None:
        self.calls = 0

    def fresh(self) -> Counting:
        return Counting(self.log)


def direct(system: mbilqr.System, controller: BaseController, x0: np.ndarray, steps: int):
    """The closed loop simulated with plain mj_step: states (steps + 1, n)."""
    data = mujoco.MjData(system.model)
    data.qpos[:], data.qvel[:] = system.from_features(x0)
    X = [system.to_features(data.qpos, data.qvel)]
    for _ in range(steps):
        data.ctrl[:] = controller(X[-1])
        mujoco.mj_step(system.model, data)
        X.append(system.to_features(data.qpos, data.qvel))
    return np.array(X)


def test_zero_sizes_reproduce_the_undisturbed_run(system: mbilqr.System) -> None:
    lqr = GoalLqr(system)
    zero = Disturbance(actuator_noise=0.0, observation_noise=0.0, push=0.0, mass=1.0)
    plain = evaluate(
        system, lqr, n_tests=6, seed=2, steps=80, keep_trajectories=True, latency_calls=0
    )
    quiet = evaluate(
        system,
        lqr,
        n_tests=6,
        seed=2,
        steps=80,
        keep_trajectories=True,
        latency_calls=0,
        disturbance=zero,
    )
    assert plain.trajectories is not None and quiet.trajectories is not None
    np.testing.assert_array_equal(quiet.trajectories, plain.trajectories)
    np.testing.assert_array_equal(quiet.controls, plain.controls)
    for i in range(6):
        np.testing.assert_array_equal(
            plain.trajectories[i], direct(system, lqr, plain.starts[i], 80)
        )


def test_a_mass_change_is_the_analytic_pendulum_with_that_mass(system: mbilqr.System) -> None:
    heavy = perturbed(system, mass=1.5, length=1.2, damping=2.0)
    assert system.model.body_mass[1] == 0.15, "the nominal model is untouched"
    x0 = system.sample_starts(1, 0)[0]
    U = np.full((100, 1), 0.3)
    analytic = mbilqr.AnalyticPendulum(dt=0.02, mass=0.15 * 1.5, length=0.61 * 1.2, damping=0.1)
    np.testing.assert_allclose(heavy.rollout(x0, U), analytic.rollout(x0, U), atol=1e-9)
    # and the evaluation simulates it: the same controller moves differently on it
    lqr = GoalLqr(system)
    run = evaluate(
        system,
        lqr,
        starts=x0[None],
        steps=100,
        keep_trajectories=True,
        latency_calls=0,
        disturbance=Disturbance(mass=1.5),
    )
    nominal = evaluate(
        system, lqr, starts=x0[None], steps=100, keep_trajectories=True, latency_calls=0
    )
    assert run.trajectories is not None and nominal.trajectories is not None
    np.testing.assert_array_equal(run.trajectories[0, 0], nominal.trajectories[0, 0])
    assert np.abs(run.trajectories[0, -1] - nominal.trajectories[0, -1]).max() > 1e-3
    np.testing.assert_allclose(
        run.trajectories[0], direct(perturbed(system, mass=1.5), lqr, x0, 100), atol=0
    )


def test_actuator_noise_is_a_share_of_the_control_range(system: mbilqr.System) -> None:
    class Still(BaseController):
        def __call__(self, x: npt.ArrayLike, /) -> np.ndarray:
            return np.zeros(1)

    noisy = Disturbance(actuator_noise=0.05)
    run = evaluate(
        system, Still(), n_tests=40, seed=1, steps=200, latency_calls=0, disturbance=noisy
    )
    assert run.controls.std() == pytest.approx(0.05 * 0.8, rel=0.05)
    again = evaluate(
        system, Still(), n_tests=40, seed=1, steps=200, latency_calls=0, disturbance=noisy
    )
    np.testing.assert_array_equal(run.controls, again.controls)
    other = evaluate(
        system, Still(), n_tests=40, seed=2, steps=200, latency_calls=0, disturbance=noisy
    )
    assert not np.array_equal(other.controls, run.controls)
    # episode i's noise does not depend on how many other episodes run
    fewer = evaluate(
        system,
        Still(),
        starts=run.starts[:4],
        seed=1,
        steps=200,
        latency_calls=0,
        disturbance=noisy,
    )
    np.testing.assert_array_equal(fewer.controls, run.controls[:4])


def test_pushes_kick_the_joint_velocity(system: mbilqr.System) -> None:
    lqr = GoalLqr(system)
    starts = system.sample_starts(5, 3)
    kwargs = {"starts": starts, "steps": 150, "keep_trajectories": True, "latency_calls": 0}
    plain = evaluate(system, lqr, **kwargs)
    pushed = evaluate(system, lqr, disturbance=Disturbance(push=0.7, push_every_s=1.0), **kwargs)
    assert plain.trajectories is not None and pushed.trajectories is not None
    np.testing.assert_array_equal(pushed.trajectories[:, :50], plain.trajectories[:, :50])
    # at step 50 (1 s) the velocity is the one the undisturbed step gave, plus or minus 0.7
    kick = pushed.trajectories[:, 50, 2] - plain.trajectories[:, 50, 2]
    np.testing.assert_allclose(np.abs(kick), 0.7, rtol=1e-12)
    np.testing.assert_array_equal(pushed.trajectories[:, 50, :2], plain.trajectories[:, 50, :2])


def test_the_controller_sees_noisy_observations(system: mbilqr.System) -> None:
    seen: list[np.ndarray] = []

    class Recorder(BaseController):
        def __call__(self, x: npt.ArrayLike, /) -> np.ndarray:
            return np.zeros(1)

        def batch(self, X: npt.ArrayLike, /) -> np.ndarray:
            seen.append(np.array(X))
            return np.zeros((len(seen[-1]), 1))

    run = evaluate(
        system,
        Recorder(),
        n_tests=30,
        seed=0,
        steps=100,
        keep_trajectories=True,
        latency_calls=0,
        disturbance=Disturbance(observation_noise=0.02),
    )
    assert run.trajectories is not None
    observed = np.stack(seen, axis=1)
    angle_error = np.arctan2(observed[..., 0], observed[..., 1]) - np.arctan2(
        run.trajectories[:, :-1, 0], run.trajectories[:, :-1, 1]
    )
    velocity_error = observed[..., 2] - run.trajectories[:, :-1, 2]
    assert angle_error.std() == pytest.approx(0.02, rel=0.05)
    assert velocity_error.std() == pytest.approx(0.02, rel=0.05)


def test_the_cost_is_the_tasks_over_the_applied_controls(system: mbilqr.System) -> None:
    run = evaluate(
        system,
        GoalLqr(system),
        n_tests=4,
        seed=0,
        steps=60,
        keep_trajectories=True,
        latency_calls=0,
        disturbance=Disturbance(actuator_noise=0.1),
    )
    assert run.trajectories is not None
    for X, U, cost in zip(run.trajectories, run.controls, run.cost, strict=True):
        dx = X - system.goal
        expected = sum(d @ system.Q @ d for d in dx[:-1]) + sum(u @ system.R @ u for u in U)
        expected += dx[-1] @ system.Qf @ dx[-1]
        assert cost == pytest.approx(expected, rel=1e-12)
    assert run.summary()["median_cost"] == float(np.median(run.cost))


def test_stateful_controllers_are_reset_per_run_and_the_probe_leaves_them_alone(
    system: mbilqr.System,
) -> None:
    log: list[tuple[int, int]] = []
    controller = Counting(log)
    run = evaluate(system, controller, n_tests=3, seed=0, steps=20, latency_calls=50)
    assert controller.calls == 0 and run.latency is not None and run.latency.calls == 50
    copies = list(dict.fromkeys(i for i, _ in log))
    assert controller.serial not in copies and len(copies) == 4
    runs = [[n for i, n in log if i == c] for c in copies]
    assert runs[:3] == [list(range(1, 21))] * 3, "one fresh copy per episode, 20 steps each"
    # the probe replays runs on a fourth copy, reset at the start of each run
    assert runs[3] == [*range(1, 21), *range(1, 21), *range(1, 11)]


def test_latency_calls_zero_skips_the_probe(system: mbilqr.System) -> None:
    run = evaluate(system, GoalLqr(system), n_tests=2, steps=5, latency_calls=0)
    assert run.latency is None and run.summary()["latency"] is None
    with pytest.raises(InvalidArgumentError):
        run.timed  # noqa: B018


def test_bad_disturbances(system: mbilqr.System) -> None:
    with pytest.raises(InvalidArgumentError):
        Disturbance(actuator_noise=-0.1)
    with pytest.raises(InvalidArgumentError):
        Disturbance(mass=0.0)
    with pytest.raises(InvalidArgumentError):
        Disturbance.of("wind", 1.0)
    with pytest.raises(InvalidArgumentError):
        evaluate(
            system,
            GoalLqr(system),
            n_tests=2,
            steps=5,
            latency_calls=0,
            disturbance=Disturbance(push=1.0, push_joint="elbow"),
        )
    assert Disturbance.of("noise", 0.1) == Disturbance(actuator_noise=0.1)


class Unpicklable(Counting):
    """A stateful controller holding a lock (which does not pickle)."""

    def __init__(self) -> None:
        super().__init__([])
        self.lock = threading.Lock()

    def fresh(self) -> Unpicklable:
        return Unpicklable()


@pytest.mark.slow
def test_a_stateful_run_on_a_process_pool_equals_the_one_process_run(
    system: mbilqr.System,
) -> None:
    mpc = IlqrMpc(system, horizon=20, iterations=1)
    disturbance = Disturbance(actuator_noise=0.1, observation_noise=0.01, push=0.5)
    args: dict[str, Any] = {"n_tests": 20, "seed": 3, "steps": 30, "latency_calls": 0}
    here = evaluate(system, mpc, disturbance=disturbance, **args)
    with local_pool(2) as pool:
        there = evaluate(system, mpc, disturbance=disturbance, executor=pool, **args)
    for field in ("starts", "distances", "controls", "cost", "unstable_step", "success"):
        np.testing.assert_array_equal(getattr(there, field), getattr(here, field))
    # the noise did reach the runs: each episode's controls differ from the undisturbed ones
    calm = evaluate(system, mpc, **args)
    assert (np.abs(calm.controls - here.controls).max(axis=(1, 2)) > 0).all()


def test_a_controller_that_does_not_pickle_is_refused_before_any_work(
    system: mbilqr.System,
) -> None:
    with ThreadPoolExecutor(1) as pool, pytest.raises(InvalidArgumentError, match="pickle"):
        evaluate(system, Unpicklable(), n_tests=2, steps=3, latency_calls=0, executor=pool)
