"""The exact box-QP law of the memory's controllers for m >= 2, against an exhaustive
active-set enumeration of the box QP written here with NumPy."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import mbilqr
from mbilqr.errors import InvalidArgumentError, ShapeError

LOWER, UPPER = -0.5, 0.5


def enumerated(H: np.ndarray, ustar: np.ndarray) -> np.ndarray:
    """``argmin_{LOWER <= u <= UPPER} (u - u*)' H (u - u*) / 2`` over every active set: each
    control free, at its lower or at its upper bound, the free ones from the KKT system."""
    m = len(ustar)
    best, best_value = ustar, np.inf
    for states in itertools.product((0, 1, 2), repeat=m):
        u = np.array([(0.0, LOWER, UPPER)[s] for s in states])
        free = np.array([s == 0 for s in states])
        fixed = ~free
        if free.any():
            rhs = -H[np.ix_(free, fixed)] @ (u[fixed] - ustar[fixed])
            u[free] = ustar[free] + np.linalg.solve(H[np.ix_(free, free)], rhs)
        if np.all(u >= LOWER - 1e-12) and np.all(u <= UPPER + 1e-12):
            d = u - ustar
            value = d @ H @ d / 2
            if value < best_value:
                best, best_value = u, value
    return best


def spd(rng: np.random.Generator, count: int, m: int) -> np.ndarray:
    """``count`` random symmetric positive definite m x m matrices."""
    L = rng.uniform(-1, 1, size=(count, m, m))
    return L @ L.transpose(0, 2, 1) + 0.05 * np.eye(m)


def memory(m: int, count: int = 40, seed: int = 0, hessians: bool = True) -> mbilqr.Memory:
    """A memory of ``count`` random exemplars, n = 2, bounds [-0.5, 0.5] per control, with the
    TI pass's control Hessians when ``hessians``."""
    rng = np.random.default_rng(seed)
    arrays = (
        rng.uniform(-2, 2, size=(count, 2)),
        rng.uniform(-0.5, 0.5, size=(count, m)),
        rng.uniform(-2, 2, size=(count, m, 2)),
    )
    ti = {
        "ti_gains": rng.uniform(-2, 2, size=(count, m, 2)),
        "ti_controls": rng.uniform(-1, 1, size=(count, m)),
    }
    extra = {"ti_quu": spd(rng, count, m)} if hessians else {}
    bounds = {"lower": [LOWER] * m, "upper": [UPPER] * m}
    return mbilqr.Memory.from_arrays(*arrays, **ti, **extra, **bounds)


def model(mem: mbilqr.Memory, variant: str, i: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The proposal ``y_i`` of exemplar ``i`` at ``x`` under C-TI or C-TI-FF, and the TI pass's
    Hessian."""
    u = mem.controls if variant == "C-TI" else mem.ti_controls
    K, Q = mem.ti_gains, mem.ti_quu
    assert u is not None and K is not None and Q is not None
    return u[i] + K[i] @ (x - mem.states[i]), Q[i]


@pytest.mark.parametrize("m", [2, 3])
@pytest.mark.parametrize("variant", ["C-TI", "C-TI-FF"])
@pytest.mark.parametrize("k", [1, 3])
def test_exact_law_is_the_box_qp_of_the_averaged_model(m: int, variant: str, k: int) -> None:
    mem = memory(m, seed=m)
    ctrl = mem.controller(variant, k)
    assert ctrl.exact
    X = np.random.default_rng(100 + m).uniform(-2, 2, size=(150, 2))
    U = ctrl.batch(X)
    differs = 0
    for x, u in zip(X, U, strict=True):
        d2 = ((mem.states - x) ** 2).sum(axis=1)
        near = np.argsort(d2, kind="stable")[:k]
        models = [model(mem, variant, int(i), x) for i in near]
        ystar = np.mean([y for y, _ in models], axis=0)
        H = np.mean([q for _, q in models], axis=0)
        want = enumerated(H, ystar)
        np.testing.assert_allclose(u, want, atol=1e-8)
        assert np.all((u >= LOWER) & (u <= UPPER)), "bounds respected exactly"
        assert np.all(u[np.abs(want) == UPPER] == want[np.abs(want) == UPPER])
        np.testing.assert_array_equal(ctrl(x), u)
        differs += not np.allclose(u, np.clip(ystar, LOWER, UPPER), atol=1e-6)
    assert differs > 5, "the exact law must differ from the clip somewhere"


def test_one_control_keeps_the_clip_bit_for_bit() -> None:
    with_q, without = memory(1, seed=4), memory(1, seed=4, hessians=False)
    X = np.random.default_rng(7).uniform(-2, 2, size=(300, 2))
    for variant in ("C-TD", "C-TI", "C-TI-FF"):
        a, b = with_q.controller(variant, 2), without.controller(variant, 2)
        assert not a.exact and not b.exact
        np.testing.assert_array_equal(a.batch(X), b.batch(X))


def test_memory_without_hessians_clips() -> None:
    mem = memory(2, seed=5, hessians=False)
    ctrl = mem.controller("C-TI")
    assert not ctrl.exact and not mem.controller("A").exact
    assert not memory(2, seed=5).controller("C-TD").exact, "C-TD's gains are the clamped law"
    X = np.random.default_rng(8).uniform(-2, 2, size=(100, 2))
    near = mem.nearest(X)[0][:, 0]
    assert mem.ti_gains is not None
    proposals = mem.controls[near] + np.einsum(
        "bij,bj->bi", mem.ti_gains[near], X - mem.states[near]
    )
    np.testing.assert_array_equal(ctrl.batch(X), np.clip(proposals, LOWER, UPPER))


def test_bad_hessians_are_typed() -> None:
    good = memory(2, count=3)
    assert good.ti_quu is not None
    indefinite = np.array(good.ti_quu)
    indefinite[1] = [[1.0, 0.0], [0.0, -1.0]]
    with pytest.raises(InvalidArgumentError, match="ti_quu of exemplar 1"):
        good.replace(ti_quu=indefinite)
    asymmetric = np.array(good.ti_quu)
    asymmetric[0, 0, 1] += 0.5
    with pytest.raises(InvalidArgumentError, match="symmetric"):
        good.replace(ti_quu=asymmetric)
    with pytest.raises(ShapeError):
        good.replace(ti_quu=np.zeros((3, 2, 3)))
    with pytest.raises(InvalidArgumentError, match="ti_gains"):
        good.replace(ti_gains=None, ti_controls=None)
