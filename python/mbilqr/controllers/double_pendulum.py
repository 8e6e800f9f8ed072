"""A mbilqr controller behind the RealAIGym double-pendulum controller interface.

The benchmark's simulator and scripts hand a controller the state ``x = [q1, q2, qd1, qd2]``
(q1 from hanging down, q2 relative to link 1) and the time, and take two torques back. This
adapter maps the state to the system's features ``phi(x) = [sin q1, cos q1, sin q2, cos q2,
qd1, qd2]``, applies the feature-space law ``pi`` and returns

    u_n = u_{n-1} + a_n (pi(phi(x_n)) - u_{n-1}),     u_0 = pi(phi(x_0))   (a = 1: no filter)

on the driven joint and exactly 0 on the passive one; ``a_n = a`` everywhere, or, with a
level ``filter_above``, only where the goal switch's cost-to-go ``V(x_n)`` exceeds it
(``a_n = 1`` nearer the goal, where a lag would cost the stabiliser its margin under
measurement noise). The filter starts from the law's first output: from rest, a
filter started at 0 would ramp up to it in jumps. The state the law sees may be the
measured one, or built from it: the velocities differenced from the angles
(:class:`~mbilqr.controllers.velocity.PositionDifference`), then, below a level of the
switch's cost-to-go, carried forward over the adapter's last outputs
(:class:`~mbilqr.controllers.prediction.DelayPrediction`). The law is the arena's composition of a
memory's controller (:func:`arena_law`): the LQR at the goal where its cost-to-go is below
``rho``; a brake on the driven joint where the pendulum's energy is more than ``brake`` above
the upright state's (:class:`EnergyBrake`); the memory's law elsewhere.

It offers both of the benchmark's call conventions, duck-typed (their package is not a
dependency): ``get_control_output(x, t)``, ``init()``, ``reset()``, ``save(dir)`` for their
simulator and benchmarker, the underscore forms ``get_control_output_``, ``init_``,
``reset_``, ``save_`` and ``set_goal``, ``set_start``, ``set_parameters`` for their
global-policy wrapper; and ``start(runs)``, ``act(X, t)`` for mbilqr's own lockstep runs of
many episodes (:mod:`mbilqr.experiments.realaigym`).
"""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr import _core
from mbilqr.checks import finite, positive
from mbilqr.controllers.base import BaseController, ControllerProtocol
from mbilqr.controllers.lqr import BasinSwitch, GoalLqr
from mbilqr.controllers.prediction import DelayPrediction
from mbilqr.controllers.velocity import PositionDifference
from mbilqr.errors import InvalidArgumentError, NonFiniteError, ShapeError, SystemMismatchError
from mbilqr.systems import System, load_system
from mbilqr.systems.realaigym import NOMINAL, Parameters

__all__ = [
    "ARENA_DEFAULTS",
    "VELOCITIES",
    "AngleBasinSwitch",
    "DoublePendulumController",
    "EnergyBrake",
    "arena_law",
    "consulted",
]

FloatArray = npt.NDArray[np.float64]

ARENA_DEFAULTS: dict[str, Any] = {
    "variant": "C-TI-FF",
    "k": 1,
    "selection": "nearest",
    "rho": None,
    "blend": 1.0,
    "lqr_R": None,
    "brake": None,
    "brake_gain": 1.0,
    "filter": 1.0,
    "filter_above": None,
    "velocity": "measured",
    "predict": 0,
    "predict_below": None,
}
"""How a memory is run in the arena unless its ``meta["realaigym"]`` says otherwise: the
memory's ``variant``, ``k`` neighbours and ``selection``; ``rho`` the goal LQR's switching
level (None: no switch), ``blend`` the share of it below which the LQR acts alone
(:class:`AngleBasinSwitch`; 1: a plain switch) and ``lqr_R`` its control weight (None: the
system's ``R``);
``brake`` the energy above the upright state's (J) beyond which :class:`EnergyBrake` brakes
with gain ``brake_gain`` (None: no brake); ``filter`` the output filter's gain ``a`` (1:
none) and ``filter_above`` the switch's cost-to-go above which it acts (None: everywhere);
``velocity`` the velocities the law sees: ``"measured"``, or ``"differenced"`` from the
measured angles (:class:`~mbilqr.controllers.velocity.PositionDifference`); ``predict`` the
number of the adapter's last outputs over which the state is carried forward
(:class:`~mbilqr.controllers.prediction.DelayPrediction`; 0: none) and ``predict_below`` the
switch's cost-to-go below which the law sees the prediction (None: everywhere)."""

