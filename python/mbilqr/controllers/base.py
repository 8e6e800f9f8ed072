"""The controller protocol of mbilqr, and a base class that fills in its defaults.

A controller maps a state x (n,) to a control u (m,). Every controller has

- ``__call__(x) -> u``: one control step;
- ``batch(X) -> U``: the controls of many independent states (B, n) -> (B, m);
- ``reset()``: forget whatever one run taught it (a no-op for a stateless controller);
- ``fresh()``: a new controller with the same settings and none of this one's run state;
- ``stateful``: True when a control depends on the earlier calls of the run (a single-use
  memory, an MPC warm start). A stateful controller serves one run at a time, so the
  evaluation gives each run its own :meth:`fresh` copy and steps it one state at a time;
  a stateless one serves every run with one :meth:`batch` call per step.

The memory's controllers (:class:`mbilqr.Controller`, in Rust) implement it directly; a Python
controller subclasses :class:`BaseController` and writes ``__call__``.
"""

from __future__ import annotations

import copy
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

__all__ = ["BaseController", "BatchController", "ControllerProtocol", "lockstep", "rows_times"]

FloatArray = npt.NDArray[np.float64]


@runtime_checkable
class ControllerProtocol(Protocol):
    """What mbilqr needs of a controller; see the module docs."""

    @property
    def stateful(self) -> bool:
        """Whether a control depends on the earlier calls of the run."""
        ...

    def __call__(self, x: FloatArray, /) -> Any:
        """The control u (m,) for one state x (n,)."""
        ...

    def batch(self, X: FloatArray, /) -> Any:
        """The controls U (B, m) for independent states X (B, n)."""
        ...

    def reset(self) -> None:
        """Forgets the run state."""
        ...

    def fresh(self) -> Any:
        """A new controller with the same settings and no run state."""
        ...


class BaseController(ABC):
    """A controller written in Python: subclasses implement ``__call__``; the defaults are a
    row-by-row :meth:`batch`, a no-op :meth:`reset`, :meth:`fresh` as a deep copy after
    :meth:`reset`, and ``stateful = False``."""

    stateful: bool = False

    @abstractmethod
    def __call__(self, x: FloatArray, /) -> FloatArray:
        """The control u (m,) for one state x (n,)."""

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """``[self(x) for x in X]`` as a (B, m) array."""
        states = np.asarray(X, dtype=np.float64)
        return np.array([np.asarray(self(x), dtype=np.float64) for x in states])

    def reset(self) -> None:  # noqa: B027 (a stateless controller has nothing to forget)
        """Forgets the run state (none by default)."""

    def fresh(self) -> BaseController:
        """A deep copy, reset."""
        twin = copy.deepcopy(self)
        twin.reset()
        return twin


class BatchController(BaseController):
    """A controller written for batches: subclasses implement :meth:`batch`, and a single
    step is the batch of one row, ``u = batch(x[None])[0]``."""

    @abstractmethod
    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, m) of states (B, n)."""

    def __call__(self, x: npt.ArrayLike, /) -> FloatArray:
        """The control (m,) of one state (n,): ``batch(x[None])[0]``."""
        u: FloatArray = self.batch(np.asarray(x, dtype=np.float64)[None])[0]
        return u


def rows_times(X: FloatArray, W: FloatArray) -> FloatArray:
    """``X W`` for a batch of rows ``X`` (B, k) and ``W`` (k, c), ``y_bj = sum_i x_bi w_ij``,
    each row's result the same bits whatever the batch around it, so that a
    :class:`BatchController`'s single step is exactly its batch's row. ``X @ W`` does not
    promise that: BLAS may pick its kernel, and with it the order of the sums, by the batch's
    size (with numpy's OpenBLAS 0.3.31 on an AVX2 machine, rows of one batch differed in the
    last bit from the same rows alone). ``np.einsum`` without ``optimize`` runs numpy's own
    loops, in an order set by the operands' layouts, not by B; ``W`` is made C-contiguous so
    that its layout is always the same."""
    y: FloatArray = np.einsum("bi,ij->bj", X, np.ascontiguousarray(W))
    return y


def lockstep(controller: ControllerProtocol, runs: int) -> Callable[[FloatArray], Any]:
    """A function X (runs, n) -> U (runs, m) that serves ``runs`` independent runs one step
    each: ``controller.batch`` when it is stateless, else one :meth:`fresh` copy per run, each
    called on its own state."""
    if not controller.stateful:
        return controller.batch
    copies = [controller.fresh() for _ in range(runs)]
    return lambda X: np.array([c(x) for c, x in zip(copies, X, strict=True)])
