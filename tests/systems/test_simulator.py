"""The simulator: MuJoCo's silent resets of unstable simulations are reported by rollout,
linearize, evaluate and build; an empty batch is refused before it reaches MuJoCo (where it
would crash the interpreter)."""

from __future__ import annotations

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

import mbilqr
from mbilqr.controllers import BaseController
from mbilqr.errors import InvalidArgumentError, ShapeError, SimulationError
from mbilqr.memory import run_attempt


class Still(BaseController):
    """u = 0."""

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.zeros(1)


@pytest.fixture(scope="module")
def acrobot() -> mbilqr.System:
    """The acrobot, whose simulation goes unstable at extreme speeds."""
    return mbilqr.systems.acrobot()


def wild(system: mbilqr.System) -> np.ndarray:
    """A start at 1e6 rad/s, which MuJoCo finds unstable (and resets) on the first step."""
    return system.to_features([0.1, 0.2], [1e6, -1e6])


def test_rollout_raises_with_the_step_and_the_state(acrobot: mbilqr.System) -> None:
    calm = acrobot.to_features([0.1, 0.2], [0.5, -0.5])
    acrobot.rollout(calm, np.zeros((10, 1)))  # no error
    with pytest.raises(SimulationError, match="step 0") as caught:
        acrobot.rollout(wild(acrobot), np.zeros((10, 1)))
    assert caught.value.step == 0
    np.testing.assert_allclose(caught.value.state, [0.1, 0.2, 1e6, -1e6])
    assert isinstance(caught.value, mbilqr.errors.DynamicsError)


def test_linearize_raises_too(acrobot: mbilqr.System) -> None:
    x0 = wild(acrobot)
    with pytest.raises(SimulationError) as caught:
        acrobot.linearize(np.array([x0, x0]), np.zeros((1, 1)))
    assert caught.value.step == 0


def test_evaluate_fails_the_unstable_episodes_only(acrobot: mbilqr.System) -> None:
    goal = acrobot.goal
    starts = np.array([goal, wild(acrobot), goal])
    result = mbilqr.evaluate(acrobot, Still(), starts=starts, steps=5, latency_calls=3)
    np.testing.assert_array_equal(result.unstable_step, [-1, 0, -1])
    np.testing.assert_array_equal(result.success, [True, False, True])
    assert not result.held[1] and result.summary()["unstable"] == 1


def test_an_unstable_attempt_is_rejected_with_its_error(acrobot: mbilqr.System) -> None:
    state = acrobot.__getstate__()
    state["start_low"] = state["start_high"] = np.array([0.1, 0.2, 1e6, -1e6])
    unstable = mbilqr.System(**state)
    attempt = run_attempt(unstable, 0, 0)
    assert not attempt.kept and attempt.error is not None and "unstable" in attempt.error
    with ThreadPoolExecutor(1) as pool, pytest.raises(mbilqr.errors.AttemptsExhaustedError):
        mbilqr.Memory.build(unstable, 1, executor=pool, progress=False, max_attempts=2)


def test_empty_batches_are_refused(acrobot: mbilqr.System) -> None:
    with pytest.raises(ShapeError):
        acrobot.simulator.simulate(np.empty((0, 5)), np.empty((0, 1, 1)), 1)
    with pytest.raises(InvalidArgumentError, match="n_tests"):
        mbilqr.evaluate(acrobot, Still(), n_tests=0)
    with pytest.raises(ShapeError, match="starts"):
        mbilqr.evaluate(acrobot, Still(), starts=np.empty((0, 6)))


CRASHERS = """
import numpy as np, mbilqr
from mbilqr.controllers import BaseController
class Still(BaseController):
    def __call__(self, x):
        return np.zeros(1)
system = mbilqr.systems.pendulum()
for kwargs in ({"n_tests": 0}, {"starts": np.empty((0, 3))}, {"n_tests": -1}):
    try:
        mbilqr.evaluate(system, Still(), **kwargs)
    except mbilqr.MbilqrError as err:
        print(type(err).__name__)
"""


def test_what_crashed_mujoco_is_a_typed_error_in_a_fresh_process() -> None:
    done = subprocess.run(
        [sys.executable, "-c", CRASHERS], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["InvalidArgumentError", "ShapeError", "InvalidArgumentError"]
