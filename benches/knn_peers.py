"""mbilqr's control step from Python against scipy cKDTree and pykdtree, in one run.

The peers only answer the 1-NN query; mbilqr does the whole C-TI step (query, gain apply, clip)
and still has to be faster. Data are trajectory-shaped, as in benches/memory.rs: S solutions of
H steps on random smooth curves, d = 3; queries are exemplars moved by up to +-0.05. Every figure
is the median of several rounds; the ratios compare figures taken in the same run.

    .venv/bin/python benches/knn_peers.py [--rounds 7] [--calls 20000]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from pykdtree.kdtree import KDTree as PyKDTree
from scipy.spatial import cKDTree

import mbilqr

FloatArray = NDArray[np.float64]


def trajectories(solutions: int, steps: int, n: int, seed: int) -> FloatArray:
    """x_j(t) = c_j + a_j sin(w_j t + p_j) per solution, stacked (solutions * steps, n)."""
    rng = np.random.default_rng(seed)
    c = rng.uniform(-1.5, 1.5, (solutions, 1, n))
    a = rng.uniform(0.3, 1.5, (solutions, 1, n))
    w = rng.uniform(0.005, 0.05, (solutions, 1, n))
    p = rng.uniform(0.0, 6.3, (solutions, 1, n))
    t = np.arange(steps)[None, :, None]
    states: FloatArray = (c + a * np.sin(w * t + p)).reshape(-1, n)
    return states


def per_call(fn: Callable[[FloatArray], object], xs: list[FloatArray], rounds: int) -> float:
    """The median over rounds of the mean seconds per call of fn over xs."""
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        for x in xs:
            fn(x)
        times.append((time.perf_counter() - start) / len(xs))
    return statistics.median(times)


def once(fn: Callable[[], object], rounds: int) -> float:
    """The median seconds of fn() over rounds."""
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def run(solutions: int, steps: int, rounds: int, calls: int) -> None:
    n, rng = 3, np.random.default_rng(7)
    states = trajectories(solutions, steps, n, seed=42)
    count = len(states)
    memory = mbilqr.Memory.from_arrays(
        states,
        rng.uniform(-1, 1, (count, 1)),
        rng.uniform(-1, 1, (count, 1, n)),
        ti_gains=rng.uniform(-1, 1, (count, 1, n)),
        lower=[-0.4],
        upper=[0.4],
    )
    ctrl = memory.controller("C-TI")
    ckd, pyk = cKDTree(states), PyKDTree(states)
    picks = rng.integers(0, count, max(calls, 200_000))
    Q = states[picks] + rng.uniform(-0.05, 0.05, (len(picks), n))
    xs = list(Q[:calls])
    rows = [x[None, :] for x in xs]

    ours = per_call(ctrl, xs, rounds)
    ck = per_call(ckd.query, xs, rounds)
    pk = per_call(lambda r: pyk.query(r, k=1), rows, rounds)
    print(f"N = {count:,} (d = 3, {solutions} x {steps} trajectory-shaped), single calls:")
    print(f"  mbilqr ctrl(x) (C-TI step)   {ours * 1e6:7.3f} us")
    print(f"  pykdtree query (1-NN)        {pk * 1e6:7.3f} us   ratio {pk / ours:5.2f}x")
    print(f"  cKDTree.query (1-NN)         {ck * 1e6:7.3f} us   ratio {ck / ours:5.2f}x")

    t_ours = once(lambda: ctrl.batch(Q), rounds)
    t_ck = once(lambda: ckd.query(Q, workers=-1), rounds)
    t_pk = once(lambda: pyk.query(Q, k=1), rounds)
    rate = len(Q) / t_ours / 1e6
    print(f"  batch of {len(Q):,}: mbilqr ctrl.batch {rate:6.2f} M steps/s")
    print(f"    cKDTree(workers=-1) {len(Q) / t_ck / 1e6:6.2f} M/s   ratio {t_ck / t_ours:5.2f}x")
    print(f"    pykdtree            {len(Q) / t_pk / 1e6:6.2f} M/s   ratio {t_pk / t_ours:5.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=20_000)
    args = parser.parse_args()
    run(200, 200, args.rounds, args.calls)
    run(2000, 200, args.rounds, args.calls)


if __name__ == "__main__":
    main()
