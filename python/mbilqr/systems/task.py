"""The iLQR task on a system: the goal, the cost weights, the horizon, the success radius eps,
the iteration cap and the start region, each checked when the task is made.

The cost of a trajectory is ``J = sum_k (x_k - x_G)'Q(x_k - x_G) + u_k'R u_k
+ (x_H - x_G)'Qf(x_H - x_G)``; a solution is a success when ``||x_H - x_G||_2 <= eps``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count, finite, positive
from mbilqr.errors import InvalidArgumentError, NotPositiveDefiniteError, ShapeError

__all__ = ["Rng", "Task"]

FloatArray = npt.NDArray[np.float64]
Rng = np.random.Generator | int | None
"""A NumPy Generator, or a seed for ``numpy.random.default_rng``."""


def weight(name: str, value: npt.ArrayLike, size: int, definite: bool) -> FloatArray:
    """A size x size symmetric weight from a diagonal (1-D) or a full matrix (2-D); checks that
    it is positive semidefinite (definite: positive definite)."""
    array = finite(name, value)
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


class Task:
    """The checked task of a system with features ``feature_names`` (n), ``control_dim`` (m)
    controls and ``coords`` = nq + nv joint coordinates.

    Attributes: ``goal`` (n,), ``Q`` and ``Qf`` (n, n), ``R`` (m, m), ``horizon`` H,
    ``iterations``, ``eps``, and ``start_low``/``start_high`` (nq + nv,), the box in
    ``(qpos, qvel)`` that starts are drawn from.
    """

    def __init__(
        self,
        feature_names: Sequence[str],
        control_dim: int,
        coords: int,
        *,
        goal: npt.ArrayLike,
        Q: npt.ArrayLike,
        R: npt.ArrayLike,
        Qf: npt.ArrayLike,
        horizon: int,
        eps: float,
        iterations: int,
        start_low: npt.ArrayLike,
        start_high: npt.ArrayLike,
    ) -> None:
        n = len(feature_names)
        self.goal: FloatArray = finite("goal", goal)
        if self.goal.shape != (n,):
            raise ShapeError(
                f"goal must have the {n} features {list(feature_names)}, "
                f"got shape {self.goal.shape}"
            )
        self.Q: FloatArray = weight("Q", Q, n, definite=False)
        self.R: FloatArray = weight("R", R, control_dim, definite=True)
        self.Qf: FloatArray = weight("Qf", Qf, n, definite=False)
        self.horizon: int = count("horizon", horizon)
        self.iterations: int = count("iterations", iterations)
        self.eps: float = positive("eps", eps)
        self.start_low: FloatArray = finite("start_low", start_low)
        self.start_high: FloatArray = finite("start_high", start_high)
        for label, bound in (("start_low", self.start_low), ("start_high", self.start_high)):
            if bound.shape != (coords,):
                raise ShapeError(
                    f"{label} must have nq + nv = {coords} entries (qpos, then qvel), "
                    f"got shape {bound.shape}"
                )
        if np.any(self.start_low > self.start_high):
            raise InvalidArgumentError("the start region needs start_low <= start_high")

    def sample_coords(self, n: int, rng: Rng = None) -> FloatArray:
        """``n`` points (n, nq + nv) uniform in the start box."""
        return np.random.default_rng(rng).uniform(
            self.start_low, self.start_high, size=(n, self.start_low.size)
        )
