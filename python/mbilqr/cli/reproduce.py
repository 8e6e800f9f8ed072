"""``mbilqr reproduce``: the paper's experiment, its figures and report."""

from __future__ import annotations

import argparse

from mbilqr.cli.types import Subparsers, count
from mbilqr.experiments import reproduce

__all__ = ["add_reproduce"]


def _reproduce(args: argparse.Namespace) -> int:
    """Run the paper's experiment; print where the files are and the verdicts."""
    summary = reproduce(
        args.output,
        quick=args.quick,
        seeds=args.seeds,
        sizes=args.sizes,
        tests=args.tests,
        fresh=args.fresh,
        workers=args.workers,
    )
    for claim in summary["claims"]:
        print(f"[{claim['verdict']}] {claim['claim']}: {claim['measured']}")
    print(f"results, figures and report.md written to {args.output}/")
    return 0


def add_reproduce(sub: Subparsers) -> None:
    """Register ``mbilqr reproduce``."""
    p = sub.add_parser("reproduce", help="the paper's experiment: success rates, figures, report")
    p.add_argument("--quick", action="store_true", help="2 seeds, up to 20 solutions, 200 tests")
    p.add_argument("--fresh", action="store_true", help="rebuild cached memories")
    p.add_argument("-o", "--output", default="reproduction", help="output folder (reproduction)")
    p.add_argument("--seeds", type=count, help="number of seeds (5; quick: 2)")
    p.add_argument("--sizes", type=count, nargs="+", help="memory sizes (1 2 5 ... 200)")
    p.add_argument("--tests", type=count, help="tests per seed and size (1000; quick: 200)")
    p.add_argument("--workers", type=count, help="build processes (default: all cores)")
    p.set_defaults(func=_reproduce)
