"""``mbilqr grow``: grow a memory where its controller fails, and report what it bought."""

from __future__ import annotations

import argparse
import contextlib
from pathlib import Path

from mbilqr.cli.types import Subparsers, add_selection, count, natural, seed
from mbilqr.controllers import VARIANTS
from mbilqr.experiments.growth_study import growth_study
from mbilqr.memory import Memory, local_pool
from mbilqr.systems import BUILTIN, load_system

__all__ = ["add_grow"]


def _share(text: str) -> float:
    """An argument type: a number strictly between 0 and 1."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0 < value < 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1), got {text}")
    return value


def _grow(args: argparse.Namespace) -> int:
    """Grow, study, print the summary."""
    system = load_system(args.system)
    start = None if args.start is None else Memory.load(args.start)
    with contextlib.ExitStack() as stack:
        executor = None if args.workers is None else stack.enter_context(local_pool(args.workers))
        summary = growth_study(
            system,
            args.report if args.report is not None else Path(args.output).with_suffix(""),
            output=args.output,
            start=start,
            seed=args.seed,
            tests=args.tests,
            baseline=not args.no_baseline,
            weights=args.weights,
            executor=executor,
            progress=not args.no_progress,
            target=args.target,
            confidence=args.confidence,
            max_solutions=args.max_solutions,
            initial=args.initial,
            variant=args.variant,
            k=args.k,
            selection=args.selection,
            criterion=args.criterion,
            validation=args.validation,
            accept_each=args.accept_each,
        )
    last = summary["growth"][-1]
    low, high = last["success_ci95"]
    print(
        f"{args.output}: {last['solutions']} {system.name} solutions in {summary['rounds']} "
        f"rounds, {summary['grow_wall_s']:.0f} s; held-out success "
        f"{100 * last['success_rate']:.1f} % [{100 * low:.1f}, {100 * high:.1f}], held "
        f"{100 * last['held_rate']:.1f} % of {last['tests']}"
        + ("" if summary["covered"] else " (target not shown: a budget ran out)")
    )
    return 0


def add_grow(sub: Subparsers) -> None:
    """Register ``mbilqr grow``."""
    p = sub.add_parser(
        "grow",
        help="grow a memory where its controller fails, until a coverage is shown",
        description=(
            "Start from a memory (--from) or a small random build, and add iLQR solutions "
            "from the starts where the memory's controller fails, until N fresh random starts "
            "in a row succeed (N = ceil(ln(1 - confidence) / ln(target))) or a budget runs "
            "out. Saves the memory to OUTPUT after every round (rerun to resume) and writes "
            "results.json, report.md and figures to --report."
        ),
    )
    p.add_argument(
        "--system", required=True, help=f"a built-in ({', '.join(sorted(BUILTIN))}) or a spec"
    )
    p.add_argument("--from", dest="start", help="a memory file to grow (default: a new build)")
    p.add_argument("--target", type=_share, default=0.99, help="success share (default 0.99)")
    p.add_argument("--confidence", type=_share, default=0.95, help="(default 0.95)")
    p.add_argument("--max-solutions", type=count, default=200, help="budget (default 200)")
    p.add_argument("--initial", type=count, default=10, help="random solutions to start from")
    p.add_argument("--variant", default="C-TI-FF", choices=list(VARIANTS))
    p.add_argument("-k", type=count, default=1, help="neighbours of the probes (default 1)")
    add_selection(p)
    p.add_argument(
        "--criterion",
        default="held",
        choices=["held", "success"],
        help="what a probe must achieve (default held: inside eps for the last second)",
    )
    p.add_argument(
        "--validation",
        type=natural,
        help="judge new solutions on this many fixed validation starts (default max(300, N) "
        "for N probes a round; 0: on the round's own probes)",
    )
    p.add_argument(
        "--accept-each",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="apply the acceptance rule to each new solution in turn (default), or to a "
        "round's solutions together",
    )
    p.add_argument(
        "--weights",
        default="q",
        choices=["q", "p", "ones"],
        help="metric weights: diag(Q), the goal DARE's diag(P), or ones (default q)",
    )
    p.add_argument("--seed", type=seed, default=0, help="random seed (default 0)")
    p.add_argument("--tests", type=count, default=2000, help="held-out starts (default 2000)")
    p.add_argument("--no-baseline", action="store_true", help="skip the random-sampling curve")
    p.add_argument("--workers", type=count, help="local worker processes (default: one a CPU)")
    p.add_argument("-o", "--output", required=True, help="the memory file to write")
    p.add_argument("--report", help="the report folder (default: OUTPUT without its suffix)")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.set_defaults(func=_grow)
