"""The three RealAIGym protocols, implemented from their definitions: v2 performance, v2
robustness and v3 global policy. Every run is simulated by :func:`simulate` (RK4 at 2 ms, the
controller called every step) from ``[0, 0, 0, 0]``.

**v2 performance** (10 s). The run's rows ``k = 0 .. N-1`` (N = 5,000: time, state and applied
torque, the final state dropped) give: *up* where the end effector's height exceeds 0.45 m;
the swing-up time ``T[i*]``, ``i*`` the first of the unbroken run of up rows that reaches row
``N - 2`` (``T[N-1]`` when row ``N - 2`` is down: a failure); success when it is below
``T[N-1]``; energy ``sum_k sum_i |(q_i,k+1 - q_i,k) u_i,k|``, torque cost
``sum_k dt u_k'u_k``, smoothness ``std(diff u_1) + std(diff u_2)`` and velocity cost
``sum_k dt qd_k'qd_k`` (sums over ``k < N - 1``). The score is
``success (1 - (1/5) sum_i tanh(pi c_i / n_i))`` with ``n = (20, 60, 20, 0.1, 400)``.

**v2 robustness** (10 s a run, the controller on the nominal model). A run succeeds when its
final state, ``q1`` wrapped to ``[0, 2 pi)`` and ``q2`` to ``[-pi, pi)``, is strictly within
``(0.35, 0.35, 1, 1)`` of ``(pi, 0, 0, 0)``. Six tests, 21 values each: the model (one
parameter at a time: ``Ir`` in ``linspace(0, 1e-4)``, ``m1 r1``, ``I1``, ``m2 r2``, ``m2``,
``I2`` at ``linspace(0.75, 1.25)`` times nominal, ``b1, b2`` in ``linspace(-0.1, 0.1)``,
``cf1, cf2`` in ``linspace(-0.2, 0.2)``: the share of the 210 runs that succeed); velocity
noise ``sigma in linspace(0, 0.5)`` and torque noise ``sigma in linspace(0, 1.1)``, 10 runs a
level, a level passing when more than half succeed (the share of levels that pass); the
torque response ``k in linspace(0.1, 2)`` and the delay ``linspace(0, 0.04)`` s (the share that
succeed); 50 random perturbation profiles (:func:`perturbation_profile`). The score is the
mean of the six shares.

**v3 global policy** (60 s). The benchmark's wrapper (:class:`ResetWrapper`) drives the
pendulum, 15 times, for 0.2 s to a random target with a PID; the score is the time with the
end effector above 0.45 m divided by 60 (rows ``k >= 1`` of the 30,000).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr.errors import InvalidArgumentError
from mbilqr.experiments.realaigym.simulation import BatchPolicy, Conditions, Runs, simulate
from mbilqr.systems.realaigym import BENCHMARK_DT, NOMINAL, end_effector_height

__all__ = [
    "MODEL_TESTS",
    "NORMALIZATION",
    "PID_GAINS",
    "RESET_LENGTH",
    "ResetWrapper",
    "global_policy",
    "perf_metrics",
    "performance",
    "perturbation_profile",
    "reset_schedule",
    "robustness",
    "robustness_conditions",
    "robustness_success",
]

FloatArray = npt.NDArray[np.float64]

NORMALIZATION = {
    "swingup_time": 20.0,
    "energy": 60.0,
    "torque_cost": 20.0,
    "smoothness": 0.1,
    "velocity_cost": 400.0,
}
"""The performance score's normalisations ``n_i``."""

UP_HEIGHT = 0.45
"""The end effector counts as up above 0.9 (l1 + l2) = 0.45 m."""

TOLERANCE = np.array([0.35, 0.35, 1.0, 1.0])
"""The robustness runs' success box around ``(pi, 0, 0, 0)``."""

GRID = 21
"""Values per robustness grid."""

REPETITIONS = 10
"""Runs per noise level."""

PROFILES = 50
"""Perturbation profiles of the robustness test."""

_FACTORS = np.linspace(0.75, 1.25, GRID)
MODEL_TESTS: dict[str, tuple[str, FloatArray]] = {
    "Ir": ("absolute", np.linspace(0.0, 1e-4, GRID)),
    "m1r1": ("factor", _FACTORS),
    "I1": ("factor", _FACTORS),
    "b1": ("absolute", np.linspace(-0.1, 0.1, GRID)),
    "cf1": ("absolute", np.linspace(-0.2, 0.2, GRID)),
    "m2r2": ("factor", _FACTORS),
    "m2": ("factor", _FACTORS),
    "I2": ("factor", _FACTORS),
    "b2": ("absolute", np.linspace(-0.1, 0.1, GRID)),
    "cf2": ("absolute", np.linspace(-0.2, 0.2, GRID)),
}
"""The model test's parameters and grids: a factor of the nominal value, or the value."""

