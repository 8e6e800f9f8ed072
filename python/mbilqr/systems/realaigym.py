"""The RealAIGym double pendulum (design C.1, model 1.1) as the benchmark defines it: its
parameters, the two built-in robots (the acrobot, elbow driven; the pendubot, shoulder driven)
and a batched plant of its manipulator equations, integrated as the benchmark does (RK4
at 0.002 s, the torque held over the step).

With ``q = (q1, q2)`` (q1 from hanging straight down, q2 relative to link 1), the plant is

    M(q) qdd + C(q, qd) qd = G(q) + D tau - F(qd),

    M11 = I1 + I2 + m2 l1^2 + 2 m2 l1 r2 cos q2 + (gr^2 + 1) Ir,
    M12 = M21 = I2 + m2 l1 r2 cos q2 - gr Ir,          M22 = I2 + gr^2 Ir,
    C qd = (-m2 l1 r2 sin q2 (2 qd1 qd2 + qd2^2),  m2 l1 r2 sin q2 qd1^2),
    G = (-m1 g r1 sin q1 - m2 g (l1 sin q1 + r2 sin(q1 + q2)),  -m2 g r2 sin(q1 + q2)),
    F_i = b_i qd_i + cf_i atan(100 qd_i),

where I1, I2 are the links' inertias about their joint axes and D is the actuation matrix
(``diag(0, 1)`` for the acrobot, ``diag(1, 0)`` for the pendubot). The end effector is at
height ``y = -l1 cos q1 - l2 cos(q1 + q2)``.

The MuJoCo models of the two robots (``assets/realaigym_*.xml``) carry the nominal parameters
with the centre-of-mass inertias ``I_i - m_i r_i^2`` and no damping, friction or motor inertia;
``tests/systems/test_realaigym.py`` checks them against :class:`Plant`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr._core import AnalyticDoublePendulum, DoublePendulumBatch
from mbilqr.errors import InvalidArgumentError, ShapeError
from mbilqr.systems.system import System

__all__ = [
    "BENCHMARK_DT",
    "NOMINAL",
    "PLANNING_DT",
    "ROBOTS",
    "TORQUE_LIMIT",
    "Parameters",
    "Plant",
    "analytic_model",
    "end_effector_height",
    "realaigym_acrobot",
    "realaigym_pendubot",
    "robot_system",
    "wrap_angles",
]

FloatArray = npt.NDArray[np.float64]

_ASSETS = Path(__file__).resolve().parent / "assets"

BENCHMARK_DT = 0.002
"""The benchmark's simulation and control step (s): RK4, the controller called every step."""

PLANNING_DT = 0.01
"""The built-in robots' planning step (s): iLQR plans at five benchmark steps a control."""

TORQUE_LIMIT = 6.0
"""The driven joint's torque limit (N m); the passive joint's is 0."""

ROBOTS = ("acrobot", "pendubot")
"""The two robots: the acrobot drives the elbow (joint 2), the pendubot the shoulder (joint 1)."""


