"""Which metric picks the better neighbour: plain Euclidean 1-NN against the state cost's
diag(Q) and the goal DARE's diag(P), on the same random memories and the same held-out starts.

    .venv/bin/python benches/neighbour_metrics.py --solutions 20 50 --tests 2000

For each built-in system it builds one memory of the largest size (seed 0; smaller sizes are its
prefixes), then scores C-TI-FF with each metric's weights on starts from a stream no build uses,
and prints success and held rates with 95 % Wilson intervals.
"""

from __future__ import annotations

import argparse

import numpy as np

import mbilqr
from mbilqr.evaluation import wilson
from mbilqr.experiments.growth_study import prefix
from mbilqr.memory.growth import metric_weights


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--systems", nargs="+", default=["pendulum", "cartpole", "acrobot"])
    parser.add_argument("--solutions", type=int, nargs="+", default=[20, 50])
    parser.add_argument("--tests", type=int, default=2000)
    parser.add_argument("--variant", default="C-TI-FF")
    args = parser.parse_args()
    print("| system | solutions | metric | success | held |")
    print("|---|---|---|---|---|")
    for name in args.systems:
        system = mbilqr.systems.BUILTIN[name]()
        memory = mbilqr.Memory.build(system, max(args.solutions), seed=0, progress=False)
        starts = system.sample_starts(args.tests, np.random.default_rng([0, 5, 0]))
        for size in args.solutions:
            for metric in ("ones", "q", "p"):
                weighted = prefix(memory, size).replace(weights=metric_weights(system, metric))
                result = mbilqr.evaluate(system, weighted.controller(args.variant), starts=starts)
                cells = []
                for hits in (result.success, result.held):
                    low, high = wilson(int(hits.sum()), result.n_tests)
                    cells.append(f"{100 * hits.mean():.1f} % [{100 * low:.1f}, {100 * high:.1f}]")
                print(f"| {name} | {size} | {metric} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
