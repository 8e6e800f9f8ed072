"""The ``--workers`` and ``--dask`` options of the commands that run work on an executor
(``build``, ``compare``)."""

from __future__ import annotations

import argparse
import contextlib
from concurrent.futures import Executor
from typing import Any

from mbilqr.cli.types import count
from mbilqr.errors import BuildError, InvalidArgumentError
from mbilqr.memory import local_pool

__all__ = ["add_workers", "executor_of"]


def add_workers(parser: argparse.ArgumentParser, default: str) -> None:
    """Add ``--workers N`` and ``--dask ADDRESS``; ``default`` says what runs without them."""
    parser.add_argument(
        "--workers", type=count, help=f"local worker processes (default: {default})"
    )
    parser.add_argument("--dask", metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS")


def _dask_executor(address: str, stack: contextlib.ExitStack) -> tuple[Executor, int]:
    """A Dask executor on the scheduler at ``address`` and twice its thread count; the client
    is closed with ``stack``."""
    try:
        from distributed import Client
    except ImportError as err:
        raise BuildError("--dask needs Dask: pip install 'mbilqr[dask]'") from err
    client: Any = stack.enter_context(Client(address))  # type: ignore[no-untyped-call]
    threads = sum(client.nthreads().values())
    return client.get_executor(pure=False), 2 * max(threads, 1)


def executor_of(
    args: argparse.Namespace, stack: contextlib.ExitStack
) -> tuple[Executor | None, int | None]:
    """The executor of ``--workers`` or ``--dask`` (None: neither was given), closed with
    ``stack``, and the tasks to keep in flight on it (None: the caller's default)."""
    if args.workers is not None and args.dask is not None:
        raise InvalidArgumentError("give --workers or --dask, not both")
    if args.workers is not None:
        return stack.enter_context(local_pool(args.workers)), None
    if args.dask is not None:
        return _dask_executor(args.dask, stack)
    return None, None
