"""One attempt of a build: an iLQR solve from a seeded random start, and its record.

Attempt ``i`` of a build with seed ``s`` draws its start state and its random initial controls
from its own generator ``numpy.random.default_rng([s, i])`` and runs ``system.solve`` from them;
it is *kept* when ``||x_H - x_G||_2 <= system.eps``. A kept solution ``(X, U, K, K^TI)`` gives the
exemplars ``(x_k, u_k, K_k, K^TI_k)`` for ``k = 0..H-1``, with the TI pass's value terms
``(V_k, V_x,k, V_xx,k)`` and control Hessians ``Q^TI_uu,k + mu I``.
"""

from __future__ import annotations

import io
import json
import math
import time
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from mbilqr._core import Solution
from mbilqr.errors import BuildMismatchError, MbilqrError
from mbilqr.systems import System, thread_copy

__all__ = ["Attempt", "Trajectory", "json_float", "run_attempt", "solve_attempt"]

FloatArray = npt.NDArray[np.float64]


class Trajectory(NamedTuple):
    """A kept solution's exemplar arrays: ``X[:H]`` (H, n), ``U`` (H, m), ``K`` and ``K_ti``
    (H, m, n), ``U + k_ti`` (H, m), the TI pass's (unclamped) nominal controls, and that
    pass's value terms ``V_ti`` (H,), ``Vx_ti`` (H, n) and ``Vxx_ti`` (H, n, n) and its control
    Hessians ``Quu_ti`` (H, m, m)."""

    states: FloatArray
    controls: FloatArray
    gains: FloatArray
    ti_gains: FloatArray
    ti_controls: FloatArray
    values: FloatArray
    value_gradients: FloatArray
    value_hessians: FloatArray
    ti_quu: FloatArray

    @classmethod
    def of(cls, sol: Solution) -> Trajectory | None:
        """The exemplar arrays of ``sol`` (copies), or None when it lacks the TI pass's law,
        value terms or control Hessians (not solved with ``time_independent=True``)."""
        ti = (sol.K_ti, sol.k_ti, sol.V_ti, sol.Vx_ti, sol.Vxx_ti, sol.Quu_ti)
        if any(a is None for a in ti):
            return None
        K_ti, k_ti, V, Vx, Vxx, Quu_ti = (np.array(a, dtype=np.float64) for a in ti)
        X, U, K = sol.X[:-1].copy(), sol.U.copy(), sol.K.copy()
        return cls(X, U, K, K_ti, sol.U + k_ti, V, Vx, Vxx, Quu_ti)


@dataclass(frozen=True)
class Attempt:
    """One iLQR solve of a build: attempt ``index`` from ``start`` (features).

    ``error`` names an mbilqr error raised by the solve itself (the attempt is then rejected);
    ``trajectory`` is set exactly when ``kept``. ``seconds`` is the solve's wall time.
    """

    index: int
    start: FloatArray
    kept: bool
    terminal_distance: float
    cost: float
    iterations: int
    converged: bool
    seconds: float
    error: str | None = None
    trajectory: Trajectory | None = None

    def to_bytes(self) -> bytes:
        """The attempt as an ``.npz`` archive (JSON scalars plus float64 arrays)."""
        scalars = {
            "index": self.index,
            "kept": self.kept,
            "terminal_distance": json_float(self.terminal_distance),
            "cost": json_float(self.cost),
            "iterations": self.iterations,
            "converged": self.converged,
            "seconds": self.seconds,
            "error": self.error,
        }
        arrays: dict[str, npt.NDArray[Any]] = {
            "scalars": np.frombuffer(json.dumps(scalars).encode(), dtype=np.uint8),
            "start": self.start,
        }
        if self.trajectory is not None:
            arrays.update(self.trajectory._asdict())
        buffer = io.BytesIO()
        np.savez(buffer, allow_pickle=False, **arrays)
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> Attempt:
        """Parses :meth:`to_bytes` (never unpickles)."""
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            scalars = json.loads(archive["scalars"].tobytes())
            if "states" in archive and any(f not in archive for f in Trajectory._fields):
                raise BuildMismatchError(
                    "the journal was written by an older mbilqr (no TI controls, value "
                    "terms or Q_uu); delete the .partial file to rebuild"
                )
            trajectory = (
                Trajectory(*(archive[name] for name in Trajectory._fields))
                if "states" in archive
                else None
            )
            start = archive["start"]
        return cls(
            index=int(scalars["index"]),
            start=start,
            kept=bool(scalars["kept"]),
            terminal_distance=_float(scalars["terminal_distance"]),
            cost=_float(scalars["cost"]),
            iterations=int(scalars["iterations"]),
            converged=bool(scalars["converged"]),
            seconds=float(scalars["seconds"]),
            error=scalars["error"],
            trajectory=trajectory,
        )


def json_float(value: float) -> float | None:
    """``value``, or None where it is NaN or infinite (JSON has neither)."""
    return float(value) if math.isfinite(value) else None


def _float(value: float | None) -> float:
    """The inverse of :func:`json_float` (None becomes NaN)."""
    return math.nan if value is None else float(value)


def run_attempt(system: System | bytes, seed: int, index: int) -> Attempt:
    """Attempt ``index`` of a build: start ``x0`` and initial controls ``U0`` from
    ``default_rng([seed, index])`` (``x0`` first), then :func:`solve_attempt`. ``system`` may be
    given pickled (as the executors receive it)."""
    model = thread_copy(system) if isinstance(system, bytes) else system
    rng = np.random.default_rng([seed, index])
    x0 = model.sample_starts(1, rng)[0]
    return solve_attempt(model, index, x0, model.random_controls(rng))


def solve_attempt(
    system: System | bytes, index: int, x0: npt.ArrayLike, U0: npt.ArrayLike
) -> Attempt:
    """``system.solve(x0, U0, time_independent=True)`` as attempt ``index``: kept when it ends
    within eps of the goal. ``system`` may be given pickled.

    An :class:`~mbilqr.errors.MbilqrError` of the solve rejects the attempt (it is a property of
    the start, the same on every run); any other exception propagates to the caller, which
    retries the attempt.
    """
    model = thread_copy(system) if isinstance(system, bytes) else system
    start = np.array(x0, dtype=np.float64)
    began = time.perf_counter()
    try:
        sol = model.solve(start, U0, time_independent=True)
    except MbilqrError as err:
        seconds = time.perf_counter() - began
        message = f"{type(err).__name__}: {err}"
        return Attempt(index, start, False, math.nan, math.nan, 0, False, seconds, message)
    seconds = time.perf_counter() - began
    trajectory = Trajectory.of(sol)
    kept = bool(sol.terminal_distance <= model.eps) and trajectory is not None
    trajectory = trajectory if kept else None
    return Attempt(
        index,
        start,
        kept,
        float(sol.terminal_distance),
        float(sol.cost),
        int(sol.iterations),
        bool(sol.converged),
        seconds,
        None,
        trajectory,
    )
