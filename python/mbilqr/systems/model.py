"""MuJoCo models: compiling an MJCF file or string, checking that mbilqr can control it, naming
its joints, and a digest of the compiled model that identifies it (included files and all)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import mujoco  # type: ignore[import-untyped]
import numpy as np

from mbilqr.errors import ModelError

__all__ = ["FULL_PHYSICS", "check_model", "joint_name", "load_model", "model_digest"]

FULL_PHYSICS = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
"""The MuJoCo state signature ``(time, qpos, qvel)`` of a model without activations."""

_SUPPORTED_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def load_model(model: str | os.PathLike[str]) -> tuple[mujoco.MjModel, str]:
    """Compiles an MJCF path or XML string; returns the model and the source to pickle.

    A string whose first non-blank character is ``<`` is XML; anything else is a path (kept
    absolute, so a pickled system reloads it from any working directory).
    """
    if isinstance(model, str) and model.lstrip().startswith("<"):
        try:
            return mujoco.MjModel.from_xml_string(model), model
        except ValueError as e:
            raise ModelError(f"the MJCF XML does not compile: {e}") from e
    path = Path(model).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"no MJCF file at {path}")
    try:
        return mujoco.MjModel.from_xml_path(str(path)), str(path)
    except ValueError as e:
        raise ModelError(f"the MJCF file {path} does not compile: {e}") from e


def check_model(model: mujoco.MjModel) -> None:
    """Raises ModelError unless the model has actuators, only hinge/slide joints, control limits
    on every actuator, and a physics state of exactly (time, qpos, qvel)."""
    if model.nu == 0:
        raise ModelError("the model has no actuator, so there is nothing to control")
    if model.njnt == 0:
        raise ModelError("the model has no joint, so it has no state")
    bad = [
        joint_name(model, j)
        for j in range(model.njnt)
        if model.jnt_type[j] not in _SUPPORTED_JOINTS
    ]
    if bad:
        raise ModelError(f"only hinge and slide joints are supported; not {bad}")
    unlimited = [i for i in range(model.nu) if not model.actuator_ctrllimited[i]]
    if unlimited:
        raise ModelError(f"actuators {unlimited} have no ctrlrange; iLQR needs control bounds")
    if mujoco.mj_stateSize(model, FULL_PHYSICS) != 1 + model.nq + model.nv:
        raise ModelError(
            "models with actuator activations, delays or plugin state are not supported"
        )


def joint_name(model: mujoco.MjModel, j: int) -> str:
    """The joint's name, or ``joint<j>`` when it has none."""
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"


def model_digest(model: mujoco.MjModel) -> str:
    """The SHA-256 of the compiled model (MuJoCo's binary MJB form, ``mj_saveModel``).

    It covers everything the compiler read (``<include>``d files, meshes, defaults) and the
    options as they are now (a timestep override included), and nothing of where the files lie.
    """
    buffer = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buffer)
    return hashlib.sha256(buffer.tobytes()).hexdigest()
