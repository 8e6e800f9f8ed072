"""The verified goal basin against direct simulation of fresh starts inside it."""

from __future__ import annotations

import numpy as np
import pytest

import mbilqr
from mbilqr.controllers import GoalLqr
from mbilqr.evaluation import verify_basin
from mbilqr.evaluation.basin import _ellipsoid


@pytest.mark.parametrize("name", ["pendulum", "cartpole"])
def test_fresh_starts_inside_the_basin_are_caught(name: str) -> None:
    system = mbilqr.systems.BUILTIN[name]()
    basin = verify_basin(system, samples=300, seed=0)
    lqr = GoalLqr(system)
    starts = _ellipsoid(lqr, system, basin.rho, 300, np.random.default_rng(12345))
    inside = starts[lqr.value(starts) <= basin.rho]
    assert len(inside) > 250
    result = mbilqr.evaluate(system, lqr, starts=inside, latency_calls=1)
    assert result.held.all()
    # and the basin is no bigger than it needs to be: far outside it, LQR alone fails
    far = system.sample_starts(200, 7)
    assert not mbilqr.evaluate(system, lqr, starts=far, latency_calls=1).held.all()


def test_the_basin_is_deterministic() -> None:
    system = mbilqr.systems.pendulum()
    assert verify_basin(system, samples=100, seed=1) == verify_basin(system, samples=100, seed=1)