VELOCITIES = ("measured", "differenced")
"""The adapter's ``velocity`` settings."""


class AngleBasinSwitch(BasinSwitch):
    """``lqr(x)`` where the goal LQR's cost-to-go in wrapped angle coordinates,
    ``V(d) = d' T'PT d`` with ``d = (wrap(q1 - pi), wrap(q2), qd1, qd2)`` and ``T`` the
    features' Jacobian at the goal, is at most ``blend rho``; ``outer(x)`` where it is above
    ``rho``; between them the blend ``lam lqr(x) + (1 - lam) outer(x)``,
    ``lam = (rho - V) / ((1 - blend) rho)``, so that the torque does not jump where the
    switch takes over (``blend = 1``: a plain switch at ``rho``). (The feature form
    ``(x - x_G)' P (x - x_G)`` sees a state hanging down as close: ``P`` is small along
    ``cos q``, to which the linearization is blind.)"""

    def __init__(
        self, lqr: GoalLqr, rho: float, outer: ControllerProtocol, blend: float = 1.0
    ) -> None:
        super().__init__(lqr, rho, outer)
        self.blend = positive("blend", blend)
        if self.blend > 1:
            raise InvalidArgumentError(f"blend must be in (0, 1], got {blend!r}")
        self._band = (1.0 - self.blend) * self.rho
        jacobian = np.zeros((6, 4))
        jacobian[0, 0], jacobian[2, 1], jacobian[4, 2], jacobian[5, 3] = -1.0, 1.0, 1.0, 1.0
        self._p = jacobian.T @ lqr.P @ jacobian
        self._rows = tuple(tuple(row) for row in self._p.tolist())
        if lqr.K.shape[0] != 1:
            raise InvalidArgumentError("the angle switch serves one control")
        self._gain = tuple(lqr.K[0].tolist())
        self._goal = tuple(lqr.goal.tolist())
        self._low, self._high = float(lqr.lower[0]), float(lqr.upper[0])

    def value(self, x: tuple[float, ...], /) -> float:
        """``V(d)`` of one feature state given as six floats."""
        s1, c1, s2, c2, v1, v2 = x
        a, b = math.atan2(-s1, -c1), math.atan2(s2, c2)
        p = self._rows
        return float(
            p[0][0] * a * a
            + p[1][1] * b * b
            + p[2][2] * v1 * v1
            + p[3][3] * v2 * v2
            + 2.0 * (p[0][1] * a * b + p[0][2] * a * v1 + p[0][3] * a * v2)
            + 2.0 * (p[1][2] * b * v1 + p[1][3] * b * v2 + p[2][3] * v1 * v2)
        )

    def __call__(self, x: npt.ArrayLike, /) -> FloatArray:
        """The control for one feature state (6,)."""
        values = np.asarray(x, dtype=np.float64)
        s1, c1, s2, c2, v1, v2 = floats = tuple(values.tolist())
        value = self.value(floats)
        if value > self.rho:
            return np.asarray(self.outer(values), dtype=np.float64)
        k, g = self._gain, self._goal
        feedback = -(
            k[0] * (s1 - g[0])
            + k[1] * (c1 - g[1])
            + k[2] * (s2 - g[2])
            + k[3] * (c2 - g[3])
            + k[4] * (v1 - g[4])
            + k[5] * (v2 - g[5])
        )
        u = min(max(feedback, self._low), self._high)
        weight = 1.0 if self._band == 0.0 else min((self.rho - value) / self._band, 1.0)
        if weight < 1.0:
            u = weight * u + (1.0 - weight) * float(np.asarray(self.outer(values))[0])
        return np.array((u,))

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, 1) for independent feature states (B, 6); the outer controller is
        called only on the rows where it takes part (:meth:`consults`)."""
        return self.batch_values(X)[0]

    def batch_values(self, X: npt.ArrayLike, /) -> tuple[FloatArray, FloatArray]:
        """:meth:`batch` and :meth:`values` of feature states (B, 6) at once."""
        states = np.ascontiguousarray(X, dtype=np.float64)
        value = self.values(states)
        inside = value <= self.rho
        weight = np.zeros(len(states))
        weight[inside] = (
            1.0 if self._band == 0.0 else np.minimum((self.rho - value[inside]) / self._band, 1.0)
        )
        U = np.zeros((len(states), 1))
        outer = weight < 1.0
        if outer.any():
            U[outer] = np.asarray(self.outer.batch(states[outer]), dtype=np.float64).reshape(-1, 1)
        if inside.any():
            w = weight[inside, None]
            U[inside] = w * self.lqr.batch(states[inside]) + (1.0 - w) * U[inside]
        return U, value

    def consults(self, X: FloatArray) -> npt.NDArray[np.bool_]:
        """Where the outer controller takes part in the control of feature states (B, 6):
        ``V(d) > blend rho`` (and where the outer controller consults its own, when it says)."""
        out: npt.NDArray[np.bool_] = self.values(X) > self.blend * self.rho
        return _consults(self.outer, X, out)

    def values(self, X: FloatArray) -> FloatArray:
        """``V(d)`` (B,) of feature states (B, 6)."""
        d = np.empty((len(X), 4))
        np.arctan2(-X[:, 0], -X[:, 1], out=d[:, 0])
        np.arctan2(X[:, 2], X[:, 3], out=d[:, 1])
        d[:, 2:] = X[:, 4:]
        out: FloatArray = np.einsum("bi,ij,bj->b", d, self._p, d)
        return out

    def inside(self, X: FloatArray) -> npt.NDArray[np.bool_]:
        """Where the LQR takes part: ``V(d) <= rho`` for feature states (B, 6)."""
        inside: npt.NDArray[np.bool_] = self.values(X) <= self.rho
        return inside

    def fresh(self) -> AngleBasinSwitch:
        """The same switch over a fresh copy of the outer controller."""
        outer: Any = self.outer.fresh()
        return AngleBasinSwitch(self.lqr, self.rho, outer, self.blend)


class EnergyBrake(BaseController):
    """``u = clip(-c qd_d, lower, upper)`` on the driven joint ``d`` where the energy of the
    nominal plant,

        E(x) = 1/2 qd' M(q2) qd - (m1 r1 + m2 l1) g cos q1 - m2 r2 g cos(q1 + q2),

    is more than ``level`` above the upright state's ``E_up = (m1 r1 + m2 l1) g + m2 r2 g``;
    ``outer(x)`` elsewhere. Braking takes the power ``-c qd_d^2 <= 0`` out of a frictionless
    plant, so above the level the energy can only fall: out of the memory's coverage at high
    speed (where a reset can leave the pendulum) nothing spins it up further."""

    def __init__(
        self,
        outer: ControllerProtocol,
        driven: int,
        level: float,
        gain: float,
        bounds: tuple[float, float],
        parameters: Parameters = NOMINAL,
    ) -> None:
        if driven not in (0, 1):
            raise InvalidArgumentError(f"driven must be 0 or 1, got {driven!r}")
        self.outer, self.driven = outer, int(driven)
        self.level, self.gain = float(finite("brake", level)), positive("brake_gain", gain)
        self._low, self._high = float(bounds[0]), float(bounds[1])
        p = parameters
        self._h = p.m2 * p.l1 * p.r2
        self._m = (p.I1 + p.I2 + p.m2 * p.l1 * p.l1, p.I2)
        self._g = ((p.m1 * p.r1 + p.m2 * p.l1) * p.g, p.m2 * p.r2 * p.g)
        self._limit = self._g[0] + self._g[1] + self.level

    @property
    def stateful(self) -> bool:  # type: ignore[override]
        """Whether the outer controller is."""
        return bool(self.outer.stateful)

    def energy(self, X: FloatArray) -> FloatArray:
        """``E(x)`` (B,) of feature states (B, 6)."""
        s1, c1, s2, c2, v1, v2 = X.T
        m11 = self._m[0] + 2.0 * self._h * c2
        m12 = self._m[1] + self._h * c2
        kinetic = 0.5 * (m11 * v1 * v1 + 2.0 * m12 * v1 * v2 + self._m[1] * v2 * v2)
        out: FloatArray = kinetic - self._g[0] * c1 - self._g[1] * (c1 * c2 - s1 * s2)
        return out

    def __call__(self, x: npt.ArrayLike, /) -> FloatArray:
        """The control for one feature state (6,)."""
        values = np.asarray(x, dtype=np.float64)
        s1, c1, s2, c2, v1, v2 = values.tolist()
        m11 = self._m[0] + 2.0 * self._h * c2
        m12 = self._m[1] + self._h * c2
        kinetic = 0.5 * (m11 * v1 * v1 + 2.0 * m12 * v1 * v2 + self._m[1] * v2 * v2)
        if kinetic - self._g[0] * c1 - self._g[1] * (c1 * c2 - s1 * s2) > self._limit:
            brake = -self.gain * (v1 if self.driven == 0 else v2)
            return np.array((min(max(brake, self._low), self._high),))
        return np.asarray(self.outer(values), dtype=np.float64)

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, 1) of independent feature states (B, 6); the outer controller is
        called only on the rows below the level."""
        states = np.ascontiguousarray(X, dtype=np.float64)
        hot = self.energy(states) > self._limit
        U = np.zeros((len(states), 1))
        if not hot.all():
            U[~hot] = np.asarray(self.outer.batch(states[~hot]), dtype=np.float64).reshape(-1, 1)
        U[hot, 0] = np.clip(-self.gain * states[hot, 4 + self.driven], self._low, self._high)
        return U

    def consults(self, X: FloatArray) -> npt.NDArray[np.bool_]:
        """Where the outer controller takes part in the control of feature states (B, 6):
        at most ``level`` above the upright state's energy."""
        out: npt.NDArray[np.bool_] = self.energy(X) <= self._limit
        return _consults(self.outer, X, out)

    def reset(self) -> None:
        """Resets the outer controller."""
        self.outer.reset()

    def fresh(self) -> EnergyBrake:
        """The same brake over a fresh copy of the outer controller."""
        twin = copy.copy(self)
        twin.outer = self.outer.fresh()
        return twin


