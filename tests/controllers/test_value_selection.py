"""The value-based choice among the k nearest exemplars against a NumPy recomputation: the
brute-force k nearest under the weighted metric, then the argmin of the predicted cost-to-go
``c_i(x) = V_i + V_x,i'dx + dx'V_xx,i dx / 2`` (ties to the lower index), then that one
exemplar's law."""

from __future__ import annotations

import pickle

import numpy as np
import numpy.typing as npt
import pytest

import mbilqr
from mbilqr import errors

FloatArray = npt.NDArray[np.float64]
N, NX, NU = 300, 3, 2
WEIGHTS = np.array([1.0, 0.3, 2.0])
LOWER, UPPER = np.array([-0.8, -1.0]), np.array([0.8, 1.0])


def arrays(seed: int, count: int = N) -> dict[str, FloatArray]:
    rng = np.random.default_rng(seed)
    root = rng.normal(size=(count, NX, NX))
    return {
        "states": rng.uniform(-2, 2, size=(count, NX)),
        "controls": rng.uniform(-1, 1, size=(count, NU)),
        "gains": rng.normal(size=(count, NU, NX)),
        "ti_gains": rng.normal(size=(count, NU, NX)),
        "ti_controls": rng.uniform(-1.2, 1.2, size=(count, NU)),
        "values": rng.uniform(0, 5, size=count),
        "value_gradients": rng.normal(size=(count, NX)),
        "value_hessians": root @ np.transpose(root, (0, 2, 1)),
    }


def memory(seed: int, count: int = N) -> mbilqr.Memory:
    return mbilqr.Memory.from_arrays(
        **arrays(seed, count), lower=LOWER, upper=UPPER, weights=WEIGHTS
    )


def predicted(m: mbilqr.Memory, i: FloatArray, x: FloatArray) -> FloatArray:
    """``c_i(x)`` for the exemplars ``i``."""
    assert m.values is not None and m.value_gradients is not None
    assert m.value_hessians is not None
    dx = x - m.states[i]
    quad = np.einsum("ki,kij,kj->k", dx, m.value_hessians[i], dx)
    return m.values[i] + np.einsum("ki,ki->k", m.value_gradients[i], dx) + quad / 2


def chosen(m: mbilqr.Memory, x: FloatArray, k: int, unused: FloatArray | None = None) -> int:
    """The oracle's exemplar: brute-force k nearest (ties to the lower index), argmin c_i."""
    pool = np.arange(len(m)) if unused is None else np.flatnonzero(unused)
    d2 = ((m.states[pool] - x) ** 2 * WEIGHTS).sum(axis=1)
    near = pool[np.lexsort((pool, d2))[:k]]
    c = predicted(m, near, x)
    return int(near[np.lexsort((near, c))[0]])


def law(m: mbilqr.Memory, variant: str, i: int, x: FloatArray) -> FloatArray:
    """Exemplar i's law of ``variant`` at x, clipped."""
    dx = x - m.states[i]
    assert m.ti_gains is not None and m.ti_controls is not None
    u = {
        "A": m.controls[i],
        "C-TD": m.controls[i] + m.gains[i] @ dx,
        "C-TI": m.controls[i] + m.ti_gains[i] @ dx,
        "C-TI-FF": m.ti_controls[i] + m.ti_gains[i] @ dx,
    }[variant]
    return np.clip(u, LOWER, UPPER)


@pytest.mark.parametrize("variant", ["A", "C-TD", "C-TI", "C-TI-FF"])
@pytest.mark.parametrize("k", [1, 4, 8, 16])
def test_value_choice_matches_the_numpy_recomputation(variant: str, k: int) -> None:
    m = memory(k)
    ctrl = m.controller(variant, k, selection="value")
    X = np.random.default_rng(100 + k).uniform(-2.5, 2.5, size=(400, NX))
    expected = np.array([law(m, variant, chosen(m, x, k), x) for x in X])
    got = np.array([ctrl(x) for x in X])
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(ctrl.batch(X), got)
    assert ctrl.selection == "value" and ctrl.k == k


