"""``mbilqr prune``: remove a memory's redundant exemplars within a tolerance, and report."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from mbilqr.cli.types import Subparsers, count, natural, seed
from mbilqr.controllers import VARIANTS
from mbilqr.errors import MemoryFileExistsError
from mbilqr.experiments.pruning_study import pruning_study
from mbilqr.memory import Memory, local_pool, system_of
from mbilqr.memory.pruning import METHODS, PruneSettings

__all__ = ["add_prune"]


def _number(text: str) -> float:
    """An argument type: a number (its range is the pruning's to check)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _prune(args: argparse.Namespace) -> int:
    """Prune, study, print the summary."""
    settings = PruneSettings(
        tolerance=args.tolerance,
        method=args.method,
        variant=args.variant,
        basin_tails=args.basin_tails,
        validation=args.validation,
        clip=args.clip,
        segment_steps=args.segment_steps,
        confirmation=args.confirmation,
    )
    settings.check()
    if Path(args.output).exists() and not args.overwrite:
        raise MemoryFileExistsError(f"{args.output} exists; pass --overwrite to replace it")
    memory = Memory.load(args.memory)
    system = system_of(memory, args.system)
    with contextlib.ExitStack() as stack:
        executor = None if args.workers is None else stack.enter_context(local_pool(args.workers))
        summary = pruning_study(
            system,
            memory,
            args.report if args.report is not None else Path(args.output).with_suffix(""),
            output=args.output,
            overwrite=args.overwrite,
            seed=args.seed,
            tests=args.tests,
            executor=executor,
            settings=settings,
        )
    before, after = summary["unpruned"], summary["pruned"]
    print(
        f"{args.output}: {after['exemplars']} of {before['exemplars']} exemplars kept "
        f"({before['exemplars'] / after['exemplars']:.1f}x fewer) in "
        f"{summary['prune_wall_s']:.0f} s; held-out success {100 * before['success_rate']:.2f}"
        f" -> {100 * after['success_rate']:.2f} %, held {100 * before['held_rate']:.2f} -> "
        f"{100 * after['held_rate']:.2f} % of {after['tests']}"
    )
    return 0


def add_prune(sub: Subparsers) -> None:
    """Register ``mbilqr prune``."""
    p = sub.add_parser(
        "prune",
        help="remove redundant exemplars while success and held stay within a tolerance",
        description=(
            "Remove exemplars of MEMORY while the success and held rates of its controller on "
            "validation starts stay within TOLERANCE of the unpruned memory's, save the pruned "
            "memory to OUTPUT (with which exemplars were removed and why in its metadata) and "
            "write results.json, report.md and pruning_curve.png to --report."
        ),
    )
    p.add_argument("memory", help="a memory file (.mbq)")
    p.add_argument("-o", "--output", required=True, help="the pruned memory file to write")
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it exists")
    p.add_argument(
        "--system", help="the system: a built-in name or a spec file (default: the memory's own)"
    )
    p.add_argument(
        "--tolerance", type=_number, default=0.005, help="rate that may be lost, in [0, 1)"
    )
    p.add_argument("--method", default="redundancy", choices=list(METHODS))
    p.add_argument("--variant", default="C-TI-FF", choices=list(VARIANTS))
    p.add_argument(
        "--basin-tails",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="drop each solution's tail inside the verified goal basin and add the goal LQR "
        "as an exemplar (default on)",
    )
    p.add_argument(
        "--clip",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="compare the laws after the clip to the bounds (default), or before it",
    )
    p.add_argument("--validation", type=count, default=1000, help="validation starts")
    p.add_argument(
        "--confirmation",
        type=natural,
        default=PruneSettings.confirmation,
        help="starts that confirm the method's result, undoing its last steps while it is not "
        "within the tolerance there (0: none)",
    )
    p.add_argument(
        "--segment-steps",
        type=count,
        default=PruneSettings.segment_steps,
        help="steps of a piece of the segments method",
    )
    p.add_argument("--tests", type=count, default=2000, help="held-out starts of the report")
    p.add_argument("--seed", type=seed, default=0, help="random seed (default 0)")
    p.add_argument("--workers", type=count, help="local worker processes for the evaluations")
    p.add_argument("--report", help="the report folder (default: OUTPUT without its suffix)")
    p.set_defaults(func=_prune)
