"""``mbilqr evaluate``: the closed-loop success of a memory's controller on its own system."""

from __future__ import annotations

import argparse
import json
from typing import Any

from mbilqr.cli.types import Subparsers, add_selection, count, seed
from mbilqr.controllers import VARIANTS
from mbilqr.evaluation import evaluate
from mbilqr.memory import Memory, system_of

__all__ = ["add_evaluate"]


def _seconds(value: float | None) -> str:
    """``value`` s to two decimals, or "never"."""
    return "never" if value is None else f"{value:.2f} s"


def _evaluate(args: argparse.Namespace) -> int:
    """Evaluate one controller of a memory file on the memory's system; print a summary."""
    memory = Memory.load(args.memory)
    system = system_of(memory, args.system)
    controller = memory.controller(
        args.variant, args.k, single_use=args.single_use, selection=args.selection
    )
    result = evaluate(
        system,
        controller,
        n_tests=args.tests,
        seed=args.seed,
        steps=args.steps,
        progress=not args.json,
    )
    summary: dict[str, Any] = {
        "memory": args.memory,
        "variant": args.variant,
        "k": args.k,
        "selection": args.selection,
        **result.summary(),
    }
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    latency = result.timed
    rule = f", the value choice among {args.k}" if args.selection == "value" else ""
    print(
        f"{args.variant}{rule} on {system.name} ({len(memory)} exemplars): "
        f"success {100 * result.success_rate:.1f} %, held {100 * result.held_rate:.1f} % "
        f"of {result.n_tests} runs of {result.steps} steps\n"
        f"median time to goal {_seconds(summary['median_time_to_goal_s'])}; control step median "
        f"{latency.median_us:.2f} us, p99 {latency.p99_us:.2f} us; {result.wall_s:.2f} s"
    )
    return 0


def add_evaluate(sub: Subparsers) -> None:
    """Register ``mbilqr evaluate``."""
    p = sub.add_parser(
        "evaluate",
        help="closed-loop success of a memory's controller",
        description=(
            "Run a memory's controller in closed loop from random starts of its system. The "
            "memory records the system it was built on (a built-in or a spec file); --system "
            "names another one, which must have the same settings."
        ),
    )
    p.add_argument("memory", help="a memory file (.mbq)")
    p.add_argument(
        "--system", help="the system: a built-in name or a spec file (default: the memory's own)"
    )
    p.add_argument("--variant", default="C-TI", choices=list(VARIANTS))
    p.add_argument("-k", type=count, default=1, help="neighbours (default 1)")
    add_selection(p)
    p.add_argument("--single-use", action="store_true", help="each exemplar once per run")
    p.add_argument("--tests", type=count, default=1000, help="test runs (default 1000)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the test starts (default 0)")
    p.add_argument("--steps", type=count, help="control steps per run (default 2H)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_evaluate)
