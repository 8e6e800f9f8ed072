"""The systems family: MuJoCo models, their state features, the task, batched simulation, spec
files and the built-in systems.

- :mod:`~mbilqr.systems.model`: compiling and checking an MJCF model, its digest;
- :mod:`~mbilqr.systems.features`: ``(qpos, qvel)`` to features and back, with Jacobians;
- :mod:`~mbilqr.systems.task`: the goal, weights, horizon, eps and start region;
- :mod:`~mbilqr.systems.simulator`: batched MuJoCo steps and transition derivatives;
- :mod:`~mbilqr.systems.system`: :class:`System`, the composition of the four, as iLQR dynamics;
- :mod:`~mbilqr.systems.spec`: TOML spec files;
- :mod:`~mbilqr.systems.builtin`: :func:`pendulum`, :func:`cartpole`, :func:`acrobot`,
  :func:`arm`;
- :mod:`~mbilqr.systems.origin`: the system a memory names, found again;
- :mod:`~mbilqr.systems.copies`: a system's copies for the workers of an executor.
"""

from __future__ import annotations

from mbilqr.systems.builtin import ASSETS, BUILTIN, acrobot, arm, cartpole, pendulum
from mbilqr.systems.copies import on_copy, thread_copy
from mbilqr.systems.origin import load_system
from mbilqr.systems.system import TI_LAW, System

__all__ = [
    "ASSETS",
    "BUILTIN",
    "TI_LAW",
    "System",
    "acrobot",
    "arm",
    "cartpole",
    "load_system",
    "on_copy",
    "pendulum",
    "thread_copy",
]
