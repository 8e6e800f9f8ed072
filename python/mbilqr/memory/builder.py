"""Building exemplar memories: many iLQR solves from random starts, in parallel, resumable.

A build runs the attempts of :mod:`~mbilqr.memory.attempt` on any
:class:`concurrent.futures.Executor`, but accepts their results in index order, and the memory
holds the first ``n_solutions`` kept attempts by index. So the memory's exemplars and its build
log are the same bit for bit whatever the executor, the number of workers or the order in which
results arrive; only the wall-clock timings in ``meta["build"]["runtime"]`` vary
(:func:`strip_runtime` drops them for comparisons). A kept solution's exemplars get
``solution_id`` = its place in kept order and ``step = k``.

With ``path=``, every finished attempt is appended to the journal ``path + ".partial"``
(:mod:`~mbilqr.memory.journal`); a rerun of the same call reads it back and computes only the
attempts it lacks. The finished memory is saved atomically to ``path`` and the journal removed.
"""

from __future__ import annotations

import json
import os
import pickle
import sys
import time
from collections.abc import Mapping
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from tqdm import tqdm  # type: ignore[import-untyped]

from mbilqr.checks import count
from mbilqr.checks import seed as check_seed
from mbilqr.errors import (
    AttemptsExhaustedError,
    BuildMismatchError,
    FormatError,
    InvalidArgumentError,
)
from mbilqr.memory.assemble import assemble, check_extendable
from mbilqr.memory.attempt import Attempt, run_attempt
from mbilqr.memory.build_log import BuildLog, Session, changed_settings
from mbilqr.memory.journal import JOURNAL_KIND, Journal, journal_path
from mbilqr.memory.runner import MAX_RETRIES, AttemptRunner
from mbilqr.memory.store import MemoryStore
from mbilqr.systems import TI_LAW, System

__all__ = [
    "MAX_RETRIES",
    "BuildOptions",
    "build",
    "extend",
    "log_of",
    "saved_memory",
    "strip_runtime",
]

_M = TypeVar("_M", bound=MemoryStore)


@dataclass(frozen=True)
class BuildOptions:
    """How a build runs; only ``max_attempts`` can change what it returns (by stopping it).

    ``executor`` is any ``concurrent.futures.Executor`` (None: :func:`local_pool`); ``progress``
    shows a tqdm bar on stderr; ``max_attempts`` caps the attempts; ``path`` saves the memory
    there, journaling every attempt to ``path + ".partial"``; ``batch`` is the number of
    attempts in flight. :meth:`check` validates them.
    """

    executor: Executor | None = None
    progress: bool = True
    max_attempts: int | None = None
    path: str | os.PathLike[str] | None = None
    batch: int | None = None

    def check(self) -> None:
        """InvalidArgumentError for an executor that is none, or a cap or batch below 1."""
        if self.executor is not None and not isinstance(self.executor, Executor):
            raise InvalidArgumentError(
                f"executor must be a concurrent.futures.Executor, got "
                f"{type(self.executor).__name__}"
            )
        for name, value in (("max_attempts", self.max_attempts), ("batch", self.batch)):
            if value is not None:
                count(name, value)


def log_of(memory: MemoryStore) -> BuildLog:
    """The typed build log of a built memory; BuildMismatchError when it has none."""
    return BuildLog.from_json(memory.meta.get("build"))


def _meta(system: System, log: BuildLog) -> dict[str, Any]:
    """The memory's metadata: the system's task, where the system comes from, the build log."""
    return {
        "system": system.name,
        "origin": system.origin,
        "features": list(system.feature_names),
        "dt": system.timestep,
        "H": system.horizon,
        "eps": system.eps,
        "Q": system.Q.tolist(),
        "R": system.R.tolist(),
        "Qf": system.Qf.tolist(),
        "build": log.to_json(),
    }


