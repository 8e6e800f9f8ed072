"""Joint velocities from the measured positions: a backward difference over the controller's
own calls, for a plant whose velocity measurements are noisier than its positions.

At a call at time ``t`` with measured angles ``q``, after calls at ``t1`` (angles ``q1``) and
``t2`` (``q2``), with ``h = t - t1`` and the differences wrapped to ``(-pi, pi]``,

    qd = (3 wrap(q - q1) - wrap(q1 - q2)) / (2 h)    when t1 - t2 = h (second order),
    qd = wrap(q - q1) / h                            when only t1 is within reach,

and the measured velocities otherwise: at the first call, after a gap longer than
``max_gap`` (a call skipped, as the global protocol's resets skip the controller for 0.2 s)
or when the clock goes back. A smooth path's second-order difference is off by
``h^2 q''' / 3`` (a millisecond of lag at first order), and it holds none of the velocity
measurement's noise: the RealAIGym protocols perturb only the measured velocities, so the
estimate is immune to that test by construction (a real encoder's positions carry noise of
their own).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mbilqr.checks import positive

__all__ = ["PositionDifference"]

FloatArray = npt.NDArray[np.float64]

_SPACING = 1e-9
"""How far apart two steps may be and still count as equal (s): the benchmark's accumulated
clock rounds its 2 ms steps by far less."""


def _wrap(a: FloatArray) -> FloatArray:
    """Angles wrapped to ``(-pi, pi]``."""
    out: FloatArray = np.arctan2(np.sin(a), np.cos(a))
    return out


def _wrap1(a: float) -> float:
    """An angle wrapped to ``(-pi, pi]``."""
    return math.atan2(math.sin(a), math.cos(a))


class PositionDifference:
    """The velocity estimate of the module docs for B runs in lockstep (one clock)."""

    def __init__(self, max_gap: float = 0.005) -> None:
        self.max_gap = positive("max_gap", max_gap)
        self.start()

    def start(self) -> None:
        """Forgets the calls before."""
        self._q: list[FloatArray] = []
        self._t: list[float] = []
        self._one: list[tuple[float, float, float]] = []

    def velocities(
        self, q1: float, q2: float, v1: float, v2: float, t: float | None
    ) -> tuple[float, float]:
        """The estimated velocities of one run's call with measured ``[q1, q2, v1, v2]``:
        :meth:`states` for a batch of one, in plain floats (the two paths keep their own
        calls)."""
        one = self._one
        if t is None or not math.isfinite(t):
            self._one = []
            return v1, v2
        if one and 0.0 < t - one[-1][0] <= self.max_gap:
            t1, p1, p2 = one[-1]
            h = t - t1
            d1, d2 = _wrap1(q1 - p1), _wrap1(q2 - p2)
            if len(one) == 2 and abs((t1 - one[0][0]) - h) <= _SPACING:
                _, r1, r2 = one[0]
                v1 = (3.0 * d1 - _wrap1(p1 - r1)) / (2.0 * h)
                v2 = (3.0 * d2 - _wrap1(p2 - r2)) / (2.0 * h)
            else:
                v1, v2 = d1 / h, d2 / h
            self._one = [one[-1], (t, q1, q2)]
        else:
            self._one = [(t, q1, q2)]
        return v1, v2

    def states(self, X: FloatArray, t: float | None) -> FloatArray:
        """States (B, 4) ``[q1, q2, qd1, qd2]`` with the velocities estimated from this
        call's and the calls' before angles (module docs); None for ``t``: the measured."""
        q = np.array(X[:, :2], dtype=np.float64)
        out = np.array(X, dtype=np.float64)
        if t is None or not math.isfinite(t):
            self.start()
            return out
        reach = bool(self._t) and 0.0 < t - self._t[-1] <= self.max_gap
        if reach and self._q[-1].shape == q.shape:
            h = t - self._t[-1]
            step = _wrap(q - self._q[-1])
            if len(self._t) == 2 and abs((self._t[-1] - self._t[-2]) - h) <= _SPACING:
                out[:, 2:] = (3.0 * step - _wrap(self._q[-1] - self._q[-2])) / (2.0 * h)
            else:
                out[:, 2:] = step / h
            self._q, self._t = [self._q[-1], q], [self._t[-1], t]
        else:
            self._q, self._t = [q], [t]
        return out
