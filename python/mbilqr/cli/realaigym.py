"""``mbilqr realaigym``: the RealAIGym double-pendulum arena. ``score`` runs a memory through
the benchmark's protocols and writes the report; ``grow`` builds the arena memory of a robot
(docs/realaigym.md)."""

from __future__ import annotations

import argparse
import contextlib
import sys
import time

from mbilqr.cli.types import Subparsers, seed
from mbilqr.cli.workers import add_workers, executor_of
from mbilqr.controllers import DoublePendulumController
from mbilqr.controllers.double_pendulum import VELOCITIES
from mbilqr.errors import InvalidArgumentError
from mbilqr.experiments.realaigym.recipe import Recipe, grow_arena
from mbilqr.experiments.realaigym.report import (
    PROTOCOLS,
    SEEDS,
    check_output,
    score,
    write_report,
)
from mbilqr.memory import Memory
from mbilqr.systems.realaigym import ROBOTS

__all__ = ["add_realaigym"]


def _score(args: argparse.Namespace) -> int:
    """Score a memory in the arena and write the report."""
    out = check_output(args.output, args.overwrite)
    controller = DoublePendulumController.load(args.memory, velocity=args.velocity)
    if controller.robot != args.robot:
        raise InvalidArgumentError(
            f"{args.memory} is a memory of the {controller.robot}, not of the {args.robot}"
        )
    memory = Memory.load(args.memory)
    protocols = PROTOCOLS if args.protocol == "all" else (args.protocol,)
    began = time.perf_counter()
    results = score(args.robot, controller, protocols, tuple(args.seeds))
    about = {
        "memory": args.memory,
        "exemplars": len(memory),
        "solutions": len(set(memory.solution_ids.tolist())),
        "law": controller.arena_settings,
        "anchors": memory.meta.get("realaigym_anchors", []),
    }
    write_report(out, results, about)
    summary = []
    if "performance" in results:
        summary.append(f"performance {results['performance']['score']:.3f}")
    if "robustness" in results:
        summary.append(f"robustness {results['robustness']['score']:.3f}")
    if "global" in results:
        summary.append(
            "global " + ", ".join(f"{r['score']:.3f} (seed {r['seed']})" for r in results["global"])
        )
    print(
        f"{args.robot}: {'; '.join(summary)}; {time.perf_counter() - began:.0f} s; "
        f"report in {out}/report.md",
        file=sys.stderr,
    )
    return 0


def _grow(args: argparse.Namespace) -> int:
    """Grow the arena memory of a robot."""
    recipe = Recipe(minutes=args.minutes, seed=args.seed)
    with contextlib.ExitStack() as stack:
        executor, _ = executor_of(args, stack)
        memory = grow_arena(
            args.robot, args.output, recipe, executor=executor, overwrite=args.overwrite
        )
    print(f"{args.output}: {len(memory)} exemplars", file=sys.stderr)
    return 0


def add_realaigym(sub: Subparsers) -> None:
    """Register ``mbilqr realaigym score`` and ``mbilqr realaigym grow``."""
    p = sub.add_parser(
        "realaigym",
        help="the RealAIGym double-pendulum arena (score a memory, grow one)",
        description="The RealAIGym double-pendulum benchmark (docs/realaigym.md).",
    )
    verbs = p.add_subparsers(dest="verb", required=True, parser_class=type(p))
    s = verbs.add_parser(
        "score",
        help="run a memory through the benchmark's protocols",
        description=(
            "Run a memory's arena controller through the v2 performance, v2 robustness and v3 "
            "global-policy protocols, simulated at 500 Hz, and write report.md, results.json "
            "and global_policy.png to a folder."
        ),
    )
    s.add_argument("--robot", required=True, choices=ROBOTS)
    s.add_argument("--memory", required=True, help="a memory file (.mbq) of that robot")
    s.add_argument("-o", "--output", required=True, help="the report folder")
    s.add_argument(
        "--protocol",
        default="all",
        choices=[*PROTOCOLS, "all"],
        help="which protocol to run (default all)",
    )
    s.add_argument(
        "--seeds",
        type=seed,
        nargs="+",
        default=list(SEEDS),
        help=f"the global protocol's seeds (default {' '.join(map(str, SEEDS))})",
    )
    s.add_argument(
        "--velocity",
        choices=VELOCITIES,
        default=None,
        help="the velocities the law sees: the measured ones, or differenced from the measured "
        "angles (default: the memory's setting, measured unless it records one)",
    )
    s.add_argument("--overwrite", action="store_true", help="replace an existing report folder")
    s.set_defaults(func=_score)
    g = verbs.add_parser(
        "grow",
        help="grow the arena memory of a robot",
        description=(
            "Grow one global memory of a robot for all three protocols within a time budget "
            "(docs/realaigym.md gives the recipe)."
        ),
    )
    g.add_argument("--robot", required=True, choices=ROBOTS)
    g.add_argument("-o", "--output", required=True, help="the memory file to write (.mbq)")
    g.add_argument(
        "--minutes", type=float, default=Recipe.minutes, help="the wall-time budget (default 30)"
    )
    g.add_argument("--seed", type=seed, default=0, help="the growth's seed (default 0)")
    g.add_argument("--overwrite", action="store_true", help="replace an existing memory file")
    add_workers(g, "all cores")
    g.set_defaults(func=_grow)
