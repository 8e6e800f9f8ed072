"""The edges of the input layer, each against an independent oracle (scipy, brute force, hand
values): a NaN never becomes a control, options are refused up front, masks and indices mean
what they say, the box-QP says when it gives up, wrong types name the expected type, and
numerics at the edges are refused or scaled rather than silently wrong."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import mbilqr
from mbilqr import _core, errors

INF = np.inf


def line_memory(gains: float = 1.0, rows: int = 5, **kw: Any) -> _core.Memory:
    """``rows`` exemplars on a line in 2-D, m = 1, TD gains ``(gains, -gains)``."""
    states = np.stack([np.arange(rows, dtype=float), np.zeros(rows)], axis=1)
    controls = np.linspace(-0.5, 0.5, rows)[:, None]
    k = np.tile([[gains, -gains]], (rows, 1, 1))
    return _core.Memory.from_arrays(states, controls, k, ti_gains=k, ti_controls=controls, **kw)


# -- 3. A NaN never becomes a control ------------------------------------------------------


@pytest.mark.parametrize("variant", ["C-TD", "C-TI", "C-TI-FF"])
@pytest.mark.parametrize("k", [1, 2])
def test_overflowing_gains_raise_instead_of_clipping(variant: str, k: int) -> None:
    """K (x - x_i) = 1e308 * 2 - 1e308 * (-2) = inf - (-inf)... and inf - inf = NaN."""
    memory = line_memory(gains=1e308, lower=np.array([-1.0]), upper=np.array([1.0]))
    ctrl = _core.Controller(memory, variant, k=k)
    x = np.array([2.0, 3.0])  # 1e308 * 0 + ... -> 1e308*(x0-xi) - 1e308*3 overflows
    with pytest.raises(errors.NonFiniteError):
        ctrl(x)
    for rows in (3, 1000):  # the per-row path and the leaf-ordered batch path
        X = np.tile(x, (rows, 1))
        X[0] = [0.0, 0.0]
        with pytest.raises(errors.NonFiniteError):
            ctrl.batch(X)
    if k == 1:
        assert ctrl(np.array([1.0, 0.0]))[0] == -0.25, "a finite control still works"


@pytest.mark.parametrize("h", [1e-160, 1e-170, 0.0, -1.0, INF, np.nan, 1e160])
def test_a_bandwidth_whose_2h2_is_not_normal_is_refused(h: float) -> None:
    with pytest.raises(errors.InvalidArgumentError, match="bandwidth"):
        _core.Controller(line_memory(), "A", k=2, kernel="gaussian", bandwidth=h)


def test_a_tiny_but_normal_bandwidth_gives_the_nearest() -> None:
    """2 h^2 = 2e-300 is normal: the weights of the farther exemplars underflow to 0."""
    ctrl = _core.Controller(line_memory(), "A", k=3, kernel="gaussian", bandwidth=1e-150)
    assert ctrl(np.array([1.1, 0.0]))[0] == -0.25


BAD_BOUNDS = [
    ([1.0], [0.0]),
    ([np.nan], [1.0]),
    ([0.0], [np.nan]),
    ([INF], [INF]),
    ([-INF], [-INF]),
    ([INF], [1.0]),
]


@pytest.mark.parametrize(("lower", "upper"), BAD_BOUNDS)
def test_bounds_that_hold_no_control_are_refused_everywhere(lower: list, upper: list) -> None:
    lo, hi = np.array(lower), np.array(upper)
    with pytest.raises(errors.MbilqrError):
        line_memory(lower=lo, upper=hi)
    with pytest.raises(errors.InvalidArgumentError):
        _core.ILQR(
            _core.AnalyticPendulum(),
            np.eye(3),
            np.eye(1),
            np.eye(3),
            np.zeros(3),
            lower=lo,
            upper=hi,
        )
    with pytest.raises(errors.InvalidArgumentError):
        _core.box_qp(np.eye(1), [0.0], lo, hi)


def test_unbounded_sides_are_fine() -> None:
    memory = line_memory(lower=np.array([-INF]), upper=np.array([INF]))
    assert np.isinf(memory.upper[0])
    x, free = _core.box_qp(np.eye(2) * 2, [-1.0, 4.0], [-INF, -1.0], [INF, INF])
    np.testing.assert_allclose(x, [0.5, -1.0])
    assert free == [True, False]


@pytest.mark.parametrize("k", [6, 100])
def test_k_beyond_the_memory_is_one_error_everywhere(k: int) -> None:
    memory = line_memory(rows=5)
    for call in (
        lambda: _core.Controller(memory, "A", k=k),
        lambda: memory.nearest(np.zeros(2), k),
        lambda: memory.nearest(np.zeros((600, 2)), k),
        lambda: mbilqr.Memory(memory).controller("A", k),
    ):
        with pytest.raises(errors.InvalidArgumentError, match=f"k = {k} exceeds the 5"):
            call()
    assert memory.nearest(np.zeros(2), 5)[0].tolist() == [0, 1, 2, 3, 4], "k = N is fine"


# -- 4. Masks, indices and the box-QP ------------------------------------------------------


def test_select_with_a_boolean_mask_selects_where_true() -> None:
    memory = line_memory(rows=5)
    mask = np.array([True, False, True, False, False])
    np.testing.assert_array_equal(memory.select(mask).states, memory.states[mask])
    with pytest.raises(errors.ShapeError):
        memory.select(np.array([True, False]))
    with pytest.raises(errors.InvalidArgumentError):
        memory.select(np.array([1.0, 2.0]))


def test_used_indices_and_masks_mean_what_they_say() -> None:
    memory = line_memory(rows=5)
    mask = np.array([False, True, True, False, False])
    ctrl = _core.Controller(memory, "A", single_use=True, used=mask)
    assert ctrl.used.tolist() == [1, 2]
    ctrl = _core.Controller(memory, "A", single_use=True, used=np.array([4, 0], np.uint8))
    assert ctrl.used.tolist() == [0, 4]
    for bad, exc in [
        (np.array([1.5]), errors.InvalidArgumentError),
        ([1.0], errors.InvalidArgumentError),
        ([-1], errors.InvalidArgumentError),
        ([5], errors.InvalidArgumentError),
        (mask[:3], errors.ShapeError),
        (np.zeros((1, 1), int), errors.ShapeError),
    ]:
        with pytest.raises(exc):
            _core.Controller(memory, "A", single_use=True, used=bad)


@pytest.mark.parametrize(
    ("H", "g"),
    [
        (np.eye(2), [1e200, -1e200]),  # the objective overflows: no step is ever accepted
        (np.eye(3), [1e300, 1e300, -1e300]),
    ],
)
def test_box_qp_says_when_it_gives_up(H: np.ndarray, g: list) -> None:
    m = len(g)
    with pytest.raises(errors.ConvergenceError):
        _core.box_qp(H, g, -np.ones(m), np.ones(m))


def test_box_qp_answers_are_kkt_points_by_hand() -> None:
    """min x0^2 + x1^2 / 2 - x0 - 3 x1 on [-1, 1]^2: x0 = 1/2 free, x1 = 1 clamped."""
    x, free = _core.box_qp(np.diag([2.0, 1.0]), [-1.0, -3.0], [-1.0, -1.0], [1.0, 1.0])
    np.testing.assert_allclose(x, [0.5, 1.0])
    assert free == [True, False]


def test_a_non_symmetric_hessian_is_an_error() -> None:
    with pytest.raises(errors.NotPositiveDefiniteError, match="symmetric"):
        _core.box_qp(np.array([[2.0, 1.0], [0.0, 2.0]]), [1.0, 1.0], [-1, -1], [1, 1])
    # Symmetric up to round-off is fine.
    h = np.array([[2.0, 1.0], [1.0 + 1e-14, 2.0]])
    _core.box_qp(h, [1.0, 1.0], [-1, -1], [1, 1])


# -- 8 (types) and 9 (numbers) -------------------------------------------------------------


def test_the_python_memory_makes_a_controller() -> None:
    core = line_memory()
    wrapped = mbilqr.Memory(core)
    x = np.array([1.2, 0.3])
    np.testing.assert_array_equal(_core.Controller(wrapped, "A")(x), _core.Controller(core, "A")(x))
    np.testing.assert_array_equal(
        mbilqr.Controller(wrapped, "C-TD")(x), mbilqr.Controller(core, "C-TD")(x)
    )


@pytest.mark.parametrize("bad", [[1, 2], "memory", None, 3.0, np.zeros(3)])
def test_a_wrong_memory_names_the_expected_type(bad: Any) -> None:
    with pytest.raises(TypeError, match=r"mbilqr\.Memory or mbilqr\._core\.Memory, got"):
        _core.Controller(bad, "A")


def test_numpy_scalars_are_numbers_and_bools_are_not() -> None:
    memory = line_memory()
    ctrl = _core.Controller(
        memory, "A", k=np.int64(2), kernel="gaussian", bandwidth=np.float32(0.5)
    )
    assert (ctrl.k, ctrl.bandwidth) == (2, 0.5)
    assert _core.Controller(memory, "A", k=np.uint8(3)).k == 3
    pend = _core.AnalyticPendulum(dt=np.float32(0.02), mass=np.int64(1))
    assert pend.dt == pytest.approx(0.02) and pend.mass == 1.0
    ilqr = _core.ILQR(
        pend,
        np.eye(3),
        np.eye(1),
        np.eye(3),
        np.zeros(3),
        max_iter=np.int32(3),
        tol=np.float32(1e-3),
        mu_init=np.float16(1),
    )
    assert ilqr.state_dim == 3
    for kw in [
        {"k": True},
        {"k": 2.0},
        {"k": np.float64(2)},
        {"k": "2"},
        {"kernel": "gaussian", "bandwidth": True},
        {"kernel": "gaussian", "bandwidth": "1"},
        {"kernel": "gaussian", "bandwidth": 1 + 0j},
        {"kernel": "gaussian", "bandwidth": np.bool_(1)},
    ]:
        with pytest.raises(TypeError, match="must be"):
            _core.Controller(memory, "A", **kw)
    with pytest.raises(TypeError):
        _core.AnalyticPendulum(dt=True)
    with pytest.raises(TypeError):
        _core.ILQR(pend, np.eye(3), np.eye(1), np.eye(3), np.zeros(3), max_iter=2.5)


def _real(shape: tuple[int, ...]) -> np.ndarray:
    return np.ones(shape)


def _complex(shape: tuple[int, ...]) -> np.ndarray:
    return np.ones(shape) * (1 + 1e-3j)


def _strings(shape: tuple[int, ...]) -> np.ndarray:
    return np.full(shape, "a", dtype=object)


COMPLEX_CALLS = {
    "solve_dare": lambda f: _core.solve_dare(f((2, 2)), np.eye(2), np.eye(2), np.eye(2)),
    "box_qp": lambda f: _core.box_qp(np.eye(2), f((2,)), -np.ones(2), np.ones(2)),
    "from_arrays": lambda f: _core.Memory.from_arrays(
        f((3, 2)), np.ones((3, 1)), np.ones((3, 1, 2))
    ),
    "call": lambda f: _core.Controller(line_memory(), "A")(f((2,))),
    "batch": lambda f: _core.Controller(line_memory(), "A").batch(f((4, 2))),
    "nearest": lambda f: line_memory().nearest(f((2,))),
    "rollout": lambda f: _core.AnalyticPendulum().rollout(f((3,)), np.zeros((2, 1))),
}


@pytest.mark.parametrize("entry", sorted(COMPLEX_CALLS))
def test_complex_and_non_numeric_arrays_are_refused_by_type(entry: str) -> None:
    call = COMPLEX_CALLS[entry]
    call(_real)  # the real version works
    with pytest.raises(errors.InvalidArgumentError, match="complex"):
        call(_complex)
    with pytest.raises(errors.ShapeError, match="float64"):
        call(_strings)


def test_huge_weighted_states_are_refused_at_construction() -> None:
    states = np.array([[1e160, 0.0], [-1e160, 1.0], [0.0, 2.0]])
    args = (states, np.zeros((3, 1)), np.zeros((3, 1, 2)))
    with pytest.raises(errors.InvalidArgumentError, match="overflow"):
        _core.Memory.from_arrays(*args)
    small = states * 1e-160
    with pytest.raises(errors.InvalidArgumentError, match="overflow"):
        _core.Memory.from_arrays(small * 1e10, *args[1:], weights=np.array([1e300, 1.0]))
    _core.Memory.from_arrays(small, *args[1:], weights=np.array([1e300, 1.0]))  # exact: fine


def test_queries_whose_distance_overflows_are_refused() -> None:
    memory = line_memory()
    far = np.array([1e160, 1e160])
    ctrl = _core.Controller(memory, "A")
    for call in (
        lambda: ctrl(far),
        lambda: ctrl.batch(np.tile(far, (700, 1))),
        lambda: ctrl.batch(far[None]),
        lambda: memory.nearest(far),
        lambda: memory.nearest(np.tile(far, (700, 1)), 2),
        lambda: _core.Controller(memory, "A", k=2)(far),
    ):
        with pytest.raises(errors.NonFiniteError, match="overflow"):
            call()


def test_nearest_matches_brute_force_with_ties_to_the_lower_index() -> None:
    rng = np.random.default_rng(7)
    states = np.round(rng.normal(size=(300, 3)) * 2) / 2  # many ties
    w = np.array([1.0, 4.0, 0.25])
    memory = _core.Memory.from_arrays(states, np.zeros((300, 1)), np.zeros((300, 1, 3)), weights=w)
    X = np.round(rng.normal(size=(700, 3)) * 2) / 2
    ix, dx = memory.nearest(X, 4)
    s = np.sqrt(w)
    for b in range(0, 700, 7):
        d2 = ((s * X[b] - s * states) ** 2).sum(axis=1)
        order = np.lexsort((np.arange(300), d2))[:4]
        assert ix[b].tolist() == order.tolist()
        np.testing.assert_allclose(dx[b], np.sqrt(d2[order]), rtol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("rho", "m"), [(0.9, 2), (1.3, 4), (0.5, 60)])
def test_a_60_state_dare_matches_scipy(seed: int, rho: float, m: int) -> None:
    rng = np.random.default_rng(seed)
    n = 60
    a = rng.standard_normal((n, n))
    a *= rho / np.max(np.abs(np.linalg.eigvals(a)))
    b = rng.standard_normal((n, m))
    want = solve_discrete_are(a, b, np.eye(n), np.eye(m))
    p, k = _core.solve_dare(a, b, np.eye(n), np.eye(m))
    assert np.abs(p - want).max() <= 1e-8 * np.abs(want).max()
    assert np.max(np.abs(np.linalg.eigvals(a - b @ k))) < 1.0
