"""A MuJoCo model as an iLQR problem: state features, the task, and batched dynamics.

The state features ``x`` are built from MuJoCo's ``(qpos, qvel)`` joint by joint, in the model's
joint order: an *angle* joint ``q`` gives ``[sin q, cos q]``, any other joint gives ``q``; the
velocities ``qvel`` follow. Back from features, an angle is ``q = atan2(sin q, cos q)``.

The dynamics ``x_{k+1} = f(x_k, u_k)`` is one MuJoCo step of the model. Its Jacobians in feature
space come by the chain rule

    A_k = T(q_{k+1}, v_{k+1}) A^mj_k P(x_k),        B_k = T(q_{k+1}, v_{k+1}) B^mj_k,

where ``A^mj, B^mj`` are MuJoCo's forward-difference transition derivatives in ``(qpos, qvel)``
(those of ``mujoco.mjd_transitionFD`` with ``eps = 1e-6``, bit for bit), ``T = dx/d(q, v)``
(``d(sin q, cos q)/dq = (cos q, -sin q)``) and ``P = d(q, v)/dx``
(``dq/d(s, c) = (c, -s)/(s^2 + c^2)``). All the perturbed one-step simulations of a trajectory
run in a single batched ``mujoco.rollout`` call, which also yields the successor states.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
from mujoco import rollout as mj_rollout

from mbilqr._core import ILQR, Solution
from mbilqr.errors import (
    InvalidArgumentError,
    ModelError,
    NonFiniteError,
    NotPositiveDefiniteError,
    ShapeError,
)

__all__ = ["System"]

FloatArray = npt.NDArray[np.float64]
Rng = np.random.Generator | int | None

_FULL_PHYSICS = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
_FD_EPS = 1e-6
_SUPPORTED_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def _load_model(model: str | os.PathLike[str]) -> tuple[mujoco.MjModel, str]:
    """Compiles an MJCF path or XML string; returns the model and the source to pickle.

    A string whose first non-blank character is ``<`` is XML; anything else is a path (kept
    absolute, so a pickled system reloads it from any working directory).
    """
    if isinstance(model, str) and model.lstrip().startswith("<"):
        try:
            return mujoco.MjModel.from_xml_string(model), model
        except ValueError as e:
            raise ModelError(f"the MJCF XML does not compile: {e}") from e
    path = Path(model).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"no MJCF file at {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path)), str(path)
    except ValueError as e:
        raise ModelError(f"the MJCF file {path} does not compile: {e}") from e


def _check_model(model: mujoco.MjModel) -> None:
    """Raises ModelError unless the model has actuators, only hinge/slide joints, control limits
    on every actuator, and a physics state of exactly (time, qpos, qvel)."""
    if model.nu == 0:
        raise ModelError("the model has no actuator, so there is nothing to control")
    if model.njnt == 0:
        raise ModelError("the model has no joint, so it has no state")
    bad = [
        _joint_name(model, j)
        for j in range(model.njnt)
        if model.jnt_type[j] not in _SUPPORTED_JOINTS
    ]
    if bad:
        raise ModelError(f"only hinge and slide joints are supported; not {bad}")
    unlimited = [i for i in range(model.nu) if not model.actuator_ctrllimited[i]]
    if unlimited:
        raise ModelError(f"actuators {unlimited} have no ctrlrange; iLQR needs control bounds")
    if mujoco.mj_stateSize(model, _FULL_PHYSICS) != 1 + model.nq + model.nv:
        raise ModelError(
            "models with actuator activations, delays or plugin state are not supported"
        )


def _joint_name(model: mujoco.MjModel, j: int) -> str:
    """The joint's name, or ``joint<j>`` when it has none."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"


