"""``mbilqr info``: what a memory file holds and how it was built."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from mbilqr.cli.types import Subparsers
from mbilqr.memory import Memory

__all__ = ["add_info", "describe"]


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
        "value_terms": memory.values is not None,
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
        f"(TI gains: {'yes' if info['ti_gains'] else 'no'}, "
        f"value terms: {'yes' if info['value_terms'] else 'no'})",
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


def add_info(sub: Subparsers) -> None:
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
