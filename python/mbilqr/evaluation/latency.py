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
    """Times single ``controller(x)`` calls on ``calls`` states drawn from ``states`` (B, n).

    A stateful controller is timed on a :meth:`~ControllerProtocol.fresh` copy, reset before
    each call, so the timing neither changes the caller's run state nor times a run's history.
    """
    pool = np.asarray(states, dtype=np.float64)
    if pool.ndim != 2 or pool.shape[0] == 0:
        raise InvalidArgumentError("measure_latency needs a non-empty (B, n) array of states")
    calls = count("calls", calls)
    rng = np.random.default_rng(seed)
    sample = np.ascontiguousarray(pool[rng.integers(0, pool.shape[0], size=calls)])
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
    us = times / 1e3
    return Latency(
        median_us=float(np.median(us)),
        p99_us=float(np.percentile(us, 99)),
        max_us=float(us.max()),
        calls=calls,
    )
