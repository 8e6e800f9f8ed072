"""Pruning a memory: remove exemplars while its success and held rates on held-out starts stay
within a tolerance of the unpruned memory's (the paper's future work).

The rates are those of the memory's controller (``variant``, the nearest exemplar) on
``validation`` starts from ``default_rng([seed, 6, 0])``, a stream that no build, growth or
report draws from; every candidate memory is scored on the same starts as the unpruned one
(a paired comparison), and a candidate is *within* the tolerance when

```text
success(candidate) >= success(unpruned) - tolerance,
held(candidate)    >= held(unpruned)    - tolerance.
```

Two steps, each kept only when its result is within the tolerance, and a confirmation:

1. **Goal tails** (``basin_tails``): each solution's exemplars from its first state inside the
   verified goal basin ``(x - x_G)' P (x - x_G) <= rho`` (:func:`mbilqr.evaluation.verify_basin`)
   to its end are dropped, and one exemplar at the goal with the goal LQR's law
   ``u = -K (x - x_G)`` (as its TD and TI gains, ``u_G = 0``) is added: near the goal the
   controller then applies the LQR, not a law centred on an off-goal ending of a solution.
2. **The method**, judged from here on against the better of the unpruned memory's and the
   goal tails' counts (so it never gives back what the tails bought):
   - ``"redundancy"``: Hart's condensed nearest neighbour on the control law
     (:mod:`~mbilqr.memory.redundancy`) for each law tolerance ``delta`` of ``deltas`` in turn,
     until one whose memory is not within the tolerance; the one before it wins;
   - ``"trajectories"``: whole solutions are dropped greedily, the best covered first (the
     lowest mean law error ``e(i, j_i)`` over their exemplars, ``j_i`` the nearest exemplar of
     another solution still kept), in batches of ``ceil(solutions / batches)``, re-scored and
     re-evaluated after each batch; a batch that is not within the tolerance is refused and the
     batch halved; a refused solution alone is kept from then on, and the dropping goes on
     with the next best covered, until every solution left is kept;
   - ``"segments"``: the whole-trajectory method, then the same greedy dropping of the pieces
     of ``segment_steps`` consecutive steps of the solutions left (a piece is needed only where
     no other solution's laws cover its states: the sparsification that LQR-trees imply);
   - ``"none"``: only the goal tails.
3. **Confirmation** (``confirmation`` starts, from ``default_rng([seed, 6, 3])``; 0: none).
   Each step accepted spends part of the tolerance on the same validation starts, so a long
   greedy fits them: the last accepted memory is scored on the confirmation starts against the
   best of the unpruned memory and the goal tails there, and while it is not within the
   tolerance the accepted steps (the goal tails the first of them) are undone from the last,
   until one is, or none is left and the memory stays unpruned.

The pruned memory keeps the metadata of the unpruned one and adds ``meta["pruning"]`` (a list,
one entry per pruning): the settings, the source's size and SHA-256, which exemplars were
removed and why (each goal tail as its solution and first step; each dropped solution with its
batch and score, each dropped segment as ``[solution_id, first, stop]``, and the units refused
alone; the redundant exemplars as runs of steps, with the ``delta`` that predicted them: the
stand-in of each is its nearest exemplar in the pruned memory, the one its controller applies
there; :func:`removed_exemplars` lists them all), the validation and confirmation scores of
every candidate, and how many accepted steps the confirmation undid. It is a memory file of
the current format like any other. Deterministic given the seed, for any executor (the
candidates' evaluations run there, one task each, used in order; the redundancy method
condenses the next ``delta`` while the last one is evaluated).
"""

from __future__ import annotations

