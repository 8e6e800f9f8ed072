"""Closed-loop evaluation of a controller on a :class:`mbilqr.System` in MuJoCo.

:func:`evaluate` runs ``n_tests`` episodes from starts drawn with ``system.sample_starts`` and
scores each by the paper's criterion (``||x_T - x_G|| <= eps`` after ``steps`` control steps) and
a stricter one ("held": inside eps for the whole last second). All episodes advance in lockstep:
each control step is one ``controller.batch(X)`` over every running episode and one batched
``mujoco.rollout`` step, so 1000 episodes cost little more than one. Every episode is independent
of the others, so the lockstep result equals the one-at-a-time result bit for bit. An episode
that MuJoCo finds unstable (and resets) fails, and ``unstable_step`` says when.

A controller implements :class:`~mbilqr.controllers.ControllerProtocol`. A stateful one (a
single-use :class:`mbilqr.Controller` remembers the exemplars it spent, an MPC its plan) gets
one fresh copy per episode, stepped one state at a time (still in lockstep with the others).
Such a controller's Python loop is the slow part of a run (an MPC solve per step and episode),
so with an ``executor`` (any ``concurrent.futures.Executor``: mbilqr's local process pool, Dask)
its episodes run in slices of ``ceil(B / 16)`` on the executor's workers, which get a pickled
copy of the controller and the system. Each episode draws its noise from its own stream and
gets its own fresh copy, so the result equals the one-process result bit for bit.

A :class:`~mbilqr.evaluation.disturbance.Disturbance` adds actuator and observation noise,
pushes, or a wrong model (the run simulates a perturbed copy of the system while the controller
keeps the one it was made for). Each episode's closed-loop cost
``J = sum_{k<T} (x_k - x_G)'Q(x_k - x_G) + u_k'R u_k + (x_T - x_G)'Qf(x_T - x_G)`` is taken over
the true states and the applied (noisy, clipped) controls, which the result keeps.
"""

from __future__ import annotations

import math
import pickle
import time
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.checks import seed as check_seed
from mbilqr.checks import states as check_states
from mbilqr.controllers import ControllerProtocol, lockstep
from mbilqr.errors import InvalidArgumentError
from mbilqr.evaluation.disturbance import Disturbance, perturbed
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
    latency: Latency | None
    steps: int
    eps: float
    wall_s: float
    unstable_step: IntArray
    controls: FloatArray
    cost: FloatArray
    disturbance: Disturbance
    trajectories: FloatArray | None = None

    @property
    def n_tests(self) -> int:
        """The number of episodes."""
        return int(self.success.size)

    @property
    def timed(self) -> Latency:
        """The latency probe's result; InvalidArgumentError when none ran (latency_calls=0)."""
        if self.latency is None:
            raise InvalidArgumentError("no latency was measured: the run had latency_calls=0")
        return self.latency

    @property
    def success_rate(self) -> float:
        """The share of episodes ending within eps of the goal."""
        return float(np.mean(self.success)) if self.n_tests else 0.0

    @property
    def held_rate(self) -> float:
        """The share of episodes inside eps for the whole last second."""
        return float(np.mean(self.held)) if self.n_tests else 0.0

    def summary(self) -> dict[str, Any]:
        """The rates, the time to goal of the successes, the median cost, the latency, the
        disturbance and the wall time."""
        reached = self.time_to_goal[np.isfinite(self.time_to_goal)]
        return {
            "n_tests": self.n_tests,
            "steps": self.steps,
            "eps": self.eps,
            "success_rate": self.success_rate,
            "held_rate": self.held_rate,
            "median_time_to_goal_s": float(np.median(reached)) if reached.size else None,
            "median_final_distance": float(np.median(self.final_distance)),
            "median_cost": float(np.median(self.cost)),
            "unstable": int(np.count_nonzero(self.unstable_step >= 0)),
            "latency": None if self.latency is None else self.latency.to_dict(),
            "disturbance": self.disturbance.to_dict(),
            "wall_s": self.wall_s,
        }


