"""mbilqr.System.from_spec: the example spec, key handling, and clear errors for bad specs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import mbilqr
from mbilqr import systems
from mbilqr.errors import MbilqrError, ModelError, SpecError

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "pendulum_spec.toml"

CART_POLE = """
<mujoco model="cart-pole">
  <worldbody>
    <body name="cart">
      <joint name="slider" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.1 0.1 0.05" mass="1"/>
      <body name="pole">
        <joint name="pole" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.02" mass="0.2"/>
      </body>
    </body>
  </worldbody>
  <actuator><motor joint="slider" ctrlrange="-2 2"/></actuator>
</mujoco>
"""

SPEC = """
model = "models/cartpole.xml"
angle_joints = ["pole"]
horizon = 50
eps = 0.1

[cost]
goal = [0.0, 0.0, -1.0, 0.0, 0.0]
Q = [1.0, 1.0, 1.0, 0.1, 0.1]
R = [0.01]
Qf = [[10, 0, 0, 0, 0], [0, 10, 0, 0, 0], [0, 0, 10, 0, 0], [0, 0, 0, 1, 0], [0, 0, 0, 0, 1]]

[start.position]
pole = [-0.5, 0.5]

[start.velocity]
slider = [-1, 1]
pole = [-2.0, 2.0]
"""


def write_spec(tmp_path: Path, text: str = SPEC, model: str = CART_POLE) -> Path:
    """A spec at tmp_path/cartpole.toml with its model at tmp_path/models/cartpole.xml."""
    (tmp_path / "models").mkdir(exist_ok=True)
    (tmp_path / "models" / "cartpole.xml").write_text(model)
    path = tmp_path / "cartpole.toml"
    path.write_text(text)
    return path


def test_example_spec_is_the_builtin_pendulum() -> None:
    spec, builtin = mbilqr.System.from_spec(EXAMPLE), systems.pendulum()
    # The same compiled model wherever each file lies (an installed package, a checkout).
    assert spec.settings() == builtin.settings()
    assert (spec.origin, builtin.origin) == (f"spec:{EXAMPLE}", "builtin:pendulum")
    ours, theirs = spec.__getstate__(), builtin.__getstate__()
    for key in ("model", "origin"):
        ours.pop(key), theirs.pop(key)
    for key, value in theirs.items():
        np.testing.assert_array_equal(ours[key], value, err_msg=key)
    x0, U = builtin.sample_starts(1, 0)[0], builtin.random_controls(0)
    np.testing.assert_array_equal(spec.rollout(x0, U), builtin.rollout(x0, U))


def test_spec_keys_and_defaults(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write_spec(tmp_path)
    monkeypatch.chdir(tmp_path / "models")  # the model path is relative to the spec, not cwd
    system = mbilqr.System.from_spec(path)
    assert system.name == "cartpole"
    assert system.feature_names == ("slider", "sin(pole)", "cos(pole)", "slider_vel", "pole_vel")
    assert (system.horizon, system.eps, system.iterations) == (50, 0.1, 100)
    assert system.timestep == 0.002  # MuJoCo's default: the model's own
    np.testing.assert_array_equal(system.Qf, np.diag([10.0, 10, 10, 1, 1]))
    np.testing.assert_array_equal(system.start_low, [0.0, -0.5, -1.0, -2.0])  # slider fixed at 0
    np.testing.assert_array_equal(system.start_high, [0.0, 0.5, 1.0, 2.0])
    np.testing.assert_array_equal(system.lower, [-2.0])


def replace(old: str, new: str) -> str:
    """SPEC with one substring replaced (it must occur)."""
    assert old in SPEC
    return SPEC.replace(old, new)


BAD_SPECS = {
    "toml syntax": replace("horizon = 50", "horizon = "),
    "missing key": replace("horizon = 50\n", ""),
    "missing cost key": replace("R = [0.01]\n", ""),
    "unknown key": replace("horizon = 50", "horizon = 50\nhorizn = 50"),
    "unknown cost key": replace("R = [0.01]", "R = [0.01]\nS = [1.0]"),
    "unknown start part": replace("[start.velocity]", "[start.acceleration]"),
    "horizon as string": replace("horizon = 50", 'horizon = "50"'),
    "eps as bool": replace("eps = 0.1", "eps = true"),
    "Q as string": replace("Q = [1.0, 1.0, 1.0, 0.1, 0.1]", 'Q = "diag"'),
    "unknown angle joint": replace('angle_joints = ["pole"]', 'angle_joints = ["elbow"]'),
    "unknown start joint": replace("pole = [-0.5, 0.5]", "elbow = [-0.5, 0.5]"),
    "goal of the wrong size": replace("goal = [0.0, 0.0, -1.0, 0.0, 0.0]", "goal = [0.0, 1.0]"),
    "Q of the wrong size": replace("Q = [1.0, 1.0, 1.0, 0.1, 0.1]", "Q = [1.0, 1.0]"),
    "empty start range": replace("pole = [-0.5, 0.5]", "pole = [0.5, -0.5]"),
    "start range of three": replace("pole = [-0.5, 0.5]", "pole = [-0.5, 0.0, 0.5]"),
    "negative eps": replace("eps = 0.1", "eps = -0.1"),
}


@pytest.mark.parametrize("case", sorted(BAD_SPECS))
def test_bad_specs_raise_spec_error(tmp_path: Path, case: str) -> None:
    with pytest.raises(SpecError) as info:
        mbilqr.System.from_spec(write_spec(tmp_path, BAD_SPECS[case]))
    assert str(tmp_path / "cartpole.toml") in str(info.value)
    assert isinstance(info.value, MbilqrError) and isinstance(info.value, ValueError)


def test_unknown_joint_error_names_the_joints(tmp_path: Path) -> None:
    with pytest.raises(SpecError, match=r"elbow.*pole"):
        mbilqr.System.from_spec(write_spec(tmp_path, BAD_SPECS["unknown start joint"]))


@pytest.mark.parametrize(
    "model",
    [
        "<mujoco><worldbody><body></mujoco>",
        CART_POLE.replace('<actuator><motor joint="slider" ctrlrange="-2 2"/></actuator>', ""),
    ],
    ids=["does not parse", "no actuator"],
)
def test_bad_models_raise_model_error(tmp_path: Path, model: str) -> None:
    with pytest.raises(ModelError):
        mbilqr.System.from_spec(write_spec(tmp_path, model=model))


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        mbilqr.System.from_spec(tmp_path / "absent.toml")
    with pytest.raises(FileNotFoundError):
        mbilqr.System.from_spec(write_spec(tmp_path, replace("models/cartpole.xml", "nope.xml")))
