"""The ``mbilqr build`` and ``mbilqr info`` subcommands: make a memory file, and describe one."""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
from concurrent.futures import Executor, ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from mbilqr.errors import BuildError, InvalidArgumentError
from mbilqr.memory import Memory
from mbilqr.system import System
from mbilqr.systems import BUILTIN

__all__ = ["add_build", "add_info", "describe", "load_system"]


def load_system(name: str) -> System:
    """A built-in system by name (``pendulum``, ``cartpole``, ``acrobot``) or the system of a
    TOML spec file; InvalidArgumentError when ``name`` is neither."""
    if name in BUILTIN:
        return BUILTIN[name]()
    if Path(name).is_file():
        return System.from_spec(name)
    raise InvalidArgumentError(
        f"--system must be one of {sorted(BUILTIN)} or a spec file; no file {name!r}"
    )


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


def _executor(
    args: argparse.Namespace, stack: contextlib.ExitStack
) -> tuple[Executor | None, int | None]:
    """The executor of ``--workers`` or ``--dask`` (None: the builder's default pool) and the
    attempts to keep in flight on it (None: the builder's default)."""
    if args.workers is not None and args.dask is not None:
        raise InvalidArgumentError("give --workers or --dask, not both")
    if args.workers is not None:
        if args.workers < 1:
            raise InvalidArgumentError(f"--workers must be >= 1, got {args.workers}")
        spawn = multiprocessing.get_context("spawn")
        return stack.enter_context(ProcessPoolExecutor(args.workers, mp_context=spawn)), None
    if args.dask is not None:
        return _dask_executor(args.dask, stack)
    return None, None


def _build(args: argparse.Namespace) -> int:
    """Build (or resume building) a memory file and print what it holds."""
    with contextlib.ExitStack() as stack:
        executor, batch = _executor(args, stack)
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


def add_build(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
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
    p.add_argument("--solutions", type=int, required=True, help="kept solutions to collect")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("-o", "--output", required=True, help="the memory file to write")
    p.add_argument("--workers", type=int, help="local worker processes (default: one per CPU)")
    p.add_argument("--dask", metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS")
    p.add_argument("--max-attempts", type=int, help="stop with an error after this many attempts")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_build)


def _file_version(path: str) -> int:
    """The format version stored in a memory file's header (bytes 8-11, little-endian)."""
    with open(path, "rb") as f:
        return int.from_bytes(f.read(12)[8:12], "little")


def _build_summary(meta: dict[str, Any]) -> dict[str, Any] | None:
    """The build statistics of a memory's metadata, or None when it was not built."""
    build = meta.get("build")
    if build is None:
        return None
    runtime = build["runtime"]
    tried = build["tried"]
    return {
        "seed": [segment[0] for segment in build["segments"]],
        "kept": build["kept"],
        "tried": tried,
        "share_kept": build["kept"] / tried if tried else None,
        "seconds": runtime["seconds"],
        "seconds_per_solve": runtime["solve_seconds"] / tried if tried else None,
        "worker_failures": runtime["worker_failures"],
        "resumed_attempts": runtime["resumed_attempts"],
        "executors": runtime["executors"],
    }


def describe(memory: Memory, path: str) -> dict[str, Any]:
    """What ``mbilqr info`` reports of the memory saved at ``path``, as JSON values."""
    meta = memory.meta
    return {
        "file": path,
        "format_version": _file_version(path),
        "bytes": Path(path).stat().st_size,
        "system": meta.get("system"),
        "dt": meta.get("dt"),
        "H": meta.get("H"),
        "eps": meta.get("eps"),
        "exemplars": len(memory),
        "solutions": int(np.unique(memory.solution_ids).size),
        "state_dim": memory.dim,
        "control_dim": memory.control_dim,
        "features": meta.get("features"),
        "lower": memory.lower.tolist(),
        "upper": memory.upper.tolist(),
        "ti_gains": memory.ti_gains is not None,
        "build": _build_summary(meta),
    }


def _text(info: dict[str, Any]) -> str:
    """The human-readable form of :func:`describe`."""
    lines = [
        f"file        {info['file']} (format version {info['format_version']}, "
        f"{info['bytes'] / 1e6:.2f} MB)",
        f"system      {info['system']} (dt {info['dt']} s, H {info['H']}, eps {info['eps']})",
        f"dimensions  n = {info['state_dim']} {info['features'] or ''}, "
        f"m = {info['control_dim']}, from {info['lower']} to {info['upper']}",
        f"exemplars   {info['exemplars']} from {info['solutions']} solutions "
        f"(TI gains: {'yes' if info['ti_gains'] else 'no'})",
    ]
    build = info["build"]
    if build is None:
        lines.append("build       no build log (not made by mbilqr build)")
        return "\n".join(lines)
    share = f"{100 * build['share_kept']:.1f} %" if build["share_kept"] is not None else "-"
    per_solve = build["seconds_per_solve"] or 0.0
    lines += [
        f"attempts    {build['kept']} kept of {build['tried']} tried ({share}), "
        f"seed {', '.join(map(str, build['seed']))}",
        f"build time  {build['seconds']:.1f} s wall, {per_solve:.3f} s per solve, "
        f"{build['worker_failures']} worker failures, "
        f"{build['resumed_attempts']} attempts resumed from a journal",
    ]
    return "\n".join(lines)


def _info(args: argparse.Namespace) -> int:
    """Print what a memory file holds."""
    info = describe(Memory.load(args.file), args.file)
    print(json.dumps(info, indent=2) if args.json else _text(info))
    return 0


def add_info(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``mbilqr info``."""
    p = sub.add_parser(
        "info",
        help="describe a memory file",
        description=(
            "Show a memory file's system, counts (exemplars, solutions, attempts), "
            "dimensions, build statistics and file format version."
        ),
    )
    p.add_argument("file", help="the memory file (.mbq)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    p.set_defaults(func=_info)
