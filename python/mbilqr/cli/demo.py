"""``mbilqr demo``: iLQR swing-ups of the paper's pendulum, with their cost and time."""

from __future__ import annotations

import argparse
import time

import numpy as np

from mbilqr._core import ILQR, AnalyticPendulum
from mbilqr.cli.types import Subparsers, count, positive, seed

__all__ = ["add_demo"]


def _demo(args: argparse.Namespace) -> int:
    """Swing up the paper's pendulum with iLQR from random starts; print cost and time."""
    pendulum = AnalyticPendulum(dt=args.dt)
    solver = ILQR(
        pendulum,
        np.diag([10.0, 100.0, 1.0]),
        [[0.01]],
        np.diag([10.0, 1000.0, 1000.0]),
        [0.0, -1.0, 0.0],
        max_iter=args.iterations,
    )
    rng = np.random.default_rng(args.seed)
    kept = 0
    start = time.perf_counter()
    print(f"iLQR swing-up of the torque-limited pendulum (H={args.horizon}, dt={args.dt})")
    for trial in range(args.trials):
        th, thd = rng.uniform(-np.pi / 2, np.pi / 2), rng.uniform(-3.0, 3.0)
        u0 = rng.uniform(-0.4, 0.4, size=(args.horizon, 1))
        t0 = time.perf_counter()
        sol = solver.solve([np.sin(th), np.cos(th), thd], u0, time_independent=True)
        ms = 1e3 * (time.perf_counter() - t0)
        ok = sol.terminal_distance <= 0.2
        kept += ok
        print(
            f"  start {trial:2d}: th={th:+.2f} thdot={thd:+.2f}  cost {sol.cost:10.2f}  "
            f"|x_H - x_G| {sol.terminal_distance:.3f} {'kept' if ok else '    '}  "
            f"{sol.iterations:3d} it  {ms:6.2f} ms"
        )
    total = time.perf_counter() - start
    print(
        f"{kept}/{args.trials} solutions reach the goal within 0.2; "
        f"{1e3 * total / args.trials:.2f} ms per solve"
    )
    return 0


def add_demo(sub: Subparsers) -> None:
    """Register ``mbilqr demo``."""
    p = sub.add_parser("demo", help="iLQR swing-up of the paper's pendulum (cost and time)")
    p.add_argument("--trials", type=count, default=10, help="random starts (default 10)")
    p.add_argument("--seed", type=seed, default=0, help="random seed (default 0)")
    p.add_argument("--horizon", type=count, default=200, help="iLQR horizon H (default 200)")
    p.add_argument("--iterations", type=count, default=100, help="iteration cap (default 100)")
    p.add_argument("--dt", type=positive, default=0.02, help="time step in s (default 0.02)")
    p.set_defaults(func=_demo)
