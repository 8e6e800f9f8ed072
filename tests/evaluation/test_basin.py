"""The verified goal basin against direct simulation of fresh starts inside it, on the quick
pendulum (``tests.quick``: the built-in pendulum's model and costs on a short task) and the
built-in cart-pole."""

from __future__ import annotations

import numpy as np
import pytest

import mbilqr
from mbilqr.controllers import GoalLqr
from mbilqr.evaluation import verify_basin
from mbilqr.evaluation.basin import _ellipsoid
from tests.quick import quick_pendulum

SYSTEMS = {"quick-pendulum": quick_pendulum, "cartpole": mbilqr.systems.cartpole}


@pytest.mark.parametrize("name", sorted(SYSTEMS))
def test_fresh_starts_inside_the_basin_are_caught(name: str) -> None:
    """Fresh starts inside the verified level are all held by the goal LQR; starts of the
    system's region are not all held."""
    system = SYSTEMS[name]()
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
    system = quick_pendulum()
    assert verify_basin(system, samples=100, seed=1) == verify_basin(system, samples=100, seed=1)