import functools
import hashlib
import math
import pickle
from collections.abc import Sequence
from concurrent.futures import Executor, Future
from dataclasses import asdict, dataclass, field
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.checks import seed as check_seed
from mbilqr.controllers import VARIANTS, GoalLqr, goal_linearization
from mbilqr.errors import InvalidArgumentError
from mbilqr.evaluation import evaluate, verify_basin
from mbilqr.memory.assemble import next_solution_id
from mbilqr.memory.identity import check_system
from mbilqr.memory.redundancy import (
    Condensed,
    Laws,
    Neighbours,
    condense,
    law_errors,
    laws,
    neighbours,
)
from mbilqr.memory.store import MemoryStore
from mbilqr.systems import System, on_copy

__all__ = [
    "DELTAS",
    "METHODS",
    "PRUNING_FORMAT",
    "Candidate",
    "PruneSettings",
    "Pruned",
    "Score",
    "confirmation_starts",
    "coverage_scores",
    "goal_tails",
    "prune",
    "redundant",
    "removed_exemplars",
    "validation_starts",
]

_M = TypeVar("_M", bound=MemoryStore)
FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

PRUNING_FORMAT = 1
"""The version of the layout of a ``meta["pruning"]`` entry."""
METHODS = ("redundancy", "trajectories", "segments", "none")
"""The pruning methods (module docs)."""
DELTAS = (0.005, 0.01, 0.02, 0.04, 0.08, 0.16, 0.32, 0.64)
"""The law tolerances the redundancy method tries, as shares of the control range."""
_STREAM = 6
_CONFIRMATION = 3


@dataclass(frozen=True)
class PruneSettings:
    """How to prune (module docs): the rate ``tolerance`` in [0, 1), the ``method``, the
    controller ``variant`` whose laws and rates count, whether to treat the ``basin_tails``,
    the ``validation`` starts, the ``candidates`` and ``radius`` of the law error, the law
    tolerances ``deltas``, the ``batches`` of the trajectory method, the closed-loop ``steps``
    (2H by default), the ``basin_samples`` of each round of the basin's verification, and
    whether the law error compares the laws after the ``clip`` to the bounds (or before it),
    the ``segment_steps`` of the segment method's pieces, and the ``confirmation`` starts that
    check the method's result (0: none)."""

    tolerance: float = 0.005
    method: str = "redundancy"
    variant: str = "C-TI-FF"
    basin_tails: bool = True
    validation: int = 1000
    candidates: int = 16
    radius: int = 4
    deltas: tuple[float, ...] = DELTAS
    batches: int = 8
    steps: int | None = None
    basin_samples: int = 500
    clip: bool = True
    segment_steps: int = 20
    confirmation: int = 1000

    def check(self) -> None:
        """InvalidArgumentError for a tolerance outside [0, 1), an unknown method or variant,
        a count below 1, ``radius > candidates`` or a law tolerance that is not >= 0."""
        tol = self.tolerance
        if isinstance(tol, bool) or not isinstance(tol, float | int) or not 0 <= tol < 1:
            raise InvalidArgumentError(f"tolerance must be in [0, 1), got {tol!r}")
        if self.method not in METHODS:
            raise InvalidArgumentError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.variant not in VARIANTS:
            raise InvalidArgumentError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        for name in (
            "validation",
            "candidates",
            "radius",
            "batches",
            "basin_samples",
            "segment_steps",
        ):
            count(name, getattr(self, name))
        count("confirmation", self.confirmation, minimum=0)
        if self.steps is not None:
            count("steps", self.steps)
        if self.radius > self.candidates:
            raise InvalidArgumentError(
                f"radius ({self.radius}) must not exceed candidates ({self.candidates})"
            )
        if not self.deltas or not all(
            isinstance(d, float | int) and math.isfinite(d) and d >= 0 for d in self.deltas
        ):
            raise InvalidArgumentError(f"deltas must be numbers >= 0, got {self.deltas!r}")


