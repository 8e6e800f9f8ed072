"""mbilqr's control step from Python against scipy cKDTree and pykdtree, in one run.

The peers only answer the 1-NN query; mbilqr does the whole C-TI step (query, gain apply, clip)
and still has to be faster. The value-based choice (``selection="value"``: the one of the k
nearest of lowest predicted cost-to-go) and the k-NN mean it replaces are timed in the same
rounds at k = 4 and 8, as ratios to the default step. Data are trajectory-shaped, as in
benches/memory.rs: S solutions of H steps on random smooth curves, d = 3; queries are exemplars
moved by up to +-0.05. Every figure is the median of several rounds, in each of which mbilqr and
the peers take turns; a ratio is the median over rounds of the peer's time over mbilqr's in the
same round.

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


def interleaved(fns: dict[str, Callable[[], object]], rounds: int) -> dict[str, list[float]]:
    """The seconds of each fn() in every round; within a round the fns take turns, so that a
    change in the machine's load hits them alike. Each timed call follows an untimed one, which
    warms the caches that the other fns used and outlasts their worker threads' spinning."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            fn()
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return times


def ratio(times: dict[str, list[float]], peer: str, ours: str) -> float:
    """The median over rounds of peer's time over ours in the same round."""
    return statistics.median(p / o for p, o in zip(times[peer], times[ours], strict=True))


def each(fn: Callable[[FloatArray], object], xs: list[FloatArray]) -> Callable[[], None]:
    """fn called on every element of xs, in one call."""

    def run() -> None:
        for x in xs:
            fn(x)

    return run


def run(solutions: int, steps: int, rounds: int, calls: int) -> None:
    n, rng = 3, np.random.default_rng(7)
    states = trajectories(solutions, steps, n, seed=42)
    count = len(states)
    memory = mbilqr.Memory.from_arrays(
        states,
        rng.uniform(-1, 1, (count, 1)),
        rng.uniform(-1, 1, (count, 1, n)),
        ti_gains=rng.uniform(-1, 1, (count, 1, n)),
        values=rng.uniform(0, 10, count),
        value_gradients=rng.normal(size=(count, n)),
        value_hessians=np.repeat(np.eye(n)[None], count, axis=0) * rng.uniform(1, 5, (count, 1, 1)),
        lower=[-0.4],
        upper=[0.4],
    )
    ctrl = memory.controller("C-TI")
    others = {
        f"{selection} k={k}": memory.controller("C-TI", k, selection=selection)
        for k in (4, 8)
        for selection in ("value", "nearest")
    }
    ckd, pyk = cKDTree(states), PyKDTree(states)
    picks = rng.integers(0, count, max(calls, 200_000))
    Q = states[picks] + rng.uniform(-0.05, 0.05, (len(picks), n))
    xs = list(Q[:calls])
    rows = [x[None, :] for x in xs]

    single = interleaved(
        {
            "ours": each(ctrl, xs),
            "ck": each(ckd.query, xs),
            "pk": each(lambda r: pyk.query(r, k=1), rows),
            **{name: each(c, xs) for name, c in others.items()},
        },
        rounds,
    )
    us = {name: statistics.median(t) / len(xs) * 1e6 for name, t in single.items()}
    print(f"N = {count:,} (d = 3, {solutions} x {steps} trajectory-shaped), single calls:")
    print(f"  mbilqr ctrl(x) (C-TI step)   {us['ours']:7.3f} us")
    pk, ck = ratio(single, "pk", "ours"), ratio(single, "ck", "ours")
    print(f"  pykdtree query (1-NN)        {us['pk']:7.3f} us   ratio {pk:5.2f}x")
    print(f"  cKDTree.query (1-NN)         {us['ck']:7.3f} us   ratio {ck:5.2f}x")
    for name in others:
        label = name.replace("value", "value choice,").replace("nearest", "k-NN mean,")
        slower = ratio(single, name, "ours")
        print(f"  ctrl(x) {label:<22}{us[name]:7.3f} us   {slower:5.2f}x the default")

    batch = interleaved(
        {
            "ours": lambda: ctrl.batch(Q),
            "ck": lambda: ckd.query(Q, workers=-1),
            "pk": lambda: pyk.query(Q, k=1),
        },
        rounds,
    )
    rate = {name: len(Q) / statistics.median(t) / 1e6 for name, t in batch.items()}
    print(f"  batch of {len(Q):,}: mbilqr ctrl.batch {rate['ours']:6.2f} M steps/s")
    pk, ck = ratio(batch, "pk", "ours"), ratio(batch, "ck", "ours")
    print(f"    cKDTree(workers=-1) {rate['ck']:6.2f} M/s   ratio {ck:5.2f}x")
    print(f"    pykdtree            {rate['pk']:6.2f} M/s   ratio {pk:5.2f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=20_000)
    args = parser.parse_args()
    run(200, 200, args.rounds, args.calls)
    run(2000, 200, args.rounds, args.calls)


if __name__ == "__main__":
    main()
