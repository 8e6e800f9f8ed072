"""Which exemplars of a memory predict each other's control laws: the arithmetic of pruning.

Exemplar ``j``'s law under a memory variant is ``u_j(x) = clip(c_j + G_j (x - x_j))``, with
``(c_j, G_j)`` = ``(u_j, 0)`` for A, ``(u_j, K_j)`` for C-TD, ``(u_j, K^TI_j)`` for C-TI and
``(u_j + k^TI_j, K^TI_j)`` for C-TI-FF. The *law error* of ``j`` standing in for ``i`` is

```text
e(i, j) = max_{p in P_i} max_k |u_j(p) - u_i(p)|_k / (upper_k - lower_k),
P_i     = {x_i} + {(x_i + x_l) / 2 : l among the r nearest exemplars of other solutions},
```

the largest disagreement of the two laws, as a share of the control range (1 where a control
is unbounded), over the state of ``i`` and the midpoints to its neighbours across the bundle of
solutions: the states that ``i`` serves (its cell ends near those midpoints; those along its own
solution are close to ``x_i`` and those across it are far). When fewer than ``r`` of the ``C``
nearest are of other solutions, the nearest of its own fill in. So the rule compares the whole
affine law over a neighbourhood, not only the control at ``x_i``. The laws are compared after
the clip to the bounds, as the controller applies them, or with ``clip=False`` before it: two
laws saturated at the same bound agree on every probe after the clip, yet may disagree at the
states of the cell where neither saturates (a bang-bang swing-up is all saturated).

:func:`condense` is Hart's condensed nearest neighbour (1968) on the law: the kept set ``S``
starts as the protected exemplars; in a seeded order, each exemplar ``i`` outside ``S`` whose
nearest member ``j`` of ``S`` (under the memory's weighted metric, ties to the lower index) has
``e(i, j) > delta`` joins ``S``; passes repeat until one adds nothing. So every exemplar left
out is predicted within ``delta`` by its nearest kept exemplar *in the final memory*, the one
whose law the pruned controller applies at ``x_i``. The module is plain NumPy on the memory's
arrays and its k-d tree.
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
    """The affine laws ``offsets_j + gains_j (x - states_j)`` of a memory's exemplars under one
    variant, compared after the clip to the bounds (as the controller applies them) or, without
    ``clip``, before it; with the control range that scales their errors."""

    states: FloatArray
    offsets: FloatArray
    gains: FloatArray
    lower: FloatArray
    upper: FloatArray
    clip: bool = True

    @property
    def span(self) -> FloatArray:
        """``upper - lower`` where both are finite, 1 elsewhere."""
        span = self.upper - self.lower
        return np.where(np.isfinite(span) & (span > 0), span, 1.0)

    def at(self, index: IntArray, points: FloatArray) -> FloatArray:
        """``c_j + G_j (p - x_j)`` for exemplars ``index`` (...,) at points (..., P, n), unclipped:
        (..., P, m)."""
        dx = points - self.states[index][..., None, :]
        raw: FloatArray = self.offsets[index][..., None, :] + np.einsum(
            "...mn,...pn->...pm", self.gains[index], dx
        )
        if self.clip:
            clipped: FloatArray = np.clip(raw, self.lower, self.upper)
            return clipped
        return raw


def laws(memory: MemoryStore, variant: str, clip: bool = True) -> Laws:
    """The :class:`Laws` of ``memory`` under ``variant`` (module docs), compared after the clip
    when ``clip``; InvalidArgumentError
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
        clip,
    )


@dataclass(frozen=True)
class Neighbours:
    """Each exemplar's ``C`` nearest other exemplars (nearest first, ties to the lower index)
    and its probe points ``P_i`` (module docs), (N, 1 + r, n)."""

    candidates: IntArray
    probes: FloatArray


