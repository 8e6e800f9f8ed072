"""mbilqr.systems.copies: one unpickled copy of a system per thread and blob, against MuJoCo
through the original system's own rollout."""

from __future__ import annotations

import pickle
import threading

import numpy as np

from mbilqr.systems import System, cartpole, on_copy, pendulum, thread_copy


def _rollout(system: System, x0: np.ndarray, controls: np.ndarray) -> np.ndarray:
    """A task of an executor: the copy's rollout."""
    return system.rollout(x0, controls)


def _in_thread(blob: bytes) -> System:
    """:func:`thread_copy` of ``blob`` on a new thread."""
    found: list[System] = []
    worker = threading.Thread(target=lambda: found.append(thread_copy(blob)))
    worker.start()
    worker.join()
    return found[0]


def test_a_copy_simulates_as_the_original() -> None:
    system = pendulum()
    rng = np.random.default_rng(3)
    x0, controls = system.sample_starts(1, rng)[0], system.random_controls(rng)
    copied = on_copy(pickle.dumps(system), _rollout, x0, controls)
    np.testing.assert_array_equal(copied, system.rollout(x0, controls))


def test_one_copy_per_thread_and_blob() -> None:
    blob = pickle.dumps(pendulum())
    here = thread_copy(blob)
    assert thread_copy(blob) is here
    there = _in_thread(blob)
    assert there is not here and there.settings() == here.settings()
    other = thread_copy(pickle.dumps(cartpole()))
    assert other is not here and other.name == "cartpole"
    assert thread_copy(blob) is not here  # only the last blob's copy is kept
