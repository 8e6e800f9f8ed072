"""A short pendulum task for the tests of machinery (building, resuming, executors, growth,
pruning) whose subject is not the paper's task: the built-in pendulum's model, costs and
features, with a 40-step horizon, 30 iterations and starts near upright; a variant with a
narrower start box for growth, and the same task as a spec file for the tests that find a
memory's system again from its file."""

from __future__ import annotations

import math
from pathlib import Path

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


def quick_growth_pendulum() -> mbilqr.System:
    """:func:`quick_pendulum` with a narrower start box, ``th in [pi - 0.8, pi + 0.8]``,
    ``thdot in [-0.8, 0.8]``, for the tests of growth.

    The C-TI controller of one solution holds about 40 % of its starts, and growth from seed 3
    (the growth tests' settings) runs four rounds in which planned solves are both kept and
    dropped and the acceptance rule both accepts and rejects; the growth tests assert the
    branches they need. A growth costs about 1.5 s instead of the paper task's 15 s."""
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
        start_low=[math.pi - 0.8, -0.8],
        start_high=[math.pi + 0.8, 0.8],
        timestep=0.02,
        name="quick-growth-pendulum",
        origin="tests:quick-growth-pendulum",
    )


_QUICK_PENDULUM_SPEC = """\
name = "quick-pendulum"
model = "{model}"
angle_joints = ["hinge"]
horizon = 40
iterations = 30
eps = 0.2
timestep = 0.02

[cost]
goal = [0.0, -1.0, 0.0]
Q = [10.0, 100.0, 1.0]
R = [0.01]
Qf = [10.0, 1000.0, 1000.0]

[start.position]
hinge = [{low}, {high}]
[start.velocity]
hinge = [-1.0, 1.0]
"""
"""The TOML spec of :func:`quick_pendulum`, with the model's path and the angle bounds to fill
in (:func:`quick_pendulum_spec`)."""


def quick_pendulum_spec(folder: Path) -> Path:
    """Writes :func:`quick_pendulum` as a spec file ``folder/quick_pendulum.toml`` and returns
    its path: ``System.from_spec`` of it has the same settings, and its origin
    (``"spec:<path>"``) lets ``mbilqr.memory.system_of`` and the CLI find the system of a memory
    built on it again."""
    path = folder / "quick_pendulum.toml"
    text = _QUICK_PENDULUM_SPEC.format(
        model=(ASSETS / "pendulum.xml").as_posix(),
        low=repr(math.pi - 1.2),
        high=repr(math.pi + 1.2),
    )
    path.write_text(text)
    return path
