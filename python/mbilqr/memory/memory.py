"""The memory that users hold: the exemplar storage of :mod:`~mbilqr.memory.store` plus the
ways to make it (:meth:`Memory.build`) and grow it (:meth:`Memory.extend`)."""

from __future__ import annotations

import os
from concurrent.futures import Executor
from typing import TypeVar

from mbilqr.memory import builder
from mbilqr.memory.build_log import BuildLog
from mbilqr.memory.store import MemoryStore
from mbilqr.systems import System

__all__ = ["Memory"]

_M = TypeVar("_M", bound="Memory")


class Memory(MemoryStore):
    """An immutable memory of exemplars (see :class:`~mbilqr.memory.store.MemoryStore`) that
    can be built from a system and grown."""

    __slots__ = ()

    @classmethod
    def build(
        cls: type[_M],
        system: System,
        n_solutions: int,
        *,
        seed: int = 0,
        executor: Executor | None = None,
        progress: bool = True,
        max_attempts: int | None = None,
        path: str | os.PathLike[str] | None = None,
        batch: int | None = None,
    ) -> _M:
        """The memory of the first ``n_solutions`` iLQR solutions of ``system`` that reach the
        goal within eps, from seeded random starts (:mod:`mbilqr.memory.builder`).

        Args:
            system: the :class:`mbilqr.System` (it must pickle, as every System does).
            n_solutions: how many kept solutions (>= 1).
            seed: an integer >= 0; attempt ``i`` uses ``default_rng([seed, i])``.
            executor: any ``concurrent.futures.Executor`` (Dask:
                ``client.get_executor(pure=False)``, Ray: :class:`~mbilqr.memory.RayExecutor`);
                by default a :class:`~mbilqr.memory.WorkerPool`, one worker process a CPU,
                which works from any script, stdin or notebook.
            progress: show a tqdm bar (kept of ``n_solutions``, with the attempts tried).
            max_attempts: the most attempts to run; when they keep too few, raises
                ``AttemptsExhaustedError`` whose ``memory`` holds the solutions kept so far
                (and, with ``path``, the journal stays, so a rerun with a larger cap goes on).
            path: save the memory there, journaling each attempt to ``path + ".partial"`` so
                that a rerun after a crash resumes. An existing memory at ``path`` made by the
                same build is loaded and returned; any other file raises ``BuildMismatchError``.
            batch: attempts kept in flight (default twice the executor's workers when it says,
                else twice the CPU count); it changes the speed, never the result.

        A worker failure (an exception other than an ``MbilqrError`` of the solve, a crashed
        process) is logged on the ``mbilqr.builder`` logger, counted in the build log and
        retried up to :data:`~mbilqr.memory.builder.MAX_RETRIES` times before ``BuildError``.
        """
        options = builder.BuildOptions(executor, progress, max_attempts, path, batch)
        return builder.build(system, n_solutions, memory_class=cls, seed=seed, options=options)

    def extend(
        self: _M,
        system: System,
        n_more: int,
        *,
        seed: int | None = None,
        executor: Executor | None = None,
        progress: bool = True,
        max_attempts: int | None = None,
        path: str | os.PathLike[str] | None = None,
        batch: int | None = None,
    ) -> _M:
        """This built memory grown by ``n_more`` kept solutions, the attempts continuing after
        the last one tried with the build's seed unless ``seed`` is given (so build(n) then
        extend(m) equals build(n + m), up to the runtime log). The other arguments are those of
        :meth:`build`; ``system`` must have the build's settings, else ``BuildMismatchError``.
        """
        options = builder.BuildOptions(executor, progress, max_attempts, path, batch)
        return builder.extend(self, system, n_more, seed=seed, options=options)

    @property
    def build_log(self) -> BuildLog | None:
        """The typed build log (``meta["build"]``), or None for a memory not made by a build."""
        return BuildLog.from_json(self.meta["build"]) if "build" in self.meta else None