@dataclass(frozen=True)
class Score:
    """Successes and held runs of a memory's controller out of ``tests`` starts."""

    success: int
    held: int
    tests: int

    def within(self, reference: Score, tolerance: float) -> bool:
        """Both rates at least ``reference``'s less ``tolerance`` (on the same starts)."""
        slack = tolerance * self.tests + 1e-9
        return reference.success - self.success <= slack and reference.held - self.held <= slack

    def best(self, other: Score) -> Score:
        """The larger of both counts (on the same starts)."""
        return Score(max(self.success, other.success), max(self.held, other.held), self.tests)

    def to_dict(self) -> dict[str, int]:
        """The counts as a JSON-ready dict."""
        return asdict(self)


@dataclass
class Candidate:
    """A memory that pruning tried: what it is (``label``), its validation score, whether it
    was within the tolerance and whether it was taken."""

    label: str
    memory: MemoryStore
    score: Score
    within: bool
    taken: bool = False

    def to_dict(self) -> dict[str, Any]:
        """All but the memory, JSON-ready, with its exemplar and solution counts."""
        return {
            "label": self.label,
            "exemplars": len(self.memory),
            "solutions": int(np.unique(self.memory.solution_ids).size),
            **self.score.to_dict(),
            "within": self.within,
            "taken": self.taken,
        }


@dataclass
class Pruned:
    """What :func:`prune` made: the pruned memory, the unpruned memory's score, every candidate
    in the order tried, and the provenance entry written to ``meta["pruning"]``."""

    memory: MemoryStore
    reference: Score
    candidates: list[Candidate] = field(default_factory=list)
    entry: dict[str, Any] = field(default_factory=dict)


def validation_starts(system: System, settings: PruneSettings, seed: int) -> FloatArray:
    """The validation starts: ``settings.validation`` from ``default_rng([seed, 6, 0])``."""
    return system.sample_starts(settings.validation, np.random.default_rng([seed, _STREAM, 0]))


def _score(
    system: System, memory: MemoryStore, variant: str, starts: FloatArray, steps: int | None
) -> Score:
    """The :class:`Score` of ``memory``'s ``variant`` controller (nearest) on ``starts``."""
    result = evaluate(
        system, memory.controller(variant), starts=starts, steps=steps, latency_calls=0
    )
    return Score(int(result.success.sum()), int(result.held.sum()), result.n_tests)


class _Judge:
    """Scores candidate memories on the validation starts, on the executor when given."""

    def __init__(
        self,
        system: System,
        settings: PruneSettings,
        starts: FloatArray,
        executor: Executor | None,
    ) -> None:
        self.system, self.settings, self.starts, self.executor = system, settings, starts, executor
        self.reference = Score(0, 0, 0)

    def submit(self, memory: MemoryStore) -> Future[Score]:
        """The score of ``memory``: on the executor, or computed here (then already done)."""
        variant, starts, steps = self.settings.variant, self.starts, self.settings.steps
        if self.executor is not None:
            # each task simulates its own copy of the system (a System is not thread-safe)
            blob = pickle.dumps(self.system)
            return self.executor.submit(on_copy, blob, _score, memory, variant, starts, steps)
        done: Future[Score] = Future()
        done.set_result(_score(self.system, memory, variant, starts, steps))
        return done

    def judged(self, label: str, memory: MemoryStore, score: Score) -> Candidate:
        """``memory`` as a candidate, judged against the reference."""
        return Candidate(
            label, memory, score, score.within(self.reference, self.settings.tolerance)
        )

    def candidate(self, label: str, memory: MemoryStore) -> Candidate:
        """``memory`` scored and judged."""
        return self.judged(label, memory, self.submit(memory).result())


def _ranges(memory: MemoryStore, index: npt.ArrayLike) -> list[list[int]]:
    """Exemplars ``index`` as runs ``[solution_id, first_step, last_step + 1]`` of consecutive
    steps, sorted (a compact, JSON-ready list)."""
    rows = np.asarray(index, dtype=np.int64)
    pairs = sorted(
        zip(memory.solution_ids[rows].tolist(), memory.steps[rows].tolist(), strict=True)
    )
    runs: list[list[int]] = []
    for sid, step in pairs:
        if runs and runs[-1][0] == sid and runs[-1][2] == step:
            runs[-1][2] += 1
        else:
            runs.append([int(sid), int(step), int(step) + 1])
    return runs