def _finite(name: str, value: npt.ArrayLike) -> FloatArray:
    """``value`` as a float64 array; NonFiniteError if it holds NaN or an infinity."""
    array = np.array(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise NonFiniteError(f"{name} must be finite")
    return array


def _weight(name: str, value: npt.ArrayLike, size: int, definite: bool) -> FloatArray:
    """A size x size symmetric weight from a diagonal (1-D) or a full matrix (2-D); checks that
    it is positive semidefinite (definite: positive definite)."""
    array = _finite(name, value)
    if array.ndim == 1 and array.shape == (size,):
        array = np.diag(array)
    if array.shape != (size, size):
        raise ShapeError(
            f"{name} must be a diagonal of length {size} or a {size} x {size} matrix, "
            f"got shape {array.shape}"
        )
    if not np.allclose(array, array.T, rtol=1e-12, atol=0.0):
        raise NotPositiveDefiniteError(f"{name} must be symmetric")
    smallest = float(np.linalg.eigvalsh(array)[0])
    if smallest < 0.0 or (definite and smallest <= 0.0):
        kind = "positive definite" if definite else "positive semidefinite"
        raise NotPositiveDefiniteError(
            f"{name} must be {kind}; its smallest eigenvalue is {smallest}"
        )
    return array


class System:
    """A MuJoCo model with the iLQR task on it, usable as batched ``mbilqr.ILQR`` dynamics.

    Args:
        model: an MJCF file path, or the MJCF XML itself (a string starting with ``<``). Joints
            must be hinges or slides; every actuator needs a ``ctrlrange``; no activations.
        angle_joints: names of the (hinge) joints represented as ``[sin q, cos q]``.
        goal: the goal x_G in features (``state_dim``).
        Q, R, Qf: the weights of ``J = sum_k (x_k - x_G)'Q(x_k - x_G) + u_k'R u_k
            + (x_H - x_G)'Qf(x_H - x_G)``; each a diagonal (1-D) or a full matrix.
        horizon: H, the number of control steps.
        eps: a solution is a success when ``||x_H - x_G||_2 <= eps``.
        start_low, start_high: the start region, a box in ``(qpos, qvel)`` (length
            ``nq + nv``, angles in radians) sampled uniformly by :meth:`sample_starts`.
        iterations: the iLQR iteration cap.
        timestep: overrides the model's ``opt.timestep`` (s) when given.
        name: a label (the model's name by default).

    Attributes ``state_dim`` (n), ``control_dim`` (m), ``lower`` and ``upper`` (the actuators'
    ctrlrange, shape (m,)) are what ``mbilqr.ILQR`` reads. Instances pickle by their
    constructor arguments; a path-based model is recompiled from the path on unpickling.
    """

    def __init__(
        self,
        model: str | os.PathLike[str],
        *,
        angle_joints: Sequence[str] = (),
        goal: npt.ArrayLike,
        Q: npt.ArrayLike,
        R: npt.ArrayLike,
        Qf: npt.ArrayLike,
        horizon: int,
        eps: float,
        start_low: npt.ArrayLike,
        start_high: npt.ArrayLike,
        iterations: int = 100,
        timestep: float | None = None,
        name: str | None = None,
    ) -> None:
        self.model, source = _load_model(model)
        _check_model(self.model)
        if timestep is not None:
            if not (isinstance(timestep, (int, float)) and np.isfinite(timestep) and timestep > 0):
                raise InvalidArgumentError(f"timestep must be a positive number, got {timestep!r}")
            self.model.opt.timestep = float(timestep)
        self.name: str = (
            name if name is not None else (self.model.names.split(b"\0")[0].decode() or "model")
        )
        self.joint_names: tuple[str, ...] = tuple(
            _joint_name(self.model, j) for j in range(self.model.njnt)
        )
        self.angle_joints: tuple[str, ...] = tuple(angle_joints)
        self._layout_features()
        self.control_dim: int = int(self.model.nu)
        self.lower: FloatArray = self.model.actuator_ctrlrange[:, 0].copy()
        self.upper: FloatArray = self.model.actuator_ctrlrange[:, 1].copy()
        self._set_task(goal, Q, R, Qf, horizon, eps, iterations)
        self._set_region(start_low, start_high)
        self._data = mujoco.MjData(self.model)
        self._roller = mj_rollout.Rollout(nthread=0)
        self._model_lists: dict[int, list[mujoco.MjModel]] = {}
        self._last: tuple[FloatArray, FloatArray, FloatArray] = (
            np.empty(0),
            np.empty(0),
            np.empty(0),
        )
        self._args: dict[str, Any] = {
            "model": source,
            "angle_joints": self.angle_joints,
            "goal": self.goal,
            "Q": self.Q,
            "R": self.R,
            "Qf": self.Qf,
            "horizon": self.horizon,
            "eps": self.eps,
            "start_low": self.start_low,
            "start_high": self.start_high,
            "iterations": self.iterations,
            "timestep": self.timestep,
            "name": self.name,
        }

    # -- construction ---------------------------------------------------------------------

    def _layout_features(self) -> None:
        """Index maps between (qpos, qvel) and the features, and the feature names."""
        known = set(self.joint_names)
        unknown = [j for j in self.angle_joints if j not in known]
        if unknown:
            raise InvalidArgumentError(
                f"unknown angle joint(s) {unknown}; the model's joints are {list(self.joint_names)}"
            )
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        sin_rows: list[int] = []
        lin_rows: list[int] = []
        ang_cols: list[int] = []
        lin_cols: list[int] = []
        names: list[str] = []
        for j in np.argsort(self.model.jnt_qposadr):
            joint, adr = self.joint_names[j], int(self.model.jnt_qposadr[j])
            if joint in self.angle_joints:
                if self.model.jnt_type[j] != hinge:
                    raise InvalidArgumentError(f"angle joint {joint!r} is not a hinge")
                sin_rows.append(len(names))
                ang_cols.append(adr)
                names += [f"sin({joint})", f"cos({joint})"]
            else:
                lin_rows.append(len(names))
                lin_cols.append(adr)
                names.append(joint)
        self._sin_rows = np.array(sin_rows, dtype=np.intp)
        self._cos_rows = self._sin_rows + 1
        self._lin_rows = np.array(lin_rows, dtype=np.intp)
        self._ang_cols = np.array(ang_cols, dtype=np.intp)
        self._lin_cols = np.array(lin_cols, dtype=np.intp)
        self._vel_rows = len(names) + np.arange(self.model.nv)
        self._vel_cols = self.model.nq + np.arange(self.model.nv)
        self.feature_names: tuple[str, ...] = (
            *names,
            *(f"{self.joint_names[j]}_vel" for j in np.argsort(self.model.jnt_dofadr)),
        )
        self.state_dim: int = len(self.feature_names)

    def _set_task(
        self,
        goal: npt.ArrayLike,
        Q: npt.ArrayLike,
        R: npt.ArrayLike,
        Qf: npt.ArrayLike,
        horizon: int,
        eps: float,
        iterations: int,
    ) -> None:
        """Validates and stores the goal, the weights, H, eps and the iteration cap."""
        n, m = self.state_dim, self.control_dim
        self.goal: FloatArray = _finite("goal", goal)
        if self.goal.shape != (n,):
            raise ShapeError(
                f"goal must have the {n} features {list(self.feature_names)}, "
                f"got shape {self.goal.shape}"
            )
        self.Q: FloatArray = _weight("Q", Q, n, definite=False)
        self.R: FloatArray = _weight("R", R, m, definite=True)
        self.Qf: FloatArray = _weight("Qf", Qf, n, definite=False)
        for label, value in (("horizon", horizon), ("iterations", iterations)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise InvalidArgumentError(f"{label} must be an integer >= 1, got {value!r}")
        self.horizon: int = int(horizon)
        self.iterations: int = int(iterations)
        if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not eps > 0:
            raise InvalidArgumentError(f"eps must be a positive number, got {eps!r}")
        self.eps: float = float(eps)

    def _set_region(self, low: npt.ArrayLike, high: npt.ArrayLike) -> None:
        """Validates and stores the start box in (qpos, qvel)."""
        size = self.model.nq + self.model.nv
        self.start_low: FloatArray = _finite("start_low", low)
        self.start_high: FloatArray = _finite("start_high", high)
        for label, bound in (("start_low", self.start_low), ("start_high", self.start_high)):
            if bound.shape != (size,):
                raise ShapeError(
                    f"{label} must have nq + nv = {size} entries (qpos, then qvel), "
                    f"got shape {bound.shape}"
                )
        if np.any(self.start_low > self.start_high):
            raise InvalidArgumentError("the start region needs start_low <= start_high")

    @classmethod
    def from_spec(cls, path: str | os.PathLike[str]) -> System:
        """The system described by a TOML spec file (see docs/systems.md for every key)."""
        from mbilqr.spec import load_spec

        return load_spec(path)

    @property
    def timestep(self) -> float:
        """The simulation (and control) step dt in seconds, ``model.opt.timestep``."""
        return float(self.model.opt.timestep)

    def __getstate__(self) -> dict[str, Any]:
        """The constructor arguments (the model as its path or XML)."""
        return dict(self._args)

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Rebuilds the system, recompiling the model, from its constructor arguments."""
        self.__init__(**state)  # type: ignore[misc]

    def __repr__(self) -> str:
        return (
            f"System({self.name!r}, features={list(self.feature_names)}, m={self.control_dim}, "
            f"H={self.horizon}, dt={self.timestep})"
        )

    # -- features -------------------------------------------------------------------------

    def to_features(self, qpos: npt.ArrayLike, qvel: npt.ArrayLike) -> FloatArray:
        """Features ``x`` (..., n) of joint positions (..., nq) and velocities (..., nv)."""
        q, v = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
        if q.shape[-1:] != (self.model.nq,) or v.shape[-1:] != (self.model.nv,):
            raise ShapeError(
                f"qpos and qvel need trailing sizes {self.model.nq} and {self.model.nv}"
            )
        x = np.empty((*np.broadcast_shapes(q.shape[:-1], v.shape[:-1]), self.state_dim))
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
        if features.shape[-1:] != (self.state_dim,):
            raise ShapeError(
                f"features need a trailing size of {self.state_dim}, got shape {features.shape}"
            )
        q = np.empty((*features.shape[:-1], self.model.nq))
        q[..., self._ang_cols] = np.arctan2(
            features[..., self._sin_rows], features[..., self._cos_rows]
        )
        q[..., self._lin_cols] = features[..., self._lin_rows]
        return q, features[..., self._vel_rows].copy()

    def sample_starts(self, n: int, rng: Rng = None) -> FloatArray:
        """``n`` start states (n, state_dim): ``(qpos, qvel)`` uniform in the start box, as
        features. ``rng`` is a Generator or a seed for ``numpy.random.default_rng``."""
        coords = np.random.default_rng(rng).uniform(
            self.start_low, self.start_high, size=(n, self.start_low.size)
        )
        return self.to_features(coords[:, : self.model.nq], coords[:, self.model.nq :])

    def random_controls(self, rng: Rng = None) -> FloatArray:
        """An initial control sequence (H, m), uniform within the ctrlrange (as in the paper)."""
        return np.random.default_rng(rng).uniform(
            self.lower, self.upper, size=(self.horizon, self.control_dim)
        )

    # -- batched dynamics -----------------------------------------------------------------

    def rollout(self, x0: npt.ArrayLike, U: npt.ArrayLike) -> FloatArray:
        """``X[0] = x0``, ``X[k+1] = f(X[k], clip(U[k]))``: x0 (n,), U (H, m) -> X (H+1, n).

        The simulated trajectory is remembered, so that a following :meth:`linearize` of the
        same ``(X, U)`` reuses its states instead of simulating the nominal steps again."""
        start = np.asarray(x0, dtype=np.float64)
        if start.shape != (self.state_dim,):
            raise ShapeError(f"x0 must have shape ({self.state_dim},), got {start.shape}")
        controls = self._clipped(U)
        qpos, qvel = self.from_features(start)
        state0 = np.concatenate(([0.0], qpos, qvel))
        states = self._simulate(state0[None], controls[None], controls.shape[0])[0]
        X = np.empty((controls.shape[0] + 1, self.state_dim))
        X[0] = start
        X[1:] = self._state_features(states)
        self._last = (X.copy(), controls, np.vstack((state0, states)))
        return X

    def linearize(self, X: npt.ArrayLike, U: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``A[k] = df/dx``, ``B[k] = df/du`` at ``(X[k], clip(U[k]))``: X (H+1, n), U (H, m) ->
        A (H, n, n), B (H, n, m), by the chain rule of the module docstring. A control within
        1e-6 of its upper bound is differenced backwards, as ``mjd_transitionFD`` does."""
        controls = self._clipped(U)
        horizon = controls.shape[0]
        states = np.asarray(X, dtype=np.float64)
        if states.shape != (horizon + 1, self.state_dim):
            raise ShapeError(
                f"X must have shape ({horizon + 1}, {self.state_dim}), got {states.shape}"
            )
        last_X, last_U, last_states = self._last
        if np.array_equal(states, last_X) and np.array_equal(controls, last_U):
            a_mj, b_mj, nxt = self._transition_fd(last_states[:-1], controls, last_states[1:, 1:])
        else:
            qpos, qvel = self.from_features(states[:horizon])
            base = np.hstack((np.zeros((horizon, 1)), qpos, qvel))
            a_mj, b_mj, nxt = self._transition_fd(base, controls, None)
        out = self._output_jacobian(nxt)
        return out @ a_mj @ self._input_jacobian(states[:horizon]), out @ b_mj

    def _transition_fd(
        self, base: FloatArray, controls: FloatArray, nominal: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Forward differences of one MuJoCo step at the full-physics states ``base`` (H, 1+nq+nv)
        under ``controls`` (H, nu), in one batched rollout. ``nominal`` (H, nq+nv) are the
        unperturbed successors when known (else they are simulated too). Returns
        ``A^mj`` (H, 2nv, 2nv), ``B^mj`` (H, 2nv, nu) and the successors (H, 2nv)."""
        horizon, nv, nu = base.shape[0], self.model.nv, self.control_dim
        extra = 1 if nominal is None else 0
        npert = extra + 2 * nv + nu
        state0 = np.repeat(base[:, None, :], npert, axis=1)
        coords = np.arange(2 * nv)
        state0[:, extra + coords, 1 + coords] += _FD_EPS
        ctrl = np.repeat(controls[:, None, :], npert, axis=1)
        du = np.where(controls + _FD_EPS > self.upper, -_FD_EPS, _FD_EPS)
        j = np.arange(nu)
        ctrl[:, extra + 2 * nv + j, j] += du
        nxt = self._simulate(state0.reshape(-1, base.shape[1]), ctrl.reshape(-1, 1, nu), 1)
        nxt = nxt[:, 0, 1:].reshape(horizon, npert, 2 * nv)
        successors = nxt[:, 0] if nominal is None else nominal
        diff = nxt[:, extra:] - successors[:, None]
        a_mj = diff[:, : 2 * nv].transpose(0, 2, 1) / _FD_EPS
        b_mj = diff[:, 2 * nv :].transpose(0, 2, 1) / du[:, None, :]
        return a_mj, b_mj, successors

    def _clipped(self, U: npt.ArrayLike) -> FloatArray:
        """U (H, m) as a contiguous float64 array clipped to [lower, upper]."""
        controls = np.asarray(U, dtype=np.float64)
        if controls.ndim != 2 or controls.shape[1] != self.control_dim or controls.shape[0] < 1:
            raise ShapeError(
                f"U must have shape (H, {self.control_dim}) with H >= 1, got {controls.shape}"
            )
        return np.ascontiguousarray(np.clip(controls, self.lower, self.upper))

    def _simulate(self, state0: FloatArray, controls: FloatArray, nstep: int) -> FloatArray:
        """One batched ``mujoco.rollout``: state0 (B, 1+nq+nv), controls (B, nstep, nu) ->
        states after each step (B, nstep, 1+nq+nv)."""
        nbatch = state0.shape[0]
        models = self._model_lists.setdefault(nbatch, [self.model] * nbatch)
        state = np.empty((nbatch, nstep, state0.shape[1]))
        sensordata = np.empty((nbatch, nstep, self.model.nsensordata))
        self._roller.rollout(
            models,
            [self._data],
            np.ascontiguousarray(state0),
            np.ascontiguousarray(controls),
            skip_checks=True,
            nstep=nstep,
            state=state,
            sensordata=sensordata,
        )
        return state

    def _state_features(self, states: FloatArray) -> FloatArray:
        """Features of full-physics states (..., 1+nq+nv) (time, qpos, qvel)."""
        nq = self.model.nq
        return self.to_features(states[..., 1 : 1 + nq], states[..., 1 + nq :])

    def _output_jacobian(self, coords: FloatArray) -> FloatArray:
        """``T = dx/d(q, v)`` (H, n, nq+nv) at coords (H, nq+nv)."""
        T = np.zeros((coords.shape[0], self.state_dim, coords.shape[1]))
        angles = coords[:, self._ang_cols]
        T[:, self._sin_rows, self._ang_cols] = np.cos(angles)
        T[:, self._cos_rows, self._ang_cols] = -np.sin(angles)
        T[:, self._lin_rows, self._lin_cols] = 1.0
        T[:, self._vel_rows, self._vel_cols] = 1.0
        return T

    def _input_jacobian(self, x: FloatArray) -> FloatArray:
        """``P = d(q, v)/dx`` (H, nq+nv, n) at features x (H, n)."""
        P = np.zeros((x.shape[0], self.model.nq + self.model.nv, self.state_dim))
        s, c = x[:, self._sin_rows], x[:, self._cos_rows]
        r2 = s * s + c * c
        P[:, self._ang_cols, self._sin_rows] = c / r2
        P[:, self._ang_cols, self._cos_rows] = -s / r2
        P[:, self._lin_cols, self._lin_rows] = 1.0
        P[:, self._vel_cols, self._vel_rows] = 1.0
        return P

    # -- iLQR -----------------------------------------------------------------------------

    def ilqr(self, **overrides: Any) -> ILQR:
        """An ``mbilqr.ILQR`` over this system with its Q, R, Qf, goal, control bounds and
        iteration cap; keyword ``overrides`` replace or add ILQR options (e.g. ``tol``)."""
        options: dict[str, Any] = {
            "lower": self.lower,
            "upper": self.upper,
            "max_iter": self.iterations,
        }
        options.update(overrides)
        return ILQR(self, self.Q, self.R, self.Qf, self.goal, **options)

    def solve(
        self,
        x0: npt.ArrayLike,
        U0: npt.ArrayLike | None = None,
        *,
        seed: Rng = None,
        time_independent: bool = True,
        **overrides: Any,
    ) -> Solution:
        """iLQR from ``x0``; the initial controls are ``U0`` or, when it is None,
        :meth:`random_controls` drawn with ``seed``. Returns the ``mbilqr.Solution`` (with the
        paper's time-independent gains ``K_ti`` unless ``time_independent=False``)."""
        controls = self.random_controls(seed) if U0 is None else U0
        return self.ilqr(**overrides).solve(x0, controls, time_independent=time_independent)
