"""System spec files: a TOML file naming an MJCF model and the iLQR task on it.

docs/systems.md documents every key; examples/pendulum_spec.toml is the paper's pendulum::

    model = "pendulum.xml"          # MJCF, relative to the spec file
    angle_joints = ["hinge"]
    horizon = 200
    eps = 0.2

    [cost]
    goal = [0.0, -1.0, 0.0]
    Q = [10.0, 100.0, 1.0]          # a diagonal, or a list of rows
    R = [0.01]
    Qf = [10.0, 1000.0, 1000.0]

    [start.position]                # joint = [low, high]
    hinge = [-1.5707963267948966, 1.5707963267948966]
    [start.velocity]
    hinge = [-3.0, 3.0]
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mbilqr.errors import (
    InvalidArgumentError,
    NonFiniteError,
    NotPositiveDefiniteError,
    ShapeError,
    SpecError,
)
from mbilqr.systems.model import joint_name, load_model

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib  # type: ignore[import-not-found, unused-ignore]

__all__ = ["TASK_ERRORS", "read_spec"]

_TOP_REQUIRED = {"model": str, "horizon": int, "eps": float, "cost": dict, "start": dict}
_TOP_OPTIONAL = {"name": str, "angle_joints": list, "iterations": int, "timestep": float}
_COST_KEYS = ("goal", "Q", "R", "Qf")
_START_KEYS = ("position", "velocity")
TASK_ERRORS = (InvalidArgumentError, ShapeError, NonFiniteError, NotPositiveDefiniteError)
_TYPE_NAMES = {
    str: "a string",
    int: "an integer",
    float: "a number",
    dict: "a table",
    list: "a list",
}


def read_spec(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The :class:`mbilqr.System` arguments of the TOML spec file at ``path``, with the model
    compiled once (for the start region) and ``origin = "spec:<absolute path>"``. The task is
    checked by the System; :data:`TASK_ERRORS` of its constructor are the spec's errors.

    Raises SpecError for a malformed spec (TOML syntax, a missing or unknown key, a wrong type,
    an unknown joint, a goal or weight of the wrong size), ModelError for an MJCF model that
    does not compile or cannot be controlled, FileNotFoundError for a missing file.
    """
    spec_path = Path(path)
    try:
        with spec_path.open("rb") as f:
            spec = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{spec_path}: not valid TOML: {e}") from e
    _check_table(spec_path, "", spec, _TOP_REQUIRED, _TOP_OPTIONAL)
    model_path = (spec_path.parent / spec["model"]).resolve()
    model, _ = load_model(model_path)
    cost = _cost(spec_path, spec["cost"])
    low, high = _start_region(spec_path, model, spec["start"])
    angle_joints = spec.get("angle_joints", [])
    if not all(isinstance(j, str) for j in angle_joints):
        raise SpecError(f"{spec_path}: angle_joints must be a list of joint names")
    arguments: dict[str, Any] = {
        "model": model_path,
        "angle_joints": angle_joints,
        "horizon": spec["horizon"],
        "eps": float(spec["eps"]),
        "iterations": spec.get("iterations", 100),
        "timestep": None if "timestep" not in spec else float(spec["timestep"]),
        "start_low": low,
        "start_high": high,
        "name": spec.get("name", spec_path.stem),
        "origin": f"spec:{spec_path.resolve()}",
        **cost,
    }
    return arguments


def _check_table(
    path: Path,
    where: str,
    table: Mapping[str, Any],
    required: Mapping[str, type],
    optional: Mapping[str, type],
) -> None:
    """SpecError unless ``table`` has every required key, no unknown key, and the right types
    (an int is accepted for a float; a bool is never a number)."""
    missing = sorted(set(required) - set(table))
    if missing:
        raise SpecError(f"{path}: missing key(s) {', '.join(where + k for k in missing)}")
    known = {**required, **optional}
    unknown = sorted(set(table) - set(known))
    if unknown:
        raise SpecError(
            f"{path}: unknown key(s) {', '.join(where + k for k in unknown)}; "
            f"known keys are {', '.join(where + k for k in known)}"
        )
    for key, value in table.items():
        expected = known[key]
        numeric = expected is float and isinstance(value, int)
        if isinstance(value, bool) or not (isinstance(value, expected) or numeric):
            raise SpecError(f"{path}: {where}{key} must be {_TYPE_NAMES[expected]}, got {value!r}")


def _is_number(value: Any) -> bool:
    """Whether ``value`` is a TOML integer or float (not a boolean)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _numbers(path: Path, where: str, value: Any) -> list[Any]:
    """``value`` if it is a list of numbers or a list of lists of numbers, else SpecError."""
    flat = isinstance(value, list) and all(_is_number(v) for v in value)
    nested = isinstance(value, list) and all(
        isinstance(row, list) and all(_is_number(v) for v in row) for row in value
    )
    if not value or not (flat or nested):
        raise SpecError(f"{path}: {where} must be a list of numbers (or of rows), got {value!r}")
    return list(value)


def _cost(path: Path, table: Mapping[str, Any]) -> dict[str, Any]:
    """The goal and the weights of the [cost] table."""
    _check_table(path, "cost.", table, dict.fromkeys(_COST_KEYS, list), {})
    return {
        key: np.array(_numbers(path, f"cost.{key}", table[key]), dtype=float) for key in _COST_KEYS
    }


def _start_region(path: Path, model: Any, table: Mapping[str, Any]) -> tuple[Any, Any]:
    """The start box (qpos then qvel) of the [start] table: ``joint = [low, high]`` entries
    under ``position`` and ``velocity``; a joint not listed starts at its qpos0, at rest."""
    _check_table(path, "start.", table, {}, dict.fromkeys(_START_KEYS, dict))
    names = {joint_name(model, j): j for j in range(model.njnt)}
    low = np.concatenate([model.qpos0, np.zeros(model.nv)])
    high = low.copy()
    for part, offsets, base in (
        ("position", model.jnt_qposadr, 0),
        ("velocity", model.jnt_dofadr, model.nq),
    ):
        for joint, bounds in table.get(part, {}).items():
            where = f"start.{part}.{joint}"
            if joint not in names:
                raise SpecError(
                    f"{path}: {where}: unknown joint {joint!r}; the model's joints are "
                    f"{sorted(names)}"
                )
            pair = _numbers(path, where, bounds)
            if len(pair) != 2 or isinstance(pair[0], list) or pair[0] > pair[1]:
                raise SpecError(f"{path}: {where} must be [low, high] with low <= high")
            index = base + int(offsets[names[joint]])
            low[index], high[index] = pair
    return low, high
