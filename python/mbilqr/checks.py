"""Argument checks shared by every family: counts, seeds and finite arrays, each raising the
typed error of :mod:`mbilqr.errors` with the argument's name. NumPy scalars are accepted
wherever Python numbers are; booleans are never numbers."""

from __future__ import annotations

import numbers

import numpy as np
import numpy.typing as npt

from mbilqr.errors import InvalidArgumentError, NonFiniteError, ShapeError

__all__ = ["count", "finite", "positive", "seed", "states"]

FloatArray = npt.NDArray[np.float64]


def count(name: str, value: object, minimum: int = 1) -> int:
    """``value`` as an int >= ``minimum``, else InvalidArgumentError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise InvalidArgumentError(f"{name} must be an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise InvalidArgumentError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def seed(name: str, value: object) -> int:
    """``value`` as an int >= 0 (a random seed), else InvalidArgumentError."""
    return count(name, value, minimum=0)


def positive(name: str, value: object) -> float:
    """``value`` as a finite float > 0, else InvalidArgumentError."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidArgumentError(f"{name} must be a positive number, got {value!r}")
    number = float(value)
    if not (np.isfinite(number) and number > 0):
        raise InvalidArgumentError(f"{name} must be a positive number, got {value!r}")
    return number


def finite(name: str, value: npt.ArrayLike) -> FloatArray:
    """``value`` as a float64 array; NonFiniteError if it holds NaN or an infinity,
    InvalidArgumentError if it is complex."""
    if np.iscomplexobj(value):
        raise InvalidArgumentError(f"{name} must be real, got a complex array")
    array = np.array(value, dtype=np.float64)
    if not np.all(np.isfinite(array)):
        raise NonFiniteError(f"{name} must be finite")
    return array


def states(name: str, value: npt.ArrayLike, dim: int) -> FloatArray:
    """``value`` as a finite (B, dim) float64 array with B >= 1 (one state (dim,) becomes a
    batch of one); ShapeError otherwise."""
    array = np.atleast_2d(finite(name, value))
    if array.ndim != 2 or array.shape[1] != dim or array.shape[0] == 0:
        raise ShapeError(f"{name} must have shape (B, {dim}) with B >= 1, got {array.shape}")
    return array
