"""The ``mbilqr`` command line: one module per command.

Each command's module has a function ``add_<name>(subparsers)`` that registers its parser and
sets ``func`` to the handler; :func:`main` dispatches to it. A handler returns the exit status;
an mbilqr error, or a file that cannot be read or written, is printed to stderr as
``mbilqr: error: ...`` with exit status 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from mbilqr._core import __version__
from mbilqr.cli.build import add_build
from mbilqr.cli.compare import add_compare
from mbilqr.cli.demo import add_demo
from mbilqr.cli.evaluate import add_evaluate
from mbilqr.cli.grow import add_grow
from mbilqr.cli.info import add_info
from mbilqr.cli.prune import add_prune
from mbilqr.cli.realaigym import add_realaigym
from mbilqr.cli.render import add_render
from mbilqr.cli.reproduce import add_reproduce
from mbilqr.cli.types import Parser, Subparsers
from mbilqr.errors import MbilqrError

__all__ = ["SUBCOMMANDS", "build_parser", "main"]

Handler = Callable[[argparse.Namespace], int]


SUBCOMMANDS: list[Callable[[Subparsers], None]] = [
    add_demo,
    add_reproduce,
    add_evaluate,
    add_build,
    add_grow,
    add_prune,
    add_compare,
    add_render,
    add_realaigym,
    add_info,
]


def build_parser() -> Parser:
    """The parser with every registered subcommand."""
    parser = Parser(
        prog="mbilqr",
        description="Memory-based global iterative LQR: build, evaluate and reproduce.",
    )
    parser.add_argument("--version", action="version", version=__version__)
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for add in SUBCOMMANDS:
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mbilqr`` script."""
    args = build_parser().parse_args(argv)
    handler: Handler = args.func
    try:
        return handler(args)
    except (MbilqrError, OSError) as err:
        print(f"mbilqr: error: {err}", file=sys.stderr)
        return 2