def neighbours(memory: MemoryStore, candidates: int, radius: int) -> Neighbours:
    """The :class:`Neighbours` of every exemplar of ``memory``: its ``candidates`` nearest
    others by the memory's k-d tree, and its probes over ``radius`` of them, those of other
    solutions first, nearest first (``radius <= candidates``; both at most
    ``len(memory) - 1``)."""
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
    sids = memory.solution_ids
    same = sids[others] == sids[:, None]
    across = np.take_along_axis(others, np.argsort(same, axis=1, kind="stable"), axis=1)
    near = states[across[:, :radius]]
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
    """The outcome of :func:`condense`: which exemplars stay, and for each one left out its
    nearest kept exemplar (-1 for those kept) and law error (NaN for those kept), and the
    passes it took."""

    kept: BoolArray
    by: IntArray
    error: FloatArray
    passes: int


class _Nearest:
    """The nearest member of a growing set, for every exemplar, by brute force: adding ``s``
    updates all ``N`` distances at once (ties to the lower index)."""

    def __init__(self, states: FloatArray, weights: FloatArray) -> None:
        self.columns = np.ascontiguousarray((states * np.sqrt(weights)).T)
        self.distance = np.full(len(states), np.inf)
        self.index = np.full(len(states), -1, dtype=np.int64)

    def add(self, member: int) -> IntArray:
        """``member`` joins the set; the exemplars whose nearest member it now is."""
        d = np.zeros(self.columns.shape[1])
        for column in self.columns:
            d += np.square(column - column[member])
        closer = (d < self.distance) | ((d == self.distance) & (member < self.index))
        self.distance[closer] = d[closer]
        self.index[closer] = member
        return np.flatnonzero(closer)


def _pair_errors(
    law: Laws, probes: FloatArray, own: FloatArray, who: IntArray, by: IntArray
) -> FloatArray:
    """``e(who_q, by_q)`` (Q,) with ``own`` = each exemplar's law at its ``probes``."""
    errors = np.empty(len(who))
    span = law.span
    for first in range(0, len(who), _CHUNK):
        rows, cols = who[first : first + _CHUNK], by[first : first + _CHUNK]
        stand_in = law.at(cols, probes[rows])
        errors[first : first + _CHUNK] = (np.abs(stand_in - own[rows]) / span).max(axis=(1, 2))
    return errors


def condense(
    law: Laws,
    near: Neighbours,
    weights: FloatArray,
    delta: float,
    order: IntArray,
    protected: BoolArray,
) -> Condensed:
    """Hart's condensed nearest neighbour on the law (module docs), visiting exemplars in
    ``order``, starting from the ``protected`` ones, until a pass adds none.

    Done exactly but vectorised: the error of every exemplar to its nearest kept one is kept
    up to date (recomputed for those whose nearest changes), and each pass jumps to the next
    exemplar in ``order`` that fails, which is the one the plain loop would add next."""
    size, probes = len(law.states), near.probes
    own = law.at(np.arange(size), probes)
    nearest = _Nearest(law.states, weights)
    rank = np.empty(size, dtype=np.int64)
    rank[order] = np.arange(size)
    kept = np.zeros(size, dtype=bool)
    error = np.full(size, np.inf)
    failing = np.ones(size, dtype=bool)  # by position in ``order``: not kept, error > delta

    def add(member: int) -> None:
        kept[member] = True
        failing[rank[member]] = False
        changed = nearest.add(member)
        changed = changed[~kept[changed]]
        error[changed] = _pair_errors(law, probes, own, changed, nearest.index[changed])
        failing[rank[changed]] = error[changed] > delta

    for member in np.flatnonzero(protected).tolist():
        add(member)
    passes, added = 0, True
    while added:
        passes, added, cursor = passes + 1, False, 0
        while cursor < size:
            position = cursor + int(np.argmax(failing[cursor:]))
            if not failing[position]:
                break
            add(int(order[position]))
            added, cursor = True, position + 1
    out = np.flatnonzero(~kept)
    by = np.full(size, -1, dtype=np.int64)
    by[out] = nearest.index[out]
    final = np.full(size, np.nan)
    final[out] = error[out]
    return Condensed(kept, by, final, passes)