PID_GAINS = (10.0, 0.1, 1.0)
"""The reset PID's ``(kp, ki, kd)``."""

RESETS = 15
"""Resets of a global-protocol run."""

RESET_LENGTH = 0.2
"""How long a reset drives the pendulum (s)."""

PID_DT = 0.001
"""The reset PID's integration step per call (s), not the simulation's."""


# -- v2 performance ---------------------------------------------------------------------------


def perf_metrics(T: FloatArray, X: FloatArray, U: FloatArray) -> dict[str, float]:
    """The performance metrics and score of one run's rows: T (N,), X (N, 4), U (N, 2)
    (module docs)."""
    up = end_effector_height(X[:, :2]) > UP_HEIGHT
    n = len(T)
    index = n - 1
    for i in range(n - 2, 0, -1):
        if not up[i]:
            break
        index = i
    swingup = math.inf if T[-1] < 0.99 * 10.0 else float(T[index])
    success = swingup < T[-1]
    dt = np.diff(T)
    metrics = {
        "success": float(success),
        "swingup_time": swingup,
        "energy": float(np.sum(np.abs(np.diff(X[:, :2], axis=0) * U[:-1]))),
        "torque_cost": float(np.sum(dt * np.sum(U[:-1] ** 2, axis=1))),
        "smoothness": float(np.std(np.diff(U[:, 0])) + np.std(np.diff(U[:, 1]))),
        "velocity_cost": float(np.sum(dt * np.sum(X[:-1, 2:] ** 2, axis=1))),
    }
    penalty = sum(math.tanh(math.pi * metrics[k] / v) for k, v in NORMALIZATION.items())
    metrics["score"] = float(success) * (1.0 - penalty / len(NORMALIZATION)) if success else 0.0
    return metrics


def performance(robot: str, policy: BatchPolicy) -> tuple[dict[str, float], Runs]:
    """The v2 performance protocol: one 10 s run from rest; its metrics, score and run."""
    runs = simulate(robot, policy, [Conditions()], duration=10.0)
    rows = len(runs.T) - 1
    return perf_metrics(runs.T[:rows], runs.X[0, :rows], runs.U[0]), runs


# -- v2 robustness ----------------------------------------------------------------------------


def perturbation_profile(rng: np.random.Generator, duration: float = 10.0) -> FloatArray:
    """One random perturbation profile (N, 2) on ``arange(0, duration, dt)``: 3 Gaussian
    pulses a joint, ``a exp(-(t - mu)^2 / (2 sigma^2))``. The six centres are drawn in
    sequence ``mu_1 = 1 + 0.5 U``, ``mu_i = mu_{i-1} + 1 + 0.5 U`` (at least 1 s apart),
    shuffled among the joints; ``sigma ~ U(0.05, 0.1)`` s; ``|a| ~ U(0.5, 5)`` N m with a
    random sign."""
    count, gap = 6, 1.0
    wiggle = (duration - (count + 1) * gap) / count
    centres = np.empty(count)
    last = 0.0
    for i in range(count):
        last = last + gap + rng.random() * wiggle
        centres[i] = last
    rng.shuffle(centres)
    mu = centres.reshape(2, 3)
    sigma = 0.05 + rng.random((2, 3)) * 0.05
    amplitude = rng.uniform(-4.5, 4.5, (2, 3))
    amplitude += 0.5 * np.sign(amplitude)
    t = np.arange(0.0, duration, BENCHMARK_DT)
    pulses = amplitude[..., None] * np.exp(
        -((t - mu[..., None]) ** 2) / (2 * sigma[..., None] ** 2)
    )
    out: FloatArray = pulses.sum(axis=1).T
    return out


@dataclass(frozen=True)
class _Case:
    """One robustness run: its test, the grid value and the conditions."""

    test: str
    value: float
    conditions: Conditions


