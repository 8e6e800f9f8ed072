"""Closed-loop evaluation of a controller on a :class:`mbilqr.System` in MuJoCo.

:func:`evaluate` runs ``n_tests`` episodes from starts drawn with ``system.sample_starts`` and
scores each by the paper's criterion (``||x_T - x_G|| <= eps`` after ``steps`` control steps) and
a stricter one ("held": inside eps for the whole last second). All episodes advance in lockstep:
each control step is one ``controller.batch(X)`` over every running episode and one batched
``mujoco.rollout`` step, so 1000 episodes cost little more than one. Every episode is independent
of the others, so the lockstep result equals the one-at-a-time result bit for bit. An episode
that MuJoCo finds unstable (and resets) fails, and ``unstable_step`` says when.

A controller implements :class:`~mbilqr.controllers.ControllerProtocol`. A stateful one (a
single-use :class:`mbilqr.Controller` remembers the exemplars it spent) gets one fresh copy per
episode, stepped one state at a time (still in lockstep with the others).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.checks import seed as check_seed
from mbilqr.checks import states as check_states
from mbilqr.controllers import ControllerProtocol, lockstep
from mbilqr.errors import InvalidArgumentError
from mbilqr.evaluation.latency import Latency, measure_latency
from mbilqr.systems import System

__all__ = ["Evaluation", "evaluate"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class Evaluation:
    """The outcome of :func:`evaluate`, one entry per episode (arrays of length ``n_tests``).

    ``time_to_goal`` is the time (s) of the first state within eps of the goal, NaN when the
    episode never gets there; ``distances`` (n_tests, steps + 1) is ``||x_k - x_G||`` along each
    episode; ``unstable_step`` is the first control step at which MuJoCo reset the episode as
    unstable (-1: never; such an episode fails and is not held); ``trajectories``
    (n_tests, steps + 1, n) holds the states when requested, else None.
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
    unstable_step: IntArray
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
            "unstable": int(np.count_nonzero(self.unstable_step >= 0)),
            "latency": self.latency.to_dict(),
            "wall_s": self.wall_s,
        }


def _simulate(
    system: System, controller: ControllerProtocol, starts: FloatArray, steps: int, progress: bool
) -> tuple[FloatArray, IntArray]:
    """The feature trajectories (B, steps + 1, n) of the closed loop from ``starts`` (B, n), and
    the first step at which MuJoCo reset each episode as unstable (-1: never)."""
    physics = system.features.physics(starts)
    policy = lockstep(controller, starts.shape[0])
    X = np.empty((starts.shape[0], steps + 1, system.state_dim))
    X[:, 0] = system.features.of_physics(physics)
    unstable = np.full(starts.shape[0], -1, dtype=np.int64)
    for k in _progress(range(steps), progress, "closed loop"):
        U = np.asarray(policy(np.ascontiguousarray(X[:, k])), dtype=np.float64)
        physics, reset = system.simulator.step(
            physics, U.reshape(starts.shape[0], system.control_dim)
        )
        unstable[reset & (unstable < 0)] = k
        X[:, k + 1] = system.features.of_physics(physics)
    return X, unstable


def _progress(items: range, enabled: bool, desc: str) -> Any:
    """``items`` wrapped in a tqdm bar when enabled."""
    if not enabled:
        return items
    from tqdm.auto import tqdm  # type: ignore[import-untyped]

    return tqdm(items, desc=desc, leave=False)


def _time_to_goal(inside: BoolArray, dt: float) -> FloatArray:
    """Seconds to the first True of each row of ``inside`` (B, steps + 1), NaN if none."""
    first = np.argmax(inside, axis=1).astype(np.float64)
    return np.where(inside.any(axis=1), first * dt, np.nan)


def evaluate(
    system: System,
    controller: ControllerProtocol,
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
        controller: a controller of the protocol (see the module docs for stateful ones).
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
    if not isinstance(system, System):
        raise InvalidArgumentError(f"system must be an mbilqr.System, got {type(system).__name__}")
    steps = 2 * system.horizon if steps is None else count("steps", steps)
    latency_calls = count("latency_calls", latency_calls)
    x0 = (
        system.sample_starts(count("n_tests", n_tests), check_seed("seed", seed))
        if starts is None
        else check_states("starts", starts, system.state_dim)
    )
    t0 = time.perf_counter()
    X, unstable = _simulate(system, controller, x0, steps, progress)
    wall = time.perf_counter() - t0
    distances = np.linalg.norm(X - system.goal, axis=2)
    inside = distances <= system.eps
    hold = min(steps + 1, max(1, round(1.0 / system.timestep)))
    stable = unstable < 0
    return Evaluation(
        starts=x0,
        final_distance=distances[:, -1],
        success=inside[:, -1] & stable,
        held=inside[:, -hold:].all(axis=1) & stable,
        time_to_goal=_time_to_goal(inside, system.timestep),
        distances=distances,
        latency=measure_latency(
            controller, X[:, 1:].reshape(-1, system.state_dim), calls=latency_calls, seed=seed
        ),
        steps=steps,
        eps=system.eps,
        wall_s=wall,
        unstable_step=unstable,
        trajectories=X if keep_trajectories else None,
    )
