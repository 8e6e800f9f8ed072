"""The ``mbilqr reproduce`` and ``mbilqr evaluate`` subcommands."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

import mbilqr
from mbilqr import systems
from mbilqr.errors import InvalidArgumentError

__all__ = ["add_evaluate", "add_reproduce"]

if TYPE_CHECKING:
    Subparsers = argparse._SubParsersAction[argparse.ArgumentParser]


def _reproduce(args: argparse.Namespace) -> int:
    """Run the paper's experiment; print where the files are and the verdicts."""
    summary = mbilqr.reproduce(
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
    p.add_argument("--seeds", type=int, help="number of seeds (5; quick: 2)")
    p.add_argument("--sizes", type=int, nargs="+", help="memory sizes (1 2 5 ... 200)")
    p.add_argument("--tests", type=int, help="tests per seed and size (1000; quick: 200)")
    p.add_argument("--workers", type=int, help="build processes (default: all cores)")
    p.set_defaults(func=_reproduce)


def _system_of(memory: mbilqr.Memory) -> mbilqr.System:
    """The built-in system named in the memory's metadata."""
    name = memory.meta.get("system")
    if name not in systems.BUILTIN:
        raise InvalidArgumentError(
            f"the memory names the system {name!r}; evaluate knows {sorted(systems.BUILTIN)}"
        )
    return systems.BUILTIN[name]()


def _seconds(value: float | None) -> str:
    """``value`` s to two decimals, or "never"."""
    return "never" if value is None else f"{value:.2f} s"


def _evaluate(args: argparse.Namespace) -> int:
    """Evaluate one controller of a memory file; print a summary (or JSON)."""
    memory = mbilqr.Memory.load(args.memory)
    system = _system_of(memory)
    controller = memory.controller(args.variant, args.k, single_use=args.single_use)
    result = mbilqr.evaluate(
        system,
        controller,
        n_tests=args.tests,
        seed=args.seed,
        steps=args.steps,
        progress=not args.json,
    )
    summary: dict[str, Any] = {"memory": args.memory, "variant": args.variant, **result.summary()}
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    latency = result.latency
    print(
        f"{args.variant} on {system.name} ({len(memory)} exemplars): "
        f"success {100 * result.success_rate:.1f} %, held {100 * result.held_rate:.1f} % "
        f"of {result.n_tests} runs of {result.steps} steps\n"
        f"median time to goal {_seconds(summary['median_time_to_goal_s'])}; control step median "
        f"{latency.median_us:.2f} us, p99 {latency.p99_us:.2f} us; {result.wall_s:.2f} s"
    )
    return 0


def add_evaluate(sub: Subparsers) -> None:
    """Register ``mbilqr evaluate``."""
    p = sub.add_parser("evaluate", help="closed-loop success of a memory's controller")
    p.add_argument("memory", help="a memory file (.mbq)")
    p.add_argument("--variant", default="C-TI", choices=["A", "C-TD", "C-TI", "C-TI-FF"])
    p.add_argument("-k", type=int, default=1, help="neighbours (default 1)")
    p.add_argument("--single-use", action="store_true", help="each exemplar once per run")
    p.add_argument("--tests", type=int, default=1000, help="test runs (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed of the test starts (default 0)")
    p.add_argument("--steps", type=int, help="control steps per run (default 2H)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_evaluate)
