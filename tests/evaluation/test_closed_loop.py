"""Tests of mbilqr.evaluation: trivial controllers, lockstep equals one at a time, latency. They
run on ``tests.quick.quick_pendulum`` (the built-in pendulum on a short task) with a memory of
eight of its solutions: their subject is the closed loop, not the paper task's numbers (LQR's
convergence near the goal is checked over the paper task's 8 s)."""

from __future__ import annotations

import numpy as np
import pytest

import mbilqr
from mbilqr.controllers import BaseController
from mbilqr.evaluation import evaluate, measure_latency
from tests.pendulum import solved_memory
from tests.quick import quick_pendulum


class Zero(BaseController):
    """A controller that never pushes; counts its batch calls."""

    def __init__(self) -> None:
        self.batches = 0

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(1)

    def batch(self, X: np.ndarray) -> np.ndarray:
        self.batches += 1
        return np.zeros((len(X), 1))


class Lqr(BaseController):
    """u = clip(-K (x - x_G)), the DARE gain at the pendulum's upright goal."""

    def __init__(self, system: mbilqr.System) -> None:
        A, B = system.linearize(np.array([system.goal, system.goal]), np.zeros((1, 1)))
        _, self.K = mbilqr.solve_dare(A[0], B[0], system.Q, system.R)
        self.system = system

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return self.batch(np.asarray(x)[None])[0]

    def batch(self, X: np.ndarray) -> np.ndarray:
        u = -(np.asarray(X) - self.system.goal) @ self.K.T
        return np.clip(u, self.system.lower, self.system.upper)


@pytest.fixture(scope="module")
def system() -> mbilqr.System:
    """The quick pendulum in MuJoCo."""
    return quick_pendulum()


@pytest.fixture(scope="module")
def memory(system: mbilqr.System) -> mbilqr.Memory:
    """A memory of the first eight iLQR solutions from seed 0 that end within eps (320
    exemplars, 20 leaves of the k-d tree)."""
    return solved_memory(system, 8, seed=0)


def test_zero_controller_at_rest_never_succeeds(system: mbilqr.System) -> None:
    ctrl = Zero()
    result = evaluate(system, ctrl, starts=[[0.0, 1.0, 0.0]] * 3, steps=50, latency_calls=10)
    assert ctrl.batches == 50
    assert result.n_tests == 3 and result.steps == 50
    assert result.success_rate == 0.0 and result.held_rate == 0.0
    np.testing.assert_array_equal(result.final_distance, 2.0)
    assert np.all(np.isnan(result.time_to_goal))
    assert result.distances.shape == (3, 51)


def test_lqr_near_the_goal_succeeds_and_holds() -> None:
    """On the paper's pendulum (2H = 8 s), LQR from near upright ends within 1e-3 of it."""
    system = mbilqr.systems.pendulum()
    th = np.pi + np.array([-0.05, 0.0, 0.1])
    starts = system.to_features(th[:, None], np.array([[0.1], [0.0], [-0.1]]))
    result = evaluate(system, Lqr(system), starts=starts, latency_calls=10)
    assert result.steps == 2 * system.horizon
    assert result.success.all() and result.held.all()
    np.testing.assert_array_equal(result.time_to_goal, 0.0)
    assert result.final_distance.max() < 1e-3


def test_random_starts_are_the_systems(system: mbilqr.System) -> None:
    result = evaluate(system, Zero(), n_tests=7, seed=3, steps=2, latency_calls=5)
    np.testing.assert_array_equal(result.starts, system.sample_starts(7, 3))


def test_held_needs_the_whole_last_second(system: mbilqr.System) -> None:
    # Starting 0.1 rad off upright with no torque: inside eps at first, falls out later.
    start = system.to_features([[np.pi - 0.1]], [[0.0]])
    result = evaluate(system, Zero(), starts=start, steps=100, latency_calls=5)
    assert result.time_to_goal[0] == 0.0
    assert not result.held[0] and not result.success[0]


@pytest.mark.parametrize("variant", ["A", "C-TD", "C-TI"])
@pytest.mark.parametrize("single_use", [False, True])
def test_lockstep_equals_one_at_a_time(
    system: mbilqr.System, memory: mbilqr.Memory, variant: str, single_use: bool
) -> None:
    """Each of 12 runs in lockstep equals the run alone, bit for bit (latency is not timed: it
    is not the subject)."""
    ctrl = memory.controller(variant, single_use=single_use)
    together = evaluate(
        system, ctrl, n_tests=12, seed=5, steps=150, keep_trajectories=True, latency_calls=0
    )
    assert together.trajectories is not None
    for i, start in enumerate(together.starts):
        alone = evaluate(
            system, ctrl, starts=start[None], steps=150, keep_trajectories=True, latency_calls=0
        )
        assert alone.trajectories is not None
        assert np.array_equal(alone.trajectories[0], together.trajectories[i])
        assert alone.time_to_goal[0] == together.time_to_goal[i] or (
            np.isnan(alone.time_to_goal[0]) and np.isnan(together.time_to_goal[i])
        )


def test_lockstep_over_the_leaf_ordered_batch_equals_one_at_a_time(
    system: mbilqr.System, memory: mbilqr.Memory
) -> None:
    """600 runs in lockstep: each step's batch is over 512 rows, so the core searches them in
    leaf order. Every run equals, bit for bit, the same run in a lockstep batch of 300 (below
    512 rows the core serves row by row, as one call each), and every tenth run equals the run
    alone."""
    ctrl = memory.controller("C-TI")

    def runs(starts: np.ndarray) -> np.ndarray:
        """The trajectories of ``starts`` run in lockstep, 40 steps."""
        result = evaluate(
            system, ctrl, starts=starts, steps=40, keep_trajectories=True, latency_calls=0
        )
        assert result.trajectories is not None
        return result.trajectories

    starts = system.sample_starts(600, 6)
    together = runs(starts)
    np.testing.assert_array_equal(
        np.concatenate([runs(starts[:300]), runs(starts[300:])]), together
    )
    for i in range(0, 600, 10):
        np.testing.assert_array_equal(runs(starts[i : i + 1])[0], together[i])


def test_deterministic_given_the_seed(system: mbilqr.System, memory: mbilqr.Memory) -> None:
    first = evaluate(system, memory.controller("C-TI"), n_tests=30, seed=1, steps=100)
    second = evaluate(system, memory.controller("C-TI"), n_tests=30, seed=1, steps=100)
    np.testing.assert_array_equal(first.distances, second.distances)
    assert first.summary()["success_rate"] == second.success_rate


def test_single_use_copies_leave_the_callers_controller_unspent(
    system: mbilqr.System, memory: mbilqr.Memory
) -> None:
    ctrl = memory.controller("C-TD", single_use=True)
    evaluate(system, ctrl, n_tests=3, steps=20, latency_calls=20)
    assert len(ctrl.used) == 0


def test_latency_statistics(memory: mbilqr.Memory) -> None:
    latency = measure_latency(memory.controller("C-TI"), memory.states, calls=200)
    assert latency.calls == 200
    assert 0.0 < latency.median_us <= latency.p99_us <= latency.max_us
    assert set(latency.to_dict()) == {"median_us", "p99_us", "max_us", "calls"}


def test_bad_arguments(system: mbilqr.System) -> None:
    with pytest.raises(mbilqr.errors.InvalidArgumentError):
        evaluate(system, Zero(), n_tests=2, steps=0)
    with pytest.raises(mbilqr.errors.InvalidArgumentError):
        measure_latency(Zero(), np.empty((0, 3)))
