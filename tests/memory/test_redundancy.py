"""The redundancy rule of pruning against a brute-force recomputation: nearest neighbours by
an explicit distance matrix, the law error by a loop over probe points, the greedy rule by a
plain loop; and the coverage score of the trajectory method likewise. The brute force reads
the memory's arrays once (:class:`Exemplars`): ``MemoryStore.states`` copies them per access."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from mbilqr.errors import InvalidArgumentError
from mbilqr.memory import MemoryStore
from mbilqr.memory.pruning import coverage_scores, redundant

N, n, m = 240, 3, 1
LOWER, UPPER = -0.4, 0.4


def synthetic(seed: int = 0, solutions: int = 8) -> MemoryStore:
    """Exemplars along smooth curves, each with the linearization of a smooth law
    ``u(x) = 0.5 sin(x_0) + 0.2 x_1 x_2`` plus a little noise, so that neighbours predict one
    another to various degrees, some controls beyond the bounds."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, N // solutions)
    starts = rng.uniform(-2, 2, (solutions, n))
    ends = rng.uniform(-0.5, 0.5, (solutions, n))
    X = np.concatenate([s + (e - s) * t[:, None] ** 0.7 for s, e in zip(starts, ends, strict=True)])
    X += 0.01 * rng.standard_normal(X.shape)
    u = 0.5 * np.sin(X[:, 0]) + 0.2 * X[:, 1] * X[:, 2]
    grad = np.stack([0.5 * np.cos(X[:, 0]), 0.2 * X[:, 2], 0.2 * X[:, 1]], axis=1)
    K = grad[:, None, :] + 0.02 * rng.standard_normal((N, m, n))
    K_ti = grad[:, None, :] + 0.05 * rng.standard_normal((N, m, n))
    U = u[:, None] + 0.01 * rng.standard_normal((N, m))
    return MemoryStore.from_arrays(
        X,
        U,
        K,
        ti_gains=K_ti,
        ti_controls=U + 0.02 * rng.standard_normal((N, m)),
        solution_ids=np.repeat(np.arange(solutions), N // solutions).astype(np.uint32),
        steps=np.tile(np.arange(N // solutions), solutions).astype(np.uint32),
        lower=[LOWER],
        upper=[UPPER],
        weights=[1.0, 0.5, 2.0],
    )


@dataclass(frozen=True)
class Exemplars:
    """A memory's arrays, read out once for the brute-force loops."""

    states: np.ndarray
    controls: np.ndarray
    gains: np.ndarray
    ti_gains: np.ndarray
    ti_controls: np.ndarray
    solution_ids: np.ndarray
    weights: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @classmethod
    def of(cls, memory: MemoryStore) -> Exemplars:
        """The arrays of ``memory``."""
        assert memory.ti_gains is not None and memory.ti_controls is not None
        return cls(
            memory.states,
            memory.controls,
            memory.gains,
            memory.ti_gains,
            memory.ti_controls,
            memory.solution_ids,
            memory.weights,
            memory.lower,
            memory.upper,
        )


def brute_neighbours(memory: Exemplars, C: int) -> np.ndarray:
    """The ``C`` nearest other exemplars of each, by the weighted distance matrix."""
    X, w = memory.states, memory.weights
    d2 = (((X[:, None, :] - X[None, :, :]) ** 2) * w).sum(axis=2)
    out = []
    for i in range(len(X)):
        order = [j for j in np.argsort(d2[i], kind="stable") if j != i]
        out.append(order[:C])
    return np.array(out)


def brute_law(
    memory: Exemplars, variant: str, j: int, x: np.ndarray, clip: bool = True
) -> np.ndarray:
    """Exemplar ``j``'s law at ``x`` under ``variant``, written out, clipped when ``clip``."""
    dx = x - memory.states[j]
    if variant == "A":
        u = memory.controls[j]
    elif variant == "C-TD":
        u = memory.controls[j] + memory.gains[j] @ dx
    elif variant == "C-TI":
        u = memory.controls[j] + memory.ti_gains[j] @ dx
    else:
        u = memory.ti_controls[j] + memory.ti_gains[j] @ dx
    return np.clip(u, memory.lower, memory.upper) if clip else np.asarray(u)


def brute_error(
    memory: Exemplars,
    variant: str,
    near: np.ndarray,
    r: int,
    i: int,
    j: int,
    clip: bool = True,
) -> float:
    """``e(i, j)``: the largest disagreement over ``x_i`` and the midpoints to ``r`` of its
    nearest (``near[i]``), those of other solutions first, as a share of the control range."""
    X, sids = memory.states, memory.solution_ids
    across = [k for k in near[i] if sids[k] != sids[i]] + [k for k in near[i] if sids[k] == sids[i]]
    probes = [X[i]] + [(X[i] + X[k]) / 2 for k in across[:r]]
    span = memory.upper - memory.lower
    return max(
        float(
            np.max(
                np.abs(
                    brute_law(memory, variant, j, p, clip) - brute_law(memory, variant, i, p, clip)
                )
                / span
            )
        )
        for p in probes
    )


def brute_nearest_kept(memory: Exemplars, kept: np.ndarray, i: int) -> int:
    """The nearest kept exemplar of ``i`` by the weighted distance (ties to the lower index),
    -1 when none is kept."""
    members = np.flatnonzero(kept)
    if members.size == 0:
        return -1
    d2 = (((memory.states[members] - memory.states[i]) ** 2) * memory.weights).sum(axis=1)
    return int(members[np.argmin(d2)])


def brute_condense(
    memory: Exemplars, variant: str, delta: float, seed: int, C: int, r: int, clip: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Hart's rule written as a plain loop: the kept mask and each left-out exemplar's
    nearest kept one."""
    near = brute_neighbours(memory, C)
    order = np.random.default_rng([seed, 6, 1]).permutation(N)
    kept = np.zeros(N, dtype=bool)
    added = True
    while added:
        added = False
        for i in order:
            if kept[i]:
                continue
            j = brute_nearest_kept(memory, kept, i)
            if j < 0 or brute_error(memory, variant, near, r, i, j, clip) > delta:
                kept[i], added = True, True
    by = np.array([-1 if kept[i] else brute_nearest_kept(memory, kept, i) for i in range(N)])
    return kept, by


@pytest.mark.parametrize(
    ("variant", "clip"), [("C-TI-FF", True), ("C-TD", True), ("A", True), ("C-TI-FF", False)]
)
def test_the_rule_matches_a_brute_force_recomputation(variant: str, clip: bool) -> None:
    memory = synthetic()
    deltas = [0.0, 0.01, 0.05, 0.2]
    results = redundant(memory, variant, deltas, seed=4, candidates=6, radius=3, clip=clip)
    arrays = Exemplars.of(memory)
    removed = []
    for delta, result in zip(deltas, results, strict=True):
        want_kept, want_by = brute_condense(arrays, variant, delta, 4, 6, 3, clip)
        np.testing.assert_array_equal(result.kept, want_kept)
        np.testing.assert_array_equal(result.by, want_by)
        kept, error = result.kept, result.error
        assert np.all(error[~kept] <= delta) and np.isnan(error[kept]).all()
        removed.append(int((~kept).sum()))
    assert 0 < removed[-1] < N, removed


def test_every_left_out_exemplar_is_predicted_by_its_nearest_kept_one() -> None:
    memory = synthetic(1)
    (result,) = redundant(memory, "C-TI-FF", [0.05], seed=0, candidates=8, radius=4)
    kept, by, error = result.kept, result.by, result.error
    arrays = Exemplars.of(memory)
    near = brute_neighbours(arrays, 8)
    assert (~kept).sum() > N // 4
    for i in np.flatnonzero(~kept).tolist():
        assert by[i] == brute_nearest_kept(arrays, kept, i)
        assert brute_error(arrays, "C-TI-FF", near, 4, i, int(by[i])) == pytest.approx(
            error[i], abs=1e-12
        )
        assert error[i] <= 0.05


def test_protected_exemplars_stay() -> None:
    memory = synthetic(2)
    protected = np.zeros(N, dtype=bool)
    protected[::3] = True
    (result,) = redundant(
        memory, "C-TI", [1.0], seed=0, candidates=6, radius=2, protected=protected
    )
    assert result.kept[protected].all() and not result.kept.all()


def test_the_rule_is_deterministic_given_the_seed_and_depends_on_it() -> None:
    memory = synthetic(3)
    a = redundant(memory, "C-TI-FF", [0.05], seed=1)[0].kept
    b = redundant(memory, "C-TI-FF", [0.05], seed=1)[0].kept
    c = redundant(memory, "C-TI-FF", [0.05], seed=2)[0].kept
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_coverage_scores_match_a_brute_force_recomputation() -> None:
    memory = synthetic(4)
    got = coverage_scores(memory, "C-TI-FF", candidates=6, radius=3)
    arrays = Exemplars.of(memory)
    near = brute_neighbours(arrays, 6)
    sids = arrays.solution_ids
    errors = np.empty(len(sids))
    for i in range(len(sids)):
        others = [j for j in near[i] if sids[j] != sids[i]]
        errors[i] = brute_error(arrays, "C-TI-FF", near, 3, i, int(others[0])) if others else np.inf
    for sid in np.unique(sids):
        assert got[int(sid)] == pytest.approx(np.mean(errors[sids == sid]), rel=1e-12)
    # any units (here: pieces of three steps) average the same errors, each over its exemplars,
    # with the stand-ins still of another solution
    pieces = sids.astype(np.int64) * 1000 + np.asarray(memory.steps, dtype=np.int64) // 3
    by_piece = coverage_scores(memory, "C-TI-FF", candidates=6, radius=3, units=pieces)
    assert set(by_piece) == set(np.unique(pieces).tolist())
    for piece, score in by_piece.items():
        assert score == pytest.approx(np.mean(errors[pieces == piece]), rel=1e-12)


def test_an_unknown_variant_is_refused() -> None:
    with pytest.raises(InvalidArgumentError, match="no law"):
        redundant(synthetic(), "B", [0.1], seed=0)