def _consults(outer: Any, X: FloatArray, where: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """``where``, narrowed by ``outer.consults(X)`` when the outer controller has it."""
    inner = getattr(outer, "consults", None)
    if inner is None or not where.any():
        return where
    out: npt.NDArray[np.bool_] = np.array(where, copy=True)
    out[where] = inner(X[where])
    return out


def consulted(law: Any, X: FloatArray) -> npt.NDArray[np.bool_]:
    """Where the innermost controller of ``law`` (a chain of :class:`AngleBasinSwitch` and
    :class:`EnergyBrake` around a memory's controller, or that controller alone) takes part
    in the control of feature states (B, 6): elsewhere the law's output does not depend on
    it, so a memory that gives the same control at every consulted state of a run gives the
    same run."""
    return _consults(law, X, np.ones(len(X), dtype=bool))


def arena_law(memory: Any, system: System, settings: dict[str, Any]) -> ControllerProtocol:
    """The feature-space law of ``settings`` (keys of :data:`ARENA_DEFAULTS`) over ``memory``
    (an :class:`mbilqr.Memory` or the core's, anything with their ``controller`` method):
    its controller, inside an :class:`EnergyBrake` when ``brake`` is set, inside an
    :class:`AngleBasinSwitch` to the goal LQR when ``rho`` is set."""
    unknown = set(settings) - set(ARENA_DEFAULTS) - {"robot"}
    if unknown:
        raise InvalidArgumentError(f"unknown arena settings {sorted(unknown)}")
    merged = {**ARENA_DEFAULTS, **settings}
    law: ControllerProtocol = memory.controller(
        merged["variant"], merged["k"], selection=merged["selection"]
    )
    if merged["brake"] is not None:
        driven = int(system.model.actuator_trnid[0, 0])
        bounds = (float(system.lower[0]), float(system.upper[0]))
        law = EnergyBrake(law, driven, merged["brake"], merged["brake_gain"], bounds)
    if merged["rho"] is not None:
        lqr = GoalLqr(system, None if merged["lqr_R"] is None else [[merged["lqr_R"]]])
        law = AngleBasinSwitch(lqr, positive("rho", merged["rho"]), law, merged["blend"])
    return law


class DoublePendulumController:
    """The RealAIGym interface over a feature-space law of ``system`` (module docs).

    Args:
        law: a controller of ``system``'s features with one control (the driven torque).
        system: the system the law was made for: a double pendulum with two angle joints and
            one actuator (which joint it drives makes the robot).
        filter: the output filter's gain ``a`` in (0, 1]; 1 passes the law through.
        filter_above: the level of the goal switch's cost-to-go above which the filter acts
            (None: everywhere); it needs the law to be an :class:`AngleBasinSwitch`.
        velocity: ``"measured"`` hands the law the measured velocities, ``"differenced"``
            those of :class:`~mbilqr.controllers.velocity.PositionDifference` (which needs the
            calls' times).
        predict: the number of the adapter's last outputs over which
            :class:`~mbilqr.controllers.prediction.DelayPrediction` carries the state forward
            on the nominal plant (0: no prediction; it needs the calls' times).
        predict_below: the level of the goal switch's cost-to-go (of the state before the
            prediction) below which the law sees the prediction (None: everywhere); it needs
            an :class:`AngleBasinSwitch` law.
        settings: what :meth:`save` records besides the filter (the arena settings of a
            loaded memory).
    """

    def __init__(
        self,
        law: ControllerProtocol,
        system: System,
        *,
        filter: float = 1.0,
        filter_above: float | None = None,
        velocity: str = "measured",
        predict: int = 0,
        predict_below: float | None = None,
        settings: dict[str, Any] | None = None,
    ) -> None:
        if system.state_dim != 6 or system.control_dim != 1 or len(system.angle_joints) != 2:
            raise InvalidArgumentError(
                f"a double pendulum has features [sin q1, cos q1, sin q2, cos q2, qd1, qd2] and "
                f"one control; {system.name!r} has {system.feature_names} and "
                f"{system.control_dim} controls"
            )
        gain = positive("filter", filter)
        if gain > 1:
            raise InvalidArgumentError(f"filter must be in (0, 1], got {filter!r}")
        self._switch = law if isinstance(law, AngleBasinSwitch) else None
        if filter_above is not None and self._switch is None:
            raise InvalidArgumentError("filter_above needs a law with a goal switch (rho)")
        self.law, self.system, self.filter = law, system, gain
        self.filter_above = None if filter_above is None else positive("filter_above", filter_above)
        self.driven = int(system.model.actuator_trnid[0, 0])
        self.robot = "acrobot" if self.driven == 1 else "pendubot"
        self.settings = dict(settings or {})
        if velocity not in VELOCITIES:
            raise InvalidArgumentError(f"velocity must be one of {VELOCITIES}, got {velocity!r}")
        self.velocity = velocity
        self._estimate = PositionDifference() if velocity == "differenced" else None
        if isinstance(predict, bool) or not isinstance(predict, (int, np.integer)) or predict < 0:
            raise InvalidArgumentError(f"predict must be an integer >= 0, got {predict!r}")
        if predict_below is not None and self._switch is None:
            raise InvalidArgumentError("predict_below needs a law with a goal switch (rho)")
        self.predict = int(predict)
        self.predict_below = (
            None if predict_below is None else positive("predict_below", predict_below)
        )
        self._prediction = DelayPrediction(self.robot, self.predict) if self.predict else None
        self._first = True
        self.goal: FloatArray = np.array([math.pi, 0.0, 0.0, 0.0])
        self._last = np.zeros((1, 2))
        self.last_features: FloatArray = np.zeros((0, 6))
        """The feature states (B, 6) the law was handed at the last lockstep call."""

    @classmethod
    def load(
        cls, path: str | os.PathLike[str], *, velocity: str | None = None
    ) -> DoublePendulumController:
        """The controller of a memory file exactly as ``mbilqr realaigym score`` runs it: the
        system the memory records, the variant, neighbours, goal switch, filter and velocity
        setting of its ``meta["realaigym"]`` (:data:`ARENA_DEFAULTS` for a memory without
        it), the ``velocity`` given replacing the recorded one.
        SystemMismatchError when the recorded system's settings have changed."""
        memory = _core.Memory.load(path)
        meta = json.loads(memory.meta_json)
        system = load_system(str(meta.get("origin", "")))
        recorded = meta.get("build", {}).get("settings")
        if recorded is not None and recorded != json.loads(json.dumps(system.settings())):
            raise SystemMismatchError(
                f"{path} was built on another version of {system.name!r}; rebuild it"
            )
        settings = dict(meta.get("realaigym", {}))
        settings.pop("robot", None)
        if velocity is not None:
            settings["velocity"] = velocity
        return cls.from_settings(memory, system, settings)

    @classmethod
    def from_settings(
        cls, memory: Any, system: System, settings: dict[str, Any]
    ) -> DoublePendulumController:
        """The controller of the arena ``settings`` (keys of :data:`ARENA_DEFAULTS`) over
        ``memory`` on ``system``: :func:`arena_law` of the law's settings, the filter of
        ``filter`` and ``filter_above``, the velocities of ``velocity``, the prediction of
        ``predict`` and ``predict_below``."""
        adapter = ("filter", "filter_above", "velocity", "predict", "predict_below")
        law = {k: v for k, v in settings.items() if k not in adapter}
        return cls(
            arena_law(memory, system, law),
            system,
            filter=float(settings.get("filter", ARENA_DEFAULTS["filter"])),
            filter_above=settings.get("filter_above", ARENA_DEFAULTS["filter_above"]),
            velocity=str(settings.get("velocity", ARENA_DEFAULTS["velocity"])),
            predict=settings.get("predict", ARENA_DEFAULTS["predict"]),
            predict_below=settings.get("predict_below", ARENA_DEFAULTS["predict_below"]),
            settings=law,
        )

    # -- mbilqr's lockstep runs -------------------------------------------------------------

    @staticmethod
    def features(X: FloatArray) -> FloatArray:
        """``phi(x) = [sin q1, cos q1, sin q2, cos q2, qd1, qd2]`` (B, 6) of states (B, 4)."""
        out: FloatArray = np.empty((len(X), 6))
        np.sin(X[:, 0], out=out[:, 0])
        np.cos(X[:, 0], out=out[:, 1])
        np.sin(X[:, 1], out=out[:, 2])
        np.cos(X[:, 1], out=out[:, 3])
        out[:, 4:] = X[:, 2:]
        return out

    def start(self, runs: int) -> None:
        """Forgets the filter's, the velocity estimate's and the prediction's state and sizes
        them for ``runs`` runs in lockstep."""
        self._last = np.zeros((runs, 2))
        self._first = True
        if self._estimate is not None:
            self._estimate.start()
        if self._prediction is not None:
            self._prediction.start(runs)

    def act(self, X: npt.ArrayLike, t: float = 0.0) -> FloatArray:
        """The torques (B, 2) for states (B, 4) of B runs in lockstep (module docs);
        NonFiniteError when the law returns a non-finite torque."""
        states = np.asarray(X, dtype=np.float64)
        if states.ndim != 2 or states.shape[1] != 4 or states.shape[0] != self._last.shape[0]:
            raise ShapeError(f"X must have shape ({self._last.shape[0]}, 4), got {states.shape}")
        if self._estimate is not None:
            states = self._estimate.states(states, t)
        features = self.features(states)
        if self._prediction is not None:
            features = self._predicted(features, states, t)
        self.last_features = features
        near: npt.NDArray[np.bool_] | None = None
        if self._switch is not None and self.filter_above is not None:
            law, value = self._switch.batch_values(features)
            near = value <= self.filter_above
        else:
            law = self.law.batch(features)
        wanted = np.asarray(law, dtype=np.float64).reshape(-1)
        if wanted.shape[0] != states.shape[0] or not np.isfinite(wanted).all():
            raise NonFiniteError(f"the law returned {wanted!r} for {states.shape[0]} states")
        out = np.zeros_like(self._last)
        if self.filter == 1.0 or self._first:
            out[:, self.driven] = wanted
        else:
            previous = self._last[:, self.driven]
            filtered = previous + self.filter * (wanted - previous)
            out[:, self.driven] = filtered if near is None else np.where(near, wanted, filtered)
        self._last, self._first = out, False
        if self._prediction is not None:
            self._prediction.record(out)
        result: FloatArray = out.copy()
        return result

    def _predicted(self, features: FloatArray, states: FloatArray, t: float | None) -> FloatArray:
        """The features the law sees: those of the prediction (``predict``), where the
        switch's cost-to-go of ``features`` is at most ``predict_below`` (everywhere when it
        is None), ``features`` elsewhere."""
        assert self._prediction is not None
        ahead = self.features(self._prediction.states(states, t))
        if self.predict_below is None or self._switch is None:
            return ahead
        near = self._switch.values(features) <= self.predict_below
        out: FloatArray = np.where(near[:, None], ahead, features)
        return out

    # -- the benchmark's interface ------------------------------------------------------------

    def get_control_output(self, x: npt.ArrayLike, t: float | None = None) -> FloatArray:
        """The two torques for one state ``x = [q1, q2, qd1, qd2]``; the passive one is 0."""
        state = np.asarray(x, dtype=np.float64).reshape(-1)
        if state.shape != (4,):
            raise ShapeError(f"x must have 4 entries [q1, q2, qd1, qd2], got {state.shape}")
        q1, q2, v1, v2 = state.tolist()
        if not all(map(math.isfinite, (q1, q2, v1, v2))):
            raise NonFiniteError(f"x must be finite, got {state.tolist()}")
        if self._last.shape[0] != 1:
            self.start(1)
        if self._estimate is not None:
            v1, v2 = self._estimate.velocities(q1, q2, v1, v2, t)
        features = np.array((math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2), v1, v2))
        if self._prediction is not None:
            ahead = self._prediction.state((q1, q2, v1, v2), t)
            if (
                self.predict_below is None
                or self._switch is None
                or self._switch.value(tuple(features.tolist())) <= self.predict_below
            ):
                q1, q2, v1, v2 = ahead
                features = np.array(
                    (math.sin(q1), math.cos(q1), math.sin(q2), math.cos(q2), v1, v2)
                )
        wanted = np.asarray(self.law(features), dtype=np.float64).reshape(-1)
        if wanted.shape != (1,) or not math.isfinite(wanted[0]):
            raise NonFiniteError(f"the law returned {wanted!r} for {state.tolist()}")
        previous = float(self._last[0, self.driven])
        gain = 1.0 if self._first else self.filter
        if (
            self._switch is not None
            and self.filter_above is not None
            and self._switch.value(tuple(features.tolist())) <= self.filter_above
        ):
            gain = 1.0
        u = float(wanted[0]) if gain == 1.0 else previous + gain * (float(wanted[0]) - previous)
        torques = np.zeros(2)
        torques[self.driven] = u
        self._last[0], self._first = torques, False
        if self._prediction is not None:
            self._prediction.record_one(float(torques[0]), float(torques[1]))
        return torques

    def init(self) -> None:
        """Called by the benchmark before every run: forgets the filter state."""
        self.start(1)

    def reset(self) -> None:
        """Called by the benchmark before every run: forgets the filter state."""
        self.start(1)

    def save(self, save_dir: str | os.PathLike[str]) -> None:
        """Writes ``mbilqr_controller.json`` (the robot and :attr:`arena_settings`) to
        ``save_dir``, created when missing."""
        folder = Path(save_dir)
        folder.mkdir(parents=True, exist_ok=True)
        record = {"robot": self.robot, **self.arena_settings}
        (folder / "mbilqr_controller.json").write_text(json.dumps(record, indent=2) + "\n")

    @property
    def arena_settings(self) -> dict[str, Any]:
        """What the controller runs: the law's settings and the adapter's (the filter, the
        velocities, the prediction), keys of :data:`ARENA_DEFAULTS`."""
        return {
            **self.settings,
            "filter": self.filter,
            "filter_above": self.filter_above,
            "velocity": self.velocity,
            "predict": self.predict,
            "predict_below": self.predict_below,
        }

    def set_goal(self, x: npt.ArrayLike) -> None:
        """Accepts the upright goal ``[pi, 0, 0, 0]`` (angles modulo 2 pi) only: the memory
        was built for it. InvalidArgumentError for another goal."""
        goal = finite("goal", x).reshape(-1)
        if goal.shape != (4,):
            raise ShapeError(f"the goal must have 4 entries, got {goal.shape}")
        off = np.angle(np.exp(1j * (goal[:2] - np.array([math.pi, 0.0]))))
        if np.abs(off).max() > 1e-9 or np.abs(goal[2:]).max() > 1e-9:
            raise InvalidArgumentError(
                f"this memory stabilises the upright state [pi, 0, 0, 0], not {goal.tolist()}"
            )
        self.goal = goal

    def set_start(self, x: npt.ArrayLike) -> None:
        """Accepted and ignored: the memory's law does not depend on the start."""
        finite("start", x)

    def set_parameters(self, *args: Any, **kwargs: Any) -> None:
        """Accepted and ignored: the memory's settings are fixed when it is built."""

    get_control_output_ = get_control_output
    init_ = init
    reset_ = reset
    save_ = save