def test_value_choice_differs_from_the_nearest_and_k1_is_the_nearest() -> None:
    m = memory(7)
    X = np.random.default_rng(8).uniform(-2, 2, size=(500, NX))
    nearest = m.controller("A").batch(X)
    np.testing.assert_array_equal(m.controller("A", 1, selection="value").batch(X), nearest)
    assert not np.array_equal(m.controller("A", 8, selection="value").batch(X), nearest)


def test_ties_go_to_the_lower_index() -> None:
    states = np.array([[0.0], [1.0], [-1.0]])
    m = mbilqr.Memory.from_arrays(
        states,
        np.array([[0.1], [0.2], [0.3]]),
        np.zeros((3, 1, 1)),
        values=np.array([1.0, 0.5, 0.5]),
        value_gradients=np.zeros((3, 1)),
        value_hessians=np.zeros((3, 1, 1)),
    )
    # From x = 0 exemplars 1 and 2 are at the same distance and predict the same cost 0.5.
    assert m.controller("A", 3, selection="value")([0.0])[0] == 0.2


def test_single_use_chooses_among_the_k_nearest_unused_and_marks_the_chosen() -> None:
    m = memory(11, count=30)
    ctrl = m.controller("C-TD", 4, selection="value", single_use=True)
    rng = np.random.default_rng(12)
    unused = np.ones(len(m), dtype=bool)
    for _ in range(45):
        if not unused.any():
            unused[:] = True
        x = rng.uniform(-2, 2, size=NX)
        i = chosen(m, x, 4, unused)
        np.testing.assert_allclose(ctrl(x), law(m, "C-TD", i, x), rtol=1e-12, atol=1e-12)
        unused[i] = False
        np.testing.assert_array_equal(ctrl.used, np.flatnonzero(~unused))
    back = pickle.loads(pickle.dumps(ctrl))
    assert (back.selection, back.k, back.single_use) == ("value", 4, True)
    np.testing.assert_array_equal(back.used, ctrl.used)


def test_bad_selections_and_value_terms_are_typed_errors() -> None:
    fields = arrays(0, 5)
    for name in ("values", "value_gradients", "value_hessians"):
        bare = {key: v for key, v in fields.items() if key != name}
        with pytest.raises(errors.InvalidArgumentError):
            mbilqr.Memory.from_arrays(**bare)
        wrong = {**fields, name: fields[name][:-1]}
        with pytest.raises(errors.ShapeError):
            mbilqr.Memory.from_arrays(**wrong)
        poisoned = {**fields, name: fields[name].copy()}
        poisoned[name].flat[3] = np.nan
        with pytest.raises(errors.NonFiniteError):
            mbilqr.Memory.from_arrays(**poisoned)
    plain = {key: v for key, v in fields.items() if not key.startswith("value")}
    without = mbilqr.Memory.from_arrays(**plain)
    assert without.values is None and without.value_hessians is None
    with pytest.raises(errors.InvalidArgumentError, match="value terms"):
        without.controller("C-TI", 2, selection="value")
    full = mbilqr.Memory.from_arrays(**fields)
    with pytest.raises(errors.InvalidArgumentError):
        full.controller("C-TI", 2, selection="best")
    with pytest.raises(errors.InvalidArgumentError):
        full.controller("C-TI", 2, kernel="gaussian", bandwidth=1.0, selection="value")
    assert full.controller().selection == "nearest" == mbilqr.controllers.SELECTIONS[0]


def test_memory_operations_keep_the_value_terms() -> None:
    m = memory(3, count=20)
    for other in (
        mbilqr.Memory.from_bytes(m.to_bytes()),
        mbilqr.Memory.concat([m.select(np.arange(10)), m.select(np.arange(10, 20))]),
        m.replace(meta={"x": 1}),
    ):
        for name in ("values", "value_gradients", "value_hessians"):
            np.testing.assert_array_equal(getattr(other, name), getattr(m, name))
    bare = m.replace(values=None, value_gradients=None, value_hessians=None)
    with pytest.raises(errors.InvalidArgumentError):
        mbilqr.Memory.concat([m, bare])
