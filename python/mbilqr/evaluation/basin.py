"""A verified goal basin: the largest level set ``V(x) = (x - x_G)' P (x - x_G) <= rho`` of the
goal LQR in which every simulated start succeeds and is held (after simulation-based LQR-trees,
Reist & Tedrake 2010).

:func:`verify_basin` draws starts around the goal with ``V`` spread up to ``rho_max``, runs the
LQR on all of them in lockstep, and takes ``rho`` just below the smallest ``V`` of a start that
fails (and at least by half); then it draws fresh starts inside ``V <= rho`` and shrinks
``rho`` again while any fails, until a round of ``samples`` starts all succeed. Starts are
drawn as goal-centred points of the ellipsoid, mapped to valid states (an angle's ``sin, cos``
renormalised) and their ``V`` recomputed. Deterministic given the seed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.controllers import GoalLqr
from mbilqr.errors import ConvergenceError
from mbilqr.evaluation.closed_loop import evaluate
from mbilqr.systems import System

__all__ = ["Basin", "verify_basin"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Basin:
    """The verified level ``rho`` of the goal LQR, the starts of the last (all-successful)
    check, and how many rounds it took."""

    rho: float
    checked: int
    rounds: int


def _ellipsoid(
    lqr: GoalLqr, system: System, rho: float, n: int, rng: np.random.Generator
) -> FloatArray:
    """``n`` valid states near the goal with ``V`` spread over ``[0, rho]`` (uniform radius in
    the ``V`` metric), as features."""
    dim = system.state_dim
    direction = rng.standard_normal((n, dim))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    L = np.linalg.cholesky(lqr.P + 1e-12 * np.eye(dim))
    radius = np.sqrt(rho * rng.uniform(0.0, 1.0, n))
    dx = np.linalg.solve(L.T, (direction * radius[:, None]).T).T
    qpos, qvel = system.from_features(system.goal + dx)
    return system.to_features(qpos, qvel)


def verify_basin(
    system: System,
    *,
    rho_max: float | None = None,
    samples: int = 500,
    max_rounds: int = 60,
    seed: int = 0,
    steps: int | None = None,
) -> Basin:
    """The verified basin of ``system``'s goal LQR (module docs). ``rho_max`` bounds the
    search (default: the largest ``V`` of 1,000 starts of the system's start region);
    ``steps`` is the closed-loop length (2H by default). ConvergenceError when no round of
    ``max_rounds`` passes."""
    samples, max_rounds = count("samples", samples), count("max_rounds", max_rounds)
    lqr = GoalLqr(system)
    rng = np.random.default_rng([seed, 4])
    if rho_max is None:
        rho_max = float(lqr.value(system.sample_starts(1000, rng)).max())
    rho = float(rho_max)
    for round_index in range(max_rounds):
        starts = _ellipsoid(lqr, system, rho, samples, rng)
        result = evaluate(system, lqr, starts=starts, steps=steps, latency_calls=1)
        ok = result.success & result.held
        if ok.all():
            return Basin(rho=rho, checked=samples, rounds=round_index + 1)
        rho = min(float(np.nextafter(lqr.value(starts[~ok]).min(), 0.0)), rho / 2)
    raise ConvergenceError(f"no goal basin verified in {max_rounds} rounds (last rho {rho})")
