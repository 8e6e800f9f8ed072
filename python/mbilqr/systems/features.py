"""State features of a MuJoCo model and their Jacobians.

The features ``x`` are built from ``(qpos, qvel)`` joint by joint, in the model's joint order: an
*angle* joint ``q`` gives ``[sin q, cos q]``, any other joint gives ``q``; the velocities
``qvel`` follow. Back from features, an angle is ``q = atan2(sin q, cos q)``. The Jacobians are
``T = dx/d(q, v)`` (``d(sin q, cos q)/dq = (cos q, -sin q)``) and ``P = d(q, v)/dx``
(``dq/d(s, c) = (c, -s)/(s^2 + c^2)``).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt

from mbilqr.errors import InvalidArgumentError, ShapeError
from mbilqr.systems.model import joint_name

__all__ = ["FeatureMap"]

FloatArray = npt.NDArray[np.float64]


class FeatureMap:
    """The map between a model's ``(qpos, qvel)`` and its features; see the module docs.

    ``joint_names``, ``angle_joints`` and ``names`` (one per feature) describe it; ``dim`` is
    the number of features n.
    """

    def __init__(self, model: mujoco.MjModel, angle_joints: Sequence[str]) -> None:
        """Index maps for ``model`` with the hinges ``angle_joints`` as ``[sin q, cos q]``;
        InvalidArgumentError for an unknown joint or an angle joint that is no hinge."""
        self.nq, self.nv = int(model.nq), int(model.nv)
        self.joint_names: tuple[str, ...] = tuple(joint_name(model, j) for j in range(model.njnt))
        self.angle_joints: tuple[str, ...] = tuple(angle_joints)
        unknown = [j for j in self.angle_joints if j not in set(self.joint_names)]
        if unknown:
            raise InvalidArgumentError(
                f"unknown angle joint(s) {unknown}; the model's joints are {list(self.joint_names)}"
            )
        sin_rows, lin_rows, ang_cols, lin_cols, names = self._position_layout(model)
        self._sin_rows = np.array(sin_rows, dtype=np.intp)
        self._cos_rows = self._sin_rows + 1
        self._lin_rows = np.array(lin_rows, dtype=np.intp)
        self._ang_cols = np.array(ang_cols, dtype=np.intp)
        self._lin_cols = np.array(lin_cols, dtype=np.intp)
        self._vel_rows = len(names) + np.arange(self.nv)
        self._vel_cols = self.nq + np.arange(self.nv)
        self.names: tuple[str, ...] = (
            *names,
            *(f"{self.joint_names[j]}_vel" for j in np.argsort(model.jnt_dofadr)),
        )
        self.dim: int = len(self.names)

    def _position_layout(
        self, model: mujoco.MjModel
    ) -> tuple[list[int], list[int], list[int], list[int], list[str]]:
        """The feature rows of the sines and of the linear joints, their qpos columns, and the
        position features' names, joint by joint in qpos order."""
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        sin_rows: list[int] = []
        lin_rows: list[int] = []
        ang_cols: list[int] = []
        lin_cols: list[int] = []
        names: list[str] = []
        for j in np.argsort(model.jnt_qposadr):
            joint, adr = self.joint_names[j], int(model.jnt_qposadr[j])
            if joint in self.angle_joints:
                if model.jnt_type[j] != hinge:
                    raise InvalidArgumentError(f"angle joint {joint!r} is not a hinge")
                sin_rows.append(len(names))
                ang_cols.append(adr)
                names += [f"sin({joint})", f"cos({joint})"]
            else:
                lin_rows.append(len(names))
                lin_cols.append(adr)
                names.append(joint)
        return sin_rows, lin_rows, ang_cols, lin_cols, names

    def to_features(self, qpos: npt.ArrayLike, qvel: npt.ArrayLike) -> FloatArray:
        """Features ``x`` (..., n) of joint positions (..., nq) and velocities (..., nv)."""
        q, v = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
        if q.shape[-1:] != (self.nq,) or v.shape[-1:] != (self.nv,):
            raise ShapeError(f"qpos and qvel need trailing sizes {self.nq} and {self.nv}")
        x = np.empty((*np.broadcast_shapes(q.shape[:-1], v.shape[:-1]), self.dim))
        angles = q[..., self._ang_cols]
        x[..., self._sin_rows] = np.sin(angles)
        x[..., self._cos_rows] = np.cos(angles)
        x[..., self._lin_rows] = q[..., self._lin_cols]
        x[..., self._vel_rows] = v
        return x

    def from_features(self, x: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(qpos, qvel)`` of features (..., n); an angle is ``atan2(sin q, cos q)``, in
        (-pi, pi]."""
        features = np.asarray(x, dtype=np.float64)
        if features.shape[-1:] != (self.dim,):
            raise ShapeError(
                f"features need a trailing size of {self.dim}, got shape {features.shape}"
            )
        q = np.empty((*features.shape[:-1], self.nq))
        q[..., self._ang_cols] = np.arctan2(
            features[..., self._sin_rows], features[..., self._cos_rows]
        )
        q[..., self._lin_cols] = features[..., self._lin_rows]
        return q, features[..., self._vel_rows].copy()

    def of_physics(self, states: FloatArray) -> FloatArray:
        """Features of full-physics states (..., 1+nq+nv) ``(time, qpos, qvel)``."""
        return self.to_features(states[..., 1 : 1 + self.nq], states[..., 1 + self.nq :])

    def physics(self, x: FloatArray) -> FloatArray:
        """Full-physics states (..., 1+nq+nv) at time 0 of features (..., n)."""
        qpos, qvel = self.from_features(x)
        return np.concatenate((np.zeros((*qpos.shape[:-1], 1)), qpos, qvel), axis=-1)

    def output_jacobian(self, coords: FloatArray) -> FloatArray:
        """``T = dx/d(q, v)`` (H, n, nq+nv) at coords (H, nq+nv)."""
        T = np.zeros((coords.shape[0], self.dim, coords.shape[1]))
        angles = coords[:, self._ang_cols]
        T[:, self._sin_rows, self._ang_cols] = np.cos(angles)
        T[:, self._cos_rows, self._ang_cols] = -np.sin(angles)
        T[:, self._lin_rows, self._lin_cols] = 1.0
        T[:, self._vel_rows, self._vel_cols] = 1.0
        return T

    def input_jacobian(self, x: FloatArray) -> FloatArray:
        """``P = d(q, v)/dx`` (H, nq+nv, n) at features x (H, n)."""
        P = np.zeros((x.shape[0], self.nq + self.nv, self.dim))
        s, c = x[:, self._sin_rows], x[:, self._cos_rows]
        r2 = s * s + c * c
        P[:, self._ang_cols, self._sin_rows] = c / r2
        P[:, self._ang_cols, self._cos_rows] = -s / r2
        P[:, self._lin_cols, self._lin_rows] = 1.0
        P[:, self._vel_cols, self._vel_rows] = 1.0
        return P