def removed_exemplars(entry: dict[str, Any], source: MemoryStore) -> dict[tuple[int, int], str]:
    """Every exemplar of ``source`` that the pruning ``entry`` (of ``meta["pruning"]``)
    removed, as ``(solution_id, step)``, with why: ``"goal tail"``, ``"solution dropped"`` or
    ``"redundant"``."""
    why: dict[tuple[int, int], str] = {}
    sids, steps = source.solution_ids.tolist(), source.steps.tolist()
    if entry.get("tails") and entry["tails"]["taken"]:
        first = dict((int(s), int(f)) for s, f in entry["tails"]["trimmed"])
        for sid, step in zip(sids, steps, strict=True):
            if sid in first and step >= first[sid]:
                why[(sid, step)] = "goal tail"
    for batch in entry.get("trajectories", {}).get("batches", []):
        dropped = set(batch["solutions"])
        for sid, step in zip(sids, steps, strict=True):
            if sid in dropped:
                why[(sid, step)] = "solution dropped"
    for batch in entry.get("segments", {}).get("batches", []):
        for sid, first_step, stop in batch["segments"]:
            for step in range(first_step, stop):
                why.setdefault((sid, step), "segment dropped")
    for sid, first_step, stop in entry.get("redundancy", {}).get("removed", []):
        for step in range(first_step, stop):
            why[(sid, step)] = "redundant"
    return why


# -- goal tails -------------------------------------------------------------------------------


def _goal_exemplar(system: System, memory: _M, lqr: GoalLqr) -> _M:
    """One exemplar at the goal whose every law is the goal LQR's ``u = -K (x - x_G)``, with
    the LQR's value terms ``V = 0, V_x = 0, V_xx = 2 P`` and, when the memory stores the TI
    pass's ``Q_uu``, that of the LQR, ``Q_uu = 2 (R + B'PB)``, under a new solution id."""
    n, m = system.state_dim, system.control_dim
    gain = -np.asarray(lqr.K, dtype=np.float64).reshape(1, m, n)
    quu = None
    if memory.ti_quu is not None:
        _, B, P, _ = goal_linearization(system)
        quu = (2 * (system.R + B.T @ P @ B))[None]
    return type(memory).from_arrays(
        system.goal[None],
        np.zeros((1, m)),
        gain,
        ti_gains=gain,
        ti_controls=np.zeros((1, m)),
        values=np.zeros(1),
        value_gradients=np.zeros((1, n)),
        value_hessians=2 * np.asarray(lqr.P, dtype=np.float64)[None],
        ti_quu=quu,
        solution_ids=np.array([next_solution_id(memory)], dtype=np.uint32),
        steps=np.zeros(1, dtype=np.uint32),
        lower=memory.lower,
        upper=memory.upper,
        weights=memory.weights,
        goal=memory.goal,
        meta=memory.meta,
    )


def goal_tails(
    system: System, memory: _M, seed: int, samples: int = 500
) -> tuple[_M, dict[str, Any]]:
    """``memory`` without each solution's tail inside the goal basin verified with ``samples``
    starts a round, plus the goal exemplar (module docs), and what was removed: ``rho``, the
    goal exemplar's solution id, and each trimmed solution's id with the first step removed."""
    basin = verify_basin(system, samples=samples, seed=seed)
    lqr = GoalLqr(system)
    inside = lqr.value(memory.states) <= basin.rho
    sids = memory.solution_ids.astype(np.int64)
    steps = memory.steps.astype(np.int64)
    first = np.full(int(sids.max()) + 1, np.iinfo(np.int64).max)
    np.minimum.at(first, sids[inside], steps[inside])
    drop = steps >= first[sids]
    trimmed = memory.select(np.flatnonzero(~drop))
    goal = _goal_exemplar(system, memory, lqr)
    entered = np.flatnonzero(first < np.iinfo(np.int64).max)
    log = {
        "rho": basin.rho,
        "goal_solution_id": int(goal.solution_ids[0]),
        "removed": int(drop.sum()),
        "trimmed": [[int(s), int(first[s])] for s in entered],
    }
    return type(memory).concat([trimmed, goal]), log