@dataclass(frozen=True)
class Parameters:
    """The plant's parameters (SI units): masses, lengths, centre-of-mass distances, the
    inertias about the joint axes, gravity, viscous damping ``b``, Coulomb friction ``cf``
    (the law ``b qd + cf atan(100 qd)``; either may be negative), the motor inertia ``Ir`` and
    the gear ratio ``gr``."""

    m1: float
    m2: float
    l1: float
    l2: float
    r1: float
    r2: float
    I1: float
    I2: float
    g: float = 9.81
    b1: float = 0.0
    b2: float = 0.0
    cf1: float = 0.0
    cf2: float = 0.0
    Ir: float = 0.0
    gr: float = 6.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)):
                raise InvalidArgumentError(f"{f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise InvalidArgumentError(f"{f.name} must be finite, got {value!r}")
        for name in ("m1", "m2", "l1", "l2", "I1", "I2", "gr"):
            if getattr(self, name) <= 0:
                raise InvalidArgumentError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.Ir < 0:
            raise InvalidArgumentError(f"Ir must be >= 0, got {self.Ir!r}")

    def scaled(self, name: str, factor: float) -> Parameters:
        """A copy with one parameter multiplied by ``factor``; ``"m1r1"`` and ``"m2r2"``
        scale the product by scaling the distance (the dynamics holds ``r_i`` only in
        ``m_i r_i``, except ``m2 r2`` in ``M``, which scales with it)."""
        attribute = {"m1r1": "r1", "m2r2": "r2"}.get(name, name)
        if attribute not in {f.name for f in fields(self)}:
            raise InvalidArgumentError(f"unknown parameter {name!r}")
        return replace(self, **{attribute: getattr(self, attribute) * factor})

    def to_dict(self) -> dict[str, float]:
        """The parameters as a JSON-ready dict."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


NOMINAL = Parameters(
    m1=0.5234602302310271,
    m2=0.6255677234174437,
    l1=0.2,
    l2=0.3,
    r1=0.2,
    r2=0.25569305436052964,
    I1=0.031887199591513114,
    I2=0.05086984812807257,
)
"""Design C.1, model 1.1: the plant of both robots in the benchmark's simulations."""


class Plant:
    """The batched plant of the module docs: B copies, each with its own :class:`Parameters`,
    driven through the robot's actuation matrix, stepped by the core
    (``mbilqr._core.DoublePendulumBatch``, one :func:`analytic_model` a copy). States are
    ``(B, 4)`` arrays ``[q1, q2, qd1, qd2]``, torques ``(B, 2)``.

    Args:
        robot: ``"acrobot"`` or ``"pendubot"`` (which joint the torque reaches).
        parameters: one :class:`Parameters` for every copy, or a sequence of B of them.
        batch: the number of copies when ``parameters`` is a single value.
        both_driven: the actuation matrix is the identity instead of the robot's (the
            benchmark's global-policy protocol simulates its resets on such a plant).
    """

    def __init__(
        self,
        robot: str,
        parameters: Parameters | list[Parameters] | tuple[Parameters, ...] = NOMINAL,
        batch: int = 1,
        *,
        both_driven: bool = False,
    ) -> None:
        if robot not in ROBOTS:
            raise InvalidArgumentError(f"robot must be one of {ROBOTS}, got {robot!r}")
        rows = [parameters] * batch if isinstance(parameters, Parameters) else list(parameters)
        if not rows or not all(isinstance(p, Parameters) for p in rows):
            raise InvalidArgumentError("parameters must be Parameters or a non-empty list of them")
        self.robot = robot
        self.batch = len(rows)
        self.actuation: FloatArray = (
            np.ones(2)
            if both_driven
            else np.array([0.0, 1.0])
            if robot == "acrobot"
            else np.array([1.0, 0.0])
        )
        self._models = DoublePendulumBatch([analytic_model(robot, p, BENCHMARK_DT) for p in rows])
        self._l1 = np.array([p.l1 for p in rows])
        self._l2 = np.array([p.l2 for p in rows])

    def acceleration(self, x: npt.ArrayLike, tau: npt.ArrayLike) -> FloatArray:
        """``qdd = M^-1 (G + D tau - C qd - F)`` (B, 2) at states (B, 4), torques (B, 2)."""
        out: FloatArray = self._models.acceleration(self._states(x), self._forces(tau))
        return out

    def derivative(self, x: npt.ArrayLike, tau: npt.ArrayLike) -> FloatArray:
        """``dx/dt = (qd, qdd)`` (B, 4)."""
        state = self._states(x)
        return np.concatenate((state[:, 2:], self.acceleration(state, tau)), axis=1)

    def step(self, x: npt.ArrayLike, tau: npt.ArrayLike, dt: float = BENCHMARK_DT) -> FloatArray:
        """One classical RK4 step of ``dt`` with the torque held:
        ``x + dt/6 (k1 + 2 k2 + 2 k3 + k4)``, ``k1 = f(x)``, ``k2 = f(x + dt/2 k1)``,
        ``k3 = f(x + dt/2 k2)``, ``k4 = f(x + dt k3)`` (the core's, one model a copy)."""
        out: FloatArray = self._models.step(self._states(x), self._forces(tau), dt)
        return out

    def advance(self, x: npt.ArrayLike, taus: npt.ArrayLike, dts: npt.ArrayLike) -> FloatArray:
        """The states ``x`` (B, 4) carried forward over P held torques ``taus`` (P, B, 2), the
        p-th for ``dts[p]`` seconds: :meth:`step` P times, in one call to the core."""
        torque = np.asarray(taus, dtype=np.float64)
        if torque.ndim != 3 or torque.shape[1:] != (self.batch, 2):
            raise ShapeError(f"taus must have shape (P, {self.batch}, 2), got {torque.shape}")
        out: FloatArray = self._models.advance(self._states(x), torque * self.actuation, dts)
        return out

    def _forces(self, tau: npt.ArrayLike) -> FloatArray:
        """The generalized forces ``D tau`` (B, 2) of torques (B, 2)."""
        torque = np.asarray(tau, dtype=np.float64)
        if torque.shape != (self.batch, 2):
            raise ShapeError(f"tau must have shape ({self.batch}, 2), got {torque.shape}")
        out: FloatArray = torque * self.actuation
        return out

    def height(self, x: npt.ArrayLike) -> FloatArray:
        """The end effector's height ``-l1 cos q1 - l2 cos(q1 + q2)`` (B,)."""
        state = self._states(x)
        out: FloatArray = -self._l1 * np.cos(state[:, 0]) - self._l2 * np.cos(
            state[:, 0] + state[:, 1]
        )
        return out

    def _states(self, x: npt.ArrayLike) -> FloatArray:
        state = np.asarray(x, dtype=np.float64)
        if state.shape != (self.batch, 4):
            raise ShapeError(f"x must have shape ({self.batch}, 4), got {state.shape}")
        return state


def end_effector_height(q: npt.ArrayLike, parameters: Parameters = NOMINAL) -> FloatArray:
    """``y = -l1 cos q1 - l2 cos(q1 + q2)`` of positions (..., 2)."""
    pos = np.asarray(q, dtype=np.float64)
    out: FloatArray = -parameters.l1 * np.cos(pos[..., 0]) - parameters.l2 * np.cos(
        pos[..., 0] + pos[..., 1]
    )
    return out


def wrap_angles(q: npt.ArrayLike) -> FloatArray:
    """Angles wrapped into ``[-pi, pi)``: ``(q + pi) mod 2 pi - pi``."""
    out: FloatArray = np.mod(np.asarray(q, dtype=np.float64) + np.pi, 2 * np.pi) - np.pi
    return out


def analytic_model(
    robot: str, parameters: Parameters = NOMINAL, dt: float = PLANNING_DT
) -> AnalyticDoublePendulum:
    """The core's analytic model of ``robot`` (the module's equations, RK4 of ``dt`` with the
    torque held) in the features ``[sin q1, cos q1, sin q2, cos q2, qd1, qd2]``: what the
    built-in robots plan on."""
    if robot not in ROBOTS:
        raise InvalidArgumentError(f"robot must be one of {ROBOTS}, got {robot!r}")
    p = parameters
    return AnalyticDoublePendulum(
        1 if robot == "acrobot" else 0,
        dt,
        p.m1,
        p.m2,
        p.l1,
        p.r1,
        p.r2,
        p.I1,
        p.I2,
        p.g,
        p.b1,
        p.b2,
        p.cf1,
        p.cf2,
        p.Ir,
        p.gr,
    )


def _system(robot: str, timestep: float, **task: Any) -> System:
    """The built-in System of ``robot`` at the planning ``timestep``."""
    settings: dict[str, Any] = {
        "angle_joints": ["shoulder", "elbow"],
        "goal": [0.0, -1.0, 0.0, 1.0, 0.0, 0.0],
        "Q": [1.0, 1.0, 1.0, 1.0, 0.1, 0.1],
        "R": [0.01],
        "Qf": [1000.0] * 6,
        "horizon": 300,
        "iterations": 300,
        "eps": 0.4,
        "start_low": [-math.pi, -math.pi, -1.0, -1.0],
        "start_high": [math.pi, math.pi, 1.0, 1.0],
    }
    settings.update(task)
    return System(
        _ASSETS / f"realaigym_{robot}.xml",
        timestep=timestep,
        name=f"realaigym-{robot}",
        origin=f"builtin:realaigym-{robot}",
        analytic=analytic_model(robot, NOMINAL, timestep),
        **settings,
    )


def realaigym_acrobot() -> System:
    """The RealAIGym acrobot (design C.1, model 1.1; elbow driven, |u| <= 6 N m, shoulder
    passive) planned at :data:`PLANNING_DT` with MuJoCo's RK4.

    Features ``[sin q1, cos q1, sin q2, cos q2, qd1, qd2]``, goal ``[0, -1, 0, 1, 0, 0]``
    (upright at rest), ``Q = diag(1, 1, 1, 1, 0.1, 0.1)``, ``R = 0.01``, ``Qf = 1000 I``,
    H = 300 (3 s), 300 iterations, eps = 0.4 (the arena hands the goal to the LQR, whose
    basin holds these ends); starts: both angles over the full circle, velocities in
    [-1, 1] rad/s. iLQR runs on :func:`analytic_model` (the same RK4 step, in Rust); the
    MJCF itself runs the benchmark's RK4 at 0.002 s
    (``System(ASSETS / "realaigym_acrobot.xml", ...)``)."""
    return _system("acrobot", PLANNING_DT)


def realaigym_pendubot() -> System:
    """The RealAIGym pendubot (shoulder driven, |u| <= 6 N m, elbow passive), with the task of
    :func:`realaigym_acrobot`."""
    return _system("pendubot", PLANNING_DT)


def robot_system(robot: str, **task: Any) -> System:
    """The built-in system of ``robot`` (``"acrobot"`` or ``"pendubot"``); keyword ``task``
    settings (e.g. ``R=[1.0]``) replace the built-in's."""
    if robot not in ROBOTS:
        raise InvalidArgumentError(f"robot must be one of {ROBOTS}, got {robot!r}")
    return _system(robot, PLANNING_DT, **task)
