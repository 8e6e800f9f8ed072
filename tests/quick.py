"""A short pendulum task for the tests of machinery (building, resuming, executors, growth,
pruning) whose subject is not the paper's task: the built-in pendulum's model, costs and
features, with a 40-step horizon, 30 iterations and starts near upright.

``quick_pendulum()`` is the system in Python; ``quick_spec(folder)`` writes the same task as a
TOML spec file, for the command line and for memories that must find their system again from
the origin they record (``"spec:<path>"``); ``quick_growth_pendulum()`` is the variant with a
narrower start box for the tests of growth."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

import mbilqr


def quick_pendulum() -> mbilqr.System:
    """The built-in pendulum (``mbilqr.systems.pendulum``: the same MJCF, ``Q``, ``R``, ``Qf``,
    goal and eps) on a short task: H = 40 steps of 0.02 s, 30 iterations, starts
    ``th in [pi - 1.2, pi + 1.2]`` (upright is ``th = pi``), ``thdot in [-1, 1]``.

    About half its attempts end within eps (the others stop in the hanging basin), so builds
    still keep and drop attempts, and a kept solution costs about 0.1 s instead of the
    paper task's 3 s."""
    return _short_pendulum("quick-pendulum", angle=1.2, rate=1.0)


def quick_growth_pendulum() -> mbilqr.System:
    """:func:`quick_pendulum` with a narrower start box, ``th in [pi - 0.8, pi + 0.8]``,
    ``thdot in [-0.8, 0.8]``, for the tests of growth.

    The C-TI controller of one solution holds about 40 % of its starts, and growth from seed 3
    (the growth tests' settings) runs four rounds in which planned solves are both kept and
    dropped and the acceptance rule both accepts and rejects; the growth tests assert the
    branches they need. A growth costs about 1.5 s instead of the paper task's 15 s."""
    return _short_pendulum("quick-growth-pendulum", angle=0.8, rate=0.8)


def _short_pendulum(name: str, *, angle: float, rate: float) -> mbilqr.System:
    """``mbilqr.systems.pendulum()`` (its model, costs, goal, eps and timestep) with H = 40 and
    30 iterations, from starts ``|th - pi| <= angle``, ``|thdot| <= rate``, named ``name``
    (origin ``tests:<name>``)."""
    settings = mbilqr.systems.pendulum().__getstate__()
    settings.update(
        horizon=40,
        iterations=30,
        start_low=[math.pi - angle, -rate],
        start_high=[math.pi + angle, rate],
        name=name,
        origin=f"tests:{name}",
    )
    return mbilqr.System(**settings)


def quick_spec(folder: Path, *, name: str = "quick-pendulum") -> Path:
    """Writes :func:`quick_pendulum`'s task (its constructor arguments, the model by its
    absolute path) as the spec file ``folder/<name>.toml`` and returns its path:
    ``System.from_spec`` of it has the settings of :func:`quick_pendulum` under ``name``, and
    the origin ``"spec:<path>"``."""
    args = quick_pendulum().__getstate__()
    low, high = args["start_low"].tolist(), args["start_high"].tolist()

    def entries(*keys: str) -> list[str]:
        """``key = value`` lines (a JSON number, string or array is a TOML value)."""
        return [f"{key} = {json.dumps(np.asarray(args[key]).tolist())}" for key in keys]

    lines = [
        f"name = {json.dumps(name)}",
        *entries("model", "timestep", "horizon", "iterations", "eps"),
        f"angle_joints = {json.dumps(list(args['angle_joints']))}",
        "[cost]",
        *entries("goal", "Q", "R", "Qf"),
        "[start.position]",
        f"hinge = {json.dumps([low[0], high[0]])}",
        "[start.velocity]",
        f"hinge = {json.dumps([low[1], high[1]])}",
    ]
    path = folder / f"{name}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path