def _memory(
    memory_class: type[_M],
    system: System,
    base: MemoryStore | None,
    log: BuildLog,
    attempts: list[Attempt],
) -> _M:
    """``base``'s exemplars followed by those of the kept ``attempts``, with ``log``."""
    trajectories = [a.trajectory for a in attempts if a.trajectory is not None]
    meta = _meta(system, log) if base is None else {**base.meta, "build": log.to_json()}
    weights = None if base is None else base.weights
    return assemble(memory_class, system, base, trajectories, meta, weights)


def strip_runtime(memory: _M) -> _M:
    """A copy of ``memory`` without the wall-clock parts of its build and growth logs
    (``meta["build"]["runtime"]``, ``meta["growth"]["runtime"]``): what is bit-for-bit
    identical between builds (and growths) with the same seed, for comparing them
    (``strip_runtime(a).to_bytes() == strip_runtime(b).to_bytes()``)."""
    meta = memory.meta
    for log in ("build", "growth"):
        meta.get(log, {}).pop("runtime", None)
    return memory.replace(meta=meta)


# -- the build loop -------------------------------------------------------------------------


def _accept(
    done: Mapping[int, Attempt], first: int, needed: int, limit: int
) -> tuple[list[Attempt], bool]:
    """The attempts ``first, first+1, ...`` present in ``done`` up to the ``needed``-th kept one
    (or to ``limit``); True when that many were kept."""
    accepted: list[Attempt] = []
    kept = 0
    index = first
    while kept < needed and index < limit and index in done:
        attempt = done[index]
        accepted.append(attempt)
        kept += attempt.kept
        index += 1
    return accepted, kept == needed


def _run(
    runner: AttemptRunner,
    journal: Journal,
    first: int,
    needed: int,
    limit: int,
    bar: Any,
) -> tuple[list[Attempt], bool]:
    """Runs attempts from ``first`` (reusing the journal's) until ``needed`` are kept in index
    order or ``limit`` is reached; the accepted attempts and whether enough were kept."""
    done = {a.index: a for a in journal.attempts if a.index >= first}
    submit_at = first
    while True:
        accepted, complete = _accept(done, first, needed, limit)
        kept = sum(a.kept for a in accepted)
        bar.set_postfix(tried=len(accepted), refresh=False)
        bar.update(kept - bar.n)
        if complete or first + len(accepted) >= limit:
            return accepted, complete
        while len(runner.inflight) < runner.capacity and submit_at < limit:
            if submit_at not in done:
                runner.submit(submit_at)
            submit_at += 1
        for attempt in runner.collect():
            done[attempt.index] = attempt
            journal.append(attempt)


def _check_arguments(system: object, count_name: str, number: object, seed: object) -> None:
    """Validates the system, the count and the seed of :func:`build` and :func:`extend`."""
    if not isinstance(system, System):
        raise InvalidArgumentError(f"system must be an mbilqr.System, got {type(system).__name__}")
    count(count_name, number)
    check_seed("seed", seed)


def saved_memory(memory_class: type[_M], path: Path | None) -> _M | None:
    """The memory at ``path``, None when there is no path or no file; BuildMismatchError
    when the file there is not a memory file (it is then neither used nor overwritten)."""
    if path is None or not path.exists():
        return None
    try:
        return memory_class.load(path)
    except FormatError as err:
        raise BuildMismatchError(f"{path} exists and is not a memory file ({err})") from err


def _finished(
    memory_class: type[_M],
    path: Path | None,
    settings: dict[str, Any],
    base: BuildLog,
    seed: int,
    kept: int,
) -> _M | None:
    """The memory already saved at ``path`` by this very build, or None when there is none;
    raises BuildMismatchError when ``path`` holds something else."""
    memory = saved_memory(memory_class, path)
    if memory is None:
        return None
    if memory.ti_controls is None or memory.values is None:
        raise BuildMismatchError(
            f"{path} was built by an older mbilqr, without TI controls or value terms; remove "
            "it to rebuild"
        )
    try:
        found = log_of(memory)
    except BuildMismatchError:
        found = None
    if (
        found is None
        or found.settings != settings
        or found.kept != kept
        or any(stop > base.tried and s != seed for s, _, stop in found.segments)
        or found.attempts.prefix(base.tried) != base.attempts
    ):
        raise BuildMismatchError(
            f"{path} already holds a memory from a different build (another system, seed, "
            f"or number of solutions); remove it or choose another path"
        )
    return memory


