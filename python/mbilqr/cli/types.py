"""What the command modules share: the parser class (its errors are one line on stderr) and
the argument types that check counts and seeds as they are parsed."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn, TypeAlias

from mbilqr.controllers import SELECTIONS

__all__ = ["Parser", "Subparsers", "add_selection", "count", "natural", "positive", "seed"]


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line, ``mbilqr <command>: error: ...``, on
    stderr, with exit status 2."""

    def error(self, message: str) -> NoReturn:
        """Prints ``message`` as one line and exits with status 2."""
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


Subparsers: TypeAlias = "argparse._SubParsersAction[Parser]"
"""The subparsers object that each ``add_<command>`` registers its parser on."""


def _integer(text: str, minimum: int) -> int:
    """``text`` as an int >= ``minimum``, else ``argparse.ArgumentTypeError``."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
    return value


def count(text: str) -> int:
    """An argument type: an integer >= 1."""
    return _integer(text, 1)


def natural(text: str) -> int:
    """An argument type: an integer >= 0."""
    return _integer(text, 0)


def seed(text: str) -> int:
    """An argument type: a random seed, an integer >= 0."""
    return natural(text)


def positive(text: str) -> float:
    """An argument type: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def add_selection(parser: argparse.ArgumentParser) -> None:
    """The ``--selection`` option of the commands that run a memory's controller."""
    parser.add_argument(
        "--selection",
        default="nearest",
        choices=list(SELECTIONS),
        help="the average of the k nearest, or the one of lowest predicted cost-to-go "
        "(default nearest)",
    )