def robustness_conditions(seed: int) -> list[_Case]:
    """Every run of the robustness protocol (722: 210 model, 210 + 210 noise, 21 response,
    21 delay, 50 perturbations), the noisy runs and profiles seeded from ``seed``."""
    cases: list[_Case] = []
    for name, (kind, grid) in MODEL_TESTS.items():
        for value in grid:
            params = NOMINAL.scaled(name, value) if kind == "factor" else _set(name, value)
            cases.append(_Case(f"model:{name}", float(value), Conditions(parameters=params)))
    for level, sigma in enumerate(np.linspace(0.0, 0.5, GRID)):
        for r in range(REPETITIONS):
            run_seed = _mix(seed, 1, level, r)
            cases.append(
                _Case(
                    "velocity_noise", float(sigma), Conditions(velocity_noise=sigma, seed=run_seed)
                )
            )
    for level, sigma in enumerate(np.linspace(0.0, 1.1, GRID)):
        for r in range(REPETITIONS):
            run_seed = _mix(seed, 2, level, r)
            cases.append(
                _Case("torque_noise", float(sigma), Conditions(torque_noise=sigma, seed=run_seed))
            )
    for k in np.linspace(0.1, 2.0, GRID):
        cases.append(_Case("response", float(k), Conditions(response=k)))
    for delay in np.linspace(0.0, 0.04, GRID):
        cases.append(_Case("delay", float(delay), Conditions(delay=delay)))
    rng = np.random.default_rng([seed, 3])
    for j in range(PROFILES):
        cases.append(
            _Case("perturbation", float(j), Conditions(perturbation=perturbation_profile(rng)))
        )
    return cases


def _set(name: str, value: float) -> Any:
    """The nominal parameters with ``name`` set to ``value``."""
    return type(NOMINAL)(**{**NOMINAL.to_dict(), name: float(value)})


def _mix(*parts: int) -> int:
    """One seed of several integers (a SeedSequence's first word)."""
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


def robustness_success(X_final: FloatArray) -> npt.NDArray[np.bool_]:
    """Whether final states (B, 4) are within :data:`TOLERANCE` of the goal (module docs)."""
    q1 = np.mod(X_final[:, 0], 2 * np.pi)
    q2 = np.mod(X_final[:, 1] + np.pi, 2 * np.pi) - np.pi
    off = np.column_stack((np.abs(q1 - np.pi), np.abs(q2), np.abs(X_final[:, 2:])))
    ok: npt.NDArray[np.bool_] = np.all(off < TOLERANCE, axis=1)
    return ok


def robustness(robot: str, policy: BatchPolicy, seed: int = 0, chunk: int = 400) -> dict[str, Any]:
    """The v2 robustness protocol: the six shares, their mean and every run's outcome."""
    cases = robustness_conditions(seed)
    ok = np.zeros(len(cases), dtype=bool)
    for first in range(0, len(cases), chunk):
        part = cases[first : first + chunk]
        runs = simulate(robot, policy, [c.conditions for c in part], duration=10.0)
        ok[first : first + len(part)] = robustness_success(runs.X[:, -1])
    tests = [c.test for c in cases]
    values = np.array([c.value for c in cases])
    shares: dict[str, float] = {}
    model = np.array([t.startswith("model:") for t in tests])
    shares["model"] = float(ok[model].mean())
    for test in ("velocity_noise", "torque_noise"):
        rows = np.array([t == test for t in tests])
        levels = np.unique(values[rows])
        passed = [ok[rows & (values == v)].mean() > 0.5 for v in levels]
        shares[test] = float(np.mean(passed))
    for test in ("response", "delay", "perturbation"):
        rows = np.array([t == test for t in tests])
        shares[test] = float(ok[rows].mean())
    by_parameter = {
        name: float(ok[np.array([t == f"model:{name}" for t in tests])].mean())
        for name in MODEL_TESTS
    }
    return {
        "score": float(np.mean(list(shares.values()))),
        "shares": shares,
        "model_by_parameter": by_parameter,
        "runs": [
            {"test": t, "value": float(v), "success": bool(s)}
            for t, v, s in zip(tests, values, ok, strict=True)
        ],
    }


# -- v3 global policy -------------------------------------------------------------------------


def reset_schedule(seed: int) -> tuple[FloatArray, FloatArray]:
    """The targets (151, 4) and reset times (15,) of the global protocol for ``seed``, drawn as
    the benchmark draws them from NumPy's global stream just after ``np.random.seed(seed)``:
    ``uniform(0, 2 pi, (151, 4)) - pi`` with the velocities zeroed, then
    ``linspace(3.75, 56.25, 15) + 2 (rand(15) - 0.5)``."""
    stream = np.random.RandomState(seed)
    targets = stream.uniform(0.0, 2 * np.pi, (151, 4)) - np.pi
    targets[:, 2:] = 0.0
    times = np.linspace(3.75, 56.25, RESETS) + 2 * (stream.rand(RESETS) - 0.5)
    return targets, times


