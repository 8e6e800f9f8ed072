"""Energy-based swing-up (Astrom & Furuta 2000) for the pendulum and the cart-pole.

These controllers need **hand-derived physics per system**: the pole's energy, and how the
control changes it, are derived by hand for two model shapes, and the few physical numbers they
need are read from the MuJoCo model. They work on nothing else; a new system needs its own
derivation (which is what the memory of iLQR solutions does without).

**Pendulum** (one hinge about y, its centre of mass at ``p`` below the hinge, qpos = 0 hanging).
With ``I`` the inertia about the hinge, ``m`` the mass and ``c = m |g| p_z`` (``p_z < 0``),

    E(th, thd) = 1/2 I thd^2 + c cos th,        dE/dt = thd (u - b thd),

so ``u = clip(k (E* - E) sign(thd) + b thd)`` pumps the energy towards the goal's ``E*``
(``sign(0) = 1``, so the pendulum at rest at the bottom starts moving).

**Cart-pole** (a slide along x carrying a hinge about y, the pole's centre of mass at ``p``).
The pole's energy in the cart's frame is the pendulum's, and a cart acceleration ``a`` adds the
power ``-m l a cos(th) thd`` with the lever ``l = axis_y p_z`` (the pole's x offset is
``l sin th``), so pushing the cart with a force proportional to
``-(E* - E) sign(l thd cos th)`` pumps the energy; the cart is centred by a PD term:

    u = clip(k_E (E* - E) sign(-l thd cos th) - k_x x - k_v xdot).

Neither law catches the pole: wrap one in :class:`~mbilqr.controllers.BasinSwitch` with the goal
LQR and a verified basin (:func:`mbilqr.evaluation.verify_basin`), or in
:class:`~mbilqr.controllers.UprightSwitch`, which catches by the pole's angle and rate alone
(what the cart-pole needs: docs/compare.md).
"""

from __future__ import annotations

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt

from mbilqr.checks import positive
from mbilqr.controllers.base import BatchController
from mbilqr.errors import InvalidArgumentError, ModelError
from mbilqr.systems import System

__all__ = ["CartPoleSwingUp", "PendulumSwingUp", "PoleParameters", "pole_parameters", "swing_up"]

FloatArray = npt.NDArray[np.float64]

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)


class PoleParameters:
    """The pole's physics as the energy laws use it, read from the MuJoCo model: the inertia
    ``I`` about the hinge (the mass matrix's hinge entry), the mass ``m``, the centre of mass
    ``p`` in the pole's body frame, ``c = m |g| p_z`` (so ``V = c cos th``), the lever
    ``l = axis_y p_z`` and the hinge's damping ``b``."""

    def __init__(
        self, inertia: float, mass: float, com: FloatArray, axis_y: float, g: float, damping: float
    ) -> None:
        self.inertia, self.mass, self.damping = inertia, mass, damping
        self.com = com
        self.c = mass * g * float(com[2])
        self.lever = axis_y * float(com[2])

    def energy(self, th: FloatArray, thd: FloatArray) -> FloatArray:
        """``E = 1/2 I thd^2 + c cos th`` (the pole's energy with its hinge at rest)."""
        E: FloatArray = 0.5 * self.inertia * thd**2 + self.c * np.cos(th)
        return E


def pole_parameters(system: System, hinge: str) -> PoleParameters:
    """:class:`PoleParameters` of the body that the hinge joint ``hinge`` moves; ModelError
    unless the hinge turns about the y axis with gravity along -z."""
    model = system.model
    j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, hinge)
    if j < 0 or model.jnt_type[j] != _HINGE:
        raise ModelError(f"the energy swing-up needs a hinge joint named {hinge!r}")
    axis = model.jnt_axis[j]
    gravity = model.opt.gravity
    if abs(abs(axis[1]) - 1.0) > 1e-12 or np.any(gravity[:2] != 0.0) or gravity[2] >= 0.0:
        raise ModelError("the energy swing-up is derived for a hinge about y, gravity along -z")
    body = int(model.jnt_bodyid[j])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    dof = int(model.jnt_dofadr[j])
    return PoleParameters(
        inertia=float(M[dof, dof]),
        mass=float(model.body_mass[body]),
        com=np.asarray(model.body_ipos[body] - model.jnt_pos[j], dtype=np.float64),
        axis_y=float(axis[1]),
        g=float(-gravity[2]),
        damping=float(model.dof_damping[dof]),
    )


def _joints(system: System) -> list[tuple[int, str]]:
    """``(type, name)`` of each joint of ``system``, in order."""
    return [
        (int(system.model.jnt_type[j]), system.joint_names[j]) for j in range(system.model.njnt)
    ]


def _sign(values: FloatArray) -> FloatArray:
    """``sign(v)`` with ``sign(0) = 1``."""
    return np.where(values >= 0.0, 1.0, -1.0)


