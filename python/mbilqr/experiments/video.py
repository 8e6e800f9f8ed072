"""Videos of closed-loop runs, one panel per controller, all from the same start
(``mbilqr render``).

:func:`render_video` simulates each controller from the start with
:func:`mbilqr.evaluation.evaluate` (the same closed loop as every figure of mbilqr), keeps
every ``stride``-th state, ``stride = max(1, round(1 / (fps * dt)))``, so that the video plays
in real time at about ``fps`` frames a second, and renders them offscreen
(:func:`mbilqr.systems.render.render_frames`) in a child process, ``python -m
mbilqr.experiments.video JOB``. The child gets the caller's ``MUJOCO_GL``, or ``egl`` when it
is unset and no X display is set (MuJoCo reads it once, at import: module docs of
``systems.render``), so a missing or crashing GL driver ends the child with a clear
:class:`~mbilqr.errors.RenderError`, never the caller.

The panels stand side by side, each labelled with its controller and the time; a ``.gif`` is
written with Pillow, an ``.mp4`` (H.264) with ``ffmpeg`` from the PATH or from the
``imageio-ffmpeg`` package (the ``video`` extra). The file is written under a temporary name
beside the output and renamed into place, so a failed render leaves no partial file, and an
existing file is kept unless ``overwrite``.
"""

from __future__ import annotations

import errno
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count, positive
from mbilqr.checks import states as check_states
from mbilqr.controllers import ControllerProtocol
from mbilqr.errors import InvalidArgumentError, RenderError
from mbilqr.evaluation import evaluate
from mbilqr.systems import System

__all__ = ["FORMATS", "Video", "render_video"]

FORMATS = (".gif", ".mp4")
"""The video formats :func:`render_video` writes, by file suffix."""

FloatArray = npt.NDArray[np.float64]
UInt8Array = npt.NDArray[np.uint8]

_CHILD_SECONDS = 120.0
"""The child's time limit: this much plus 0.25 s per rendered frame."""


@dataclass(frozen=True)
class Video:
    """What :func:`render_video` wrote: the file, its frames (per panel), the frame rate,
    the panels' labels and, per panel, whether the run ended within eps of the goal."""

    path: Path
    frames: int
    fps: float
    labels: tuple[str, ...]
    success: tuple[bool, ...]


@dataclass(frozen=True)
class _Job:
    """What the child needs: the system, each panel's configurations (T, nq), labels, sizes,
    the time of each frame, the frame rate and where to write."""

    system: System
    qpos: tuple[FloatArray, ...]
    labels: tuple[str, ...]
    width: int
    height: int
    times: FloatArray
    fps: float
    out: Path
    ffmpeg: str | None


