"""Shared fixtures: the paper's pendulum problem."""

from __future__ import annotations

import numpy as np
import pytest

import mbilqr

Q = np.diag([10.0, 100.0, 1.0])
R = np.array([[0.01]])
QF = np.diag([10.0, 1000.0, 1000.0])
GOAL = np.array([0.0, -1.0, 0.0])


def features(th: float, thd: float) -> np.ndarray:
    """[sin th, cos th, thdot]."""
    return np.array([np.sin(th), np.cos(th), thd])


@pytest.fixture
def pendulum() -> mbilqr.AnalyticPendulum:
    """The paper's pendulum at dt = 0.02."""
    return mbilqr.AnalyticPendulum()


@pytest.fixture
def solver(pendulum: mbilqr.AnalyticPendulum) -> mbilqr.ILQR:
    """iLQR with the paper's costs and torque limits."""
    return mbilqr.ILQR(pendulum, Q, R, QF, GOAL)