class PendulumSwingUp(BatchController):
    """``u = clip(k (E* - E) sign(thd) + b thd)`` for a single-hinge pendulum (module docs);
    ``gain`` is k (control units per joule), ``E*`` the goal's energy. The default k = 10 is in
    the middle of the gains {5, 10, 20} that swing up all 100 starts of ``benches/energy_grid.py``
    on the built-in pendulum (k = 2 swings up 2 %)."""

    def __init__(self, system: System, gain: float = 10.0) -> None:
        if _joints(system) != [(_HINGE, system.joint_names[0])]:
            raise InvalidArgumentError(
                "PendulumSwingUp is derived by hand for a single-hinge pendulum; "
                f"{system.name!r} has the joints {list(system.joint_names)}"
            )
        self.pole = pole_parameters(system, system.joint_names[0])
        self.gain = positive("gain", gain)
        self.features = system.features
        self.target = float(self.energy(system.goal[None])[0])
        self.lower, self.upper = system.lower.copy(), system.upper.copy()

    def energy(self, X: npt.ArrayLike) -> FloatArray:
        """The pendulum's energy ``E`` of states (B, n)."""
        qpos, qvel = self.features.from_features(X)
        return self.pole.energy(qpos[..., 0], qvel[..., 0])

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, 1) for states (B, n)."""
        _, qvel = self.features.from_features(X)
        thd = qvel[:, 0]
        pump = self.gain * (self.target - self.energy(X)) * _sign(thd)
        U: FloatArray = np.clip((pump + self.pole.damping * thd)[:, None], self.lower, self.upper)
        return U


class CartPoleSwingUp(BatchController):
    """``u = clip(k_E (E* - E) sign(-l thd cos th) - k_x x - k_v xdot)`` for a cart (a slide
    along x) carrying a pole (a hinge about y) (module docs); ``E*`` is the goal's energy.

    The default gains are the best of the grid of ``benches/energy_grid.py`` (100 starts of
    the built-in cart-pole, the goal LQR catching by the pole's angle and rate,
    :class:`~mbilqr.controllers.UprightSwitch`; docs/compare.md). Caught inside the verified
    basin instead, few swing-ups end at the goal: the pole rarely passes through that small
    region with the cart centred and at rest."""

    def __init__(
        self,
        system: System,
        energy_gain: float = 5.0,
        centring: float = 1.0,
        damping: float = 1.0,
    ) -> None:
        joints = _joints(system)
        if [kind for kind, _ in joints] != [_SLIDE, _HINGE]:
            raise InvalidArgumentError(
                "CartPoleSwingUp is derived by hand for a cart (slide) carrying a pole (hinge); "
                f"{system.name!r} has the joints {list(system.joint_names)}"
            )
        self.pole = pole_parameters(system, joints[1][1])
        self.energy_gain = positive("energy_gain", energy_gain)
        self.centring, self.damping = positive("centring", centring), positive("damping", damping)
        self.features = system.features
        self.target = float(self.energy(system.goal[None])[0])
        self.lower, self.upper = system.lower.copy(), system.upper.copy()

    def energy(self, X: npt.ArrayLike) -> FloatArray:
        """The pole's energy ``E`` in the cart's frame of states (B, n)."""
        qpos, qvel = self.features.from_features(X)
        return self.pole.energy(qpos[..., 1], qvel[..., 1])

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, 1) for states (B, n)."""
        qpos, qvel = self.features.from_features(X)
        direction = _sign(-self.pole.lever * qvel[:, 1] * np.cos(qpos[:, 1]))
        pump = self.energy_gain * (self.target - self.energy(X)) * direction
        centre = self.centring * qpos[:, 0] + self.damping * qvel[:, 0]
        U: FloatArray = np.clip((pump - centre)[:, None], self.lower, self.upper)
        return U


def swing_up(system: System, **gains: float) -> PendulumSwingUp | CartPoleSwingUp:
    """The energy swing-up derived for ``system``'s shape (a single-hinge pendulum or a
    cart-pole), with ``gains`` passed to its constructor; InvalidArgumentError for any other
    system (there is no energy law for it: it needs its own hand derivation) or a gain that the
    law does not have."""
    kinds = [kind for kind, _ in _joints(system)]
    law: type[PendulumSwingUp] | type[CartPoleSwingUp]
    if kinds == [_HINGE]:
        law, names = PendulumSwingUp, {"gain"}
    elif kinds == [_SLIDE, _HINGE]:
        law, names = CartPoleSwingUp, {"energy_gain", "centring", "damping"}
    else:
        raise InvalidArgumentError(
            f"no energy swing-up is derived for {system.name!r} (joints "
            f"{list(system.joint_names)}): it is hand-derived for a single-hinge pendulum and a "
            "cart-pole only"
        )
    unknown = sorted(set(gains) - names)
    if unknown:
        raise InvalidArgumentError(
            f"{law.__name__} has no gain {', '.join(unknown)}; "
            f"its gains: {', '.join(sorted(names))}"
        )
    return law(system, **gains)
