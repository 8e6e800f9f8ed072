"""The 30-state DARE and backward pass from Python, against their SciPy / NumPy peers in the
same run (n = 30, m = 8; the core takes faer's kernels at this size).

- ``mbilqr.solve_dare`` against ``scipy.linalg.solve_discrete_are`` on random systems with
  unstable modes, with the relative gap of P;
- ``mbilqr.backward_pass`` (H = 200, unbounded) against the NumPy Riccati recursion
  ``k = -Q_uu^-1 Q_u, K = -Q_uu^-1 Q_ux, V_xx = Q_xx - Q_ux'Q_uu^-1 Q_ux``.

Each figure is the median of ``--rounds`` rounds of ``--repeat`` calls, in microseconds.

    .venv/bin/python benches/large_dims.py --rounds 7
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
from scipy.linalg import solve_discrete_are

import mbilqr


def spd(rng: np.random.Generator, d: int, shift: float) -> np.ndarray:
    """A random symmetric positive definite d x d matrix, L L' + shift I."""
    lmat = rng.normal(size=(d, d))
    return lmat @ lmat.T + shift * np.eye(d)


def median_us(call: Callable[[], object], rounds: int, repeat: int) -> float:
    """The median over ``rounds`` of the mean time of ``repeat`` calls, in microseconds."""
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(repeat):
            call()
        times.append((time.perf_counter() - start) / repeat * 1e6)
    return float(np.median(times))


def lq_problem(rng: np.random.Generator, h: int, n: int, m: int) -> dict[str, np.ndarray]:
    """Random time-varying LQ data: stable A_k, SPD l_xx, l_uu, V_xx."""
    return {
        "A": 0.5 * np.eye(n) + 0.4 * rng.normal(size=(h, n, n)) / np.sqrt(n),
        "B": rng.normal(size=(h, n, m)),
        "lx": rng.normal(size=(h, n)),
        "lu": rng.normal(size=(h, m)),
        "lxx": np.stack([spd(rng, n, 0.1) for _ in range(h)]),
        "luu": np.stack([spd(rng, m, 0.5) for _ in range(h)]),
        "lux": 0.1 * rng.normal(size=(h, m, n)),
        "Vx": rng.normal(size=n),
        "Vxx": spd(rng, n, 0.1),
        "U": np.zeros((h, m)),
    }


def numpy_pass(d: dict[str, np.ndarray]) -> np.ndarray:
    """The unconstrained backward recursion in NumPy; returns the gains K (H x m x n)."""
    h, n, m = d["B"].shape
    gains = np.zeros((h, m, n))
    vx, vxx = d["Vx"], d["Vxx"]
    for t in reversed(range(h)):
        a, b = d["A"][t], d["B"][t]
        quu = d["luu"][t] + b.T @ vxx @ b
        qux = d["lux"][t] + b.T @ vxx @ a
        qu = d["lu"][t] + b.T @ vx
        k, gains[t] = -np.linalg.solve(quu, qu), -np.linalg.solve(quu, qux)
        vx = d["lx"][t] + a.T @ vx + qux.T @ k
        vxx = d["lxx"][t] + a.T @ vxx @ a + qux.T @ gains[t]
    return gains


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--n", type=int, default=30)
    parser.add_argument("--m", type=int, default=8)
    parser.add_argument("--horizon", type=int, default=200)
    args = parser.parse_args()
    n, m = args.n, args.m
    rng = np.random.default_rng(3016)
    a = rng.normal(size=(n, n)) * 1.5 / np.sqrt(n)
    b = rng.normal(size=(n, m))
    q, r = spd(rng, n, 0.1), spd(rng, m, 0.1)
    p = mbilqr.solve_dare(a, b, q, r)[0]
    expected = solve_discrete_are(a, b, q, r)
    gap = np.linalg.norm(p - expected) / np.linalg.norm(expected)
    ours = median_us(lambda: mbilqr.solve_dare(a, b, q, r), args.rounds, 20)
    peer = median_us(lambda: solve_discrete_are(a, b, q, r), args.rounds, 20)
    print(f"DARE n = {n}, m = {m}: mbilqr {ours:.0f} us, scipy {peer:.0f} us, "
          f"scipy / mbilqr {peer / ours:.2f}x, |P - P_scipy| / |P_scipy| = {gap:.1e}")  # fmt: skip
    d = lq_problem(rng, args.horizon, n, m)
    inf = np.full(m, np.inf)
    keys = ("A", "B", "lx", "lu", "lxx", "luu", "lux", "Vx", "Vxx", "U")
    inputs = [d[key] for key in keys]
    gains = mbilqr.backward_pass(*inputs, -inf, inf)[1]
    gap = np.linalg.norm(gains - numpy_pass(d)) / np.linalg.norm(gains)
    ours = median_us(lambda: mbilqr.backward_pass(*inputs, -inf, inf), args.rounds, 5)
    peer = median_us(lambda: numpy_pass(d), args.rounds, 1)
    size = f"n = {n}, m = {m}, H = {args.horizon}"
    print(f"backward pass {size}: mbilqr {ours:.0f} us, NumPy {peer:.0f} us, "
          f"NumPy / mbilqr {peer / ours:.1f}x, gap of K {gap:.1e}")  # fmt: skip


if __name__ == "__main__":
    main()
