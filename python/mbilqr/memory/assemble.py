"""Assembling a memory from kept solutions: each solution's steps become exemplars.

A kept solution ``(X, U, K, K^TI, U + k^TI)`` of horizon H gives the exemplars
``(x_k, u_k, K_k, K^TI_k, u_k + k^TI_k)``, the TI pass's value terms ``(V_k, V_x,k, V_xx,k)``
and its control Hessians ``Q^TI_uu,k + mu I`` for ``k = 0..H-1``, with ``solution_id`` one more
than the largest id so far (in order) and ``step = k``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from mbilqr.errors import BuildMismatchError
from mbilqr.memory.attempt import Trajectory
from mbilqr.memory.store import MemoryStore
from mbilqr.systems import System

__all__ = ["assemble", "check_extendable", "next_solution_id"]

_M = TypeVar("_M", bound=MemoryStore)
_FIELDS = Trajectory._fields


def check_extendable(base: MemoryStore) -> None:
    """BuildMismatchError when ``base`` predates the TI controls, the value terms or the
    control Hessians ``Q_uu`` (an older mbilqr's memory: build it anew to extend it)."""
    if any(a is None for a in (base.ti_controls, base.values, base.ti_quu)):
        raise BuildMismatchError(
            "the memory predates TI controls, value terms or Q_uu; build it anew to extend it"
        )


def next_solution_id(base: MemoryStore | None) -> int:
    """The id the next added solution gets: one more than the largest in ``base`` (0 when
    there is none)."""
    return 0 if base is None or len(base) == 0 else int(base.solution_ids.max()) + 1


def assemble(
    memory_class: type[_M],
    system: System,
    base: MemoryStore | None,
    trajectories: Sequence[Trajectory],
    meta: dict[str, Any],
    weights: npt.ArrayLike | None = None,
) -> _M:
    """A ``memory_class`` of ``base``'s exemplars (none when None) followed by those of
    ``trajectories``, bounded by ``system``'s controls, with ``meta`` and the metric
    ``weights`` (ones by default). BuildMismatchError when ``base`` predates the TI controls,
    the value terms or the control Hessians (an older mbilqr's memory: build it anew to extend
    it)."""
    if base is not None:
        check_extendable(base)
    first_id = next_solution_id(base)
    parts: dict[str, list[npt.NDArray[Any]]] = {
        name: [getattr(t, name) for t in trajectories] for name in _FIELDS
    }
    parts["solution_ids"] = [
        np.full(len(t.states), first_id + j) for j, t in enumerate(trajectories)
    ]
    parts["steps"] = [np.arange(len(t.states)) for t in trajectories]
    if base is not None:
        for name, part in parts.items():
            part.insert(0, np.asarray(getattr(base, name)))
    n, m = system.state_dim, system.control_dim
    empty = {
        "states": (0, n),
        "controls": (0, m),
        "gains": (0, m, n),
        "ti_gains": (0, m, n),
        "ti_controls": (0, m),
        "value_gradients": (0, n),
        "value_hessians": (0, n, n),
        "ti_quu": (0, m, m),
    }
    arrays = {
        name: np.concatenate(part) if part else np.empty(empty.get(name, (0,)))
        for name, part in parts.items()
    }
    return memory_class.from_arrays(
        arrays["states"],
        arrays["controls"],
        arrays["gains"],
        ti_gains=arrays["ti_gains"],
        ti_controls=arrays["ti_controls"],
        values=arrays["values"],
        value_gradients=arrays["value_gradients"],
        value_hessians=arrays["value_hessians"],
        ti_quu=arrays["ti_quu"],
        solution_ids=arrays["solution_ids"].astype(np.uint32),
        steps=arrays["steps"].astype(np.uint32),
        lower=system.lower,
        upper=system.upper,
        weights=np.ones(n) if weights is None else weights,
        goal=system.goal,
        meta=meta,
    )
