"""Which metric and which rule pick the better neighbour: plain Euclidean 1-NN against the
state cost's diag(Q) and the goal DARE's diag(P), and the value-based choice among the k
nearest under each metric, on the same random memories and the same held-out starts.

    .venv/bin/python benches/neighbour_metrics.py --solutions 20 50 --tests 2000

For each built-in system it builds one memory of the largest size (seed 0; smaller sizes are its
prefixes), then scores C-TI-FF with each metric's weights on starts from a stream no build uses:
the nearest exemplar's law (``selection="nearest"``, k = 1), and, for each k of ``--value-k``,
the law of the one of the k nearest of lowest predicted cost-to-go
``c_i(x) = V_i + V_x,i'dx + dx'V_xx,i dx / 2`` (``selection="value"``). It prints success and
held rates with 95 % Wilson intervals and the median control step.
"""

from __future__ import annotations

import argparse

import numpy as np

import mbilqr
from mbilqr.evaluation import wilson
from mbilqr.experiments.growth_study import prefix
from mbilqr.memory.growth import metric_weights


def _rules(value_k: list[int]) -> list[tuple[str, int]]:
    """The (selection, k) pairs scored: the nearest, then the value choice at each k."""
    return [("nearest", 1), *(("value", k) for k in value_k)]


def _cells(result: mbilqr.evaluation.Evaluation) -> list[str]:
    """Success and held rate with their 95 % Wilson intervals, and the median step."""
    cells = []
    for hits in (result.success, result.held):
        low, high = wilson(int(hits.sum()), result.n_tests)
        cells.append(f"{100 * hits.mean():.1f} % [{100 * low:.1f}, {100 * high:.1f}]")
    return [*cells, f"{result.timed.median_us:.2f}"]


def main() -> None:
    """Print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--systems", nargs="+", default=["pendulum", "cartpole", "acrobot"])
    parser.add_argument("--solutions", type=int, nargs="+", default=[20, 50])
    parser.add_argument("--tests", type=int, default=2000)
    parser.add_argument("--variant", default="C-TI-FF")
    parser.add_argument("--metrics", nargs="+", default=["ones", "q", "p"])
    parser.add_argument("--value-k", type=int, nargs="*", default=[4, 8, 16])
    args = parser.parse_args()
    print("| system | solutions | metric | rule | success | held | step (us) |")
    print("|---|---|---|---|---|---|---|")
    for name in args.systems:
        system = mbilqr.systems.BUILTIN[name]()
        memory = mbilqr.Memory.build(system, max(args.solutions), seed=0, progress=False)
        starts = system.sample_starts(args.tests, np.random.default_rng([0, 5, 0]))
        for size in args.solutions:
            for metric in args.metrics:
                weighted = prefix(memory, size).replace(weights=metric_weights(system, metric))
                for selection, k in _rules(args.value_k):
                    controller = weighted.controller(args.variant, k, selection=selection)
                    result = mbilqr.evaluate(system, controller, starts=starts)
                    rule = "nearest" if selection == "nearest" else f"value, k = {k}"
                    row = [name, str(size), metric, rule, *_cells(result)]
                    print("| " + " | ".join(row) + " |", flush=True)


if __name__ == "__main__":
    main()
