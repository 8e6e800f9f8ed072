"""Closed-loop runs of the RealAIGym plant as the benchmark's simulator runs them, many in
lockstep.

Each run integrates the batched plant (:class:`mbilqr.systems.realaigym.Plant`, each run with
its own parameters) and calls the controller once every step. The clock is accumulated,
``t_{n+1} = t_n + dt`` from ``t_0 = 0``, and the run takes the steps with ``t_n < duration``
(5,000 for 10 s at 2 ms). At step ``n``, with true states ``x_0 .. x_n``:

1. **measurement**: ``y = x_{max(n - d, 0)}`` with ``d = int(delay / dt)`` (before ``d`` steps
   have passed, the start state), plus ``sigma_v`` times standard normal noise on the two
   velocities;
2. **command**: ``u = pi(y, t_n)``, two torques;
3. **response**: ``nu = nu_{n-1} + k (u - nu_{n-1})`` with ``nu_{-1} = 0`` (``k = 1`` passes
   the command through);
4. **torque noise**: ``sigma_u`` times standard normal noise on the driven joint;
5. **limits**: ``nu`` clipped to the torque limits (6 N m on the driven joint, 0 on the passive
   one; 6 N m on both with ``both_driven``);
6. **perturbation**: ``nu += p[int(t_n / dt)]`` (added after the clip);
7. ``x_{n+1} = RK4(x_n, nu)`` with ``nu`` held over the step; the plant's actuation matrix
   keeps only the driven joint's torque (both with ``both_driven``).

``nu_n`` is the applied torque: it is what the runs record and what the next step's response
starts from. Every noise of a run comes from its own stream ``default_rng([seed, kind])``, so a
run does not depend on the others in its batch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import numpy.typing as npt

from mbilqr.errors import InvalidArgumentError, NonFiniteError, ShapeError
from mbilqr.systems.realaigym import BENCHMARK_DT, NOMINAL, TORQUE_LIMIT, Parameters, Plant

__all__ = ["BatchPolicy", "Conditions", "Runs", "simulate", "time_grid"]

FloatArray = npt.NDArray[np.float64]


class BatchPolicy(Protocol):
    """What the runs call: torques (B, 2) for measured states (B, 4) at time ``t``; ``start``
    forgets any run state and sizes it for a batch of B runs."""

    def start(self, runs: int) -> None: ...

    def act(self, X: FloatArray, t: float) -> FloatArray: ...


@dataclass(frozen=True)
class Conditions:
    """The disturbances of one run (module docs); the defaults disturb nothing.

    ``parameters`` is the simulated plant (the controller keeps its own model);
    ``velocity_noise`` and ``torque_noise`` are standard deviations, ``response`` the gain k,
    ``delay`` the measurement delay in seconds, ``perturbation`` torques (N, 2) indexed by
    ``int(t / dt)``, or None; ``seed`` seeds the run's noise streams."""

    parameters: Parameters = NOMINAL
    velocity_noise: float = 0.0
    torque_noise: float = 0.0
    response: float = 1.0
    delay: float = 0.0
    perturbation: FloatArray | None = field(default=None, compare=False)
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("velocity_noise", "torque_noise", "delay"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise InvalidArgumentError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (np.isfinite(self.response) and self.response > 0):
            raise InvalidArgumentError(
                f"response must be a finite number > 0, got {self.response!r}"
            )
        if self.perturbation is not None and (
            self.perturbation.ndim != 2 or self.perturbation.shape[1] != 2
        ):
            raise ShapeError(f"perturbation must have shape (N, 2), got {self.perturbation.shape}")


@dataclass
class Runs:
    """The runs of :func:`simulate`: the time grid T (N+1,), the true states X (B, N+1, 4) and
    the applied torques U (B, N, 2)."""

    T: FloatArray
    X: FloatArray
    U: FloatArray


def time_grid(duration: float, dt: float = BENCHMARK_DT) -> FloatArray:
    """The accumulated clock ``t_0 = 0``, ``t_{n+1} = t_n + dt`` up to the first ``t >=
    duration`` (the benchmark's ``while t < tf`` loop): N+1 times."""
    times = [0.0]
    t = 0.0
    while t < duration:
        t += dt
        times.append(t)
    return np.array(times)


def simulate(
    robot: str,
    policy: BatchPolicy,
    conditions: list[Conditions],
    *,
    duration: float = 10.0,
    x0: npt.ArrayLike | None = None,
    dt: float = BENCHMARK_DT,
    both_driven: bool = False,
) -> Runs:
    """Runs ``policy`` on ``robot`` under each of ``conditions`` in lockstep for ``duration``
    seconds from ``x0`` (one start (4,) for every run or one per run (B, 4); default
    ``[0, 0, 0, 0]``), one controller call per step (module docs).
    NonFiniteError when the policy returns a non-finite torque."""
    runs = len(conditions)
    if runs == 0:
        raise InvalidArgumentError("simulate needs at least one run")
    T = time_grid(duration, dt)
    steps = len(T) - 1
    plant = Plant(robot, [c.parameters for c in conditions], both_driven=both_driven)
    driven = 1 if robot == "acrobot" else 0
    X = np.empty((runs, steps + 1, 4))
    U = np.zeros((runs, steps, 2))
    start = np.zeros(4) if x0 is None else np.asarray(x0, dtype=np.float64)
    if start.shape not in ((4,), (runs, 4)):
        raise ShapeError(f"x0 must have shape (4,) or ({runs}, 4), got {start.shape}")
    X[:, 0] = start
    delays = np.array([int(c.delay / dt) for c in conditions])
    gain = np.array([[c.response] for c in conditions])
    noise_v = _noise(conditions, 0, [c.velocity_noise for c in conditions], (steps, 2))
    noise_u = _noise(conditions, 1, [c.torque_noise for c in conditions], (steps,))
    push = _perturbations(conditions, T[:-1], dt)
    limit = np.full(2, TORQUE_LIMIT) if both_driven else np.zeros(2)
    limit[driven] = TORQUE_LIMIT
    rows = np.arange(runs)
    applied = np.zeros((runs, 2))
    policy.start(runs)
    for n in range(steps):
        measured = X[rows, np.maximum(n - delays, 0)]
        measured[:, 2:] += noise_v[:, n]
        command = np.asarray(policy.act(measured, float(T[n])), dtype=np.float64)
        if command.shape != (runs, 2) or not np.all(np.isfinite(command)):
            raise NonFiniteError(f"the policy returned {command!r} for {runs} runs at t = {T[n]}")
        applied = applied + gain * (command - applied)
        applied[:, driven] += noise_u[:, n]
        applied = np.clip(applied, -limit, limit) + push[:, n]
        U[:, n] = applied
        X[:, n + 1] = plant.step(X[:, n], applied, dt)
    return Runs(T, X, U)


def _noise(
    conditions: list[Conditions], kind: int, sigma: list[float], shape: tuple[int, ...]
) -> FloatArray:
    """``sigma_i`` times standard normal draws of ``shape`` for each run i, from
    ``default_rng([seed_i, kind])``; zeros where ``sigma_i`` is 0."""
    out = np.zeros((len(conditions), *shape))
    for i, c in enumerate(conditions):
        if sigma[i] > 0:
            out[i] = sigma[i] * np.random.default_rng([c.seed, kind]).standard_normal(shape)
    return out


def _perturbations(conditions: list[Conditions], times: FloatArray, dt: float) -> FloatArray:
    """The perturbation torques (B, N, 2) at steps ``n`` with clock ``times[n]``: row
    ``int(t_n / dt)`` of each run's profile, zero past its end or without one."""
    out = np.zeros((len(conditions), len(times), 2))
    index = (times / dt).astype(int)
    for i, c in enumerate(conditions):
        if c.perturbation is not None:
            inside = index < len(c.perturbation)
            out[i, inside] = c.perturbation[index[inside]]
    return out
