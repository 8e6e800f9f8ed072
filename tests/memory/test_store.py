"""The exemplar memory and its controllers against NumPy references (brute-force k-NN)."""

from __future__ import annotations

import pickle
import threading
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

import mbilqr
from mbilqr.errors import (
    EmptyMemoryError,
    InvalidArgumentError,
    MbilqrError,
    NonFiniteError,
    ShapeError,
)

FloatArray = NDArray[np.float64]


def make_arrays(
    seed: int, n_sol: int = 20, steps: int = 30, n: int = 3, m: int = 2
) -> dict[str, Any]:
    """Trajectory-shaped exemplars: smooth random curves, with random TD and TI gains."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps)[None, :, None] * 0.1
    phase = rng.uniform(0, 2 * np.pi, (n_sol, 1, n))
    amp = rng.uniform(0.5, 2.0, (n_sol, 1, n))
    states = (amp * np.sin(t * (1 + phase) + phase)).reshape(-1, n)
    count = states.shape[0]
    return {
        "states": states,
        "controls": rng.normal(size=(count, m)),
        "gains": rng.normal(size=(count, m, n)),
        "ti_gains": rng.normal(size=(count, m, n)),
        "ti_controls": rng.normal(size=(count, m)),
        "solution_ids": np.repeat(np.arange(n_sol), steps),
        "steps": np.tile(np.arange(steps), n_sol),
        "lower": np.full(m, -1.5),
        "upper": np.full(m, 1.5),
        "weights": rng.uniform(0.5, 2.0, n),
    }


def brute_knn(arrays: dict[str, Any], x: FloatArray, k: int) -> tuple[NDArray[np.intp], FloatArray]:
    """The k nearest under d^2 = sum_j (s_j x_j - s_j y_j)^2, s = sqrt(w), ties by index."""
    s = np.sqrt(arrays["weights"])
    diff = x * s - arrays["states"] * s
    d2 = np.zeros(len(diff))
    for j in range(diff.shape[1]):
        d2 = d2 + diff[:, j] * diff[:, j]
    order = np.lexsort((np.arange(len(d2)), d2))[:k]
    return order, d2[order]


def reference_control(
    arrays: dict[str, Any],
    x: FloatArray,
    variant: str,
    k: int,
    bandwidth: float | None = None,
) -> FloatArray:
    """u = clip(sum c_j y_j / sum c_j) by the formulas of the paper, in NumPy."""
    idx, d2 = brute_knn(arrays, x, k)
    proposals = []
    for i in idx:
        y = arrays["ti_controls" if variant == "C-TI-FF" else "controls"][i].copy()
        if variant != "A":
            gain = arrays["gains" if variant == "C-TD" else "ti_gains"][i]
            y = y + gain @ (x - arrays["states"][i])
        proposals.append(y)
    c = np.ones(k) if bandwidth is None else np.exp(-(d2 - d2[0]) / (2 * bandwidth**2))
    u = (c[:, None] * np.array(proposals)).sum(axis=0) / c.sum()
    clipped: FloatArray = np.clip(u, arrays["lower"], arrays["upper"])
    return clipped


@pytest.fixture(scope="module")
def arrays() -> dict[str, Any]:
    return make_arrays(0)


@pytest.fixture(scope="module")
def memory(arrays: dict[str, Any]) -> mbilqr.Memory:
    return mbilqr.Memory.from_arrays(**arrays, meta={"system": "test", "dt": 0.02})


def queries(seed: int, count: int, n: int = 3) -> FloatArray:
    return np.random.default_rng(seed).uniform(-2.2, 2.2, (count, n))


@pytest.mark.parametrize("variant", ["A", "C-TD", "C-TI", "C-TI-FF"])
@pytest.mark.parametrize("k", [1, 3])
def test_variants_match_numpy(
    memory: mbilqr.Memory, arrays: dict[str, Any], variant: str, k: int
) -> None:
    ctrl = memory.controller(variant, k)
    X = queries(1, 200)
    for x in X:
        np.testing.assert_allclose(ctrl(x), reference_control(arrays, x, variant, k), atol=1e-12)
    np.testing.assert_array_equal(ctrl.batch(X), np.array([ctrl(x) for x in X]))


def test_gaussian_kernel_matches_numpy(memory: mbilqr.Memory, arrays: dict[str, Any]) -> None:
    ctrl = memory.controller("C-TD", 4, kernel="gaussian", bandwidth=0.3)
    for x in queries(2, 100):
        expected = reference_control(arrays, x, "C-TD", 4, bandwidth=0.3)
        np.testing.assert_allclose(ctrl(x), expected, atol=1e-12)


def test_clipping_binds(memory: mbilqr.Memory, arrays: dict[str, Any]) -> None:
    ctrl = memory.controller("C-TD")
    U = ctrl.batch(queries(3, 2000) * 3)
    assert np.all(U >= -1.5) and np.all(U <= 1.5)
    assert np.any(U == 1.5) and np.any(U == -1.5)


def test_nearest_matches_brute_force(memory: mbilqr.Memory, arrays: dict[str, Any]) -> None:
    X = np.vstack([queries(4, 100), arrays["states"][:50]])
    idx, dist = memory.nearest(X, k=5)
    assert idx.shape == dist.shape == (150, 5)
    for row, x in enumerate(X):
        ref_idx, ref_d2 = brute_knn(arrays, x, 5)
        np.testing.assert_array_equal(idx[row], ref_idx)
        np.testing.assert_array_equal(dist[row], np.sqrt(ref_d2))
    one_idx, _ = memory.nearest(list(X[0]), k=2)
    assert one_idx.shape == (2,)
    np.testing.assert_array_equal(one_idx, idx[0, :2])


def test_duplicates_tie_to_lowest_index() -> None:
    states = np.zeros((6, 2))
    memory = mbilqr.Memory.from_arrays(states, np.arange(6.0)[:, None], np.zeros((6, 1, 2)))
    idx, _ = memory.nearest([1.0, 1.0], k=4)
    np.testing.assert_array_equal(idx, [0, 1, 2, 3])
    assert memory.controller("A")([0.0, 0.0])[0] == 0.0


def test_single_use_matches_reference(arrays: dict[str, Any]) -> None:
    memory = mbilqr.Memory.from_arrays(**arrays)
    ctrl = memory.controller("A", single_use=True)
    spent = np.zeros(len(memory), dtype=bool)
    path = queries(5, 300)
    us = []
    for x in path:
        s = np.sqrt(arrays["weights"])
        diff = x * s - arrays["states"] * s
        d2 = sum(diff[:, j] * diff[:, j] for j in range(3))
        d2[spent] = np.inf
        i = int(np.lexsort((np.arange(len(d2)), d2))[0])
        spent[i] = True
        us.append(ctrl(x))
        np.testing.assert_array_equal(us[-1], np.clip(arrays["controls"][i], -1.5, 1.5))
    np.testing.assert_array_equal(ctrl.used, np.flatnonzero(spent))
    ctrl.reset()
    assert len(ctrl.used) == 0
    np.testing.assert_array_equal(ctrl.batch(path), np.array(us))


def test_views_are_read_only_and_zero_copy(memory: mbilqr.Memory, arrays: dict[str, Any]) -> None:
    assert len(memory) == 600 and memory.dim == 3 and memory.control_dim == 2
    for name in ("states", "controls", "gains", "ti_gains", "weights", "lower", "upper"):
        view = getattr(memory, name)
        np.testing.assert_array_equal(view, arrays[name])
        assert not view.flags.writeable and not view.flags.owndata
        with pytest.raises(ValueError):
            view.flat[0] = 1.0
    # The states live once, in the tree's leaf blocks: each access is a fresh copy of them.
    assert not np.shares_memory(memory.states, memory.states)
    np.testing.assert_array_equal(memory.solution_ids, arrays["solution_ids"])
    np.testing.assert_array_equal(memory.steps, arrays["steps"])
    assert memory.goal is None
    assert memory.meta == {"system": "test", "dt": 0.02}


def test_concat_and_select(memory: mbilqr.Memory) -> None:
    both = mbilqr.Memory.concat([memory, memory])
    assert len(both) == 2 * len(memory)
    np.testing.assert_array_equal(both.states[len(memory) :], memory.states)
    picked = both.select([5, 0])
    np.testing.assert_array_equal(picked.gains, memory.gains[[5, 0]])
    assert isinstance(picked, mbilqr.Memory)


def test_subclass_keeps_its_type(memory: mbilqr.Memory) -> None:
    class Grown(mbilqr.Memory):
        __slots__ = ()

    grown = Grown.from_bytes(memory.to_bytes())
    assert isinstance(grown.select([0]), Grown)
    assert isinstance(Grown.concat([grown, grown]), Grown)


def test_concurrent_batches_equal_serial(memory: mbilqr.Memory) -> None:
    ctrl = memory.controller("C-TI", 2)
    batches = [queries(10 + i, 20_000) for i in range(6)]
    serial = [ctrl.batch(X) for X in batches]
    results: list[FloatArray | None] = [None] * len(batches)

    def work(i: int) -> None:
        results[i] = ctrl.batch(batches[i])

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(batches))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for got, want in zip(results, serial, strict=True):
        np.testing.assert_array_equal(got, want)


def test_pickling(memory: mbilqr.Memory) -> None:
    back = pickle.loads(pickle.dumps(memory))
    assert type(back) is mbilqr.Memory
    np.testing.assert_array_equal(back.gains, memory.gains)
    assert back.meta == memory.meta
    ctrl = memory.controller("C-TD", 3, kernel="gaussian", bandwidth=0.5, single_use=True)
    X = queries(6, 10)
    ctrl(X[0])
    clone = pickle.loads(pickle.dumps(ctrl))
    assert (clone.variant, clone.k, clone.kernel, clone.bandwidth) == ("C-TD", 3, "gaussian", 0.5)
    np.testing.assert_array_equal(clone.used, ctrl.used)
    np.testing.assert_array_equal(clone.batch(X), ctrl.batch(X))


def test_bad_input_is_typed(memory: mbilqr.Memory, arrays: dict[str, Any]) -> None:
    ctrl = memory.controller()
    with pytest.raises(NonFiniteError):
        ctrl(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(NonFiniteError):
        ctrl.batch(np.array([[0.0, 0.0, np.inf]]))
    with pytest.raises(NonFiniteError):
        memory.nearest([np.inf, 0.0, 0.0])
    with pytest.raises(ShapeError):
        ctrl(np.zeros(4))
    with pytest.raises(ShapeError):
        ctrl([0.0, 1.0])
    with pytest.raises(ShapeError):
        ctrl.batch(np.zeros((5, 2)))
    with pytest.raises(ShapeError):
        memory.nearest(np.zeros((2, 4)))
    bad = dict(arrays)
    bad["controls"] = arrays["controls"][:-1]
    with pytest.raises(ShapeError):
        mbilqr.Memory.from_arrays(**bad)
    bad = dict(arrays)
    bad["states"] = arrays["states"].copy()
    bad["states"][3, 1] = np.nan
    with pytest.raises(NonFiniteError):
        mbilqr.Memory.from_arrays(**bad)
    with pytest.raises(InvalidArgumentError):
        mbilqr.Memory.from_arrays(**{**arrays, "lower": [2.0, 2.0]})
    with pytest.raises(InvalidArgumentError):
        memory.controller("B")
    with pytest.raises(InvalidArgumentError):
        memory.controller(k=0)
    with pytest.raises(InvalidArgumentError):
        memory.controller(kernel="gaussian")
    with pytest.raises(InvalidArgumentError):
        memory.nearest(np.zeros(3), k=len(memory) + 1)
    no_ti = mbilqr.Memory.from_arrays(arrays["states"], arrays["controls"], arrays["gains"])
    with pytest.raises(InvalidArgumentError):
        no_ti.controller("C-TI")


def test_replace_changes_only_what_it_names(memory: mbilqr.Memory) -> None:
    other = memory.replace(meta={"system": "other"}, controls=memory.controls * 2)
    assert other.meta == {"system": "other"} and memory.meta["system"] == "test"
    np.testing.assert_array_equal(other.controls, memory.controls * 2)
    for name in ["states", "gains", "ti_gains", "ti_controls", "solution_ids", "steps", "weights"]:
        np.testing.assert_array_equal(getattr(other, name), getattr(memory, name))
    with pytest.raises(InvalidArgumentError):
        memory.replace(colour="red")


def test_empty_memory_is_typed() -> None:
    empty = mbilqr.Memory.from_arrays(np.zeros((0, 3)), np.zeros((0, 1)), np.zeros((0, 1, 3)))
    assert len(empty) == 0
    with pytest.raises(EmptyMemoryError):
        empty.controller("C-TD")
    with pytest.raises(EmptyMemoryError):
        empty.nearest(np.zeros(3))
    single = mbilqr.Memory.from_arrays(np.zeros((1, 3)), np.zeros((1, 1)), np.zeros((1, 1, 3)))
    ctrl = single.controller("A", single_use=True)
    ctrl(np.zeros(3))
    ctrl(np.zeros(3))  # the spent memory starts a new pass instead of failing mid-run
    np.testing.assert_array_equal(ctrl.used, [0])
    assert issubclass(EmptyMemoryError, MbilqrError)
