"""Every array argument of every entry point of ``mbilqr._core``, in every layout NumPy can
make, gives the answer of the canonical C-order float64 array of the same values.

The canonical input of a layout is ``np.ascontiguousarray(a, dtype=np.float64)`` (so float32
and integer inputs are compared with the float64 of their own values); the result must be
bit-identical, or the same exception class.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from mbilqr import _core

Layout = Callable[[np.ndarray], Any]


def _reversed(a: np.ndarray) -> np.ndarray:
    """A view with negative strides on every axis holding the values of ``a``."""
    flip = (slice(None, None, -1),) * a.ndim
    return np.ascontiguousarray(a[flip])[flip]


def _strided(a: np.ndarray) -> np.ndarray:
    """A non-contiguous view (every other element of a larger buffer) of the values of ``a``."""
    big = np.zeros((*a.shape[:-1], 2 * a.shape[-1]) if a.ndim else (2,), dtype=a.dtype)
    view = big[..., ::2]
    view[...] = a
    return view


def _readonly(a: np.ndarray) -> np.ndarray:
    out = a.copy()
    out.flags.writeable = False
    return out


LAYOUTS: dict[str, Layout] = {
    "fortran": np.asfortranarray,
    "transposed-view": lambda a: np.ascontiguousarray(a.T).T,
    "strided": _strided,
    "negative-strides": _reversed,
    "big-endian": lambda a: a.astype(">f8"),
    "readonly": _readonly,
    "float32": lambda a: a.astype(np.float32),
    "int64": lambda a: np.round(a * 4).astype(np.int64),
    "int32-fortran": lambda a: np.asfortranarray(np.round(a * 4).astype(np.int32)),
    "list": lambda a: a.tolist(),
    "unaligned": lambda a: _unaligned(a),
}


def _unaligned(a: np.ndarray) -> np.ndarray:
    """A float64 array whose data pointer is not 8-byte aligned."""
    raw = np.zeros(a.size * 8 + 1, dtype=np.uint8)[1:]
    out = raw.view(np.float64).reshape(a.shape)
    out[...] = a
    return out


def canonical(x: Any) -> Any:
    """The C-order float64 array of the values of ``x`` (other objects as they are)."""
    if isinstance(x, np.ndarray) or isinstance(x, list):
        return np.ascontiguousarray(x, dtype=np.float64)
    return x


def outcome(fn: Callable[..., Any], args: dict[str, Any]) -> tuple[str, Any]:
    """("ok", flattened result) or ("err", exception class)."""
    try:
        return "ok", flatten(fn(**args))
    except Exception as e:  # the class is compared
        return "err", type(e)


def flatten(result: Any) -> list[Any]:
    """The arrays and numbers of a result, in order, as comparable values."""
    if isinstance(result, tuple | list):
        return [v for r in result for v in flatten(r)]
    if isinstance(result, _core.Memory):
        parts = (
            result.states,
            result.controls,
            result.gains,
            result.ti_gains,
            result.ti_controls,
            result.lower,
            result.upper,
            result.weights,
            result.goal,
        )
        return [v for p in parts for v in flatten(p)]
    if isinstance(result, _core.Solution):
        return flatten((result.X, result.U, result.K, result.K_ti, result.cost))
    if result is None or isinstance(result, bool | float | int):
        return [result]
    return [np.asarray(result).tobytes(), np.asarray(result).shape]


RNG = np.random.default_rng(20261212)


def _spd(d: int) -> np.ndarray:
    lmat = RNG.normal(size=(d, d))
    return lmat @ lmat.T + 0.5 * np.eye(d)


def _memory_arrays() -> dict[str, np.ndarray]:
    n, m, rows = 3, 2, 40
    return {
        "states": RNG.normal(size=(rows, n)),
        "controls": RNG.normal(size=(rows, m)),
        "gains": RNG.normal(size=(rows, m, n)),
        "ti_gains": RNG.normal(size=(rows, m, n)),
        "ti_controls": RNG.normal(size=(rows, m)),
        "lower": np.array([-1.5, -0.5]),
        "upper": np.array([1.0, 2.0]),
        "weights": np.array([1.0, 2.0, 0.5]),
        "goal": np.array([0.1, -0.2, 0.3]),
    }


MEMORY_ARRAYS = _memory_arrays()
MEMORY = _core.Memory.from_arrays(**MEMORY_ARRAYS)
STATES = RNG.normal(size=(600, 3))


def _from_arrays(**a: Any) -> _core.Memory:
    return _core.Memory.from_arrays(**a)


def _ilqr(x0: Any, U0: Any, **problem: Any) -> _core.Solution:
    ilqr = _core.ILQR(_core.AnalyticPendulum(), **problem, max_iter=5)
    return ilqr.solve(x0, U0)


def _controller(variant: str, k: int) -> Callable[..., Any]:
    def run(x: Any, X: Any) -> tuple[Any, Any]:
        ctrl = _core.Controller(MEMORY, variant, k=k)
        return ctrl(x), ctrl.batch(X)

    return run


def _single_use(used: Any) -> Any:
    return _core.Controller(MEMORY, "A", single_use=True, used=used).used


ENTRY_POINTS: dict[str, tuple[Callable[..., Any], dict[str, Any]]] = {
    "solve_dare": (
        _core.solve_dare,
        {
            "a": RNG.normal(size=(4, 4)) * 0.6,
            "b": RNG.normal(size=(4, 2)),
            "q": _spd(4),
            "r": _spd(2),
        },
    ),
    "box_qp": (
        _core.box_qp,
        {
            "H": _spd(3),
            "g": RNG.normal(size=3) * 3,
            "lower": np.array([-1.0, -0.5, -2.0]),
            "upper": np.array([1.0, 0.25, 0.5]),
            "x0": np.array([0.5, 0.0, -1.0]),
        },
    ),
    "backward_pass": (
        _core.backward_pass,
        {
            "A": RNG.normal(size=(3, 3, 3)) / 2,
            "B": RNG.normal(size=(3, 3, 2)),
            "lx": RNG.normal(size=(3, 3)),
            "lu": RNG.normal(size=(3, 2)),
            "lxx": np.stack([_spd(3) for _ in range(3)]),
            "luu": np.stack([_spd(2) for _ in range(3)]),
            "lux": RNG.normal(size=(3, 2, 3)) * 0.1,
            "Vx": RNG.normal(size=3),
            "Vxx": _spd(3),
            "U": RNG.normal(size=(3, 2)) * 0.1,
            "lower": np.array([-0.3, -1.0]),
            "upper": np.array([0.3, 1.0]),
        },
    ),
    "ilqr": (
        _ilqr,
        {
            "x0": np.array([0.0, -1.0, 0.5]),
            "U0": RNG.normal(size=(12, 1)) * 0.1,
            "Q": np.diag([1.0, 2.0, 0.1]) + 0.05,
            "R": np.array([[0.5]]),
            "Qf": np.diag([10.0, 10.0, 1.0]) + 0.5,
            "goal": np.array([0.0, 1.0, 0.0]),
            "lower": np.array([-0.3]),
            "upper": np.array([0.4]),
            "u_goal": np.array([0.1]),
            "alphas": np.array([1.0, 0.5, 0.25]),
        },
    ),
    "pendulum_rollout": (
        _core.AnalyticPendulum().rollout,
        {"x0": np.array([0.1, 0.9, -0.2]), "u": RNG.normal(size=(7, 1))},
    ),
    "pendulum_linearize": (
        _core.AnalyticPendulum().linearize,
        {"x": RNG.normal(size=(6, 3)), "u": RNG.normal(size=(5, 1))},
    ),
    "from_arrays": (_from_arrays, dict(MEMORY_ARRAYS)),
    "nearest_batch": (MEMORY.nearest, {"X": STATES[:50], "k": 3}),
    "nearest_one": (MEMORY.nearest, {"X": STATES[0], "k": 2}),
    "select": (MEMORY.select, {"indices": np.array([3, 1, 1, 39, 0])}),
    "used": (_single_use, {"used": np.array([5, 2, 7])}),
    **{
        f"controller_{v}_k{k}": (_controller(v, k), {"x": STATES[1], "X": STATES})
        for v in _core.VARIANTS
        for k in (1, 3)
    },
}

INTEGER_ARGS = {"indices", "used"}


def _apply(layout: Layout, args: dict[str, Any], only: str | None = None) -> dict[str, Any]:
    out = {}
    for name, value in args.items():
        is_array = isinstance(value, np.ndarray) and value.ndim > 0
        out[name] = layout(value) if is_array and only in (None, name) else value
    return out


INTEGER_LAYOUTS: dict[str, Layout] = {
    "float32": lambda a: a.astype(np.int32),
    "int64": lambda a: a.astype(np.uint64),
    "int32-fortran": lambda a: np.asfortranarray(a.astype(np.int32)),
    "unaligned": lambda a: a.astype(np.uint16),
    "big-endian": lambda a: a.astype(">i8"),
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("entry", sorted(ENTRY_POINTS))
def test_every_layout_gives_the_c_order_answer(entry: str, layout: str) -> None:
    fn, args = ENTRY_POINTS[entry]
    is_index = bool(set(args) & INTEGER_ARGS)
    layout_fn = INTEGER_LAYOUTS.get(layout, LAYOUTS[layout]) if is_index else LAYOUTS[layout]
    given = _apply(layout_fn, args)
    reference = args if is_index else {k: canonical(v) for k, v in given.items()}
    want, got = outcome(fn, reference), outcome(fn, given)
    assert got == want, f"{entry} with {layout} arrays"
    if is_index or layout not in {"int64", "int32-fortran"}:
        assert want[0] == "ok", f"{entry}: the reference itself failed: {want[1]}"


@pytest.mark.parametrize("entry", sorted(ENTRY_POINTS))
def test_each_argument_alone_in_fortran_order(entry: str) -> None:
    """One Fortran (or reversed) argument among C-order ones is read by value too."""
    fn, args = ENTRY_POINTS[entry]
    want = outcome(fn, args)
    assert want[0] == "ok"
    for name, value in args.items():
        if isinstance(value, np.ndarray) and value.ndim > 0:
            for layout in (LAYOUTS["fortran"], _reversed):
                assert outcome(fn, _apply(layout, args, only=name)) == want, (entry, name)


def test_fortran_input_is_not_read_in_memory_order() -> None:
    """The original bug: a Fortran array arrived transposed (memory order)."""
    states = np.asfortranarray(MEMORY_ARRAYS["states"])
    memory = _core.Memory.from_arrays(states, MEMORY_ARRAYS["controls"], MEMORY_ARRAYS["gains"])
    np.testing.assert_array_equal(memory.states, MEMORY_ARRAYS["states"])
    a = np.asfortranarray(ENTRY_POINTS["solve_dare"][1]["a"])
    p_f, _ = _core.solve_dare(a, *list(ENTRY_POINTS["solve_dare"][1].values())[1:])
    p_c, _ = _core.solve_dare(*ENTRY_POINTS["solve_dare"][1].values())
    np.testing.assert_array_equal(p_f, p_c)
