"""Disturbances of a closed-loop run: actuator noise, observation noise, pushes and a wrong
model, each of a given size, all deterministic given the evaluation's seed.

At control step k of episode i, with the true physics state ``(q_k, v_k)``:

- the controller sees ``x~_k = phi(q_k + s_o n_q, v_k + s_o n_v)`` (``phi`` the feature map,
  ``n`` standard normal; ``s_o = observation_noise`` in joint units: rad, m, rad/s, m/s);
- the applied control is ``u_k = clip(pi(x~_k) + s_a (upper - lower) n_u)``
  (``s_a = actuator_noise``, a share of the control range);
- every ``push_every_s`` seconds (k = j P, j >= 1, ``P = round(push_every_s / dt)``) the
  velocity of ``push_joint`` jumps by ``+-push`` (a random sign): an impulse ``push`` times
  the joint's inertia;
- the model simulated is the nominal one with every body's mass and inertia scaled by
  ``mass``, every body's centre-of-mass and child-body offset by ``length`` (inertia by
  ``length^2``) and every joint's damping by ``damping`` (:func:`perturbed`); the controller
  keeps the nominal model.

Episode i draws its noise from its own streams ``default_rng([seed, 5, kind, i])``, so an
episode's disturbance depends neither on the other episodes nor on the sizes of the other
kinds, and a size of 0 reproduces the undisturbed run bit for bit.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from typing import Any

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt

from mbilqr.errors import InvalidArgumentError
from mbilqr.systems import System

__all__ = ["KINDS", "Disturbance", "perturbed"]

FloatArray = npt.NDArray[np.float64]

KINDS = ("noise", "observation", "push", "mass", "length", "damping")
"""The disturbance kinds by their short names (the ``mbilqr compare --disturbance`` names):
``noise`` is ``actuator_noise``, ``observation`` is ``observation_noise``."""

_FIELDS = {"noise": "actuator_noise", "observation": "observation_noise"}
_STREAM = 5


@dataclass(frozen=True)
class Disturbance:
    """The sizes of the disturbances of a run (module docs); the defaults disturb nothing.
    ``push_joint`` None is the model's last joint."""

    actuator_noise: float = 0.0
    observation_noise: float = 0.0
    push: float = 0.0
    push_joint: str | None = None
    push_every_s: float = 2.0
    mass: float = 1.0
    length: float = 1.0
    damping: float = 1.0

    def __post_init__(self) -> None:
        for name in ("actuator_noise", "observation_noise", "push"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InvalidArgumentError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("push_every_s", "mass", "length", "damping"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidArgumentError(f"{name} must be a finite number > 0, got {value!r}")

    @classmethod
    def of(cls, kind: str, size: float) -> Disturbance:
        """The disturbance of one kind of :data:`KINDS` at ``size``, e.g. ``of("mass", 1.2)``."""
        if kind not in KINDS:
            raise InvalidArgumentError(f"unknown disturbance {kind!r}; known: {', '.join(KINDS)}")
        sizes: dict[str, Any] = {_FIELDS.get(kind, kind): float(size)}
        return cls(**sizes)

    @property
    def exact_model(self) -> bool:
        """Whether the simulated model is the nominal one (mass, length, damping all 1)."""
        return self.mass == 1.0 and self.length == 1.0 and self.damping == 1.0

    def to_dict(self) -> dict[str, float | str | None]:
        """The sizes as a JSON-ready dict."""
        return asdict(self)

    def push_dof(self, system: System) -> int:
        """The velocity index of ``push_joint`` (InvalidArgumentError for an unknown one)."""
        names = system.joint_names
        joint = names[-1] if self.push_joint is None else self.push_joint
        if joint not in names:
            raise InvalidArgumentError(f"unknown push joint {joint!r}; the joints are {names}")
        return int(system.model.jnt_dofadr[names.index(joint)])

    def draws(
        self, seed: int, episodes: int, steps: int, system: System, first: int = 0
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The standard draws of episodes ``first, ..., first + episodes - 1``: actuator
        (B, steps, m), observation (B, steps, nq + nv) and push signs (B, steps) (zero where
        no push falls), each only when its size is not 0 (else zeros). Episode i's draws
        depend on ``(seed, i)`` alone, so any split of a run's episodes draws the same."""
        m, coords = system.control_dim, system.model.nq + system.model.nv
        actuator = _normal(self.actuator_noise, seed, 0, range(first, first + episodes), (steps, m))
        observation = _normal(
            self.observation_noise, seed, 1, range(first, first + episodes), (steps, coords)
        )
        pushes = np.zeros((episodes, steps))
        period = max(1, round(self.push_every_s / system.timestep))
        if self.push > 0:
            at = np.arange(period, steps, period)
            for row, i in enumerate(range(first, first + episodes)):
                rng = np.random.default_rng([seed, _STREAM, 2, i])
                pushes[row, at] = rng.choice([-1.0, 1.0], size=at.size)
        return actuator, observation, pushes


def _normal(
    size: float, seed: int, kind: int, episodes: range, shape: tuple[int, int]
) -> FloatArray:
    """Standard normal draws (len(episodes), *shape), episode i from ``default_rng([seed, 5,
    kind, i])``; zeros when ``size`` is 0."""
    out = np.zeros((len(episodes), *shape))
    if size > 0:
        for row, i in enumerate(episodes):
            out[row] = np.random.default_rng([seed, _STREAM, kind, i]).standard_normal(shape)
    return out


def perturbed(
    system: System, *, mass: float = 1.0, length: float = 1.0, damping: float = 1.0
) -> System:
    """A copy of ``system`` whose model has every body's mass scaled by ``mass``, its centre
    of mass and child-body offsets by ``length``, its inertia by ``mass length^2``, and every
    joint's damping by ``damping`` (derived constants recomputed by ``mj_setConst``). The copy
    is recompiled from the system's own source, so the nominal system is untouched."""
    twin = copy.deepcopy(system)
    model = twin.model
    bodies = slice(1, model.nbody)
    model.body_mass[bodies] *= mass
    model.body_inertia[bodies] *= mass * length**2
    model.body_ipos[bodies] *= length
    model.body_pos[np.flatnonzero(model.body_parentid > 0)] *= length
    model.dof_damping[:] *= damping
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return twin