# -- redundancy -------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Rule:
    """What the redundancy rule needs of a memory: its laws, neighbours, metric and order."""

    law: Laws
    near: Neighbours
    weights: FloatArray
    order: IntArray

    @classmethod
    def of(
        cls,
        memory: MemoryStore,
        variant: str,
        candidates: int,
        radius: int,
        seed: int,
        clip: bool = True,
    ) -> _Rule:
        """The rule's inputs for ``memory`` (the visiting order ``default_rng([seed, 6, 1])``)."""
        size = len(memory)
        near = neighbours(memory, min(candidates, size - 1), min(radius, candidates, size - 1))
        order = np.random.default_rng([seed, _STREAM, 1]).permutation(size).astype(np.int64)
        weights = np.asarray(memory.weights, dtype=np.float64)
        return cls(laws(memory, variant, clip), near, weights, order)

    def run(self, delta: float, protected: BoolArray) -> Condensed:
        """:func:`mbilqr.memory.redundancy.condense` at ``delta`` from ``protected``."""
        return condense(self.law, self.near, self.weights, float(delta), self.order, protected)


def redundant(
    memory: MemoryStore,
    variant: str,
    deltas: Sequence[float],
    *,
    seed: int,
    candidates: int = 16,
    radius: int = 4,
    protected: npt.ArrayLike | None = None,
    clip: bool = True,
) -> list[Condensed]:
    """For each law tolerance of ``deltas``, the condensed nearest neighbour on ``memory``'s
    ``variant`` laws (:func:`mbilqr.memory.redundancy.condense`, probes over the ``radius``
    nearest), visiting the exemplars in the order ``default_rng([seed, 6, 1]).permutation(N)``
    and starting from those ``protected`` (a mask, N; none by default), the laws compared after
    the clip when ``clip``."""
    rule = _Rule.of(memory, variant, candidates, radius, seed, clip)
    size = len(memory)
    mask = np.zeros(size, dtype=bool) if protected is None else np.asarray(protected, bool)
    return [rule.run(delta, mask) for delta in deltas]


Trail = list[tuple[MemoryStore, Candidate, dict[str, Any]]]
"""The memories a method accepted, in order: each with its candidate and the method's logs
(by stage) as they stood then."""
Outcome = tuple[MemoryStore, list[Candidate], dict[str, Any], Trail]
"""What a method returns: the memory, the candidates tried, its logs by stage, its trail."""


def _by_redundancy(judge: _Judge, base: _M, protected: BoolArray, seed: int) -> Outcome:
    """The redundancy method on ``base`` (module docs)."""
    settings = judge.settings
    rule = _Rule.of(
        base, settings.variant, settings.candidates, settings.radius, seed, settings.clip
    )
    pending: list[tuple[float, Condensed, _M, Future[Score]]] = []
    for delta in settings.deltas:
        if any(
            f.done() and not f.result().within(judge.reference, settings.tolerance)
            for *_, f in pending
        ):
            break
        result = rule.run(delta, protected)
        smaller = base.select(np.flatnonzero(result.kept))
        pending.append((float(delta), result, smaller, judge.submit(smaller)))
    tried: list[Candidate] = []
    trail: Trail = []
    for delta, result, smaller, future in pending:
        tried.append(judge.judged(f"redundancy delta={delta:g}", smaller, future.result()))
        if not tried[-1].within:
            break
        tried[-1].taken = True
        trail.append((smaller, tried[-1], {"redundancy": _condensed_log(base, delta, result)}))
    if not trail:
        return base, tried, {"redundancy": {"delta": None}}, trail
    pruned, _, logs = trail[-1]
    return pruned, tried, logs, trail


