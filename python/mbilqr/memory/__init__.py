"""The memory family: exemplar storage, building, growth and pruning.

- :mod:`~mbilqr.memory.store`: :class:`MemoryStore`, the immutable exemplars, files, queries;
- :mod:`~mbilqr.memory.memory`: :class:`Memory`, the store with :meth:`~Memory.build` and
  :meth:`~Memory.extend`;
- :mod:`~mbilqr.memory.attempt`: one seeded iLQR attempt of a build;
- :mod:`~mbilqr.memory.builder`: the build loop (determinism, retries);
- :mod:`~mbilqr.memory.journal`: the resumable journal of a build;
- :mod:`~mbilqr.memory.build_log`: the typed build log;
- :mod:`~mbilqr.memory.executors`: the default worker pool and Ray;
- :mod:`~mbilqr.memory.identity`: the system of a memory, found and checked;
- :mod:`~mbilqr.memory.redundancy`: which exemplars predict each other's control laws;
- :mod:`~mbilqr.memory.pruning`: removing exemplars within a tolerance of success and held.
"""

from __future__ import annotations

from mbilqr.memory.attempt import Attempt, Trajectory, run_attempt
from mbilqr.memory.build_log import BuildLog
from mbilqr.memory.builder import MAX_RETRIES, BuildOptions, strip_runtime
from mbilqr.memory.executors import RayExecutor, WorkerPool, local_pool
from mbilqr.memory.identity import check_system, system_of
from mbilqr.memory.journal import journal_path, read_journal
from mbilqr.memory.memory import Memory
from mbilqr.memory.store import MemoryStore

__all__ = [
    "MAX_RETRIES",
    "Attempt",
    "BuildLog",
    "BuildOptions",
    "Memory",
    "MemoryStore",
    "RayExecutor",
    "Trajectory",
    "WorkerPool",
    "check_system",
    "journal_path",
    "local_pool",
    "read_journal",
    "run_attempt",
    "strip_runtime",
    "system_of",
]
