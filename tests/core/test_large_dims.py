"""The DARE and the backward pass at n = 30, m = 8, where the core takes faer's kernels:
against scipy's solve_discrete_are and a NumPy Riccati recursion."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

import mbilqr
from mbilqr.errors import NonFiniteError

N, M = 30, 8


def spd(rng: np.random.Generator, d: int, shift: float) -> np.ndarray:
    """A random symmetric positive definite d x d matrix, L L' + shift I."""
    lmat = rng.normal(size=(d, d))
    return lmat @ lmat.T + shift * np.eye(d)


def test_dare_n30_m8_matches_scipy() -> None:
    rng = np.random.default_rng(1630)
    for _ in range(5):
        # Spectral radius about 1.5: several unstable modes.
        a = rng.normal(size=(N, N)) * 1.5 / np.sqrt(N)
        b = rng.normal(size=(N, M))
        q, r = spd(rng, N, 0.1), spd(rng, M, 0.1)
        expected = solve_discrete_are(a, b, q, r)
        p, k = mbilqr.solve_dare(a, b, q, r)
        assert np.linalg.norm(p - expected) <= 1e-8 * np.linalg.norm(expected)
        k_expected = np.linalg.solve(r + b.T @ expected @ b, b.T @ expected @ a)
        assert np.linalg.norm(k - k_expected) <= 1e-8 * np.linalg.norm(k_expected)
        assert max(abs(np.linalg.eigvals(a - b @ k))) < 1.0


def riccati_recursion(d: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    """The unconstrained LQ backward recursion in NumPy, from V_x, V_xx at step H:
    Q_uu = l_uu + B'V_xx B, Q_ux = l_ux + B'V_xx A, Q_u = l_u + B'V_x,
    k = -Q_uu^-1 Q_u, K = -Q_uu^-1 Q_ux,
    V_x = Q_x - Q_ux'Q_uu^-1 Q_u, V_xx = Q_xx - Q_ux'Q_uu^-1 Q_ux."""
    h, n, m = d["B"].shape
    kff, gains = np.zeros((h, m)), np.zeros((h, m, n))
    vx, vxx = d["Vx"], d["Vxx"]
    for t in reversed(range(h)):
        a, b = d["A"][t], d["B"][t]
        qx = d["lx"][t] + a.T @ vx
        qu = d["lu"][t] + b.T @ vx
        qxx = d["lxx"][t] + a.T @ vxx @ a
        quu = d["luu"][t] + b.T @ vxx @ b
        qux = d["lux"][t] + b.T @ vxx @ a
        kff[t] = -np.linalg.solve(quu, qu)
        gains[t] = -np.linalg.solve(quu, qux)
        vx = qx + qux.T @ kff[t]
        vxx = qxx + qux.T @ gains[t]
        vxx = 0.5 * (vxx + vxx.T)
    return kff, gains


def lq_problem(rng: np.random.Generator, h: int) -> dict[str, np.ndarray]:
    """Random time-varying LQ data at n = 30, m = 8: stable A_k, SPD l_xx, l_uu, V_xx."""
    return {
        "A": 0.5 * np.eye(N) + 0.4 * rng.normal(size=(h, N, N)) / np.sqrt(N),
        "B": rng.normal(size=(h, N, M)),
        "lx": rng.normal(size=(h, N)),
        "lu": rng.normal(size=(h, M)),
        "lxx": np.stack([spd(rng, N, 0.1) for _ in range(h)]),
        "luu": np.stack([spd(rng, M, 0.5) for _ in range(h)]),
        "lux": 0.1 * rng.normal(size=(h, M, N)),
        "Vx": rng.normal(size=N),
        "Vxx": spd(rng, N, 0.1),
        "U": np.zeros((h, M)),
    }


KEYS = ("A", "B", "lx", "lu", "lxx", "luu", "lux", "Vx", "Vxx", "U")


def test_backward_pass_n30_m8_h200_matches_a_numpy_riccati_recursion() -> None:
    d = lq_problem(np.random.default_rng(1631), 200)
    unbounded = np.full(M, np.inf)
    kff, gains, _ = mbilqr.backward_pass(
        d["A"], d["B"], d["lx"], d["lu"], d["lxx"], d["luu"], d["lux"],
        d["Vx"], d["Vxx"], d["U"], -unbounded, unbounded,
    )  # fmt: skip
    kff_np, gains_np = riccati_recursion(d)
    assert np.linalg.norm(kff - kff_np) <= 1e-9 * np.linalg.norm(kff_np)
    assert np.linalg.norm(gains - gains_np) <= 1e-9 * np.linalg.norm(gains_np)


@pytest.mark.parametrize(
    ("key", "step"), [("A", 0), ("A", 150), ("lxx", 199), ("lux", 7), ("U", 42)]
)
def test_backward_pass_n30_names_a_non_finite_input_at_any_step(key: str, step: int) -> None:
    """The pass checks each step's inputs as it reaches them: a NaN anywhere is still a
    NonFiniteError naming the input (the binding's names: l_xx for lxx), never a result."""
    d = lq_problem(np.random.default_rng(1632), 200)
    d[key][step].flat[3 % d[key][step].size] = np.nan
    unbounded = np.full(M, np.inf)
    name = {"lxx": "l_xx", "lux": "l_ux"}.get(key, key)
    with pytest.raises(NonFiniteError, match=rf"non-finite value in {name}\b"):
        mbilqr.backward_pass(*(d[k] for k in KEYS), -unbounded, unbounded)