def render_video(
    system: System,
    controllers: Mapping[str, ControllerProtocol],
    out: str | os.PathLike[str],
    *,
    start: npt.ArrayLike | None = None,
    seed: int = 0,
    steps: int | None = None,
    width: int = 320,
    height: int = 240,
    fps: float = 25.0,
    overwrite: bool = False,
) -> Video:
    """Renders each of ``controllers`` (label -> controller) from ``start`` (features, n;
    default ``system.sample_starts(1, seed)[0]``) for ``steps`` control steps (default 2H) into
    ``out`` (.gif or .mp4), one ``width x height`` panel each (module docs).

    Raises InvalidArgumentError (no controller, another suffix, a bad size), FileExistsError
    (``out`` exists and not ``overwrite``), FileNotFoundError (its folder does not),
    RenderError (no OpenGL, no ffmpeg for .mp4, the encoder failed)."""
    path = Path(out)
    ffmpeg = _encoder(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(errno.ENOENT, "no such folder for the video", str(path.parent))
    if path.exists() and not overwrite:
        raise FileExistsError(errno.EEXIST, "exists; pass overwrite=True to replace it", str(path))
    if not controllers:
        raise InvalidArgumentError("render_video needs at least one controller")
    width, height, fps = count("width", width), count("height", height), positive("fps", fps)
    x0 = (
        system.sample_starts(1, seed)
        if start is None
        else check_states("start", start, system.state_dim)
    )
    if x0.shape[0] != 1:
        raise InvalidArgumentError(f"start must be one state, got {x0.shape[0]}")
    stride = max(1, round(1.0 / (fps * system.timestep)))
    panels, success = [], []
    for controller in controllers.values():
        run = evaluate(
            system, controller, starts=x0, steps=steps, latency_calls=0, keep_trajectories=True
        )
        assert run.trajectories is not None
        physics = system.features.physics(run.trajectories[0, ::stride])
        panels.append(physics[:, 1 : 1 + system.model.nq])
        success.append(bool(run.success[0]))
    times = np.arange(panels[0].shape[0], dtype=np.float64) * (stride * system.timestep)
    rate = 1.0 / (stride * system.timestep)
    job = _Job(system, tuple(panels), tuple(controllers), width, height, times, rate, path, ffmpeg)
    _run_child(job)
    return Video(path, len(times), rate, tuple(controllers), tuple(success))


def _encoder(path: Path) -> str | None:
    """None for a .gif (Pillow), the ffmpeg executable for an .mp4; errors otherwise."""
    if path.suffix.lower() not in FORMATS:
        raise InvalidArgumentError(
            f"{path}: the video must end in {' or '.join(FORMATS)}, not {path.suffix!r}"
        )
    if path.suffix.lower() == ".gif":
        return None
    found = shutil.which("ffmpeg")
    if found is None:
        try:
            import imageio_ffmpeg  # type: ignore[import-untyped]
        except ImportError:
            raise RenderError(
                "writing .mp4 needs ffmpeg on the PATH or the imageio-ffmpeg package "
                "(pip install 'mbilqr[video]'); write a .gif instead"
            ) from None
        found = str(imageio_ffmpeg.get_ffmpeg_exe())
    return found


def _run_child(job: _Job) -> None:
    """Renders and writes ``job`` in ``python -m mbilqr.experiments.video`` (module docs)."""
    env = dict(os.environ)
    if not env.get("MUJOCO_GL") and not env.get("DISPLAY"):
        env["MUJOCO_GL"] = "egl"
    frames = len(job.times) * len(job.qpos)
    with tempfile.TemporaryDirectory(prefix="mbilqr-render-") as folder:
        spec = Path(folder) / "job.pickle"
        spec.write_bytes(pickle.dumps(job))
        try:
            done = subprocess.run(
                [sys.executable, "-m", "mbilqr.experiments.video", str(spec)],
                env=env,
                capture_output=True,
                text=True,
                timeout=_CHILD_SECONDS + 0.25 * frames,
                check=False,
            )
        except subprocess.TimeoutExpired:
            raise RenderError(f"rendering {frames} frames took over the time limit") from None
    if done.returncode != 0:
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        reason = lines[-1] if lines else f"exit status {done.returncode}"
        raise RenderError(f"the renderer failed (MUJOCO_GL={env.get('MUJOCO_GL', '')!r}): {reason}")


def _compose(job: _Job) -> list[UInt8Array]:
    """The video's frames: the panels side by side, each labelled (Pillow's default font)."""
    from PIL import Image, ImageDraw

    from mbilqr.systems.render import render_frames

    rendered = [
        render_frames(job.system.model, q, width=job.width, height=job.height) for q in job.qpos
    ]
    out = []
    for t, time in enumerate(job.times):
        row = Image.fromarray(np.concatenate([panel[t] for panel in rendered], axis=1))
        draw = ImageDraw.Draw(row)
        for i, label in enumerate(job.labels):
            draw.text((i * job.width + 6, 4), label, fill=(0, 0, 0))
            draw.text((i * job.width + 6, job.height - 16), f"t = {time:.2f} s", fill=(0, 0, 0))
        out.append(np.asarray(row))
    return out


def _write(job: _Job, frames: list[UInt8Array]) -> None:
    """Writes ``frames`` to a temporary file beside ``job.out``, then renames it into place."""
    tmp = job.out.with_name(f".{job.out.name}.{os.getpid()}.tmp{job.out.suffix}")
    try:
        if job.ffmpeg is None:
            _write_gif(tmp, frames, job.fps)
        else:
            _write_mp4(tmp, frames, job.fps, job.ffmpeg)
        os.replace(tmp, job.out)
    finally:
        tmp.unlink(missing_ok=True)


def _write_gif(path: Path, frames: list[UInt8Array], fps: float) -> None:
    """An endlessly looping GIF at ``fps`` (Pillow)."""
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    images[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=images[1:],
        duration=round(1000.0 / fps),
        loop=0,
    )


def _write_mp4(path: Path, frames: list[UInt8Array], fps: float, ffmpeg: str) -> None:
    """An H.264 MP4 at ``fps``, raw RGB piped into ffmpeg (frames padded to even sizes)."""
    h, w = frames[0].shape[:2]
    pad = ((0, h % 2), (0, w % 2), (0, 0))
    data = b"".join(np.pad(f, pad, mode="edge").tobytes() for f in frames)
    command = [
        ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
        "-s", f"{w + w % 2}x{h + h % 2}", "-r", f"{fps:.6g}", "-i", "-",
        "-pix_fmt", "yuv420p", "-vcodec", "libx264", "-f", "mp4", str(path),
    ]  # fmt: skip
    done = subprocess.run(command, input=data, capture_output=True, check=False)
    if done.returncode != 0:
        raise RenderError(f"ffmpeg failed: {done.stderr.decode(errors='replace').strip()}")


def _child(spec: str) -> int:
    """The child's work: render and write the job pickled at ``spec``."""
    job: _Job = pickle.loads(Path(spec).read_bytes())
    try:
        _write(job, _compose(job))
    except RenderError as err:
        print(f"{err}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1]))
