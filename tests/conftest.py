"""Shared fixtures: the paper's pendulum, iLQR on it, and one small memory solved from it."""

from __future__ import annotations

import pytest

import mbilqr
from tests.pendulum import GOAL, QF, Q, R, solved_memory


@pytest.fixture
def pendulum() -> mbilqr.AnalyticPendulum:
    """The paper's pendulum at dt = 0.02."""
    return mbilqr.AnalyticPendulum()


@pytest.fixture
def solver(pendulum: mbilqr.AnalyticPendulum) -> mbilqr.ILQR:
    """iLQR with the paper's costs and torque limits."""
    return mbilqr.ILQR(pendulum, Q, R, QF, GOAL)


@pytest.fixture(scope="session")
def pendulum_memory() -> mbilqr.Memory:
    """The first two iLQR solutions from seed 0 of the built-in MuJoCo pendulum that end within
    eps (``tests.pendulum.solved_memory``), solved once per test process: a memory is immutable,
    so the tests of several families share it."""
    return solved_memory(mbilqr.systems.pendulum(), 2, seed=0)
