"""The growth's incremental validation against simulating every run again: a candidate's
verdict, run by run, is what :func:`passes` gives on the whole batch under the candidate's
controller; a candidate far from every run simulates none; a run of a smaller batch is the
same run of the whole batch, bit for bit."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mbilqr.controllers import DoublePendulumController
from mbilqr.controllers.velocity import PositionDifference
from mbilqr.experiments.realaigym.recipe import LAW, robot_law
from mbilqr.experiments.realaigym.simulation import Conditions, simulate, time_grid
from mbilqr.experiments.realaigym.validation import Validation, _Recording, passes
from mbilqr.memory import Memory
from mbilqr.systems import realaigym as rg
from tests.controllers.test_double_pendulum import Spy, W

SECONDS = 1.0


def _law(velocity: str = "measured") -> dict[str, object]:
    return robot_law("pendubot", {**LAW, "velocity": velocity})


def _runs() -> tuple[list[Conditions], np.ndarray, np.ndarray]:
    """Eight runs: from rest under four disturbances, and from four states near the top."""
    rng = np.random.default_rng(3)
    conditions = [
        Conditions(),
        Conditions(velocity_noise=0.3, seed=4),
        Conditions(delay=0.02),
        Conditions(parameters=rg.NOMINAL.scaled("m2", 1.2)),
    ] + [Conditions()] * 4
    starts = np.zeros((8, 4))
    starts[4:] = np.column_stack(
        (math.pi + rng.uniform(-0.8, 0.8, 4), rng.uniform(-1, 1, 4), rng.uniform(-4, 4, (4, 2)))
    )
    return conditions, starts, np.array([SECONDS] * 4 + [0.5] * 4)


def _full(
    memory: Memory, runs: tuple[list[Conditions], np.ndarray, np.ndarray], velocity: str
) -> np.ndarray:
    system = rg.robot_system("pendubot")
    controller = DoublePendulumController.from_settings(memory, system, _law(velocity))
    return passes("pendubot", controller, runs, SECONDS)[0]


@pytest.mark.parametrize("velocity", ["measured", "differenced"])
def test_the_incremental_verdicts_are_the_whole_batchs(arena_memory: Path, velocity: str) -> None:
    grown = Memory.load(arena_memory)
    ids = np.unique(grown.solution_ids)
    assert len(ids) == 2
    first = np.flatnonzero(grown.solution_ids == ids[0])
    second = grown.select(np.flatnonzero(grown.solution_ids == ids[1]))
    base = grown.select(first)
    system, runs = rg.robot_system("pendubot"), _runs()
    validation = Validation("pendubot", system, _law(velocity), runs, SECONDS, base)
    np.testing.assert_array_equal(validation.ok, _full(base, runs, velocity))
    # far from every run (velocities 60 rad/s above the solution's): nothing is simulated
    far_states = second.states + np.array([0, 0, 0, 0, 60.0, 60.0])
    far = Memory.concat([base, second.replace(states=far_states)])
    verdict = validation.judge(far, far_states)
    assert len(verdict.rows) == 0 and verdict.score == validation.passed
    # the second anchor, then a perturbed copy of the first: some runs, not all, may change
    rng = np.random.default_rng(5)
    near_states = base.states + rng.normal(0, 0.05, base.states.shape)
    memory = base
    for part, states in ((second, second.states), (base.replace(states=near_states), near_states)):
        candidate = Memory.concat([memory, part])
        verdict = validation.judge(candidate, states)
        expected = _full(candidate, runs, velocity)
        ok = validation.ok.copy()
        ok[verdict.rows] = verdict.ok
        np.testing.assert_array_equal(ok, expected)
        assert verdict.score == int(expected.sum())
        assert len(verdict.rows) > 0
        validation.accept(verdict)
        memory = candidate
    np.testing.assert_array_equal(validation.ok, _full(memory, runs, velocity))


def test_a_run_of_a_smaller_batch_is_the_whole_batchs(arena_memory: Path) -> None:
    """The arena controller (the memory's value selection, the blended switch, the brake,
    the gated filter) on the runs of :func:`_runs`: runs 2, 5 and 6 alone are those runs of
    the batch of eight, bit for bit."""
    memory, system = Memory.load(arena_memory), rg.robot_system("pendubot")
    conditions, starts, _ = _runs()
    whole = simulate(
        "pendubot",
        DoublePendulumController.from_settings(memory, system, _law()),
        conditions,
        duration=SECONDS,
        x0=starts,
    )
    rows = [2, 5, 6]
    part = simulate(
        "pendubot",
        DoublePendulumController.from_settings(memory, system, _law()),
        [conditions[i] for i in rows],
        duration=SECONDS,
        x0=starts[rows],
    )
    np.testing.assert_array_equal(part.X, whole.X[rows])
    np.testing.assert_array_equal(part.U, whole.U[rows])


def test_the_recorded_states_are_what_the_law_was_handed() -> None:
    """Under velocity noise with the velocities differenced, the states the validation
    records are the law's own inputs (a spy law's), not the measured states."""
    system = rg.robot_system("pendubot")
    spy = Spy(W)
    controller = DoublePendulumController(spy, system, velocity="differenced")
    recording = _Recording(controller)
    runs = ([Conditions(velocity_noise=0.3, seed=2)] * 2, np.zeros((2, 4)), np.full(2, 0.1))
    _, X, _ = passes("pendubot", recording, runs, 0.1)
    assert len(recording.seen) == len(spy.seen) >= 50
    for seen, handed in zip(recording.seen, spy.seen, strict=True):
        np.testing.assert_array_equal(seen, handed)
    # the handed velocities are the true angles' differences, not the noisy measurements
    oracle, T = PositionDifference(), time_grid(0.1)
    for n in range(len(spy.seen)):
        clean = oracle.states(X[:, n], float(T[n]))
        if n >= 2:
            np.testing.assert_allclose(spy.seen[n][:, 4:], clean[:, 2:], rtol=1e-12, atol=1e-12)
