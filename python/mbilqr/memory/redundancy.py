"""Which exemplars of a memory predict each other's control laws: the arithmetic of pruning.

Exemplar ``j``'s law under a memory variant is ``u_j(x) = clip(c_j + G_j (x - x_j))``, with
``(c_j, G_j)`` = ``(u_j, 0)`` for A, ``(u_j, K_j)`` for C-TD, ``(u_j, K^TI_j)`` for C-TI and
``(u_j + k^TI_j, K^TI_j)`` for C-TI-FF. The *law error* of ``j`` standing in for ``i`` is

```text
e(i, j) = max_{p in P_i} max_k |u_j(p) - u_i(p)|_k / (upper_k - lower_k),
P_i     = {x_i} + {(x_i + x_l) / 2 : l among the r nearest other exemplars of i},
```

the largest disagreement of the two laws, as a share of the control range (1 where a control
is unbounded), over the state of ``i`` and the midpoints to its neighbours: the states that
``i`` serves (its cell ends near those midpoints). So the rule compares the whole affine law
over a neighbourhood, not only the control at ``x_i``.

:func:`condense` is the condensed-nearest-neighbour rule on the law: in a seeded order, each
exemplar ``i`` whose nearest still-kept candidate ``j`` (the first kept one of its ``C``
nearest, under the memory's metric) has ``e(i, j) <= delta`` is removed, and ``j`` is then
*anchored*: never removed, so that every removed exemplar's stand-in is in the final memory.
The whole module is plain NumPy on the memory's arrays and its k-d tree.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from mbilqr.errors import InvalidArgumentError
from mbilqr.memory.store import MemoryStore

__all__ = ["Condensed", "Laws", "Neighbours", "condense", "law_errors", "laws", "neighbours"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]
_CHUNK = 2048


@dataclass(frozen=True)
class Laws:
    """The affine laws ``u_j(x) = clip(offsets_j + gains_j (x - states_j))`` of a memory's
    exemplars under one variant, with the control range that scales their errors."""

    states: FloatArray
    offsets: FloatArray
    gains: FloatArray
    lower: FloatArray
    upper: FloatArray

    @property
    def span(self) -> FloatArray:
        """``upper - lower`` where both are finite, 1 elsewhere."""
        span = self.upper - self.lower
        return np.where(np.isfinite(span) & (span > 0), span, 1.0)

    def at(self, index: IntArray, points: FloatArray) -> FloatArray:
        """``u_j(p)`` for exemplars ``index`` (...,) at points (..., P, n): (..., P, m)."""
        dx = points - self.states[index][..., None, :]
        raw = self.offsets[index][..., None, :] + np.einsum(
            "...mn,...pn->...pm", self.gains[index], dx
        )
        clipped: FloatArray = np.clip(raw, self.lower, self.upper)
        return clipped


def laws(memory: MemoryStore, variant: str) -> Laws:
    """The :class:`Laws` of ``memory`` under ``variant`` (module docs); InvalidArgumentError
    for a variant it has no law for, or whose terms the memory lacks."""
    zero = np.zeros_like(memory.gains)
    terms = {
        "A": (memory.controls, zero),
        "C-TD": (memory.controls, memory.gains),
        "C-TI": (memory.controls, memory.ti_gains),
        "C-TI-FF": (memory.ti_controls, memory.ti_gains),
    }
    if variant not in terms:
        raise InvalidArgumentError(f"pruning has no law for variant {variant!r}")
    offsets, gains = terms[variant]
    if offsets is None or gains is None:
        raise InvalidArgumentError(f"the memory lacks the terms of variant {variant!r}")
    return Laws(
        np.asarray(memory.states, dtype=np.float64),
        np.asarray(offsets, dtype=np.float64),
        np.asarray(gains, dtype=np.float64),
        np.asarray(memory.lower, dtype=np.float64),
        np.asarray(memory.upper, dtype=np.float64),
    )


@dataclass(frozen=True)
class Neighbours:
    """Each exemplar's ``C`` nearest other exemplars (nearest first, ties to the lower index)
    and its probe points ``P_i`` (module docs), (N, 1 + r, n)."""

    candidates: IntArray
    probes: FloatArray


def neighbours(memory: MemoryStore, candidates: int, radius: int) -> Neighbours:
    """The :class:`Neighbours` of every exemplar of ``memory``: its ``candidates`` nearest
    others by the memory's k-d tree, and its probes over its ``radius`` nearest
    (``radius <= candidates``; both at most ``len(memory) - 1``)."""
    n_total = len(memory)
    if not 1 <= radius <= candidates <= n_total - 1:
        raise InvalidArgumentError(
            f"need 1 <= radius ({radius}) <= candidates ({candidates}) <= exemplars - 1 "
            f"({n_total - 1})"
        )
    states = np.asarray(memory.states, dtype=np.float64)
    found, _ = memory.nearest(states, candidates + 1)
    found = np.asarray(found, dtype=np.int64).reshape(n_total, candidates + 1)
    is_self = found == np.arange(n_total)[:, None]
    order = np.argsort(is_self, axis=1, kind="stable")
    others = np.take_along_axis(found, order, axis=1)[:, :candidates]
    near = states[others[:, :radius]]
    probes = np.concatenate((states[:, None, :], (states[:, None, :] + near) / 2), axis=1)
    return Neighbours(others, probes)


def law_errors(law: Laws, near: Neighbours, who: IntArray, by: IntArray) -> FloatArray:
    """``e(who_q, by_q...)`` (module docs): for exemplars ``who`` (Q,) and stand-ins ``by``
    (Q, C) the errors (Q, C), computed in chunks."""
    errors = np.empty(by.shape)
    span = law.span
    for first in range(0, len(who), _CHUNK):
        rows = slice(first, first + _CHUNK)
        points = near.probes[who[rows]]
        own = law.at(who[rows], points)
        stand_in = law.at(by[rows], np.repeat(points[:, None], by.shape[1], axis=1))
        diff = np.abs(stand_in - own[:, None]) / span
        errors[rows] = diff.max(axis=(2, 3))
    return errors


@dataclass(frozen=True)
class Condensed:
    """The outcome of :func:`condense`: which exemplars stay, and for each removed one its
    stand-in (-1 for those kept) and law error (NaN for those kept)."""

    kept: BoolArray
    by: IntArray
    error: FloatArray


def condense(
    errors: FloatArray,
    candidates: IntArray,
    delta: float,
    order: IntArray,
    protected: BoolArray,
) -> Condensed:
    """The condensed-nearest-neighbour rule on the law (module docs): visit exemplars in
    ``order``; remove ``i`` (not ``protected``, not anchored) when its first kept candidate
    ``candidates[i, c]`` has ``errors[i, c] <= delta``, and anchor that candidate."""
    size = len(candidates)
    kept = np.ones(size, dtype=bool)
    anchored = protected.copy()
    by = np.full(size, -1, dtype=np.int64)
    error = np.full(size, np.nan)
    for i in order.tolist():
        if anchored[i]:
            continue
        alive = kept[candidates[i]]
        if not alive.any():
            continue
        c = int(np.argmax(alive))
        if errors[i, c] <= delta:
            j = int(candidates[i, c])
            kept[i], by[i], error[i] = False, j, errors[i, c]
            anchored[j] = True
    return Condensed(kept, by, error)
