"""The latency of one control step, timed from Python (the call overhead included)."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.controllers import ControllerProtocol
from mbilqr.errors import InvalidArgumentError

__all__ = ["Latency", "measure_latency"]

FloatArray = npt.NDArray[np.float64]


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


def measure_latency(
    controller: ControllerProtocol, states: npt.ArrayLike, *, calls: int = 1000, seed: int = 0
) -> Latency:
    """Times single ``controller(x)`` calls on ``calls`` states drawn from ``states``.

    ``states`` (B, n) are independent states: a stateless controller is timed on a random
    sample of them; a stateful one on a :meth:`~ControllerProtocol.fresh` copy reset before
    each call. ``states`` (B, T, n) are whole runs: the fresh copy of a stateful controller
    replays randomly chosen runs in order, reset at the start of each, so a warm-started
    controller (an MPC) is timed as it runs; a stateless one is timed on a sample of the rows.
    Either way the caller's controller and its run state are never touched.
    """
    pool = np.asarray(states, dtype=np.float64)
    if pool.ndim not in (2, 3) or pool.shape[0] == 0 or pool.shape[-2] == 0:
        raise InvalidArgumentError(
            "measure_latency needs a non-empty (B, n) array of states or (B, T, n) of runs"
        )
    calls = count("calls", calls)
    rng = np.random.default_rng(seed)
    if pool.ndim == 3 and controller.stateful:
        return _replay(controller.fresh(), pool, calls, rng)
    flat = pool.reshape(-1, pool.shape[-1])
    sample = np.ascontiguousarray(flat[rng.integers(0, flat.shape[0], size=calls)])
    stateful = controller.stateful
    timed = controller.fresh() if stateful else controller
    times = np.empty(calls)
    clock = time.perf_counter_ns
    for i, x in enumerate(sample):
        if stateful:
            timed.reset()
        t0 = clock()
        timed(x)
        times[i] = clock() - t0
    return _statistics(times)


def _replay(
    timed: ControllerProtocol, runs: FloatArray, calls: int, rng: np.random.Generator
) -> Latency:
    """Times ``calls`` calls of ``timed`` along runs (B, T, n) drawn by ``rng``, each run from
    its first state, ``timed`` reset before each run."""
    times = np.empty(calls)
    clock = time.perf_counter_ns
    done = 0
    while done < calls:
        timed.reset()
        for x in np.ascontiguousarray(runs[rng.integers(0, runs.shape[0])])[: calls - done]:
            t0 = clock()
            timed(x)
            times[done] = clock() - t0
            done += 1
    return _statistics(times)


def _statistics(times_ns: FloatArray) -> Latency:
    """The :class:`Latency` of call times in nanoseconds."""
    us = times_ns / 1e3
    return Latency(
        median_us=float(np.median(us)),
        p99_us=float(np.percentile(us, 99)),
        max_us=float(us.max()),
        calls=int(us.size),
    )