def _condensed_log(base: MemoryStore, delta: float, result: Condensed) -> dict[str, Any]:
    """The redundancy method's log of ``result``, condensed at ``delta`` from ``base``."""
    removed = np.flatnonzero(~result.kept)
    errors = result.error[removed]
    return {
        "delta": delta,
        "passes": result.passes,
        "removed": _ranges(base, removed),
        "error_max": float(errors.max()) if errors.size else None,
        "error_median": float(np.median(errors)) if errors.size else None,
    }


# -- whole trajectories and their segments ----------------------------------------------------


def coverage_scores(
    memory: MemoryStore,
    variant: str,
    candidates: int = 16,
    radius: int = 4,
    clip: bool = True,
    units: npt.ArrayLike | None = None,
) -> dict[int, float]:
    """Each unit's mean law error ``e(i, j_i)`` over its exemplars, ``j_i`` the nearest
    exemplar of another solution among the ``candidates`` nearest of ``i`` (infinite when none
    is): how well the rest of ``memory`` covers it (module docs). The units are the solutions,
    or the labels ``units`` (N,) of the exemplars (a segment method's pieces)."""
    size = len(memory)
    candidates = min(candidates, size - 1)
    near = neighbours(memory, candidates, min(radius, candidates))
    sids = memory.solution_ids.astype(np.int64)
    other = sids[near.candidates] != sids[:, None]
    first = np.argmax(other, axis=1)
    by = near.candidates[np.arange(size), first][:, None]
    law = laws(memory, variant, clip)
    errors = law_errors(law, near, np.arange(size, dtype=np.int64), by)[:, 0]
    errors[~other.any(axis=1)] = np.inf
    labels = sids if units is None else np.asarray(units, dtype=np.int64)
    ids, inverse = np.unique(labels, return_inverse=True)
    totals = np.bincount(inverse, weights=errors, minlength=len(ids))
    counts = np.bincount(inverse, minlength=len(ids))
    return {int(s): float(t / c) for s, t, c in zip(ids, totals, counts, strict=True)}


_SEGMENT_BITS = 20
"""A segment's label: ``solution_id << 20 | step // segment_steps``."""


