"""The two-control step from Python with the exact box-QP law, beside the clip on the same
exemplars and the one-control step, in one run.

Three memories of 40,000 trajectory-shaped exemplars (as in benches/knn_peers.py): m = 1, d = 3
(the step of knn_peers.py), and m = 2, d = 6 with TI gains of the arm's scale, bounds +-1 and
SPD TI control Hessians, once with the Hessians (``ctrl.exact``: the Q_uu-metric projection by
the box-QP where the proposal leaves the box) and once without (the clip). Queries are
exemplars moved by up to +-0.05. Every figure is the median over rounds in which the three
take turns; a ratio is the median over rounds of the two times in the same round.

    .venv/bin/python benches/step_m2.py [--rounds 7] [--calls 20000]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from knn_peers import each, interleaved, ratio, trajectories

import mbilqr


def memory(n: int, m: int, hessians: bool) -> mbilqr.Memory:
    """200 x 200 trajectory-shaped exemplars of dimension n with m controls in [-1, 1]."""
    rng = np.random.default_rng(11)
    states = trajectories(200, 200, n, seed=42)
    count = len(states)
    a, c = rng.uniform(0.5, 2.0, count), rng.uniform(0.5, 2.0, count)
    b = rng.uniform(-0.45, 0.45, count) * np.minimum(a, c)
    blocks = np.stack([np.stack([a, b], -1), np.stack([b, c], -1)], 1)
    extra = {"ti_quu": blocks if m == 2 else a[:, None, None]} if hessians else {}
    return mbilqr.Memory.from_arrays(
        states,
        rng.uniform(-0.9, 0.9, (count, m)),
        np.zeros((count, m, n)),
        ti_gains=rng.uniform(-8.0, 8.0, (count, m, n)),
        lower=[-1.0] * m,
        upper=[1.0] * m,
        **extra,
    )


def queries(mem: mbilqr.Memory, calls: int) -> list[np.ndarray]:
    """``calls`` exemplars moved by up to +-0.05 per coordinate."""
    rng = np.random.default_rng(3)
    picks = rng.integers(0, len(mem), calls)
    return list(mem.states[picks] + rng.uniform(-0.05, 0.05, (calls, mem.dim)))


def run(rounds: int, calls: int) -> None:
    one, exact, clip = memory(3, 1, True), memory(6, 2, True), memory(6, 2, False)
    ctrls = {
        name: m.controller("C-TI") for name, m in (("m1", one), ("exact", exact), ("clip", clip))
    }
    assert ctrls["exact"].exact and not ctrls["clip"].exact
    xs1, xs2 = queries(one, calls), queries(exact, calls)
    Q2 = np.array(xs2)
    near = exact.nearest(Q2)[0][:, 0]
    assert exact.ti_gains is not None
    proposals = exact.controls[near] + np.einsum(
        "bij,bj->bi", exact.ti_gains[near], Q2 - exact.states[near]
    )
    outside = float(np.mean(np.any(np.abs(proposals) > 1.0, axis=1)))
    moved = float(np.mean(np.any(ctrls["exact"].batch(Q2) != ctrls["clip"].batch(Q2), axis=1)))
    times = interleaved(
        {
            "m1": each(ctrls["m1"], xs1),
            "exact": each(ctrls["exact"], xs2),
            "clip": each(ctrls["clip"], xs2),
        },
        rounds,
    )
    us = {name: statistics.median(t) / calls * 1e6 for name, t in times.items()}
    print(f"N = {len(exact):,} exemplars, {calls:,} single calls a round, {rounds} rounds:")
    print(f"  m = 1, d = 3, C-TI (clip = exact)      {us['m1']:7.3f} us")
    print(f"  m = 2, d = 6, C-TI, exact (box-QP)     {us['exact']:7.3f} us")
    print(f"  m = 2, d = 6, C-TI, clip               {us['clip']:7.3f} us")
    print(
        f"  exact / clip {ratio(times, 'exact', 'clip'):5.2f}x, exact / m = 1 "
        f"{ratio(times, 'exact', 'm1'):5.2f}x"
    )
    print(f"  proposals outside the box: {outside:.1%}; exact control != clip: {moved:.1%}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--calls", type=int, default=20_000)
    args = parser.parse_args()
    run(args.rounds, args.calls)


if __name__ == "__main__":
    main()
