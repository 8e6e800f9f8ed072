"""Running attempts on an executor: submission, collection, retries of failed workers.

An :class:`AttemptRunner` is given a function from an attempt index to the task that computes
it (a module-level function and its arguments, so that any executor can ship it). Whatever
order results arrive in, the caller decides which to use by index, which keeps builds and
growth deterministic for any executor.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from typing import Any

from mbilqr.errors import BuildError
from mbilqr.memory.attempt import Attempt
from mbilqr.memory.executors import local_pool

__all__ = ["MAX_RETRIES", "AttemptRunner", "Task"]

Task = Callable[[int], tuple[Callable[..., Attempt], tuple[Any, ...]]]
"""Attempt index -> ``(fn, args)``; ``fn(*args)`` computes the attempt."""

MAX_RETRIES = 3
"""How many times an attempt whose worker failed (an exception, a crashed process) is retried."""

_LOG = logging.getLogger("mbilqr.builder")


class AttemptRunner:
    """Runs attempts on an executor, retrying failed ones; owns the default pool (which
    replaces a crashed worker itself) when no executor was given."""

    def __init__(self, task: Task, executor: Executor | None, batch: int | None) -> None:
        self._task = task
        self._owned = executor is None
        self._executor = executor
        workers = getattr(executor, "_max_workers", None) or os.cpu_count() or 1
        self.capacity = batch if batch is not None else 2 * int(workers)
        self.inflight: dict[Future[Attempt], int] = {}
        self.retries: dict[int, int] = {}
        self.failures: list[str] = []

    def submit(self, index: int) -> None:
        """Queues attempt ``index``; a failure to submit counts as a failed attempt."""
        if self._executor is None:
            self._executor = local_pool()
        fn, args = self._task(index)
        try:
            future = self._executor.submit(fn, *args)
        except Exception as err:
            self._failed(index, err)
            return
        self.inflight[future] = index

    def collect(self) -> list[Attempt]:
        """Waits for at least one attempt in flight to end; the attempts that succeeded."""
        finished, _ = wait(list(self.inflight), return_when=FIRST_COMPLETED)
        results: list[Attempt] = []
        for future in finished:
            index = self.inflight.pop(future)
            try:
                results.append(future.result())
            except Exception as err:
                self._failed(index, err)
        return results

    def run_all(self, indices: Iterable[int]) -> list[Attempt]:
        """Every attempt of ``indices``, at most :attr:`capacity` in flight, in index order."""
        pending = sorted(set(indices))
        done: dict[int, Attempt] = {}
        while pending or self.inflight:
            while pending and len(self.inflight) < self.capacity:
                self.submit(pending.pop(0))
            for attempt in self.collect():
                done[attempt.index] = attempt
        return [done[i] for i in sorted(done)]

    def _failed(self, index: int, err: BaseException) -> None:
        """Logs the failure of attempt ``index`` and resubmits it, or raises BuildError once it
        has failed more than MAX_RETRIES times."""
        count = self.retries.get(index, 0) + 1
        self.retries[index] = count
        message = f"attempt {index}: {type(err).__name__}: {err}"
        self.failures.append(message)
        _LOG.warning("worker failed (try %d of %d), %s", count, MAX_RETRIES + 1, message)
        if count > MAX_RETRIES:
            raise BuildError(
                f"attempt {index} failed {count} times; the last failure: {err}"
            ) from err
        self.submit(index)

    def close(self) -> None:
        """Cancels what is still in flight and shuts the default pool down."""
        for future in self.inflight:
            future.cancel()
        self.inflight.clear()
        if self._owned and self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
