"""Closed-loop evaluation of a controller on a :class:`mbilqr.System` in MuJoCo.

:func:`evaluate` runs ``n_tests`` episodes from starts drawn with ``system.sample_starts`` and
scores each by the paper's criterion (``||x_T - x_G|| <= eps`` after ``steps`` control steps) and
a stricter one ("held": inside eps for the whole last second). All episodes advance in lockstep:
each control step is one ``controller.batch(X)`` over every running episode and one batched
``mujoco.rollout`` step, so 1000 episodes cost little more than one. Every episode is independent
of the others, so the lockstep result equals the one-at-a-time result bit for bit.

A controller is any object with ``__call__(x) -> u`` and ``batch(X) -> U``. A single-use
:class:`mbilqr.Controller` (``single_use=True``) remembers the exemplars it spent, so each episode
gets its own fresh copy of it, stepped one state at a time (still in lockstep with the others).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
from mujoco import rollout as mj_rollout

from mbilqr._core import Controller
from mbilqr.errors import InvalidArgumentError
from mbilqr.system import System

__all__ = ["ControllerLike", "Evaluation", "Latency", "evaluate", "measure_latency"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class ControllerLike(Protocol):
    """What :func:`evaluate` needs of a controller: one state or a batch of states to controls."""

    def __call__(self, x: FloatArray, /) -> Any:
        """The control u (m,) for one state x (n,)."""

    def batch(self, X: FloatArray, /) -> Any:
        """The controls U (B, m) for the states X (B, n)."""


@dataclass(frozen=True)
class Latency:
    """Wall time of single ``ctrl(x)`` calls, in microseconds (Python call overhead included)."""

    median_us: float
    p99_us: float
    max_us: float
    calls: int

    def to_dict(self) -> dict[str, float | int]:
        """The statistics as a JSON-ready dict."""
        return {
            "median_us": self.median_us,
            "p99_us": self.p99_us,
            "max_us": self.max_us,
            "calls": self.calls,
        }


@dataclass(frozen=True)
class Evaluation:
    """The outcome of :func:`evaluate`, one entry per episode (arrays of length ``n_tests``).

    ``time_to_goal`` is the time (s) of the first state within eps of the goal, NaN when the
    episode never gets there; ``distances`` (n_tests, steps + 1) is ``||x_k - x_G||`` along each
    episode; ``trajectories`` (n_tests, steps + 1, n) holds the states when requested, else None.
    """

    starts: FloatArray
    final_distance: FloatArray
    success: BoolArray
    held: BoolArray
    time_to_goal: FloatArray
    distances: FloatArray
    latency: Latency
    steps: int
    eps: float
    wall_s: float
    trajectories: FloatArray | None = None

    @property
    def n_tests(self) -> int:
        """The number of episodes."""
        return int(self.success.size)

    @property
    def success_rate(self) -> float:
        """The share of episodes ending within eps of the goal."""
        return float(np.mean(self.success)) if self.n_tests else 0.0

    @property
    def held_rate(self) -> float:
        """The share of episodes inside eps for the whole last second."""
        return float(np.mean(self.held)) if self.n_tests else 0.0

    def summary(self) -> dict[str, Any]:
        """The rates, the time to goal of the successes, the latency and the wall time."""
        reached = self.time_to_goal[np.isfinite(self.time_to_goal)]
        return {
            "n_tests": self.n_tests,
            "steps": self.steps,
            "eps": self.eps,
            "success_rate": self.success_rate,
            "held_rate": self.held_rate,
            "median_time_to_goal_s": float(np.median(reached)) if reached.size else None,
            "median_final_distance": float(np.median(self.final_distance)),
            "latency": self.latency.to_dict(),
            "wall_s": self.wall_s,
        }


class _Stepper:
    """Advances many MuJoCo states by one step each, in one batched ``mujoco.rollout`` call."""

    def __init__(self, system: System, nbatch: int) -> None:
        self._system = system
        self._models = [system.model] * nbatch
        self._data = mujoco.MjData(system.model)
        self._roller = mj_rollout.Rollout(nthread=0)
        self._state = np.empty((nbatch, 1, 1 + system.model.nq + system.model.nv))
        self._sensors = np.empty((nbatch, 1, system.model.nsensordata))

    def step(self, physics: FloatArray, controls: FloatArray) -> FloatArray:
        """The full-physics states (B, 1+nq+nv) after one step under ``controls`` (B, nu)."""
        self._roller.rollout(
            self._models,
            [self._data],
            np.ascontiguousarray(physics),
            np.ascontiguousarray(controls[:, None, :]),
            skip_checks=True,
            nstep=1,
            state=self._state,
            sensordata=self._sensors,
        )
        states: FloatArray = self._state[:, 0].copy()
        return states


def _features(system: System, physics: FloatArray) -> FloatArray:
    """Features of full-physics states (B, 1+nq+nv)."""
    nq = system.model.nq
    return system.to_features(physics[:, 1 : 1 + nq], physics[:, 1 + nq :])


def _is_single_use(controller: object) -> bool:
    """Whether ``controller`` is a stateful single-use :class:`mbilqr.Controller`."""
    return isinstance(controller, Controller) and controller.single_use


def _fresh_copy(controller: Controller) -> Controller:
    """A new controller with the same settings and no spent exemplars."""
    return Controller(
        controller.memory,
        controller.variant,
        controller.k,
        kernel=controller.kernel,
        bandwidth=controller.bandwidth,
        single_use=controller.single_use,
    )


def _policy(controller: ControllerLike, n_runs: int) -> Any:
    """A function X (B, n) -> U (B, m) over the episodes, with per-episode copies when needed."""
    if _is_single_use(controller):
        copies = [_fresh_copy(controller) for _ in range(n_runs)]  # type: ignore[arg-type]
        return lambda X: np.array([c(x) for c, x in zip(copies, X, strict=True)])
    return controller.batch


def _simulate(
    system: System, controller: ControllerLike, starts: FloatArray, steps: int, progress: bool
) -> FloatArray:
    """The feature trajectories (B, steps + 1, n) of the closed loop from ``starts`` (B, n)."""
    qpos, qvel = system.from_features(starts)
    physics = np.hstack((np.zeros((starts.shape[0], 1)), qpos, qvel))
    stepper = _Stepper(system, starts.shape[0])
    policy = _policy(controller, starts.shape[0])
    X = np.empty((starts.shape[0], steps + 1, system.state_dim))
    X[:, 0] = _features(system, physics)
    for k in _progress(range(steps), progress, "closed loop"):
        U = np.asarray(policy(np.ascontiguousarray(X[:, k])), dtype=np.float64)
        physics = stepper.step(physics, U.reshape(starts.shape[0], system.control_dim))
        X[:, k + 1] = _features(system, physics)
    return X


def _progress(items: range, enabled: bool, desc: str) -> Any:
    """``items`` wrapped in a tqdm bar when enabled."""
    if not enabled:
        return items
    from tqdm.auto import tqdm  # type: ignore[import-untyped]

    return tqdm(items, desc=desc, leave=False)


def measure_latency(
    controller: ControllerLike, states: npt.ArrayLike, *, calls: int = 1000, seed: int = 0
) -> Latency:
    """Times single ``controller(x)`` calls on ``calls`` states drawn from ``states`` (B, n).

    A single-use controller is timed on a fresh copy, reset before each call, so the timing
    neither spends the caller's exemplars nor searches an ever emptier memory.
    """
    pool = np.asarray(states, dtype=np.float64)
    if pool.ndim != 2 or pool.shape[0] == 0:
        raise InvalidArgumentError("measure_latency needs a non-empty (B, n) array of states")
    rng = np.random.default_rng(seed)
    sample = np.ascontiguousarray(pool[rng.integers(0, pool.shape[0], size=calls)])
    timed = _fresh_copy(controller) if _is_single_use(controller) else controller  # type: ignore[arg-type]
    reset = getattr(timed, "reset", None) if _is_single_use(controller) else None
    times = np.empty(calls)
    clock = time.perf_counter_ns
    for i, x in enumerate(sample):
        if reset is not None:
            reset()
        t0 = clock()
        timed(x)
        times[i] = clock() - t0
    us = times / 1e3
    return Latency(
        median_us=float(np.median(us)),
        p99_us=float(np.percentile(us, 99)),
        max_us=float(us.max()),
        calls=calls,
    )


def _time_to_goal(inside: BoolArray, dt: float) -> FloatArray:
    """Seconds to the first True of each row of ``inside`` (B, steps + 1), NaN if none."""
    first = np.argmax(inside, axis=1).astype(np.float64)
    return np.where(inside.any(axis=1), first * dt, np.nan)


def evaluate(
    system: System,
    controller: ControllerLike,
    *,
    n_tests: int = 1000,
    seed: int = 0,
    steps: int | None = None,
    starts: npt.ArrayLike | None = None,
    latency_calls: int = 1000,
    keep_trajectories: bool = False,
    progress: bool = False,
) -> Evaluation:
    """Runs ``controller`` in closed loop on ``system`` from ``n_tests`` random starts.

    Args:
        system: the MuJoCo system; its ``eps``, ``goal``, ``horizon`` and ``timestep`` apply.
        controller: any object with ``__call__(x)`` and ``batch(X)`` (see the module docs for
            single-use controllers).
        n_tests: the number of episodes (ignored when ``starts`` is given).
        seed: seeds ``system.sample_starts`` and the latency sample.
        steps: control steps per episode, ``2 * system.horizon`` by default.
        starts: explicit start features (B, n) instead of random ones.
        latency_calls: single ``controller(x)`` calls timed, on states the episodes visited.
        keep_trajectories: keep the states of every episode in ``Evaluation.trajectories``.
        progress: show a tqdm bar over the control steps.

    Returns:
        The per-episode :class:`Evaluation`.
    """
    steps = 2 * system.horizon if steps is None else int(steps)
    if steps < 1:
        raise InvalidArgumentError(f"steps must be >= 1, got {steps}")
    x0 = (
        system.sample_starts(n_tests, seed)
        if starts is None
        else np.atleast_2d(np.asarray(starts, dtype=np.float64))
    )
    t0 = time.perf_counter()
    X = _simulate(system, controller, x0, steps, progress)
    wall = time.perf_counter() - t0
    distances = np.linalg.norm(X - system.goal, axis=2)
    inside = distances <= system.eps
    hold = min(steps + 1, max(1, round(1.0 / system.timestep)))
    return Evaluation(
        starts=x0,
        final_distance=distances[:, -1],
        success=inside[:, -1],
        held=inside[:, -hold:].all(axis=1),
        time_to_goal=_time_to_goal(inside, system.timestep),
        distances=distances,
        latency=measure_latency(
            controller, X[:, 1:].reshape(-1, system.state_dim), calls=latency_calls, seed=seed
        ),
        steps=steps,
        eps=system.eps,
        wall_s=wall,
        trajectories=X if keep_trajectories else None,
    )
