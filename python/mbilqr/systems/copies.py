"""A system's copies for the workers of an executor.

A :class:`~mbilqr.systems.System` caches its last trajectory and is not thread-safe, so each
task of an executor simulates its own copy, sent as the pickled ``blob``: one unpickling per
worker thread and blob, kept for that thread's later tasks.
"""

from __future__ import annotations

import pickle
import threading
from collections.abc import Callable
from typing import TypeVar

from mbilqr.systems.system import System

__all__ = ["on_copy", "thread_copy"]

R = TypeVar("R")

_THREAD = threading.local()


def thread_copy(blob: bytes) -> System:
    """The system pickled as ``blob``, unpickled once per thread (the last blob's copy is
    kept, so a thread's tasks on the same system share one copy and no two threads do)."""
    cached: tuple[bytes, System] | None = getattr(_THREAD, "system", None)
    if cached is None or cached[0] != blob:
        cached = (blob, pickle.loads(blob))
        _THREAD.system = cached
    return cached[1]


def on_copy(blob: bytes, task: Callable[..., R], *args: object) -> R:
    """``task(system, *args)`` on this thread's copy of the system pickled as ``blob``
    (:func:`thread_copy`): what an executor runs for a task that simulates."""
    return task(thread_copy(blob), *args)
