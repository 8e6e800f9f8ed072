"""``mbilqr compare``: the controllers a user would pick instead of a memory, side by side."""

from __future__ import annotations

import argparse
import contextlib

from mbilqr.cli.types import Subparsers, count, seed
from mbilqr.cli.workers import add_workers, executor_of
from mbilqr.errors import InvalidArgumentError
from mbilqr.evaluation import KINDS
from mbilqr.experiments.compare import CONTROLLERS, DEFAULT_SIZES, compare
from mbilqr.memory import Memory, MemoryStore, system_of
from mbilqr.systems import System, load_system

__all__ = ["add_compare", "parse_disturbance"]


def parse_disturbance(text: str) -> tuple[str, tuple[float, ...]]:
    """``KIND`` (its default sizes) or ``KIND=S1,S2,...``; InvalidArgumentError otherwise."""
    kind, equals, sizes = text.partition("=")
    if kind not in KINDS:
        raise InvalidArgumentError(f"unknown disturbance {kind!r}; known: {', '.join(KINDS)}")
    if not equals:
        return kind, DEFAULT_SIZES[kind]
    try:
        return kind, tuple(float(s) for s in sizes.split(","))
    except ValueError:
        raise InvalidArgumentError(f"--disturbance {text!r}: sizes must be numbers") from None


def _systems(args: argparse.Namespace) -> list[tuple[System, MemoryStore | None]]:
    """The ``(system, memory)`` pairs of --system and --memory (given in the same order)."""
    memories = args.memory or []
    if memories and len(memories) != len(args.system):
        raise InvalidArgumentError(
            f"give one --memory per --system (got {len(args.system)} systems and "
            f"{len(memories)} memories)"
        )
    if not memories:
        return [(load_system(name), None) for name in args.system]
    pairs: list[tuple[System, MemoryStore | None]] = []
    for name, path in zip(args.system, memories, strict=True):
        memory = Memory.load(path)
        pairs.append((system_of(memory, name), memory))
    return pairs


def _compare(args: argparse.Namespace) -> int:
    """Run the comparison and print where its report is."""
    disturbances = dict(parse_disturbance(text) for text in args.disturbance or [])
    with contextlib.ExitStack() as stack:
        executor, _ = executor_of(args, stack)
        summary = compare(
            _systems(args),
            args.output,
            controllers=args.controllers,
            tests=args.tests,
            slow_tests=args.slow_tests,
            disturbances=disturbances,
            seed=args.seed,
            steps=args.steps,
            progress=args.progress,
            executor=executor,
        )
    print(
        f"{args.output}/report.md: {len(summary['rows'])} rows in {summary['wall_s']:.0f} s "
        f"({', '.join(dict.fromkeys(r['controller'] for r in summary['rows']))})"
    )
    return 0


def add_compare(sub: Subparsers) -> None:
    """Register ``mbilqr compare``."""
    p = sub.add_parser(
        "compare",
        help="compare the memory with LQR, energy swing-up and MPC, under disturbances",
        description=(
            "Evaluate controllers on the same test starts of each system, undisturbed and "
            "under each disturbance, and write results.json, results.csv, report.md and plots "
            "to OUTPUT. A controller is NAME[:key=value,...], NAME one of "
            f"{', '.join(CONTROLLERS)} (e.g. mpc:horizon=40,iterations=1). A disturbance is "
            f"KIND or KIND=S1,S2,..., KIND one of {', '.join(KINDS)} (noise: a share of the "
            "control range; observation: joint units; push: a velocity kick every 2 s on the "
            "last joint; mass, length, damping: scale factors of the simulated model)."
        ),
    )
    p.add_argument(
        "--system",
        action="append",
        required=True,
        help="a built-in name or a spec file (repeat for several systems)",
    )
    p.add_argument(
        "--memory", action="append", help="the memory file of each --system, in the same order"
    )
    p.add_argument(
        "--controllers", nargs="+", help="controllers to compare (default: every one that applies)"
    )
    p.add_argument("--tests", type=count, default=1000, help="test starts (default 1000)")
    p.add_argument(
        "--slow-tests",
        type=count,
        default=200,
        help="test starts of stateful controllers, MPC (default 200)",
    )
    p.add_argument(
        "--disturbance", action="append", help="KIND or KIND=S1,S2 (repeatable; default none)"
    )
    p.add_argument("--seed", type=seed, default=0, help="seed of starts and noise (default 0)")
    p.add_argument("--steps", type=count, help="control steps per run (default 2H)")
    p.add_argument("--progress", action="store_true", help="show a progress bar per run")
    add_workers(p, "none: MPC runs in this process")
    p.add_argument("-o", "--output", required=True, help="the output folder")
    p.set_defaults(func=_compare)
