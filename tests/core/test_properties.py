"""Property test of the input layer: every public function and method of ``mbilqr._core``
fed random shapes, dtypes, layouts, NaN/Inf, empty and huge values.

For every draw the call must either raise a typed ``mbilqr.MbilqrError`` (or ``TypeError``,
the documented builtin for a wrong type), or return exactly what the canonical C-order
float64 input returns; a returned control is always finite; nothing crashes. Deterministic
(``derandomize=True``) so that CI sees the same draws.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mbilqr import _core, errors
from tests.core.test_layouts import LAYOUTS, flatten

SETTINGS = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

ALLOWED = (errors.MbilqrError, TypeError)

SPECIAL = [np.nan, np.inf, -np.inf, 1e308, -1e308, 1e160, 5e-324, 0.0]


@st.composite
def mutated(draw: st.DrawFn, a: np.ndarray) -> Any:
    """``a`` as it is, in another layout or dtype, with special values, reshaped or empty."""
    kind = draw(st.sampled_from(["same", "layout", "special", "scale", "shape", "empty", "dtype"]))
    if kind == "layout":
        return LAYOUTS[draw(st.sampled_from(sorted(LAYOUTS)))](a)
    if kind == "special" and a.size:
        out = a.copy()
        out.flat[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from(SPECIAL))
        return out
    if kind == "scale":
        return a * draw(st.sampled_from([1e-300, 1e150, 1e300, -1.0, 0.0]))
    if kind == "shape":
        return a.reshape(-1) if a.ndim > 1 else a.reshape(1, -1)
    if kind == "empty":
        return np.zeros((0, *a.shape[1:]))
    if kind == "dtype":
        return a.astype(draw(st.sampled_from([np.float32, np.int16, np.complex128, bool, object])))
    return a


def canonical(x: Any) -> Any:
    """The C-order float64 version of a real numeric array; anything else as it is."""
    if isinstance(x, np.ndarray) and x.dtype.kind in "fiu":
        return np.ascontiguousarray(x, dtype=np.float64)
    return x


def outcome(fn: Callable[..., Any], args: dict[str, Any]) -> tuple[str, Any]:
    """("ok", comparable result) or ("err", exception class), allowed classes only."""
    try:
        result = fn(**args)
    except ALLOWED as e:
        return "err", type(e)
    return "ok", result


def check(fn: Callable[..., Any], given_args: dict[str, Any], controls: bool = False) -> None:
    """The drawn call against its canonical one (see the module docs): the same result
    bit for bit, or the same exception class (the canonical call differs only by layout and
    dtype, or is the very same call for a non-real array)."""
    got = outcome(fn, given_args)
    want = outcome(fn, {k: canonical(v) for k, v in given_args.items()})
    assert got[0] == want[0], (got, want)
    if got[0] == "err":
        assert got[1] is want[1]
        return
    assert flatten(got[1]) == flatten(want[1])
    if controls:
        assert all(np.isfinite(u).all() for u in got[1]), "a non-finite control"


def draw_args(data: st.DataObject, base: dict[str, Any]) -> dict[str, Any]:
    """One mutated argument (or none) of ``base``."""
    names = [k for k, v in base.items() if isinstance(v, np.ndarray)]
    target = data.draw(st.sampled_from([None, *names]))
    return {k: data.draw(mutated(v)) if k == target else v for k, v in base.items()}


def rng_of(data: st.DataObject) -> np.random.Generator:
    return np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))


def spd(rng: np.random.Generator, d: int) -> np.ndarray:
    lmat = rng.normal(size=(d, d))
    return lmat @ lmat.T + 0.5 * np.eye(d)


@SETTINGS
@given(st.data(), st.integers(1, 5), st.integers(1, 3))
def test_solve_dare(data: st.DataObject, n: int, m: int) -> None:
    rng = rng_of(data)
    base = {
        "a": rng.normal(size=(n, n)),
        "b": rng.normal(size=(n, m)),
        "q": spd(rng, n),
        "r": spd(rng, m),
    }
    check(_core.solve_dare, draw_args(data, base))


@SETTINGS
@given(st.data(), st.integers(1, 5))
def test_box_qp(data: st.DataObject, m: int) -> None:
    rng = rng_of(data)
    base = {
        "H": spd(rng, m),
        "g": rng.normal(size=m) * 5,
        "lower": -rng.uniform(0, 2, m),
        "upper": rng.uniform(0, 2, m),
        "x0": rng.normal(size=m),
    }
    check(_core.box_qp, draw_args(data, base))


@SETTINGS
@given(st.data(), st.integers(1, 4), st.integers(1, 3), st.integers(1, 2))
def test_backward_pass(data: st.DataObject, h: int, n: int, m: int) -> None:
    rng = rng_of(data)
    base = {
        "A": rng.normal(size=(h, n, n)) / 2,
        "B": rng.normal(size=(h, n, m)),
        "lx": rng.normal(size=(h, n)),
        "lu": rng.normal(size=(h, m)),
        "lxx": np.stack([spd(rng, n) for _ in range(h)]),
        "luu": np.stack([spd(rng, m) for _ in range(h)]),
        "lux": np.zeros((h, m, n)),
        "Vx": rng.normal(size=n),
        "Vxx": spd(rng, n),
        "U": rng.normal(size=(h, m)) * 0.1,
        "lower": -np.ones(m),
        "upper": np.ones(m),
    }
    check(_core.backward_pass, draw_args(data, base))


def _ilqr_solve(x0: Any, U0: Any, Q: Any, R: Any, Qf: Any, goal: Any, lower: Any) -> Any:
    problem = _core.ILQR(_core.AnalyticPendulum(), Q, R, Qf, goal, lower=lower, max_iter=3)
    return problem.solve(x0, U0)


@SETTINGS
@given(st.data(), st.integers(1, 8))
def test_ilqr_solve(data: st.DataObject, horizon: int) -> None:
    rng = rng_of(data)
    theta = rng.uniform(-3, 3)
    base = {
        "x0": np.array([np.sin(theta), np.cos(theta), rng.normal()]),
        "U0": rng.normal(size=(horizon, 1)) * 0.1,
        "Q": np.diag(rng.uniform(0.1, 2, 3)),
        "R": np.array([[rng.uniform(0.1, 1)]]),
        "Qf": np.diag(rng.uniform(1, 10, 3)),
        "goal": np.array([0.0, 1.0, 0.0]),
        "lower": np.array([-0.3]),
    }
    check(_ilqr_solve, draw_args(data, base))


def memory_arrays(rng: np.random.Generator, rows: int, n: int, m: int) -> dict[str, Any]:
    return {
        "states": rng.normal(size=(rows, n)),
        "controls": rng.normal(size=(rows, m)),
        "gains": rng.normal(size=(rows, m, n)),
        "ti_gains": rng.normal(size=(rows, m, n)),
        "ti_controls": rng.normal(size=(rows, m)),
        "lower": -np.ones(m),
        "upper": np.ones(m),
        "weights": rng.uniform(0, 3, n),
        "goal": rng.normal(size=n),
    }


def _from_arrays(**a: Any) -> _core.Memory:
    return _core.Memory.from_arrays(**a)


@SETTINGS
@given(st.data(), st.integers(1, 30), st.integers(1, 4), st.integers(1, 2))
def test_from_arrays(data: st.DataObject, rows: int, n: int, m: int) -> None:
    base = memory_arrays(rng_of(data), rows, n, m)
    check(_from_arrays, draw_args(data, base))


@SETTINGS
@given(st.data(), st.integers(1, 30), st.integers(1, 9), st.integers(-1, 35), st.booleans())
def test_nearest(data: st.DataObject, rows: int, n: int, k: int, batch: bool) -> None:
    rng = rng_of(data)
    memory = _core.Memory.from_arrays(**memory_arrays(rng, rows, n, 1))
    X = rng.normal(size=(data.draw(st.integers(0, 600)), n) if batch else n)
    check(memory.nearest, {"X": data.draw(mutated(X)), "k": k})


@SETTINGS
@given(st.data(), st.integers(1, 20))
def test_select(data: st.DataObject, rows: int) -> None:
    rng = rng_of(data)
    memory = _core.Memory.from_arrays(**memory_arrays(rng, rows, 2, 1))
    indices = rng.integers(0, rows, size=data.draw(st.integers(0, 25)))
    kind = data.draw(st.sampled_from(["ints", "reversed", "int32", "fortran", "out of range"]))
    given_indices = {
        "ints": indices,
        "reversed": np.ascontiguousarray(indices[::-1])[::-1],
        "int32": indices.astype(np.int32),
        "fortran": np.asfortranarray(indices),
        "out of range": np.append(indices, data.draw(st.sampled_from([-1, rows, 2**40]))),
    }[kind]
    got = outcome(memory.select, {"indices": given_indices})
    want = outcome(memory.select, {"indices": np.array(given_indices, dtype=np.int64)})
    assert (got[0], flatten(got[1]) if got[0] == "ok" else got[1]) == (
        want[0],
        flatten(want[1]) if want[0] == "ok" else want[1],
    )


def _control(
    memory: _core.Memory,
    variant: str,
    k: int,
    kernel: str | None,
    bandwidth: float | None,
    x: Any,
    X: Any,
) -> Any:
    ctrl = _core.Controller(memory, variant, k=k, kernel=kernel, bandwidth=bandwidth)
    return ctrl(x), ctrl.batch(X)


@SETTINGS
@given(
    st.data(),
    st.integers(1, 40),
    st.integers(1, 9),
    st.integers(1, 2),
    st.sampled_from(_core.VARIANTS),
    st.integers(1, 4),
    st.sampled_from([(None, None), ("gaussian", 0.5), ("gaussian", 1e-3)]),
    st.sampled_from([1.0, 1e150, 1e300]),
)
def test_controller(
    data: st.DataObject,
    rows: int,
    n: int,
    m: int,
    variant: str,
    k: int,
    averaging: tuple[str | None, float | None],
    gain_scale: float,
) -> None:
    rng = rng_of(data)
    arrays = memory_arrays(rng, rows, n, m)
    arrays["gains"] = arrays["gains"] * gain_scale
    arrays["ti_gains"] = arrays["ti_gains"] * gain_scale
    memory = _core.Memory.from_arrays(**arrays)
    X = rng.normal(size=(data.draw(st.sampled_from([0, 5, 700])), n)) * 3
    args = {
        "memory": memory,
        "variant": variant,
        "k": k,
        "kernel": averaging[0],
        "bandwidth": averaging[1],
        "x": data.draw(mutated(rng.normal(size=n))),
        "X": data.draw(mutated(X)),
    }
    check(_control, args, controls=True)
