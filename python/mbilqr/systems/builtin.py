"""The built-in systems: the paper's torque-limited pendulum, a cart-pole, an acrobot, a
fully actuated two-link arm (two controls), and the RealAIGym benchmark's acrobot and pendubot
(:mod:`mbilqr.systems.realaigym`).

Each function returns a fresh :class:`mbilqr.System` over an MJCF model shipped in
``mbilqr/systems/assets``. docs/systems.md gives their costs, start regions, timesteps and the
measured share of random starts that iLQR brings within eps of the goal.
"""

from __future__ import annotations

import math
from pathlib import Path

from mbilqr.systems.realaigym import realaigym_acrobot, realaigym_pendubot
from mbilqr.systems.system import System

__all__ = ["ASSETS", "BUILTIN", "acrobot", "arm", "cartpole", "pendulum"]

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
        origin="builtin:pendulum",
    )


def cartpole() -> System:
    """Cart-pole swing-up: a 1 kg cart pushed with at most 10 N, a 0.1 kg point mass on a 1 m
    pole, qpos = 0 the pole hanging down at the origin.

    Features ``[x, sin th, cos th, xdot, thdot]``, goal ``[0, 0, -1, 0, 0]`` (upright, centred,
    at rest), ``Q = diag(10, 10, 100, 1, 1)``, ``R = 0.1``, ``Qf = diag(100, 100, 1000, 100, 100)``,
    dt = 0.03 s, H = 130 (3.9 s), 100 iterations; starts ``x in [-0.5, 0.5]``,
    ``th in [-pi/4, pi/4]``, ``xdot, thdot in [-1, 1]``; eps = 0.2.
    """
    return System(
        ASSETS / "cartpole.xml",
        angle_joints=["pole"],
        goal=[0.0, 0.0, -1.0, 0.0, 0.0],
        Q=[10.0, 10.0, 100.0, 1.0, 1.0],
        R=[0.1],
        Qf=[100.0, 100.0, 1000.0, 100.0, 100.0],
        horizon=130,
        iterations=100,
        eps=0.2,
        start_low=[-0.5, -math.pi / 4, -1.0, -1.0],
        start_high=[0.5, math.pi / 4, 1.0, 1.0],
        timestep=0.03,
        name="cartpole",
        origin="builtin:cartpole",
    )


def acrobot() -> System:
    """Acrobot swing-up: two 1 kg, 1 m links, only the elbow driven (at most 20 N m),
    qpos = 0 both links hanging down, the elbow angle relative to the upper link.

    Features ``[sin q1, cos q1, sin q2, cos q2, q1dot, q2dot]``, goal ``[0, -1, 0, 1, 0, 0]``
    (both links upright, at rest), ``Q = diag(1, 1, 1, 1, 0.1, 0.1)``, ``R = 0.01``,
    ``Qf = 1000 I``, dt = 0.02 s, H = 200 (4 s), 100 iterations; starts
    ``q1, q2 in [-pi/4, pi/4]``, ``q1dot, q2dot in [-1, 1]``; eps = 0.2.
    """
    return System(
        ASSETS / "acrobot.xml",
        angle_joints=["shoulder", "elbow"],
        goal=[0.0, -1.0, 0.0, 1.0, 0.0, 0.0],
        Q=[1.0, 1.0, 1.0, 1.0, 0.1, 0.1],
        R=[0.01],
        Qf=[1000.0] * 6,
        horizon=200,
        iterations=100,
        eps=0.2,
        start_low=[-math.pi / 4, -math.pi / 4, -1.0, -1.0],
        start_high=[math.pi / 4, math.pi / 4, 1.0, 1.0],
        timestep=0.02,
        name="acrobot",
        origin="builtin:acrobot",
    )


def arm() -> System:
    """Two-link arm swing-up with both joints driven (two controls): the acrobot's links with a
    motor on each hinge, at most 10 N m at the shoulder and 5 N m at the elbow (holding the arm
    horizontal takes 19.6 N m, so the swing-up pumps with saturated torques); qpos = 0 both
    links hanging down, the elbow angle relative to the upper link.

    Features ``[sin q1, cos q1, sin q2, cos q2, q1dot, q2dot]``, goal ``[0, -1, 0, 1, 0, 0]``
    (both links upright, at rest), ``Q = diag(1, 1, 1, 1, 0.1, 0.1)``, ``R = 0.01 I``,
    ``Qf = 1000 I``, dt = 0.02 s, H = 150 (3 s), 100 iterations; starts
    ``q1, q2 in [-pi/4, pi/4]``, ``q1dot, q2dot in [-1, 1]``; eps = 0.2.
    """
    return System(
        ASSETS / "arm.xml",
        angle_joints=["shoulder", "elbow"],
        goal=[0.0, -1.0, 0.0, 1.0, 0.0, 0.0],
        Q=[1.0, 1.0, 1.0, 1.0, 0.1, 0.1],
        R=[0.01, 0.01],
        Qf=[1000.0] * 6,
        horizon=150,
        iterations=100,
        eps=0.2,
        start_low=[-math.pi / 4, -math.pi / 4, -1.0, -1.0],
        start_high=[math.pi / 4, math.pi / 4, 1.0, 1.0],
        timestep=0.02,
        name="arm",
        origin="builtin:arm",
    )


BUILTIN = {
    "pendulum": pendulum,
    "cartpole": cartpole,
    "acrobot": acrobot,
    "arm": arm,
    "realaigym-acrobot": realaigym_acrobot,
    "realaigym-pendubot": realaigym_pendubot,
}
"""The built-in systems by name."""