def _build_from(
    memory_class: type[_M],
    system: System,
    base: MemoryStore | None,
    needed: int,
    seed: int,
    options: BuildOptions,
) -> _M:
    """The shared body of :func:`build` and :func:`extend`: ``needed`` more kept solutions
    after ``base`` (None: from scratch)."""
    began = time.perf_counter()
    settings = json.loads(json.dumps(system.settings()))
    base_log = BuildLog(settings) if base is None else log_of(base)
    first = base_log.tried
    target = Path(options.path) if options.path is not None else None
    existing = _finished(memory_class, target, settings, base_log, seed, base_log.kept + needed)
    if existing is not None:
        if target is not None:
            journal_path(target).unlink(missing_ok=True)
        return existing
    header = {"kind": JOURNAL_KIND, "seed": seed, "first": first, "settings": settings}
    journal = Journal(None if target is None else journal_path(target), header)
    blob = pickle.dumps(system)
    runner = AttemptRunner(
        lambda index: (run_attempt, (blob, seed, index)), options.executor, options.batch
    )
    limit = sys.maxsize if options.max_attempts is None else first + options.max_attempts
    bar = tqdm(
        total=needed,
        desc=f"build {system.name}",
        unit="sol",
        file=sys.stderr,
        disable=not options.progress,
        dynamic_ncols=True,
    )
    try:
        accepted, complete = _run(runner, journal, first, needed, limit, bar)
    finally:
        bar.close()
        runner.close()
        journal.close()
    resumed = {a.index for a in journal.attempts}
    session = Session(
        seed,
        first,
        accepted,
        time.perf_counter() - began,
        runner.failures,
        sum(a.index in resumed for a in accepted),
        "WorkerPool (default)" if options.executor is None else type(options.executor).__name__,
    )
    log = base_log.merged(settings, session)
    memory = _memory(memory_class, system, base, log, accepted)
    if not complete:
        raise AttemptsExhaustedError(
            f"max_attempts={options.max_attempts} attempts kept only "
            f"{log.kept - base_log.kept} of the {needed} solutions asked for",
            memory=memory,
        )
    if target is not None:
        memory.save(target)
        journal_path(target).unlink(missing_ok=True)
    return memory


def build(
    system: System,
    n_solutions: int,
    *,
    memory_class: type[_M],
    seed: int = 0,
    options: BuildOptions = BuildOptions(),
) -> _M:
    """A ``memory_class`` of the first ``n_solutions`` kept iLQR solutions of ``system``
    (module docs); :meth:`mbilqr.Memory.build` documents the arguments."""
    _check_arguments(system, "n_solutions", n_solutions, seed)
    options.check()
    return _build_from(memory_class, system, None, int(n_solutions), int(seed), options)


def extend(
    memory: _M,
    system: System,
    n_more: int,
    *,
    seed: int | None = None,
    options: BuildOptions = BuildOptions(),
) -> _M:
    """``memory`` (made by :func:`build`) with ``n_more`` further kept solutions;
    :meth:`mbilqr.Memory.extend` documents the arguments."""
    try:
        log = log_of(memory)
    except BuildMismatchError as err:
        raise BuildMismatchError(
            "the memory has no build log; only built memories can grow"
        ) from err
    chosen = log.segments[-1][0] if seed is None and log.segments else seed
    _check_arguments(system, "n_more", n_more, chosen)
    options.check()
    check_extendable(memory)
    changed = changed_settings(log.settings, system.settings())
    if changed == ["ti_law"]:
        raise BuildMismatchError(
            "the memory was built by an older mbilqr, whose TI gains are the box-QP's "
            f"(not {TI_LAW!r}); rebuild it to extend it"
        )
    if changed:
        raise BuildMismatchError(f"the system differs from the memory's build in {changed}")
    return _build_from(type(memory), system, memory, int(n_more), int(chosen), options)  # type: ignore[arg-type]
