"""The backward pass and the box-QP against dense NumPy references and the KKT conditions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import mbilqr
from mbilqr import errors

INF = np.inf


def random_lq(rng: np.random.Generator, h: int, n: int, m: int) -> dict[str, np.ndarray]:
    """Random time-varying LQ data with PSD/PD second derivatives."""

    def spd(d: int, shift: float) -> np.ndarray:
        lmat = rng.normal(size=(d, d))
        return lmat @ lmat.T + shift * np.eye(d)

    return {
        "A": rng.normal(size=(h, n, n)) / np.sqrt(n),
        "B": rng.normal(size=(h, n, m)),
        "lx": rng.normal(size=(h, n)),
        "lu": rng.normal(size=(h, m)),
        "lxx": np.stack([spd(n, 0.1) for _ in range(h)]),
        "luu": np.stack([spd(m, 0.5) for _ in range(h)]),
        "lux": np.zeros((h, m, n)),
        "Vx": rng.normal(size=n),
        "Vxx": spd(n, 0.1),
        "U": np.zeros((h, m)),
    }


def dense_lq_minimizer(d: dict[str, np.ndarray]) -> tuple[np.ndarray, float]:
    """Minimise the LQ model over the stacked controls dU with dx_0 = 0, as one dense QP:
    J(dU) = sum lx'dx + lu'du + 1/2 dx'lxx dx + 1/2 du'luu du + du'lux dx
            + Vx'dx_H + 1/2 dx_H'Vxx dx_H.
    """
    a, b = d["A"], d["B"]
    h, n, m = b.shape
    # dx_k = S_k dU, built by forward propagation of the linear dynamics.
    s = [np.zeros((n, h * m))]
    for k in range(h):
        nxt = a[k] @ s[-1]
        nxt[:, k * m : (k + 1) * m] += b[k]
        s.append(nxt)
    hess = np.zeros((h * m, h * m))
    grad = np.zeros(h * m)
    for k in range(h):
        e = np.zeros((m, h * m))
        e[:, k * m : (k + 1) * m] = np.eye(m)
        hess += s[k].T @ d["lxx"][k] @ s[k] + e.T @ d["luu"][k] @ e
        cross = e.T @ d["lux"][k] @ s[k]
        hess += cross + cross.T
        grad += s[k].T @ d["lx"][k] + e.T @ d["lu"][k]
    hess += s[h].T @ d["Vxx"] @ s[h]
    grad += s[h].T @ d["Vx"]
    du = np.linalg.solve(hess, -grad)
    return du.reshape(h, m), float(grad @ du + 0.5 * du @ hess @ du)


def run_pass(d: dict[str, np.ndarray], lower, upper, mu: float = 0.0):
    return mbilqr.backward_pass(
        d["A"], d["B"], d["lx"], d["lu"], d["lxx"], d["luu"], d["lux"],
        d["Vx"], d["Vxx"], d["U"], lower, upper, mu=mu,
    )  # fmt: skip


@pytest.mark.parametrize(("h", "n", "m"), [(1, 1, 1), (5, 3, 1), (12, 4, 2), (8, 6, 3)])
def test_unconstrained_pass_matches_dense_qp(h: int, n: int, m: int) -> None:
    rng = np.random.default_rng(h * 100 + n * 10 + m)
    d = random_lq(rng, h, n, m)
    k, gains, dv = run_pass(d, np.full(m, -INF), np.full(m, INF))
    du_dense, change = dense_lq_minimizer(d)
    # Roll the update law u_k = k_k + K_k dx_k through the linear model from dx_0 = 0.
    dx = np.zeros(n)
    for t in range(h):
        du = k[t] + gains[t] @ dx
        np.testing.assert_allclose(du, du_dense[t], rtol=1e-8, atol=1e-10)
        dx = d["A"][t] @ dx + d["B"][t] @ du
    assert dv[0] + dv[1] == pytest.approx(change, rel=1e-8)


def test_lti_first_gain_converges_to_the_dare_gain() -> None:
    rng = np.random.default_rng(5)
    n, m, h = 4, 2, 400
    a = rng.normal(size=(n, n)) / np.sqrt(n) * 1.3
    b = rng.normal(size=(n, m))
    q, r = np.eye(n), 0.5 * np.eye(m)
    d = {
        "A": np.repeat(a[None], h, axis=0),
        "B": np.repeat(b[None], h, axis=0),
        "lx": np.zeros((h, n)),
        "lu": np.zeros((h, m)),
        "lxx": np.repeat(2 * q[None], h, axis=0),
        "luu": np.repeat(2 * r[None], h, axis=0),
        "lux": np.zeros((h, m, n)),
        "Vx": np.zeros(n),
        "Vxx": np.zeros((n, n)),
        "U": np.zeros((h, m)),
    }
    _, gains, _ = run_pass(d, np.full(m, -INF), np.full(m, INF))
    p = solve_discrete_are(a, b, q, r)
    k_dare = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
    np.testing.assert_allclose(gains[0], -k_dare, rtol=1e-8, atol=1e-10)


def test_clamped_controls_have_zero_gain_rows() -> None:
    rng = np.random.default_rng(9)
    d = random_lq(rng, 10, 3, 2)
    d["lu"] *= 50.0  # push the feed-forward far outside the box
    lower, upper = np.array([-0.1, -0.1]), np.array([0.1, 0.1])
    k, gains, _ = run_pass(d, lower, upper)
    at_bound = np.isclose(np.abs(k), 0.1)
    assert at_bound.any()
    assert np.all((k >= lower - 1e-15) & (k <= upper + 1e-15))
    for t, i in zip(*np.nonzero(at_bound), strict=True):
        assert np.all(gains[t, i] == 0.0)


def test_indefinite_quu_reports_not_positive_definite() -> None:
    rng = np.random.default_rng(1)
    d = random_lq(rng, 3, 2, 1)
    d["luu"][:] = -5.0
    d["Vxx"] = np.zeros((2, 2))
    with pytest.raises(errors.NotPositiveDefiniteError):
        run_pass(d, [-INF], [INF])
    run_pass(d, [-INF], [INF], mu=1e3)  # regularization fixes it


def test_backward_pass_rejects_bad_shapes_and_nan() -> None:
    rng = np.random.default_rng(2)
    d = random_lq(rng, 3, 2, 1)
    d["lx"] = np.zeros((4, 2))
    with pytest.raises(mbilqr.ShapeError):
        run_pass(d, [-1.0], [1.0])
    d = random_lq(rng, 3, 2, 1)
    d["A"][1, 0, 0] = np.nan
    with pytest.raises(mbilqr.NonFiniteError):
        run_pass(d, [-1.0], [1.0])


@pytest.mark.parametrize("seed", range(40))
def test_box_qp_satisfies_kkt(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 7))
    lmat = rng.normal(size=(m, m))
    hess = lmat @ lmat.T + 0.05 * np.eye(m)
    g = rng.normal(size=m) * 3
    lower, upper = -rng.uniform(0.05, 1.0, m), rng.uniform(0.05, 1.0, m)
    x, free = mbilqr.box_qp(hess, g, lower, upper, rng.uniform(lower, upper))
    grad = g + hess @ x
    tol = 1e-6 * (1 + np.abs(g).max())
    assert np.all((x >= lower) & (x <= upper))
    interior = (x > lower) & (x < upper)
    assert np.all(np.abs(grad[interior]) <= tol)
    assert np.all(grad[x == lower] >= -tol)
    assert np.all(grad[x == upper] <= tol)
    clamped = ~np.array(free)
    assert np.all((x[clamped] == lower[clamped]) | (x[clamped] == upper[clamped]))
