"""Offscreen pictures of a system's configurations with MuJoCo's renderer.

MuJoCo chooses its OpenGL backend from ``MUJOCO_GL`` (``egl``, ``osmesa``, ``glfw``) once, when
``mujoco`` is first imported, and a headless process that imported it without one cannot
render. :func:`render_frames` renders in the calling process; ``mbilqr.experiments.video``
calls it in a child process whose ``MUJOCO_GL`` it sets, so that a missing or crashing GL
driver never takes the caller down.

The camera looks along the world's y axis (every built-in system moves in the x-z plane) at
the root of the first moving body at qpos = 0 (the pivot, or the cart), from 3 times the
model's reach (the farthest point of a moving geom's bounding sphere or of a moving body's
centre of mass from that point, at least 0.25 m), so that the chain fits hanging and upright.
A headlight lights the scene (the built-in models declare no lights); the moving bodies are
drawn orange, the world's geoms dark grey, on a light background.
"""

from __future__ import annotations

import copy

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.errors import RenderError, ShapeError

__all__ = ["render_frames"]

UInt8Array = npt.NDArray[np.uint8]

BACKGROUND = (240, 240, 240)
"""The colour of the pixels no geom covers (MuJoCo clears to black without a skybox)."""

_MOVING, _WORLD = (0.9, 0.45, 0.1, 1.0), (0.25, 0.25, 0.25, 1.0)


def render_frames(
    model: mujoco.MjModel, qpos: npt.ArrayLike, *, width: int = 320, height: int = 240
) -> UInt8Array:
    """RGB pictures (T, height, width, 3) of ``model`` at each configuration of ``qpos``
    (T, nq): ``mj_forward`` at that ``qpos`` (zero velocities), then one offscreen render.

    Raises RenderError when MuJoCo has no OpenGL backend in this process (module docs) and
    ShapeError for ``qpos`` of another width than ``model.nq``."""
    configurations = np.asarray(qpos, dtype=np.float64)
    if configurations.ndim != 2 or configurations.shape[1] != model.nq:
        raise ShapeError(f"qpos must be (T, {model.nq}), got {configurations.shape}")
    width, height = count("width", width), count("height", height)
    lit = _lit_copy(model, width, height)
    try:
        renderer = mujoco.Renderer(lit, height, width)
    except Exception as err:  # MuJoCo raises several kinds when GL is missing
        raise RenderError(f"MuJoCo cannot render here: {err}") from err
    with renderer:
        data = mujoco.MjData(lit)
        camera = _camera(lit, data)
        out = np.empty((configurations.shape[0], height, width, 3), dtype=np.uint8)
        for t, q in enumerate(configurations):
            data.qpos[:] = q
            mujoco.mj_forward(lit, data)
            renderer.update_scene(data, camera)
            out[t] = renderer.render()
    out[(out == 0).all(axis=-1)] = BACKGROUND
    return out


def _lit_copy(model: mujoco.MjModel, width: int, height: int) -> mujoco.MjModel:
    """A copy of ``model`` with a bright headlight and an offscreen buffer of at least
    ``width x height``."""
    lit = copy.copy(model)
    lit.vis.headlight.ambient[:] = 0.45
    lit.vis.headlight.diffuse[:] = 0.75
    lit.vis.headlight.specular[:] = 0.1
    lit.vis.headlight.active = 1
    lit.vis.global_.offwidth = max(int(lit.vis.global_.offwidth), width)
    lit.vis.global_.offheight = max(int(lit.vis.global_.offheight), height)
    lit.geom_rgba[:] = np.where((lit.geom_bodyid > 0)[:, None], _MOVING, _WORLD)
    return lit


def _camera(model: mujoco.MjModel, data: mujoco.MjData) -> mujoco.MjvCamera:
    """A free camera looking along +y at the root of the moving bodies (module docs)."""
    mujoco.mj_forward(model, data)
    root = data.xpos[1].copy()
    moving = model.geom_bodyid > 0
    geoms = np.linalg.norm(data.geom_xpos[moving] - root, axis=1) + model.geom_rbound[moving]
    bodies = np.linalg.norm(data.xipos[1:] - root, axis=1)
    reach = max(0.25, float(np.concatenate((geoms, bodies)).max()))
    camera = mujoco.MjvCamera()
    mujoco.mjv_defaultFreeCamera(model, camera)
    camera.lookat[:] = root
    camera.distance = 3.0 * reach
    camera.azimuth, camera.elevation = 90.0, 0.0
    return camera
