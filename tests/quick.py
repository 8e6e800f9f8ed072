"""A short pendulum task for the tests of machinery (building, resuming, executors, growth,
pruning) whose subject is not the paper's task: the built-in pendulum's model, costs and
features, with a 40-step horizon, 30 iterations and starts near upright."""

from __future__ import annotations

import math

import mbilqr
from mbilqr.systems import ASSETS


def quick_pendulum() -> mbilqr.System:
    """The built-in pendulum (``mbilqr.systems.pendulum``: the same MJCF, ``Q``, ``R``, ``Qf``,
    goal and eps) on a short task: H = 40 steps of 0.02 s, 30 iterations, starts
    ``th in [pi - 1.2, pi + 1.2]`` (upright is ``th = pi``), ``thdot in [-1, 1]``.

    About half its attempts end within eps (the others stop in the hanging basin), so builds
    still keep and drop attempts, and a kept solution costs about 0.1 s instead of the
    paper task's 3 s."""
    return mbilqr.System(
        ASSETS / "pendulum.xml",
        angle_joints=["hinge"],
        goal=[0.0, -1.0, 0.0],
        Q=[10.0, 100.0, 1.0],
        R=[0.01],
        Qf=[10.0, 1000.0, 1000.0],
        horizon=40,
        iterations=30,
        eps=0.2,
        start_low=[math.pi - 1.2, -1.0],
        start_high=[math.pi + 1.2, 1.0],
        timestep=0.02,
        name="quick-pendulum",
        origin="tests:quick-pendulum",
    )
