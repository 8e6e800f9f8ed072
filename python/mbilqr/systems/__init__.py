"""Built-in systems: the paper's torque-limited pendulum, a cart-pole and an acrobot.

Each function returns a fresh :class:`mbilqr.System` over an MJCF model shipped in
``mbilqr/systems/assets``. docs/systems.md gives their costs, start regions, timesteps and the
measured share of random starts that iLQR brings within eps of the goal.
"""

from __future__ import annotations

import math
from pathlib import Path

from mbilqr.system import System

__all__ = ["ASSETS", "pendulum"]

ASSETS = Path(__file__).resolve().parent / "assets"
"""The folder of the built-in MJCF models."""


def pendulum() -> System:
    """The torque-limited pendulum (TLP) of the paper, section IV-A and Table I.

    A point mass m = 0.15 kg on a rod L = 0.61 m, damping b = 0.05, torque |u| <= 0.4 N m,
    theta = 0 hanging down; features ``x = [sin th, cos th, thdot]``, goal ``[0, -1, 0]``
    (upright), ``Q = diag(10, 100, 1)``, ``R = 0.01``, ``Qf = diag(10, 1000, 1000)``, H = 200,
    100 iterations, starts ``th in [-pi/2, pi/2]``, ``thdot in [-3, 3]``, eps = 0.2.

    The paper gives no timestep; it is 0.02 s here. At 0.01 s the 200 steps last 2 s, too short
    to pump the swing-up energy 2 m g L = 1.8 J at 0.4 N m, and no solution reaches the goal.
    """
    return System(
        ASSETS / "pendulum.xml",
        angle_joints=["hinge"],
        goal=[0.0, -1.0, 0.0],
        Q=[10.0, 100.0, 1.0],
        R=[0.01],
        Qf=[10.0, 1000.0, 1000.0],
        horizon=200,
        iterations=100,
        eps=0.2,
        start_low=[-math.pi / 2, -3.0],
        start_high=[math.pi / 2, 3.0],
        timestep=0.02,
        name="pendulum",
    )
