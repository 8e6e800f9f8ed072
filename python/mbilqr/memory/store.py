"""The storage of an exemplar memory (paper section II-C): arrays, files and queries.

:class:`MemoryStore` stores exemplars ``(x_i, u_i, K_i, K^TI_i)`` with their provenance
(solution id, time index) and metadata (control bounds, state weights, goal, free-form JSON),
with an exact k-d tree over the states under the weighted metric ``d^2 = sum_j w_j (x_j - y_j)^2``.
:meth:`MemoryStore.controller` returns the run-time controller, a
:class:`mbilqr._core.Controller` called directly (``ctrl(x)``, ``ctrl.batch(X)``) so that a
control step costs no Python code.

The class is a thin wrapper around :class:`mbilqr._core.Memory`. It knows nothing of systems or
builds: :class:`mbilqr.memory.Memory` adds building and growth on top of it, and the builder
works on any subclass.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mbilqr import _core
from mbilqr._core import Controller
from mbilqr.errors import InvalidArgumentError

__all__ = ["MemoryStore"]

_M = TypeVar("_M", bound="MemoryStore")


class MemoryStore:
    """An immutable memory of exemplars; see the module docs."""

    __slots__ = ("_core",)

    def __init__(self, core: _core.Memory) -> None:
        """Wraps an already built :class:`mbilqr._core.Memory`."""
        self._core = core

    @classmethod
    def from_arrays(
        cls: type[_M],
        states: ArrayLike,
        controls: ArrayLike,
        gains: ArrayLike,
        *,
        ti_gains: ArrayLike | None = None,
        ti_controls: ArrayLike | None = None,
        values: ArrayLike | None = None,
        value_gradients: ArrayLike | None = None,
        value_hessians: ArrayLike | None = None,
        ti_quu: ArrayLike | None = None,
        solution_ids: ArrayLike | None = None,
        steps: ArrayLike | None = None,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        weights: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        meta: Mapping[str, Any] | None = None,
    ) -> _M:
        """Builds a memory from states (N, n), controls (N, m), TD gains (N, m, n).

        ``ti_gains`` (N, m, n) serve the C-TI variant, and with ``ti_controls`` (N, m), the TI
        backward pass's unclamped ``u_i + k^TI_i``, the C-TI-FF variant; the value terms
        ``values`` V_i (N), ``value_gradients`` V_x,i (N, n) and ``value_hessians`` V_xx,i
        (N, n, n), all three or none, the ``selection="value"`` controllers; ``ti_quu``
        (N, m, m, symmetric positive definite), the TI pass's control Hessians
        ``Q^TI_uu,i + mu I``, the exact box-QP law of C-TI and C-TI-FF when m >= 2 (without them
        those controllers clip); ``solution_ids``
        (default 0) and ``steps`` (default 0..N-1) are integers in [0, 2^32); ``lower``/``upper``
        (m) bound the controls (default unbounded); ``weights`` (n, >= 0, default ones) weight
        the metric; ``meta`` is a JSON-serializable dict (system name, dt, costs, ...). Raises
        ``ShapeError``, ``NonFiniteError`` or ``InvalidArgumentError`` on bad input.
        """
        meta_json = None if meta is None else json.dumps(dict(meta), allow_nan=False)
        core = _core.Memory.from_arrays(
            states,
            controls,
            gains,
            ti_gains=ti_gains,
            ti_controls=ti_controls,
            values=values,
            value_gradients=value_gradients,
            value_hessians=value_hessians,
            ti_quu=ti_quu,
            solution_ids=solution_ids,
            steps=steps,
            lower=lower,
            upper=upper,
            weights=weights,
            goal=goal,
            meta=meta_json,
        )
        return cls(core)

    @classmethod
    def load(cls: type[_M], path: str | os.PathLike[str]) -> _M:
        """Reads a memory file; ``CorruptFileError`` / ``UnsupportedVersionError`` if bad."""
        return cls(_core.Memory.load(path))

    @classmethod
    def from_bytes(cls: type[_M], data: bytes) -> _M:
        """Parses the bytes of a memory file (see :meth:`to_bytes`)."""
        return cls(_core.Memory.from_bytes(data))

    @classmethod
    def concat(cls: type[_M], memories: Iterable[MemoryStore]) -> _M:
        """The exemplars of ``memories`` in order, with the metadata of the first.

        All must share dimensions, bounds, weights and goal, and all or none hold TI gains.
        """
        return cls(_core.Memory.concat([m._core for m in memories]))

    def select(self: _M, indices: ArrayLike) -> _M:
        """The memory of exemplars ``indices`` in that order (for pruning)."""
        return type(self)(self._core.select(indices))

    def replace(self: _M, **changes: Any) -> _M:
        """A new memory with the :meth:`from_arrays` arguments in ``changes`` replaced and
        every other array and the metadata as stored (e.g. ``memory.replace(meta=...)``)."""
        fields: dict[str, Any] = {
            "states": self.states,
            "controls": self.controls,
            "gains": self.gains,
            "ti_gains": self.ti_gains,
            "ti_controls": self.ti_controls,
            "values": self.values,
            "value_gradients": self.value_gradients,
            "value_hessians": self.value_hessians,
            "ti_quu": self.ti_quu,
            "solution_ids": self.solution_ids,
            "steps": self.steps,
            "lower": self.lower,
            "upper": self.upper,
            "weights": self.weights,
            "goal": self.goal,
            "meta": self.meta,
        }
        unknown = set(changes) - set(fields)
        if unknown:
            raise InvalidArgumentError(f"replace() got unknown fields {sorted(unknown)}")
        fields.update(changes)
        return type(self).from_arrays(**fields)

    def save(self, path: str | os.PathLike[str], overwrite: bool = False) -> None:
        """Writes the file atomically; ``MemoryFileExistsError`` unless ``overwrite``."""
        self._core.save(path, overwrite)

    def to_bytes(self) -> bytes:
        """The memory in the versioned, checksummed file format."""
        return self._core.to_bytes()

    def controller(
        self,
        variant: str = "C-TI",
        k: int = 1,
        *,
        kernel: str = "mean",
        bandwidth: float | None = None,
        single_use: bool = False,
        selection: str = "nearest",
    ) -> Controller:
        """A controller ``ctrl(x) -> u``; see :class:`mbilqr._core.Controller`.

        ``variant`` is ``"A"`` (u = u_i), ``"C-TD"`` (u = u_i + K_i (x - x_i)), ``"C-TI"``
        (the TI gains) or ``"C-TI-FF"`` (u = u_i + k^TI_i + K^TI_i (x - x_i), the TI pass's
        whole law, not in the paper); ``k`` neighbours are averaged with ``kernel="mean"`` or
        ``"gaussian"`` (weights exp(-(d_j^2 - d_1^2) / (2 bandwidth^2))); the result is clipped
        to the bounds, or for C-TI and C-TI-FF with m >= 2 and the stored ``ti_quu``
        (``ctrl.exact``) projected onto them in the averaged ``Q_uu`` metric, the box-QP
        minimizer of the TI pass's local model. ``selection="value"`` instead takes the law of
        the one of the ``k`` nearest of lowest predicted cost-to-go
        ``c_i(x) = V_i + V_x,i'dx + dx'V_xx,i dx / 2`` (ties to the lower index; it needs the
        value terms and ``kernel="mean"``).
        ``single_use`` serves each exemplar once per run, until ``reset()``.
        """
        return self._core.controller(
            variant,
            k,
            kernel=kernel,
            bandwidth=bandwidth,
            single_use=single_use,
            selection=selection,
        )

    def nearest(self, X: ArrayLike, k: int = 1) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Indices and weighted distances of the ``k`` nearest exemplars.

        ``X`` is one state (n,) giving arrays (k,), or a batch (B, n) giving (B, k); nearest
        first, ties to the lower index.
        """
        return self._core.nearest(X, k)

    def __len__(self) -> int:
        return len(self._core)

    @property
    def core(self) -> _core.Memory:
        """The wrapped :class:`mbilqr._core.Memory`."""
        return self._core

    @property
    def dim(self) -> int:
        """n, the state dimension."""
        return self._core.dim

    @property
    def control_dim(self) -> int:
        """m, the control dimension."""
        return self._core.control_dim

    @property
    def states(self) -> NDArray[np.float64]:
        """The states x_i, (N, n), read-only: a new copy at each access (the memory keeps its
        states once, in the k-d tree's leaf blocks); keep it in a variable inside loops."""
        return self._core.states

    @property
    def controls(self) -> NDArray[np.float64]:
        """The controls u_i, (N, m), a read-only view."""
        return self._core.controls

    @property
    def gains(self) -> NDArray[np.float64]:
        """The time-dependent gains K_i, (N, m, n), a read-only view."""
        return self._core.gains

    @property
    def ti_gains(self) -> NDArray[np.float64] | None:
        """The time-independent gains, (N, m, n), a read-only view, or None."""
        return self._core.ti_gains

    @property
    def ti_controls(self) -> NDArray[np.float64] | None:
        """The TI pass's nominal controls ``u_i + k^TI_i``, (N, m), a read-only view, or None."""
        return self._core.ti_controls

    @property
    def values(self) -> NDArray[np.float64] | None:
        """The TI pass's costs-to-go ``V_i``, (N,), a read-only view, or None."""
        return self._core.values

    @property
    def value_gradients(self) -> NDArray[np.float64] | None:
        """The TI pass's value gradients ``V_x,i``, (N, n), a read-only view, or None."""
        return self._core.value_gradients

    @property
    def value_hessians(self) -> NDArray[np.float64] | None:
        """The TI pass's value Hessians ``V_xx,i``, (N, n, n), a read-only view, or None."""
        return self._core.value_hessians

    @property
    def ti_quu(self) -> NDArray[np.float64] | None:
        """The TI pass's control Hessians ``Q^TI_uu,i + mu I``, (N, m, m), a read-only view, or
        None (a memory file of format version 3 or older)."""
        return self._core.ti_quu

    @property
    def solution_ids(self) -> NDArray[np.uint32]:
        """The solution id of each exemplar, (N,), a read-only view."""
        return self._core.solution_ids

    @property
    def steps(self) -> NDArray[np.uint32]:
        """The time index of each exemplar within its solution, (N,), a read-only view."""
        return self._core.steps

    @property
    def lower(self) -> NDArray[np.float64]:
        """The lower control bound, (m,) (-inf where unbounded)."""
        return self._core.lower

    @property
    def upper(self) -> NDArray[np.float64]:
        """The upper control bound, (m,) (+inf where unbounded)."""
        return self._core.upper

    @property
    def weights(self) -> NDArray[np.float64]:
        """The state weights w of the metric, (n,)."""
        return self._core.weights

    @property
    def goal(self) -> NDArray[np.float64] | None:
        """The goal state, (n,), or None."""
        return self._core.goal

    @property
    def meta(self) -> dict[str, Any]:
        """The free-form metadata (a fresh dict on each access)."""
        meta: dict[str, Any] = json.loads(self._core.meta_json)
        return meta

    def __reduce__(self) -> tuple[Any, tuple[bytes]]:
        return (type(self).from_bytes, (self.to_bytes(),))

    def __repr__(self) -> str:
        return repr(self._core)