class ResetWrapper:
    """The global protocol's wrapper around one run's inner controller (a
    :class:`BatchPolicy` of one run). At the first call with ``t >= times[c]`` it enters a
    reset towards ``targets[c]``; a reset ends at the first call where the time it has run,
    summed call to call, exceeds 0.2 s. During a reset the inner controller is not called and
    the torque is the PID ``clip(kp e + ki 0.001 sum e + kd (e - e_prev) / 0.001, -6, 6)``
    on both joints, ``e`` the target angles minus the angles (unwrapped; the sums run over
    every PID call of the run), plus the gravity compensation ``-G(q)`` of the nominal
    model."""

    def __init__(self, inner: BatchPolicy, targets: FloatArray, times: FloatArray) -> None:
        self.inner, self.targets, self.times = inner, targets, times
        self.resets: list[tuple[float, float]] = []
        self.start(1)

    def start(self, runs: int) -> None:
        """Starts one run (the wrapper serves one run at a time)."""
        if runs != 1:
            raise InvalidArgumentError("the global protocol's wrapper runs one run at a time")
        self.inner.start(1)
        self._count, self._resetting, self._timer, self._last_t = 0, False, 0.0, 0.0
        self._errors_sum = np.zeros(2)
        self._error_prev: FloatArray | None = None
        self._calls = 0
        self._goal = np.zeros(2)
        self.resets = []

    def act(self, X: FloatArray, t: float) -> FloatArray:
        """The torques (1, 2) for the state (1, 4) at time ``t``."""
        if not self._resetting and self._count < len(self.times) and t >= self.times[self._count]:
            self._resetting, self._timer = True, 0.0
            self._goal = self.targets[self._count, :2]
            self._count += 1
            self.resets.append((t, math.nan))
        if self._resetting and self._timer > RESET_LENGTH:
            self._resetting = False
            self.resets[-1] = (self.resets[-1][0], t)
        if self._resetting:
            u = self._pid(X[0])[None]
            self._timer += t - self._last_t
        else:
            u = np.asarray(self.inner.act(X, t), dtype=np.float64)
        self._last_t = t
        return u

    def _pid(self, x: FloatArray) -> FloatArray:
        """The reset PID with gravity compensation for one state (4,)."""
        kp, ki, kd = PID_GAINS
        error = self._goal - x[:2]
        self._errors_sum += error
        self._calls += 1
        derivative = (
            (error - self._error_prev) / PID_DT
            if self._error_prev is not None and self._calls > 2
            else np.zeros(2)
        )
        self._error_prev = error
        u = np.clip(kp * error + ki * self._errors_sum * PID_DT + kd * derivative, -6.0, 6.0)
        p = NOMINAL
        s1, s12 = math.sin(x[0]), math.sin(x[0] + x[1])
        gravity = np.array(
            [
                p.g * (p.m1 * p.r1 + p.m2 * p.l1) * s1 + p.g * p.m2 * p.r2 * s12,
                p.g * p.m2 * p.r2 * s12,
            ]
        )
        out: FloatArray = u + gravity
        return out


def global_policy(robot: str, policy: BatchPolicy, seed: int) -> dict[str, Any]:
    """The v3 global-policy protocol for one seed: 60 s under :class:`ResetWrapper` on the
    plant with both joints driven (limits 6 N m each); the score, the uptime, the number of
    swing-ups (rising edges of *up* more than 1 s after the last one counted), the reset
    windows, and the time, height and state series (``T``, ``height`` (30,000,), ``X``
    (30,001, 4))."""
    targets, times = reset_schedule(seed)
    wrapper = ResetWrapper(policy, targets, times)
    runs = simulate(robot, wrapper, [Conditions()], duration=60.0, both_driven=True)
    rows = len(runs.T) - 1
    T = runs.T[:rows]
    height = end_effector_height(runs.X[0, :rows, :2])
    up = height > UP_HEIGHT
    dt = np.diff(T, prepend=0.0)
    uptime = float(np.sum(dt[up]))
    swingups, last = 0, -math.inf
    for k in range(1, rows):
        if up[k] and not up[k - 1] and T[k] - last > 1.0:
            swingups, last = swingups + 1, T[k]
    return {
        "seed": seed,
        "score": uptime / 60.0,
        "uptime": uptime,
        "swingups": swingups,
        "resets": [[a, b] for a, b in wrapper.resets],
        "max_speed": float(np.abs(runs.X[0, :, 2:]).max()),
        "T": T,
        "height": height,
        "X": runs.X[0],
    }
