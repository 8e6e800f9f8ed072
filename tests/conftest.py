"""Shared fixtures: the paper's pendulum and iLQR on it."""

from __future__ import annotations

import pytest

import mbilqr
from tests.pendulum import GOAL, QF, Q, R


@pytest.fixture
def pendulum() -> mbilqr.AnalyticPendulum:
    """The paper's pendulum at dt = 0.02."""
    return mbilqr.AnalyticPendulum()


@pytest.fixture
def solver(pendulum: mbilqr.AnalyticPendulum) -> mbilqr.ILQR:
    """iLQR with the paper's costs and torque limits."""
    return mbilqr.ILQR(pendulum, Q, R, QF, GOAL)
