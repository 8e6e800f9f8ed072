"""``mbilqr build``: make (or resume making) a memory file."""

from __future__ import annotations

import argparse
import contextlib

from mbilqr.cli.info import describe
from mbilqr.cli.types import Subparsers, count, seed
from mbilqr.cli.workers import add_workers, executor_of
from mbilqr.memory import Memory
from mbilqr.systems import BUILTIN, load_system

__all__ = ["add_build"]


def _build(args: argparse.Namespace) -> int:
    """Build (or resume building) a memory file and print what it holds."""
    with contextlib.ExitStack() as stack:
        executor, batch = executor_of(args, stack)
        system = load_system(args.system)
        memory = Memory.build(
            system,
            args.solutions,
            seed=args.seed,
            executor=executor,
            progress=not args.no_progress,
            max_attempts=args.max_attempts,
            path=args.output,
            batch=batch,
        )
    info = describe(memory, args.output)
    print(
        f"{args.output}: {info['solutions']} {system.name} solutions kept of "
        f"{info['build']['tried']} attempts in {info['build']['seconds']:.1f} s "
        f"({len(memory)} exemplars)"
    )
    return 0


def add_build(sub: Subparsers) -> None:
    """Register ``mbilqr build``."""
    p = sub.add_parser(
        "build",
        help="build a memory of iLQR solutions (parallel, resumable)",
        description=(
            "Run iLQR from seeded random starts until SOLUTIONS of them reach the goal within "
            "eps, and save their exemplars to OUTPUT. Each attempt is journaled to "
            "OUTPUT.partial, so rerunning the same command after an interruption resumes. "
            "The result depends only on the system and the seed, not on the workers."
        ),
    )
    p.add_argument(
        "--system",
        required=True,
        help=f"a built-in system ({', '.join(sorted(BUILTIN))}) or a TOML spec file",
    )
    p.add_argument("--solutions", type=count, required=True, help="kept solutions to collect")
    p.add_argument("--seed", type=seed, default=0, help="random seed (default 0)")
    p.add_argument("-o", "--output", required=True, help="the memory file to write")
    add_workers(p, "one per CPU")
    p.add_argument("--max-attempts", type=count, help="stop with an error after this many attempts")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_build)