@dataclass(frozen=True)
class _Units:
    """How a greedy dropping stage cuts a memory into units: whole ``solutions`` (``steps``
    None) or their segments of ``steps`` consecutive steps."""

    name: str
    steps: int | None = None

    def of(self, memory: MemoryStore) -> IntArray:
        """Each exemplar's unit label."""
        sids = memory.solution_ids.astype(np.int64)
        if self.steps is None:
            return sids
        return (sids << _SEGMENT_BITS) | (memory.steps.astype(np.int64) // self.steps)

    def describe(self, unit: int) -> int | list[int]:
        """A unit as logged: a solution id, or a segment ``[solution_id, first, stop]``."""
        if self.steps is None:
            return unit
        first = (unit & ((1 << _SEGMENT_BITS) - 1)) * self.steps
        return [unit >> _SEGMENT_BITS, first, first + self.steps]


def _greedy_drop(judge: _Judge, base: _M, protected: BoolArray, units: _Units) -> Outcome:
    """Drops the units of ``base`` greedily, the best covered first (module docs): batches of
    ``ceil(units / batches)``, re-scored and re-evaluated after each; a refused batch is
    halved, and a refused unit alone is kept from then on (``refused``, with the number of
    batches dropped before it), until every unit left is kept or the memory has one."""
    settings = judge.settings
    current = base
    base_labels = units.of(base)
    fixed = set(base_labels[protected].tolist())
    batch = max(1, math.ceil((np.unique(base_labels).size - len(fixed)) / settings.batches))
    tried: list[Candidate] = []
    log: dict[str, Any] = {"batches": [], "refused": []}
    if units.steps is not None:
        log["segment_steps"] = units.steps
    trail: Trail = []
    while len(current) > 1:
        labels = units.of(current)
        scores = coverage_scores(
            current, settings.variant, settings.candidates, settings.radius, settings.clip, labels
        )
        ranked = sorted((s, u) for u, s in scores.items() if u not in fixed and s < np.inf)
        drop = [u for _, u in ranked[:batch]]
        if not drop or len(drop) == len(scores):
            break
        trial = current.select(np.flatnonzero(~np.isin(labels, drop)))
        candidate = judge.candidate(f"{units.name} -{len(drop)}", trial)
        tried.append(candidate)
        if candidate.within:
            candidate.taken, current = True, trial
            dropped = {units.name: [units.describe(u) for u in drop]}
            log["batches"].append({**dropped, "scores": [scores[u] for u in drop]})
            trail.append((current, candidate, _snapshot(log)))
        elif batch > 1:
            batch //= 2
        else:
            fixed.add(drop[0])
            log["refused"].append([units.describe(drop[0]), len(log["batches"])])
    return current, tried, log, trail


def _snapshot(log: dict[str, Any]) -> dict[str, Any]:
    """A copy of a greedy stage's log whose lists later batches do not extend."""
    return {key: list(value) if isinstance(value, list) else value for key, value in log.items()}


def _by_trajectories(judge: _Judge, base: _M, protected: BoolArray) -> Outcome:
    """The whole-trajectory method on ``base`` (module docs)."""
    memory, tried, log, trail = _greedy_drop(judge, base, protected, _Units("solutions"))
    return memory, tried, {"trajectories": log}, _staged(trail, "trajectories", {})


def _by_segments(judge: _Judge, base: _M, protected: BoolArray) -> Outcome:
    """The segment method on ``base`` (module docs): the whole-trajectory method, then the
    same greedy dropping of the segments of ``segment_steps`` steps left."""
    whole, tried, first, trail = _greedy_drop(judge, base, protected, _Units("solutions"))
    kept = np.isin(whole.solution_ids, base.solution_ids[protected])
    pieces = _Units("segments", judge.settings.segment_steps)
    memory, more, second, trail2 = _greedy_drop(judge, whole, kept, pieces)
    logs = {"trajectories": first, "segments": second}
    staged = _staged(trail, "trajectories", {}) + _staged(
        trail2, "segments", {"trajectories": first}
    )
    return memory, [*tried, *more], logs, staged


def _staged(trail: Trail, stage: str, before: dict[str, Any]) -> Trail:
    """``trail`` of one greedy stage with its logs as ``{**before, stage: log}``."""
    return [(m, c, {**before, stage: log}) for m, c, log in trail]


# -- confirmation -----------------------------------------------------------------------------


def confirmation_starts(system: System, settings: PruneSettings, seed: int) -> FloatArray:
    """The confirmation starts: ``settings.confirmation`` from ``default_rng([seed, 6, 3])``,
    a stream apart from the validation's."""
    return system.sample_starts(
        settings.confirmation, np.random.default_rng([seed, _STREAM, _CONFIRMATION])
    )


def _confirmed(
    judge: _Judge, references: Sequence[MemoryStore], trail: Trail
) -> tuple[int, list[Candidate], dict[str, Any]]:
    """How far ``trail`` holds on the confirmation starts: the last index (-1: none) whose
    memory is within the tolerance there of the best of ``references`` (the unpruned memory,
    and the goal tails when taken), walking back from the end two at a time; the candidates
    scored and the log."""
    scores = [judge.submit(m) for m in references]
    judge.reference = functools.reduce(Score.best, (f.result() for f in scores))
    tried: list[Candidate] = []
    index = len(trail) - 1
    while index >= 0:
        pair = [(i, judge.submit(trail[i][0])) for i in (index, index - 1) if i >= 0]
        for i, future in pair:
            memory, accepted, _ = trail[i]
            tried.append(judge.judged(f"confirmation: {accepted.label}", memory, future.result()))
            if tried[-1].within:
                tried[-1].taken = True
                return i, tried, _confirmation_log(judge, len(trail) - 1 - i)
        index -= 2
    return -1, tried, _confirmation_log(judge, len(trail))


def _confirmation_log(judge: _Judge, undone: int) -> dict[str, Any]:
    """The confirmation's entry: its starts, reference and the accepted steps it undid."""
    return {
        "tests": judge.settings.confirmation,
        "reference": judge.reference.to_dict(),
        "undone": undone,
    }


# -- the driver -------------------------------------------------------------------------------


def _source(memory: MemoryStore) -> dict[str, Any]:
    """The unpruned memory's size and digest."""
    return {
        "exemplars": len(memory),
        "solutions": int(np.unique(memory.solution_ids).size),
        "sha256": hashlib.sha256(memory.to_bytes()).hexdigest(),
    }


def prune(
    system: System,
    memory: _M,
    *,
    settings: PruneSettings,
    seed: int = 0,
    executor: Executor | None = None,
) -> Pruned:
    """``memory`` pruned on ``system`` (module docs); :meth:`mbilqr.Memory.prune` documents the
    arguments. Returns the :class:`Pruned` result, whose ``memory`` holds ``meta["pruning"]``."""
    if not isinstance(system, System):
        raise InvalidArgumentError(f"system must be an mbilqr.System, got {type(system).__name__}")
    settings.check()
    seed = check_seed("seed", seed)
    check_system(memory, system)
    if len(memory) < 2:
        raise InvalidArgumentError(f"a memory of {len(memory)} exemplar(s) cannot be pruned")
    judge = _Judge(system, settings, validation_starts(system, settings, seed), executor)
    unpruned = judge.reference = judge.submit(memory).result()
    base, tried, tails = memory, [], None
    references: list[MemoryStore] = [memory]
    protected = np.zeros(len(memory), dtype=bool)
    if settings.basin_tails:
        trimmed, tails = goal_tails(system, memory, seed, settings.basin_samples)
        candidate = judge.candidate("goal tails", trimmed)
        tried.append(candidate)
        tails["taken"] = candidate.taken = candidate.within
        if candidate.within:
            base = trimmed
            references.append(trimmed)
            protected = base.solution_ids == tails["goal_solution_id"]
            judge.reference = unpruned.best(candidate.score)
    pruned, more, logs, trail = _method(judge, base, protected, seed)
    if base is not memory:
        trail.insert(0, (base, tried[-1], {}))
    confirmation = None
    if settings.confirmation and trail:
        second = _Judge(system, settings, confirmation_starts(system, settings, seed), executor)
        index, checked, confirmation = _confirmed(second, references, trail)
        for _, undone, _ in trail[index + 1 :]:
            undone.taken = False
        pruned, logs = (trail[index][0], trail[index][2]) if index >= 0 else (memory, {})
        if tails is not None:
            tails["taken"] = tried[0].taken
        more += checked
        confirmation["stream"] = [seed, _STREAM, _CONFIRMATION]
    entry = {
        "format": PRUNING_FORMAT,
        "seed": seed,
        "settings": {**asdict(settings), "deltas": list(settings.deltas)},
        "source": _source(memory),
        "validation": {
            "stream": [seed, _STREAM, 0],
            "reference": unpruned.to_dict(),
            "method_reference": judge.reference.to_dict(),
        },
        "confirmation": confirmation,
        "tails": tails,
        **logs,
        "candidates": [c.to_dict() for c in [*tried, *more]],
    }
    history = list(memory.meta.get("pruning", []))
    final = pruned.replace(meta={**memory.meta, "pruning": [*history, entry]})
    return Pruned(final, judge.reference, [*tried, *more], entry)


def _method(judge: _Judge, base: _M, protected: BoolArray, seed: int) -> Outcome:
    """The chosen method on ``base``."""
    if judge.settings.method == "redundancy":
        return _by_redundancy(judge, base, protected, seed)
    if judge.settings.method == "trajectories":
        return _by_trajectories(judge, base, protected)
    if judge.settings.method == "segments":
        return _by_segments(judge, base, protected)
    return base, [], {}, []
