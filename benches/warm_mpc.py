"""Plain online iLQR MPC against the memory-warm MPC (value terminal) on the same starts: the
wall time per control step of the closed loop, success with its 95 % Wilson interval, and
the median closed-loop cost.

Usage: ``.venv/bin/python benches/warm_mpc.py --system pendulum --memory pendulum200.mbq
--horizon 100 --warm-horizon 12 [--tests 20] [--seed 0]``. The starts are
``system.sample_starts(tests, seed)``, T = 2H, one iLQR iteration a step, the memory's C-TI-FF
controller. To compare two builds, run it with each build's environment in turn, in one
sitting (docs/compare.md, 2026-12-21).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import mbilqr
from mbilqr.controllers import IlqrMpc, MemoryWarmMpc
from mbilqr.evaluation import evaluate, wilson


def main() -> None:
    """Time both MPCs on the same starts and print one line each."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--system", choices=sorted(mbilqr.systems.BUILTIN), default="pendulum")
    parser.add_argument("--memory", required=True)
    parser.add_argument("--horizon", type=int, default=100)
    parser.add_argument("--warm-horizon", type=int, default=12)
    parser.add_argument("--tests", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    system = mbilqr.systems.BUILTIN[args.system]()
    memory = mbilqr.Memory.load(args.memory)
    starts = system.sample_starts(args.tests, args.seed)
    controllers = {
        f"mpc, h = {args.horizon}": IlqrMpc(system, args.horizon, 1),
        f"warm mpc, value terminal, h = {args.warm_horizon}": MemoryWarmMpc(
            system,
            memory.controller("C-TI-FF"),
            args.warm_horizon,
            1,
            terminal="value",
            memory=memory,
        ),
    }
    for name, controller in controllers.items():
        began = time.perf_counter()
        run = evaluate(system, controller, starts=starts, latency_calls=0)
        step = (time.perf_counter() - began) / (len(starts) * 2 * system.horizon)
        won = int(run.success.sum())
        low, high = wilson(won, len(starts))
        print(
            f"{name}: {step * 1e3:.3f} ms a step, success {won}/{len(starts)} "
            f"[{100 * low:.1f}, {100 * high:.1f}] %, median cost {np.median(run.cost):.4e}"
        )


if __name__ == "__main__":
    main()
