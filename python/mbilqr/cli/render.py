"""``mbilqr render``: a video of closed-loop runs, one panel per controller, from one start."""

from __future__ import annotations

import argparse

from mbilqr.cli.types import Subparsers, count, positive, seed
from mbilqr.errors import InvalidArgumentError
from mbilqr.experiments.compare import CONTROLLERS, ControllerSpec, make_controller
from mbilqr.experiments.video import FORMATS, render_video
from mbilqr.memory import Memory, MemoryStore, system_of
from mbilqr.systems import System, load_system

__all__ = ["add_render", "parse_start"]


def parse_start(text: str) -> list[float]:
    """``X1,X2,...``: a start state in the system's features; InvalidArgumentError otherwise."""
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise InvalidArgumentError(f"--start {text!r}: give the features as numbers") from None


def _system(args: argparse.Namespace) -> tuple[System, MemoryStore | None]:
    """The system of --system, checked against --memory when one is given."""
    if args.memory is None:
        return load_system(args.system), None
    memory = Memory.load(args.memory)
    return system_of(memory, args.system), memory


def _render(args: argparse.Namespace) -> int:
    """Simulate, render and print what was written."""
    system, memory = _system(args)
    names = args.controllers or (["memory"] if memory is not None else ["mpc"])
    made = [make_controller(ControllerSpec.parse(n), system, memory, args.seed) for n in names]
    video = render_video(
        system,
        {m.label: m.controller for m in made},
        args.output,
        start=None if args.start is None else parse_start(args.start),
        seed=args.seed,
        steps=args.steps,
        width=args.width,
        height=args.height,
        fps=args.fps,
        overwrite=args.overwrite,
    )
    outcome = ", ".join(
        f"{label}: {'reached the goal' if ok else 'missed the goal'}"
        for label, ok in zip(video.labels, video.success, strict=True)
    )
    print(f"{video.path}: {video.frames} frames at {video.fps:.3g} fps ({outcome})")
    return 0


def add_render(sub: Subparsers) -> None:
    """Register ``mbilqr render``."""
    p = sub.add_parser(
        "render",
        help="render a video of controllers swinging a system up from one start",
        description=(
            "Simulate each controller from the same start and write a video with one panel "
            f"per controller ({' or '.join(FORMATS)}; .mp4 needs ffmpeg or imageio-ffmpeg). "
            "Rendering is offscreen with MuJoCo (MUJOCO_GL, default egl without a display). "
            f"A controller is NAME[:key=value,...], NAME one of {', '.join(CONTROLLERS)}."
        ),
    )
    p.add_argument("--system", required=True, help="a built-in name or a spec file")
    p.add_argument("--memory", help="a memory file (needed by memory, warm-mpc and the MLPs)")
    p.add_argument(
        "--controllers", nargs="+", help="the panels (default: memory with --memory, else mpc)"
    )
    p.add_argument("--start", help="the start state's features X1,X2,... (default: drawn)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the drawn start (default 0)")
    p.add_argument("--steps", type=count, help="control steps (default 2H)")
    p.add_argument("--width", type=count, default=320, help="panel width in pixels (320)")
    p.add_argument("--height", type=count, default=240, help="panel height in pixels (240)")
    p.add_argument("--fps", type=positive, default=25.0, help="frames per second, about (25)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing output file")
    p.add_argument("-o", "--output", required=True, help="the video file (.gif or .mp4)")
    p.set_defaults(func=_render)
