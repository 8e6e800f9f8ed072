"""``render_video`` and ``mbilqr render``: the frames show the simulated run (the cart's pixel
position against MuJoCo's qpos), the sizes and frame counts, the .mp4 through ffmpeg, and the
failures (no OpenGL, no encoder, an existing file) as clear errors that leave no file."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import imageio_ffmpeg  # type: ignore[import-untyped]
import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
import pytest
from PIL import Image

import mbilqr
from mbilqr.cli import main
from mbilqr.controllers import BatchController
from mbilqr.errors import InvalidArgumentError, RenderError
from mbilqr.experiments.video import render_video
from mbilqr.systems.render import BACKGROUND

pytestmark = pytest.mark.slow


class Push(BatchController):
    """A constant control ``u`` for every row."""

    def __init__(self, u: float) -> None:
        self.u = u

    def batch(self, X: npt.ArrayLike) -> npt.NDArray[np.float64]:
        return np.full((np.atleast_2d(X).shape[0], 1), self.u)


@pytest.fixture(scope="module")
def cartpole() -> mbilqr.System:
    return mbilqr.systems.cartpole()


def _frames(path: Path) -> list[npt.NDArray[np.uint8]]:
    with Image.open(path) as gif:
        out = []
        for i in range(gif.n_frames):
            gif.seek(i)
            out.append(np.asarray(gif.convert("RGB")))
        return out


def _cart_columns(frame: npt.NDArray[np.uint8], row: int) -> float:
    """The mean column of the orange (cart) pixels on ``row``."""
    orange = (frame[row, :, 0] > 150) & (frame[row, :, 2] < 100)
    assert orange.any()
    return float(np.flatnonzero(orange).mean())


def test_the_frames_show_the_simulated_cart(cartpole: mbilqr.System, tmp_path: Path) -> None:
    start = cartpole.to_features(np.zeros(2), np.zeros(2))
    steps, out = 25, tmp_path / "push.gif"
    video = render_video(
        cartpole, {"push": Push(0.3)}, out, start=start, steps=steps, width=200, height=150
    )
    frames = _frames(out)
    stride = max(1, round(1.0 / (25.0 * cartpole.timestep)))
    assert len(frames) == video.frames == len(range(0, steps + 1, stride))
    assert frames[0].shape == (150, 200, 3)
    # the cart's x in plain MuJoCo under the same constant push
    data = mujoco.MjData(cartpole.model)
    xs = [0.0]
    for _ in range(steps):
        data.ctrl[:] = 0.3
        mujoco.mj_step(cartpole.model, data)
        xs.append(float(data.qpos[0]))
    # a pinhole camera looking across the plane of motion maps x linearly onto columns
    cart_row = 75  # the camera looks at the cart's height, the middle row
    columns = [_cart_columns(f, cart_row) for f in frames]
    x = np.array(xs[::stride])
    slope, offset = np.polyfit(x, columns, 1)
    assert slope > 10 and np.abs(slope * x + offset - columns).max() < 1.5
    assert x[-1] > 0.3  # the cart moved far enough for the fit to mean something


def test_panels_stand_side_by_side(cartpole: mbilqr.System, tmp_path: Path) -> None:
    out = tmp_path / "two.gif"
    video = render_video(
        cartpole,
        {"left": Push(1.0), "right": Push(-1.0)},
        out,
        seed=3,
        steps=10,
        width=120,
        height=90,
        fps=10,
    )
    frames = _frames(out)
    assert frames[0].shape == (90, 240, 3) and video.labels == ("left", "right")
    assert video.fps == pytest.approx(1.0 / (3 * cartpole.timestep))
    left, right = frames[-1][:, :120], frames[-1][:, 120:]
    assert not np.array_equal(left, right)  # opposite pushes end in other places
    assert (frames[0] == BACKGROUND).all(axis=-1).mean() > 0.5


def test_an_mp4_has_every_frame(cartpole: mbilqr.System, tmp_path: Path) -> None:
    out = tmp_path / "run.mp4"
    video = render_video(cartpole, {"push": Push(0.5)}, out, steps=20, width=101, height=75)
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(out))
    assert frames == video.frames == 21


def test_no_opengl_is_a_render_error_and_leaves_no_file(
    cartpole: mbilqr.System, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("MUJOCO_GL", "disable")
    with pytest.raises(RenderError, match="cannot render"):
        render_video(cartpole, {"push": Push(0.1)}, tmp_path / "x.gif", steps=3)
    assert list(tmp_path.iterdir()) == []


def test_an_mp4_without_ffmpeg_is_a_render_error(
    cartpole: mbilqr.System, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(RenderError, match="ffmpeg"):
        render_video(cartpole, {"push": Push(0.1)}, tmp_path / "x.mp4", steps=3)


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"out": "x.avi"}, InvalidArgumentError),
        ({"controllers": {}}, InvalidArgumentError),
        ({"fps": 0.0}, InvalidArgumentError),
        ({"width": 0}, InvalidArgumentError),
        ({"start": [0.0, 1.0]}, mbilqr.ShapeError),
        ({"start": [[0.0] * 5, [0.0] * 5]}, InvalidArgumentError),
    ],
)
def test_bad_arguments_are_typed_errors(
    cartpole: mbilqr.System, tmp_path: Path, kwargs: dict[str, Any], error: type[Exception]
) -> None:
    args: dict[str, Any] = {"controllers": {"push": Push(0.1)}, "out": "x.gif", **kwargs}
    out = tmp_path / args.pop("out")
    with pytest.raises(error):
        render_video(cartpole, args.pop("controllers"), out, steps=3, **args)
    assert not out.exists()


def test_a_missing_folder_is_a_file_not_found_error(
    cartpole: mbilqr.System, tmp_path: Path
) -> None:
    with pytest.raises(FileNotFoundError) as info:
        render_video(cartpole, {"push": Push(0.1)}, tmp_path / "no" / "x.gif", steps=3)
    assert info.value.filename == str(tmp_path / "no")


def test_the_cli_keeps_an_existing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "lqr.gif"
    argv = ["render", "--system", "pendulum", "--controllers", "lqr", "--fps", "50"]
    argv += ["--steps", "5", "-o", str(out)]
    assert main(argv) == 0
    assert f"{out}: 6 frames" in capsys.readouterr().out
    before = out.read_bytes()
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert "exists" in captured.err and len(captured.err.strip().splitlines()) == 1
    assert out.read_bytes() == before
    assert main([*argv, "--overwrite", "--steps", "2"]) == 0
    assert len(_frames(out)) == 3