@dataclass
class _Run:
    """What one lockstep simulation records: the true states (B, steps + 1, n), the states the
    controller saw (B, steps, n), the applied controls (B, steps, m) and the first step MuJoCo
    reset each episode at (-1: never)."""

    X: FloatArray
    seen: FloatArray
    U: FloatArray
    unstable: IntArray

    @classmethod
    def joined(cls, parts: list[_Run]) -> _Run:
        """The runs of consecutive slices of episodes as one run."""
        fields = ("X", "seen", "U", "unstable")
        return cls(*(np.concatenate([getattr(p, f) for p in parts]) for f in fields))


def _perturbations(
    system: System, disturbance: Disturbance, episodes: int, steps: int, seed: int, first: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The scaled draws of ``disturbance`` for episodes ``first, ...``: the velocity kicks and
    the observation noise, both on full-physics states (B, steps, 1+nq+nv), and the actuator
    noise (B, steps, m)."""
    actuator, observation, pushes = disturbance.draws(seed, episodes, steps, system, first)
    kick = np.zeros(1 + system.model.nq + system.model.nv)
    kick[1 + system.model.nq + disturbance.push_dof(system)] = disturbance.push
    noise = disturbance.observation_noise * np.concatenate(
        (np.zeros((episodes, steps, 1)), observation), axis=2
    )
    spread = disturbance.actuator_noise * (system.upper - system.lower)
    return pushes[:, :, None] * kick, noise, spread * actuator


def _simulate(
    system: System,
    controller: ControllerProtocol,
    starts: FloatArray,
    steps: int,
    disturbance: Disturbance,
    seed: int,
    progress: bool,
    first: int = 0,
) -> _Run:
    """The closed loop on ``system`` from ``starts`` (B, n) under ``disturbance``; the starts
    are the run's episodes ``first, ..., first + B - 1`` (their noise streams)."""
    B, n, m = starts.shape[0], system.state_dim, system.control_dim
    kicks, noise, actuator = _perturbations(system, disturbance, B, steps, seed, first)
    physics = system.features.physics(starts)
    policy = lockstep(controller, B)
    run = _Run(
        np.empty((B, steps + 1, n)),
        np.empty((B, steps, n)),
        np.empty((B, steps, m)),
        np.full(B, -1, dtype=np.int64),
    )
    for k in _progress(range(steps), progress, "closed loop"):
        physics = physics + kicks[:, k]
        run.X[:, k] = system.features.of_physics(physics)
        run.seen[:, k] = system.features.of_physics(physics + noise[:, k])
        U = np.asarray(policy(np.ascontiguousarray(run.seen[:, k])), dtype=np.float64)
        run.U[:, k] = np.clip(U.reshape(B, m) + actuator[:, k], system.lower, system.upper)
        physics, reset = system.simulator.step(physics, np.ascontiguousarray(run.U[:, k]))
        run.unstable[reset & (run.unstable < 0)] = k
        run.X[:, k + 1] = system.features.of_physics(physics)
    return run


_SLICES = 16
"""A stateful controller's episodes run on an executor in this many slices (at most)."""


def _simulate_on(
    executor: Executor,
    system: System,
    controller: ControllerProtocol,
    starts: FloatArray,
    steps: int,
    disturbance: Disturbance,
    seed: int,
) -> _Run:
    """:func:`_simulate` in slices of episodes on ``executor`` (module docs), joined."""
    try:
        pickle.dumps(controller)
    except Exception as err:
        raise InvalidArgumentError(
            f"the controller {type(controller).__name__} cannot be sent to the executor's "
            f"workers ({err}); evaluate it without an executor"
        ) from err
    size = math.ceil(starts.shape[0] / _SLICES)
    firsts = range(0, starts.shape[0], size)
    futures = [
        executor.submit(
            _simulate, system, controller, starts[a : a + size], steps, disturbance, seed, False, a
        )
        for a in firsts
    ]
    return _Run.joined([f.result() for f in futures])


def _cost(system: System, X: FloatArray, U: FloatArray) -> FloatArray:
    """``sum_{k<T} dx_k'Q dx_k + u_k'R u_k + dx_T'Qf dx_T`` of each episode, dx = x - x_G."""
    dx = X - system.goal
    running = np.einsum("bki,ij,bkj->b", dx[:, :-1], system.Q, dx[:, :-1])
    effort = np.einsum("bki,ij,bkj->b", U, system.R, U)
    terminal = np.einsum("bi,ij,bj->b", dx[:, -1], system.Qf, dx[:, -1])
    cost: FloatArray = running + effort + terminal
    return cost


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
    disturbance: Disturbance | None = None,
    keep_trajectories: bool = False,
    progress: bool = False,
    executor: Executor | None = None,
) -> Evaluation:
    """Runs ``controller`` in closed loop on ``system`` from ``n_tests`` random starts.

    Args:
        system: the MuJoCo system; its ``eps``, ``goal``, ``horizon`` and ``timestep`` apply.
        controller: a controller of the protocol (see the module docs for stateful ones).
        n_tests: the number of episodes (ignored when ``starts`` is given).
        seed: seeds ``system.sample_starts``, the disturbances and the latency sample.
        steps: control steps per episode, ``2 * system.horizon`` by default.
        starts: explicit start features (B, n) instead of random ones.
        latency_calls: single ``controller(x)`` calls timed (0: none), on states the episodes'
            controller saw; a stateful controller is timed on a fresh copy replaying whole
            episodes (:func:`~mbilqr.evaluation.latency.measure_latency`), never on the copies
            in use.
        disturbance: noise, pushes or a wrong model (module docs); None disturbs nothing.
        keep_trajectories: keep the states of every episode in ``Evaluation.trajectories``.
        progress: show a tqdm bar over the control steps.
        executor: runs a stateful controller's episodes in slices on its workers (module
            docs; the controller must pickle); a stateless one always runs here, in one batch.

    Returns:
        The per-episode :class:`Evaluation`.
    """
    if not isinstance(system, System):
        raise InvalidArgumentError(f"system must be an mbilqr.System, got {type(system).__name__}")
    steps = 2 * system.horizon if steps is None else count("steps", steps)
    latency_calls = count("latency_calls", latency_calls, minimum=0)
    seed = check_seed("seed", seed)
    x0 = (
        system.sample_starts(count("n_tests", n_tests), seed)
        if starts is None
        else check_states("starts", starts, system.state_dim)
    )
    disturbance = Disturbance() if disturbance is None else disturbance
    if not isinstance(disturbance, Disturbance):
        raise InvalidArgumentError("disturbance must be an mbilqr.evaluation.Disturbance")
    plant = (
        system
        if disturbance.exact_model
        else perturbed(
            system, mass=disturbance.mass, length=disturbance.length, damping=disturbance.damping
        )
    )
    t0 = time.perf_counter()
    run = (
        _simulate_on(executor, plant, controller, x0, steps, disturbance, seed)
        if executor is not None and controller.stateful
        else _simulate(plant, controller, x0, steps, disturbance, seed, progress)
    )
    wall = time.perf_counter() - t0
    return _result(
        system, controller, x0, run, disturbance, latency_calls, seed, wall, keep_trajectories
    )


