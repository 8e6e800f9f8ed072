"""Rates with their uncertainty: the Wilson score interval of a success share."""

from __future__ import annotations

import math

__all__ = ["wilson"]

_Z95 = 1.959963984540054


def wilson(successes: int, tests: int, z: float = _Z95) -> tuple[float, float]:
    """The Wilson score interval of ``successes`` out of ``tests`` (95 % by default):

    ``(p + z^2/2t -+ z sqrt(p(1-p)/t + z^2/4t^2)) / (1 + z^2/t)`` with ``p = successes / tests``.
    Unlike the normal interval it stays inside [0, 1] and is not empty at 0 or ``tests``
    successes. ``(0.0, 1.0)`` for no tests.
    """
    if tests <= 0:
        return 0.0, 1.0
    p = successes / tests
    centre = p + z * z / (2 * tests)
    spread = z * math.sqrt(p * (1 - p) / tests + z * z / (4 * tests * tests))
    scale = 1 + z * z / tests
    return max(0.0, (centre - spread) / scale), min(1.0, (centre + spread) / scale)
