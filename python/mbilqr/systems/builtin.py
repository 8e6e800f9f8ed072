"""The built-in systems: the paper's torque-limited pendulum, a cart-pole, an acrobot and a
planar quadrotor (two controls).

Each function returns a fresh :class:`mbilqr.System` over an MJCF model shipped in
``mbilqr/systems/assets``. docs/systems.md gives their costs, start regions, timesteps and the
measured share of random starts that iLQR brings within eps of the goal.
"""

from __future__ import annotations

import math
from pathlib import Path

from mbilqr.systems.system import System

__all__ = ["ASSETS", "BUILTIN", "acrobot", "cartpole", "pendulum", "quadrotor"]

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


def quadrotor() -> System:
    """Planar quadrotor hover, two controls: a 1 kg body (pitch inertia 0.01 kg m^2) sliding in
    x and z and pitching about y, two rotors 0.2 m either side of the centre, each pushing along
    the body's axis with a thrust in [0, 8] N. The control is each rotor's thrust above hover,
    ``u_r = f_r - m g / 2`` in [-4.905, 3.095] N (the actuators' bias is the hover thrust), so
    that ``u = 0`` hovers and the cost ``u'Ru`` prices the deviation from it.

    Features ``[x, z, sin th, cos th, xdot, zdot, thdot]``, goal ``[0, 0, 0, 1, 0, 0, 0]`` (level
    hover at the origin), ``Q = diag(1, 1, 1, 1, 0.1, 0.1, 0.1)``, ``R = 0.01 I``,
    ``Qf = diag(100, 100, 100, 100, 10, 10, 10)``, dt = 0.02 s, H = 150 (3 s), 100 iterations;
    starts ``x, z in [-1, 1]``, ``th in [-pi/3, pi/3]``, ``xdot, zdot, thdot in [-1, 1]``;
    eps = 0.2.
    """
    return System(
        ASSETS / "quadrotor.xml",
        angle_joints=["pitch"],
        goal=[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
        Q=[1.0, 1.0, 1.0, 1.0, 0.1, 0.1, 0.1],
        R=[0.01, 0.01],
        Qf=[100.0, 100.0, 100.0, 100.0, 10.0, 10.0, 10.0],
        horizon=150,
        iterations=100,
        eps=0.2,
        start_low=[-1.0, -1.0, -math.pi / 3, -1.0, -1.0, -1.0],
        start_high=[1.0, 1.0, math.pi / 3, 1.0, 1.0, 1.0],
        timestep=0.02,
        name="quadrotor",
        origin="builtin:quadrotor",
    )


BUILTIN = {
    "pendulum": pendulum,
    "cartpole": cartpole,
    "acrobot": acrobot,
    "quadrotor": quadrotor,
}
"""The built-in systems by name."""