def _result(
    system: System,
    controller: ControllerProtocol,
    x0: FloatArray,
    run: _Run,
    disturbance: Disturbance,
    latency_calls: int,
    seed: int,
    wall: float,
    keep_trajectories: bool,
) -> Evaluation:
    """The :class:`Evaluation` of a simulated run (scored on the nominal goal and eps)."""
    steps = run.U.shape[1]
    distances = np.linalg.norm(run.X - system.goal, axis=2)
    inside = distances <= system.eps
    hold = min(steps + 1, max(1, round(1.0 / system.timestep)))
    stable = run.unstable < 0
    probe = run.seen if controller.stateful else run.seen.reshape(-1, system.state_dim)
    return Evaluation(
        starts=x0,
        final_distance=distances[:, -1],
        success=inside[:, -1] & stable,
        held=inside[:, -hold:].all(axis=1) & stable,
        time_to_goal=_time_to_goal(inside, system.timestep),
        distances=distances,
        latency=(
            measure_latency(controller, probe, calls=latency_calls, seed=seed)
            if latency_calls
            else None
        ),
        steps=steps,
        eps=system.eps,
        wall_s=wall,
        unstable_step=run.unstable,
        controls=run.U,
        cost=_cost(system, run.X, run.U),
        disturbance=disturbance,
        trajectories=run.X if keep_trajectories else None,
    )
