"""A MuJoCo model as an iLQR problem: the composition of a model, its state features, a task and
a simulator, usable as batched ``mbilqr.ILQR`` dynamics.

The dynamics ``x_{k+1} = f(x_k, u_k)`` is one MuJoCo step of the model. Its Jacobians in feature
space come by the chain rule

    A_k = T(q_{k+1}, v_{k+1}) A^mj_k P(x_k),        B_k = T(q_{k+1}, v_{k+1}) B^mj_k,

where ``A^mj, B^mj`` are MuJoCo's forward-difference transition derivatives in ``(qpos, qvel)``
(:mod:`mbilqr.systems.simulator`) and ``T``, ``P`` the feature Jacobians
(:mod:`mbilqr.systems.features`). All the perturbed one-step simulations of a trajectory run in
a single batched ``mujoco.rollout`` call, which also yields the successor states.

A system may carry an *analytic* model of the same step (``analytic=``, e.g. the core's
``AnalyticDoublePendulum`` for the RealAIGym robots): iLQR then runs on it in Rust, without
MuJoCo or the GIL, while every simulation of the system stays MuJoCo's. The built-in that
carries one tests that it equals the MJCF model step for step.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr._core import ILQR, Solution
from mbilqr.checks import positive
from mbilqr.errors import InvalidArgumentError, ShapeError, SpecError
from mbilqr.systems.features import FeatureMap
from mbilqr.systems.model import check_model, load_model, model_digest
from mbilqr.systems.simulator import Simulator
from mbilqr.systems.spec import TASK_ERRORS, read_spec
from mbilqr.systems.task import Rng, Task

__all__ = ["TI_LAW", "System"]

FloatArray = npt.NDArray[np.float64]

TI_LAW = "unclamped"
"""How a build stores TI gains and controls: the unclamped minimizer of each step's model in the
pass with ``V_H = P_G`` (``Solution.K_ti``, ``U + Solution.k_ti``). It is part of
:meth:`System.settings`, so solutions stored with the box-QP's zeroed gain rows (earlier builds)
never mix with these in one memory, journal or cache."""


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
        origin: where the system comes from, recorded in the memories built from it so that
            they find it again: ``"builtin:<name>"``, ``"spec:<absolute path>"``; by default
            ``"mjcf:<absolute path>"`` (or ``"xml"`` for a model given as a string).
        analytic: an analytic model of the same step in the same features (``state_dim``,
            ``control_dim``, ``dt``, ``rollout``, ``linearize``; picklable) that
            :meth:`ilqr` solves on instead of MuJoCo; None: MuJoCo.

    Attributes ``state_dim`` (n), ``control_dim`` (m), ``lower`` and ``upper`` (the actuators'
    ctrlrange, shape (m,)) are what ``mbilqr.ILQR`` reads; ``features`` maps states, ``task``
    holds the goal, weights, horizon, eps and start region (also readable as attributes of the
    system), ``simulator`` steps the model. Instances pickle by their constructor arguments; a
    path-based model is recompiled from the path on unpickling.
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
        origin: str | None = None,
        analytic: Any = None,
    ) -> None:
        self.model, source = load_model(model)
        check_model(self.model)
        if timestep is not None:
            self.model.opt.timestep = positive("timestep", timestep)
        self.name: str = (
            name if name is not None else (self.model.names.split(b"\0")[0].decode() or "model")
        )
        self.origin: str = origin if origin is not None else _default_origin(source)
        self.features = FeatureMap(self.model, angle_joints)
        self.control_dim: int = int(self.model.nu)
        self.lower: FloatArray = self.model.actuator_ctrlrange[:, 0].copy()
        self.upper: FloatArray = self.model.actuator_ctrlrange[:, 1].copy()
        self.task = Task(
            self.features.names,
            self.control_dim,
            self.model.nq + self.model.nv,
            goal=goal,
            Q=Q,
            R=R,
            Qf=Qf,
            horizon=horizon,
            eps=eps,
            iterations=iterations,
            start_low=start_low,
            start_high=start_high,
        )
        self.simulator = Simulator(self.model, self.upper)
        self.analytic: Any = self._checked_analytic(analytic)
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
            "origin": self.origin,
            "analytic": analytic,
        }

    def _checked_analytic(self, analytic: Any) -> Any:
        """``analytic`` when it matches this system's dimensions and step (or is None);
        InvalidArgumentError otherwise."""
        if analytic is None:
            return None
        shape = (getattr(analytic, "state_dim", None), getattr(analytic, "control_dim", None))
        if shape != (self.state_dim, self.control_dim) or not np.isclose(
            float(getattr(analytic, "dt", np.nan)), self.timestep, rtol=0, atol=1e-15
        ):
            raise InvalidArgumentError(
                f"the analytic model {analytic!r} does not match this system (n = "
                f"{self.state_dim}, m = {self.control_dim}, dt = {self.timestep})"
            )
        return analytic

    @classmethod
    def from_spec(cls, path: str | os.PathLike[str]) -> System:
        """The system described by a TOML spec file (see docs/systems.md for every key).

        Raises SpecError for a malformed spec, ModelError for a model that does not compile or
        cannot be controlled, FileNotFoundError for a missing file."""
        arguments = read_spec(path)
        try:
            return cls(**arguments)
        except TASK_ERRORS as e:
            raise SpecError(f"{path}: {e}") from e

    # -- what the system is -----------------------------------------------------------------

    @property
    def timestep(self) -> float:
        """The simulation (and control) step dt in seconds, ``model.opt.timestep``."""
        return float(self.model.opt.timestep)

    @property
    def state_dim(self) -> int:
        """n, the number of features."""
        return self.features.dim

    @property
    def feature_names(self) -> tuple[str, ...]:
        """The name of each feature, e.g. ``("sin(hinge)", "cos(hinge)", "hinge_vel")``."""
        return self.features.names

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The model's joint names in joint order."""
        return self.features.joint_names

    @property
    def angle_joints(self) -> tuple[str, ...]:
        """The hinges represented as ``[sin q, cos q]``."""
        return self.features.angle_joints

    @property
    def goal(self) -> FloatArray:
        """The goal x_G (n,)."""
        return self.task.goal

    @property
    def Q(self) -> FloatArray:
        """The running state weight (n, n)."""
        return self.task.Q

    @property
    def R(self) -> FloatArray:
        """The control weight (m, m)."""
        return self.task.R

    @property
    def Qf(self) -> FloatArray:
        """The terminal state weight (n, n)."""
        return self.task.Qf

    @property
    def horizon(self) -> int:
        """H, the control steps of one iLQR solution."""
        return self.task.horizon

    @property
    def iterations(self) -> int:
        """The iLQR iteration cap."""
        return self.task.iterations

    @property
    def eps(self) -> float:
        """The success radius: ``||x - x_G||_2 <= eps``."""
        return self.task.eps

    @property
    def start_low(self) -> FloatArray:
        """The lower corner of the start box in ``(qpos, qvel)``."""
        return self.task.start_low

    @property
    def start_high(self) -> FloatArray:
        """The upper corner of the start box in ``(qpos, qvel)``."""
        return self.task.start_high

    def settings(self) -> dict[str, Any]:
        """What a memory built on this system depends on, as JSON values: the name, the
        SHA-256 of the compiled model (:func:`~mbilqr.systems.model.model_digest`: included
        files count), the features, control count, dt, H, iteration cap, eps, goal, Q, R, Qf,
        bounds, start box and :data:`TI_LAW`. A memory's build log keeps them; a journal, a
        finished memory or a memory being extended or evaluated must match them."""
        return {
            "name": self.name,
            "model_sha256": model_digest(self.model),
            "features": list(self.feature_names),
            "control_dim": self.control_dim,
            "dt": self.timestep,
            "H": self.horizon,
            "iterations": self.iterations,
            "eps": self.eps,
            "goal": self.goal.tolist(),
            "Q": self.Q.tolist(),
            "R": self.R.tolist(),
            "Qf": self.Qf.tolist(),
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "start_low": self.start_low.tolist(),
            "start_high": self.start_high.tolist(),
            "ti_law": TI_LAW,
        }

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

    # -- states and controls ----------------------------------------------------------------

    def to_features(self, qpos: npt.ArrayLike, qvel: npt.ArrayLike) -> FloatArray:
        """Features ``x`` (..., n) of joint positions (..., nq) and velocities (..., nv)."""
        return self.features.to_features(qpos, qvel)

    def from_features(self, x: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(qpos, qvel)`` of features (..., n); an angle is ``atan2(sin q, cos q)``."""
        return self.features.from_features(x)

    def sample_starts(self, n: int, rng: Rng = None) -> FloatArray:
        """``n`` start states (n, state_dim): ``(qpos, qvel)`` uniform in the start box, as
        features. ``rng`` is a Generator or a seed for ``numpy.random.default_rng``."""
        coords = self.task.sample_coords(n, rng)
        nq = self.model.nq
        return self.features.to_features(coords[:, :nq], coords[:, nq:])

    def random_controls(self, rng: Rng = None) -> FloatArray:
        """An initial control sequence (H, m), uniform within the ctrlrange (as in the paper)."""
        return np.random.default_rng(rng).uniform(
            self.lower, self.upper, size=(self.horizon, self.control_dim)
        )

    # -- batched dynamics -------------------------------------------------------------------

    def rollout(self, x0: npt.ArrayLike, U: npt.ArrayLike) -> FloatArray:
        """``X[0] = x0``, ``X[k+1] = f(X[k], clip(U[k]))``: x0 (n,), U (H, m) -> X (H+1, n).

        The simulated trajectory is remembered, so that a following :meth:`linearize` of the
        same ``(X, U)`` reuses its states instead of simulating the nominal steps again."""
        start = np.asarray(x0, dtype=np.float64)
        if start.shape != (self.state_dim,):
            raise ShapeError(f"x0 must have shape ({self.state_dim},), got {start.shape}")
        controls = self._clipped(U)
        state0 = self.features.physics(start)
        states = self.simulator.simulate(state0[None], controls[None], controls.shape[0])[0]
        X = np.empty((controls.shape[0] + 1, self.state_dim))
        X[0] = start
        X[1:] = self.features.of_physics(states)
        self._last = (X.copy(), controls, np.vstack((state0, states)))
        return X

    def linearize(self, X: npt.ArrayLike, U: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``A[k] = df/dx``, ``B[k] = df/du`` at ``(X[k], clip(U[k]))``: X (H+1, n), U (H, m) ->
        A (H, n, n), B (H, n, m), by the chain rule of the module docstring."""
        controls = self._clipped(U)
        horizon = controls.shape[0]
        states = np.asarray(X, dtype=np.float64)
        if states.shape != (horizon + 1, self.state_dim):
            raise ShapeError(
                f"X must have shape ({horizon + 1}, {self.state_dim}), got {states.shape}"
            )
        last_X, last_U, last_states = self._last
        if np.array_equal(states, last_X) and np.array_equal(controls, last_U):
            a_mj, b_mj, nxt = self.simulator.transition_fd(
                last_states[:-1], controls, last_states[1:, 1:]
            )
        else:
            base = self.features.physics(states[:horizon])
            a_mj, b_mj, nxt = self.simulator.transition_fd(base, controls, None)
        out = self.features.output_jacobian(nxt)
        return out @ a_mj @ self.features.input_jacobian(states[:horizon]), out @ b_mj

    def _clipped(self, U: npt.ArrayLike) -> FloatArray:
        """U (H, m) as a contiguous float64 array clipped to [lower, upper]."""
        controls = np.asarray(U, dtype=np.float64)
        if controls.ndim != 2 or controls.shape[1] != self.control_dim or controls.shape[0] < 1:
            raise ShapeError(
                f"U must have shape (H, {self.control_dim}) with H >= 1, got {controls.shape}"
            )
        return np.ascontiguousarray(np.clip(controls, self.lower, self.upper))

    # -- iLQR -------------------------------------------------------------------------------

    def ilqr(self, **overrides: Any) -> ILQR:
        """An ``mbilqr.ILQR`` over this system (its analytic model when it has one) with its
        Q, R, Qf, goal, control bounds and iteration cap; keyword ``overrides`` replace or add
        ILQR options (e.g. ``tol``)."""
        options: dict[str, Any] = {
            "lower": self.lower,
            "upper": self.upper,
            "max_iter": self.iterations,
        }
        options.update(overrides)
        dynamics = self if self.analytic is None else self.analytic
        return ILQR(dynamics, self.Q, self.R, self.Qf, self.goal, **options)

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


def _default_origin(source: str) -> str:
    """``"xml"`` for a model given as XML, else ``"mjcf:<absolute path>"``."""
    return "xml" if source.lstrip().startswith("<") else f"mjcf:{source}"
