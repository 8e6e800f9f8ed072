"""Times a memory build of the paper's pendulum: N kept solutions on the default process pool.

Usage: ``.venv/bin/python benches/build_pendulum.py [--solutions 200] [--seed 0] [--workers N]``.
Prints the kept and tried counts, the wall time, the time per solve and the load average.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor

import mbilqr


def main() -> None:
    """Build once and print the figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--solutions", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    spawn = multiprocessing.get_context("spawn")
    began = time.perf_counter()
    with ProcessPoolExecutor(args.workers, mp_context=spawn) as pool:
        memory = mbilqr.Memory.build(
            mbilqr.systems.pendulum(), args.solutions, seed=args.seed, executor=pool
        )
    seconds = time.perf_counter() - began
    log = memory.meta["build"]
    runtime = log["runtime"]
    print(
        f"pendulum, {args.workers} workers, seed {args.seed}: {log['kept']} kept of "
        f"{log['tried']} tried ({100 * log['kept'] / log['tried']:.1f} %) in {seconds:.1f} s "
        f"(pool start included); {runtime['solve_seconds'] / log['tried']:.3f} s per solve; "
        f"load average {os.getloadavg()[0]:.2f}"
    )


if __name__ == "__main__":
    main()
