"""Building exemplar memories: many iLQR solves from random starts, in parallel, resumable.

Attempt ``i`` of a build with seed ``s`` draws its start state and its random initial controls
from its own generator ``numpy.random.default_rng([s, i])`` and runs ``system.solve`` from them;
it is *kept* when ``||x_H - x_G||_2 <= system.eps``. Attempts run on any
:class:`concurrent.futures.Executor`, but their results are accepted in index order, and the
memory holds the first ``n_solutions`` kept attempts by index. So the memory's exemplars and its
build log are the same bit for bit whatever the executor, the number of workers or the order in
which results arrive; only the wall-clock timings in ``meta["build"]["runtime"]`` vary
(:func:`strip_runtime` drops them for comparisons).

Each kept solution ``(X, U, K, K^TI)`` gives the exemplars ``(x_k, u_k, K_k, K^TI_k)`` for
``k = 0..H-1``, with ``solution_id`` the solution's place in kept order and ``step = k``.

With ``path=``, every finished attempt is appended (framed, CRC-checked, fsync'ed) to the journal
``path + ".partial"``; a rerun of the same call reads it back, drops a torn last record, and
computes only the attempts it lacks. The finished memory is saved atomically to ``path`` and the
journal removed. The journal holds NumPy arrays and JSON only (no pickles).
"""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import multiprocessing
import os
import struct
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, NamedTuple, ParamSpec, TypeVar

import numpy as np
import numpy.typing as npt
from tqdm import tqdm  # type: ignore[import-untyped]

from mbilqr.errors import (
    AttemptsExhaustedError,
    BuildError,
    BuildMismatchError,
    FormatError,
    InvalidArgumentError,
    MbilqrError,
)
from mbilqr.memory import Memory
from mbilqr.system import System

__all__ = [
    "MAX_RETRIES",
    "Attempt",
    "RayExecutor",
    "Trajectory",
    "build",
    "extend",
    "journal_path",
    "read_journal",
    "run_attempt",
    "strip_runtime",
    "system_settings",
]

FloatArray = npt.NDArray[np.float64]
_M = TypeVar("_M", bound=Memory)
_P = ParamSpec("_P")
_T = TypeVar("_T")

MAX_RETRIES = 3
"""How many times an attempt whose worker failed (an exception, a crashed process) is retried."""

_LOG = logging.getLogger("mbilqr.builder")
_BUILD_FORMAT = 1
_FRAME = struct.Struct("<4sII")
_FRAME_MAGIC = b"MBQJ"
_JOURNAL_KIND = "mbilqr-build-journal"
_FAILURES_LOGGED = 20


class Trajectory(NamedTuple):
    """A kept solution's exemplar arrays: ``X[:H]`` (H, n), ``U`` (H, m), ``K`` and ``K_ti``
    (H, m, n), and ``U + k_ti`` (H, m), the TI pass's (unclamped) nominal controls."""

    states: FloatArray
    controls: FloatArray
    gains: FloatArray
    ti_gains: FloatArray
    ti_controls: FloatArray


@dataclass(frozen=True)
class Attempt:
    """One iLQR solve of a build: attempt ``index`` from ``start`` (features).

    ``error`` names an mbilqr error raised by the solve itself (the attempt is then rejected);
    ``trajectory`` is set exactly when ``kept``. ``seconds`` is the solve's wall time.
    """

    index: int
    start: FloatArray
    kept: bool
    terminal_distance: float
    cost: float
    iterations: int
    converged: bool
    seconds: float
    error: str | None = None
    trajectory: Trajectory | None = None

    def to_bytes(self) -> bytes:
        """The attempt as an ``.npz`` archive (JSON scalars plus float64 arrays)."""
        scalars = {
            "index": self.index,
            "kept": self.kept,
            "terminal_distance": _json_float(self.terminal_distance),
            "cost": _json_float(self.cost),
            "iterations": self.iterations,
            "converged": self.converged,
            "seconds": self.seconds,
            "error": self.error,
        }
        arrays: dict[str, npt.NDArray[Any]] = {
            "scalars": np.frombuffer(json.dumps(scalars).encode(), dtype=np.uint8),
            "start": self.start,
        }
        if self.trajectory is not None:
            arrays.update(self.trajectory._asdict())
        buffer = io.BytesIO()
        np.savez(buffer, allow_pickle=False, **arrays)
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> Attempt:
        """Parses :meth:`to_bytes` (never unpickles)."""
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            scalars = json.loads(archive["scalars"].tobytes())
            if "states" in archive and "ti_controls" not in archive:
                raise BuildMismatchError(
                    "the journal was written by an older mbilqr (no TI controls); delete the "
                    ".partial file to rebuild"
                )
            trajectory = (
                Trajectory(*(archive[name] for name in Trajectory._fields))
                if "states" in archive
                else None
            )
            start = archive["start"]
        return cls(
            index=int(scalars["index"]),
            start=start,
            kept=bool(scalars["kept"]),
            terminal_distance=_float(scalars["terminal_distance"]),
            cost=_float(scalars["cost"]),
            iterations=int(scalars["iterations"]),
            converged=bool(scalars["converged"]),
            seconds=float(scalars["seconds"]),
            error=scalars["error"],
            trajectory=trajectory,
        )


def _json_float(value: float) -> float | None:
    """``value``, or None where it is NaN or infinite (JSON has neither)."""
    return float(value) if math.isfinite(value) else None


def _float(value: float | None) -> float:
    """The inverse of :func:`_json_float` (None becomes NaN)."""
    return math.nan if value is None else float(value)


# -- the worker -----------------------------------------------------------------------------

_WORKER = threading.local()


def _worker_system(blob: bytes) -> System:
    """The system pickled as ``blob``, unpickled once per worker thread (a System caches its
    last trajectory, so threads must not share one)."""
    import pickle

    cached: tuple[bytes, System] | None = getattr(_WORKER, "system", None)
    if cached is None or cached[0] != blob:
        cached = (blob, pickle.loads(blob))
        _WORKER.system = cached
    return cached[1]


def run_attempt(system: System | bytes, seed: int, index: int) -> Attempt:
    """Attempt ``index``: start ``x0`` and initial controls ``U0`` from
    ``default_rng([seed, index])`` (``x0`` first), then ``system.solve(x0, U0,
    time_independent=True)``. ``system`` may be given pickled (as the executors receive it).

    An :class:`~mbilqr.errors.MbilqrError` of the solve rejects the attempt (it is a property of
    the start, the same on every run); any other exception propagates to the builder, which
    retries the attempt.
    """
    model = _worker_system(system) if isinstance(system, bytes) else system
    rng = np.random.default_rng([seed, index])
    x0 = model.sample_starts(1, rng)[0]
    U0 = model.random_controls(rng)
    began = time.perf_counter()
    try:
        sol = model.solve(x0, U0, time_independent=True)
    except MbilqrError as err:
        seconds = time.perf_counter() - began
        message = f"{type(err).__name__}: {err}"
        return Attempt(index, x0, False, math.nan, math.nan, 0, False, seconds, message)
    seconds = time.perf_counter() - began
    kept = bool(sol.terminal_distance <= model.eps) and sol.K_ti is not None
    trajectory = None
    if kept and sol.K_ti is not None and sol.k_ti is not None:
        trajectory = Trajectory(
            sol.X[:-1].copy(), sol.U.copy(), sol.K.copy(), sol.K_ti.copy(), sol.U + sol.k_ti
        )
    return Attempt(
        index,
        x0,
        kept,
        float(sol.terminal_distance),
        float(sol.cost),
        int(sol.iterations),
        bool(sol.converged),
        seconds,
        None,
        trajectory,
    )


# -- executors ------------------------------------------------------------------------------


class RayExecutor(Executor):
    """A :class:`concurrent.futures.Executor` over Ray tasks (``pip install mbilqr[ray]``).

    ``submit(fn, *args)`` runs ``ray.remote(fn).options(**options).remote(*args).future()``.
    Ray is imported when the executor is made; call ``ray.init(...)`` first to join a cluster
    (otherwise Ray starts a local one on the first task).
    """

    def __init__(self, **options: Any) -> None:
        """``options`` are Ray task options (``num_cpus``, ``max_retries``, ...)."""
        import ray  # type: ignore[import-not-found]

        self._ray: Any = ray
        self._options = options
        self._remotes: dict[Callable[..., Any], Any] = {}

    def submit(self, fn: Callable[_P, _T], /, *args: _P.args, **kwargs: _P.kwargs) -> Future[_T]:
        """``fn(*args, **kwargs)`` as a Ray task; its ``concurrent.futures.Future``."""
        remote = self._remotes.get(fn)
        if remote is None:
            remote = self._ray.remote(fn)
            if self._options:
                remote = remote.options(**self._options)
            self._remotes[fn] = remote
        future: Future[_T] = remote.remote(*args, **kwargs).future()
        return future


def _default_executor() -> ProcessPoolExecutor:
    """A process pool with one worker per CPU, started by ``spawn`` (safe with threads)."""
    return ProcessPoolExecutor(
        max_workers=os.cpu_count() or 1, mp_context=multiprocessing.get_context("spawn")
    )


class _Runner:
    """Runs attempts on an executor, retrying failed ones; owns (and may rebuild) the default
    process pool when no executor was given."""

    def __init__(
        self, system: System, seed: int, executor: Executor | None, batch: int | None
    ) -> None:
        import pickle

        self._blob = pickle.dumps(system)
        self._seed = seed
        self._owned = executor is None
        self._executor = executor
        workers = getattr(executor, "_max_workers", None) or os.cpu_count() or 1
        self.capacity = batch if batch is not None else 2 * int(workers)
        self.inflight: dict[Future[Attempt], tuple[int, Executor]] = {}
        self.retries: dict[int, int] = {}
        self.failures: list[str] = []

    def submit(self, index: int) -> None:
        """Queues attempt ``index``; a failure to submit counts as a failed attempt."""
        if self._executor is None:
            self._executor = _default_executor()
        executor = self._executor
        try:
            future = executor.submit(run_attempt, self._blob, self._seed, index)
        except Exception as err:
            self._failed(index, err, executor)
            return
        self.inflight[future] = (index, executor)

    def collect(self) -> list[Attempt]:
        """Waits for at least one attempt in flight to end; the attempts that succeeded."""
        finished, _ = wait(list(self.inflight), return_when=FIRST_COMPLETED)
        results: list[Attempt] = []
        for future in finished:
            index, executor = self.inflight.pop(future)
            try:
                results.append(future.result())
            except Exception as err:
                self._failed(index, err, executor)
        return results

    def _failed(self, index: int, err: BaseException, executor: Executor) -> None:
        """Logs the failure of attempt ``index`` on ``executor`` and resubmits it, or raises
        BuildError once it has failed more than MAX_RETRIES times. The default pool is replaced
        when it broke (once: the other attempts lost with it find it replaced already)."""
        count = self.retries.get(index, 0) + 1
        self.retries[index] = count
        message = f"attempt {index}: {type(err).__name__}: {err}"
        self.failures.append(message)
        _LOG.warning("worker failed (try %d of %d), %s", count, MAX_RETRIES + 1, message)
        if count > MAX_RETRIES:
            raise BuildError(
                f"attempt {index} failed {count} times; the last failure: {err}"
            ) from err
        if self._owned and isinstance(err, BrokenProcessPool) and executor is self._executor:
            self._restart_pool()
        self.submit(index)

    def _restart_pool(self) -> None:
        """Replaces the broken default pool; the attempts that were in flight on it are
        resubmitted by their own failures."""
        assert self._executor is not None
        self._executor.shutdown(wait=False, cancel_futures=True)
        self._executor = _default_executor()

    def close(self) -> None:
        """Cancels what is still in flight and shuts the default pool down."""
        for future in self.inflight:
            future.cancel()
        self.inflight.clear()
        if self._owned and self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)


# -- the journal ----------------------------------------------------------------------------


def journal_path(path: str | os.PathLike[str]) -> Path:
    """The journal of a build to ``path``: ``path + ".partial"``."""
    return Path(f"{os.fspath(path)}.partial")


def _frames(data: bytes) -> Iterator[tuple[int, bytes]]:
    """``(end offset, payload)`` of each intact frame, up to the first torn or corrupt one."""
    offset = 0
    while offset + _FRAME.size <= len(data):
        magic, length, crc = _FRAME.unpack_from(data, offset)
        end = offset + _FRAME.size + length
        payload = data[offset + _FRAME.size : end]
        if magic != _FRAME_MAGIC or end > len(data) or zlib.crc32(payload) != crc:
            return
        yield end, payload
        offset = end


def _frame(payload: bytes) -> bytes:
    """A journal record: magic, length, CRC-32, payload."""
    return _FRAME.pack(_FRAME_MAGIC, len(payload), zlib.crc32(payload)) + payload


def read_journal(path: str | os.PathLike[str]) -> tuple[dict[str, Any] | None, list[Attempt]]:
    """The header and the intact attempt records of a journal file (a torn tail is ignored).

    The header is None when the file is empty or its first record is torn. Raises
    ``BuildMismatchError`` when the file is not an mbilqr journal.
    """
    header, attempts, _ = _read_journal(Path(path))
    return header, attempts


def _read_journal(path: Path) -> tuple[dict[str, Any] | None, list[Attempt], int]:
    """:func:`read_journal` plus the length of the intact part."""
    data = path.read_bytes()
    if data and not data.startswith(_FRAME_MAGIC):
        raise BuildMismatchError(f"{path} is not an mbilqr build journal; remove it or rename")
    header: dict[str, Any] | None = None
    attempts: list[Attempt] = []
    good = 0
    for end, payload in _frames(data):
        if header is None:
            header = json.loads(payload)
            if not isinstance(header, dict) or header.get("kind") != _JOURNAL_KIND:
                raise BuildMismatchError(f"{path} is not an mbilqr build journal")
        else:
            attempts.append(Attempt.from_bytes(payload))
        good = end
    return header, attempts, good


class _Journal:
    """The append-only journal of one build call (or nothing when there is no path)."""

    def __init__(self, path: Path | None, header: dict[str, Any]) -> None:
        """Opens or creates the journal at ``path``; raises BuildMismatchError when an existing
        one belongs to a different build."""
        self.attempts: list[Attempt] = []
        self._file: BinaryIO | None = None
        if path is None:
            return
        good = 0
        if path.exists():
            found, self.attempts, good = _read_journal(path)
            if found is not None and found != header:
                raise BuildMismatchError(
                    f"the journal {path} belongs to a different build "
                    f"(seed, first attempt or system settings differ); remove it or use "
                    f"another path"
                )
            if found is None:
                good = 0
        file = open(path, "r+b" if path.exists() else "wb")
        file.truncate(good)
        file.seek(good)
        self._file = file
        if good == 0:
            self._write(json.dumps(header).encode())

    def append(self, attempt: Attempt) -> None:
        """Appends one attempt durably (fsync)."""
        if self._file is not None:
            self._write(attempt.to_bytes())

    def _write(self, payload: bytes) -> None:
        """Writes one framed record and syncs it to disk."""
        assert self._file is not None
        self._file.write(_frame(payload))
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        """Closes the file (the journal stays on disk)."""
        if self._file is not None:
            self._file.close()
            self._file = None


# -- settings and the build log -------------------------------------------------------------

TI_LAW = "unclamped"
"""How the stored TI gains and controls are formed: the unclamped minimizer of each step's model
in the pass with ``V_H = P_G`` (``Solution.K_ti``, ``U + Solution.k_ti``). It is part of the build
settings, so solutions stored with the box-QP's zeroed gain rows (earlier builds) never mix with
these in one memory, journal or cache."""


def system_settings(system: System) -> dict[str, Any]:
    """What a build depends on, as JSON values: the system's name, a SHA-256 of its MJCF, its
    features, control count, dt, H, iteration cap, eps, goal, Q, R, Qf, bounds, start box and
    :data:`TI_LAW`.

    A journal, a finished memory at ``path`` or a memory being extended must match these.
    """
    source = str(system.__getstate__()["model"])
    text = source.encode() if source.lstrip().startswith("<") else Path(source).read_bytes()
    return {
        "name": system.name,
        "model_sha256": hashlib.sha256(text).hexdigest(),
        "features": list(system.feature_names),
        "control_dim": system.control_dim,
        "dt": system.timestep,
        "H": system.horizon,
        "iterations": system.iterations,
        "eps": system.eps,
        "goal": system.goal.tolist(),
        "Q": system.Q.tolist(),
        "R": system.R.tolist(),
        "Qf": system.Qf.tolist(),
        "lower": system.lower.tolist(),
        "upper": system.upper.tolist(),
        "start_low": system.start_low.tolist(),
        "start_high": system.start_high.tolist(),
        "ti_law": TI_LAW,
    }


_LOG_FIELDS = (
    "index",
    "start",
    "kept",
    "terminal_distance",
    "cost",
    "iterations",
    "converged",
    "error",
)


def _attempt_log(attempts: list[Attempt]) -> dict[str, list[Any]]:
    """The build log's columns of ``attempts`` (JSON values)."""
    return {
        "index": [a.index for a in attempts],
        "start": [a.start.tolist() for a in attempts],
        "kept": [a.kept for a in attempts],
        "terminal_distance": [_json_float(a.terminal_distance) for a in attempts],
        "cost": [_json_float(a.cost) for a in attempts],
        "iterations": [a.iterations for a in attempts],
        "converged": [a.converged for a in attempts],
        "error": [a.error for a in attempts],
    }


def _empty_build() -> dict[str, Any]:
    """The build log of a memory with no attempts yet."""
    return {
        "segments": [],
        "kept": 0,
        "tried": 0,
        "attempts": {field: [] for field in _LOG_FIELDS},
        "runtime": {
            "seconds": 0.0,
            "solve_seconds": 0.0,
            "attempt_seconds": [],
            "worker_failures": 0,
            "failures": [],
            "resumed_attempts": 0,
            "executors": [],
        },
    }


def _segments(old: list[list[int]], seed: int, first: int, stop: int) -> list[list[int]]:
    """The ``[seed, first, stop)`` attempt ranges, merging a continuation with the same seed."""
    if old and old[-1][0] == seed and old[-1][2] == first:
        return [*old[:-1], [seed, old[-1][1], stop]]
    return [*old, [seed, first, stop]]


@dataclass
class _Session:
    """What one build call ran: its attempts in index order and how it ran them."""

    seed: int
    first: int
    attempts: list[Attempt]
    seconds: float
    failures: list[str]
    resumed: int
    executor: str


def _merged_build(
    base: dict[str, Any], settings: dict[str, Any], session: _Session
) -> dict[str, Any]:
    """``base``'s build log followed by ``session``'s attempts."""
    attempts = session.attempts
    stop = session.first + len(attempts)
    old_runtime = base["runtime"]
    new_log = _attempt_log(attempts)
    return {
        "format": _BUILD_FORMAT,
        "settings": settings,
        "segments": _segments(base["segments"], session.seed, session.first, stop),
        "kept": base["kept"] + sum(a.kept for a in attempts),
        "tried": base["tried"] + len(attempts),
        "attempts": {k: base["attempts"][k] + new_log[k] for k in _LOG_FIELDS},
        "runtime": {
            "seconds": old_runtime["seconds"] + session.seconds,
            "solve_seconds": old_runtime["solve_seconds"] + sum(a.seconds for a in attempts),
            "attempt_seconds": old_runtime["attempt_seconds"] + [a.seconds for a in attempts],
            "worker_failures": old_runtime["worker_failures"] + len(session.failures),
            "failures": (old_runtime["failures"] + session.failures)[:_FAILURES_LOGGED],
            "resumed_attempts": old_runtime["resumed_attempts"] + session.resumed,
            "executors": [*old_runtime["executors"], session.executor],
        },
    }


def _meta(system: System, build_log: dict[str, Any]) -> dict[str, Any]:
    """The memory's metadata: the system's task and the build log."""
    return {
        "system": system.name,
        "features": list(system.feature_names),
        "dt": system.timestep,
        "H": system.horizon,
        "eps": system.eps,
        "Q": system.Q.tolist(),
        "R": system.R.tolist(),
        "Qf": system.Qf.tolist(),
        "build": build_log,
    }


def _memory(
    memory_class: type[_M],
    system: System,
    base: Memory | None,
    build_log: dict[str, Any],
    attempts: list[Attempt],
) -> _M:
    """``base``'s exemplars followed by those of the kept ``attempts``, with ``build_log``."""
    trajectories = [a.trajectory for a in attempts if a.trajectory is not None]
    first_id = 0 if base is None else build_log["kept"] - len(trajectories)
    horizon = system.horizon
    parts: dict[str, list[npt.NDArray[Any]]] = {
        "states": [t.states for t in trajectories],
        "controls": [t.controls for t in trajectories],
        "gains": [t.gains for t in trajectories],
        "ti_gains": [t.ti_gains for t in trajectories],
        "ti_controls": [t.ti_controls for t in trajectories],
        "solution_ids": [np.full(horizon, first_id + j) for j in range(len(trajectories))],
        "steps": [np.arange(horizon) for _ in trajectories],
    }
    if base is not None:
        if base.ti_controls is None:
            raise BuildMismatchError("the memory predates TI controls; build it anew to extend it")
        for name, part in parts.items():
            part.insert(0, np.asarray(getattr(base, name)))
    n, m = system.state_dim, system.control_dim
    empty = {
        "states": (0, n),
        "controls": (0, m),
        "gains": (0, m, n),
        "ti_gains": (0, m, n),
        "ti_controls": (0, m),
    }
    arrays = {
        name: np.concatenate(part) if part else np.empty(empty.get(name, (0,)))
        for name, part in parts.items()
    }
    return memory_class.from_arrays(
        arrays["states"],
        arrays["controls"],
        arrays["gains"],
        ti_gains=arrays["ti_gains"],
        ti_controls=arrays["ti_controls"],
        solution_ids=arrays["solution_ids"].astype(np.uint32),
        steps=arrays["steps"].astype(np.uint32),
        lower=system.lower,
        upper=system.upper,
        weights=np.ones(n),
        goal=system.goal,
        meta=_meta(system, build_log),
    )


def strip_runtime(memory: _M) -> _M:
    """A copy of ``memory`` without the wall-clock part of its build log
    (``meta["build"]["runtime"]``): what is bit-for-bit identical between builds with the same
    seed, for comparing them (``strip_runtime(a).to_bytes() == strip_runtime(b).to_bytes()``)."""
    meta = memory.meta
    meta.get("build", {}).pop("runtime", None)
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
    runner: _Runner,
    journal: _Journal,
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


def _check_count(name: str, value: object, allow_none: bool = False) -> None:
    """Raises InvalidArgumentError unless ``value`` is an int >= 1 (or None when allowed)."""
    if value is None and allow_none:
        return
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise InvalidArgumentError(f"{name} must be an integer >= 1, got {value!r}")


def _check_arguments(
    system: object, count_name: str, count: object, seed: object, executor: object, **more: object
) -> None:
    """Validates the common arguments of :func:`build` and :func:`extend`."""
    if not isinstance(system, System):
        raise InvalidArgumentError(f"system must be an mbilqr.System, got {type(system).__name__}")
    _check_count(count_name, count)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InvalidArgumentError(f"seed must be an integer >= 0, got {seed!r}")
    if executor is not None and not isinstance(executor, Executor):
        raise InvalidArgumentError(
            f"executor must be a concurrent.futures.Executor, got {type(executor).__name__}"
        )
    for name, value in more.items():
        _check_count(name, value, allow_none=True)


def _finished(
    memory_class: type[_M],
    path: Path | None,
    settings: dict[str, Any],
    base: dict[str, Any],
    seed: int,
    kept: int,
) -> _M | None:
    """The memory already saved at ``path`` by this very build, or None when there is none;
    raises BuildMismatchError when ``path`` holds something else."""
    if path is None or not path.exists():
        return None
    try:
        memory = memory_class.load(path)
    except FormatError as err:
        raise BuildMismatchError(f"{path} exists and is not a memory file ({err})") from err
    found = memory.meta.get("build")
    tried = base["tried"]
    if (
        found is None
        or found.get("settings") != settings
        or found["kept"] != kept
        or any(stop > tried and s != seed for s, _, stop in found["segments"])
        or any(found["attempts"][k][:tried] != base["attempts"][k] for k in _LOG_FIELDS)
    ):
        raise BuildMismatchError(
            f"{path} already holds a memory from a different build (another system, seed, "
            f"or number of solutions); remove it or choose another path"
        )
    if memory.ti_controls is None:
        raise BuildMismatchError(
            f"{path} was built by an older mbilqr, without TI controls; remove it to rebuild"
        )
    return memory


def _build_from(
    memory_class: type[_M],
    system: System,
    base: Memory | None,
    needed: int,
    seed: int,
    executor: Executor | None,
    progress: bool,
    max_attempts: int | None,
    path: str | os.PathLike[str] | None,
    batch: int | None,
) -> _M:
    """The shared body of :func:`build` and :func:`extend`: ``needed`` more kept solutions
    after ``base`` (None: from scratch)."""
    began = time.perf_counter()
    settings = json.loads(json.dumps(system_settings(system)))
    base_build = _empty_build() if base is None else base.meta["build"]
    first = int(base_build["tried"])
    target = Path(path) if path is not None else None
    existing = _finished(
        memory_class, target, settings, base_build, seed, base_build["kept"] + needed
    )
    if existing is not None:
        if target is not None:
            journal_path(target).unlink(missing_ok=True)
        return existing
    header = {"kind": _JOURNAL_KIND, "seed": seed, "first": first, "settings": settings}
    journal = _Journal(None if target is None else journal_path(target), header)
    runner = _Runner(system, seed, executor, batch)
    limit = sys.maxsize if max_attempts is None else first + max_attempts
    bar = tqdm(
        total=needed,
        desc=f"build {system.name}",
        unit="sol",
        file=sys.stderr,
        disable=not progress,
        dynamic_ncols=True,
    )
    try:
        accepted, complete = _run(runner, journal, first, needed, limit, bar)
    finally:
        bar.close()
        runner.close()
        journal.close()
    resumed = {a.index for a in journal.attempts}
    session = _Session(
        seed,
        first,
        accepted,
        time.perf_counter() - began,
        runner.failures,
        sum(a.index in resumed for a in accepted),
        "ProcessPoolExecutor (default)" if executor is None else type(executor).__name__,
    )
    build_log = _merged_build(base_build, settings, session)
    memory = _memory(memory_class, system, base, build_log, accepted)
    if not complete:
        raise AttemptsExhaustedError(
            f"max_attempts={max_attempts} attempts kept only "
            f"{build_log['kept'] - base_build['kept']} of the {needed} solutions asked for",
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
    seed: int = 0,
    executor: Executor | None = None,
    progress: bool = True,
    max_attempts: int | None = None,
    path: str | os.PathLike[str] | None = None,
    batch: int | None = None,
    memory_class: type[_M] = Memory,  # type: ignore[assignment]
) -> _M:
    """A memory of the first ``n_solutions`` kept iLQR solutions of ``system`` (module docs).

    Args:
        system: the :class:`mbilqr.System` (it must pickle, as every System does).
        n_solutions: how many kept solutions (>= 1).
        seed: an integer >= 0; attempt ``i`` uses ``default_rng([seed, i])``.
        executor: any ``concurrent.futures.Executor`` (Dask: ``client.get_executor(pure=False)``,
            Ray: :class:`RayExecutor`); default, a spawn-started process pool, one worker a CPU.
        progress: show a tqdm bar (kept of ``n_solutions``, with the attempts tried) on stderr.
        max_attempts: the most attempts to run; when they keep too few, raises
            ``AttemptsExhaustedError`` whose ``memory`` holds the solutions kept so far (and,
            with ``path``, the journal stays, so a rerun with a larger cap goes on from it).
        path: save the memory there, journaling each attempt to ``path + ".partial"`` so that a
            rerun after a crash resumes. An existing memory at ``path`` made by the same build
            is loaded and returned; any other file there raises ``BuildMismatchError``.
        batch: attempts kept in flight (default twice the executor's workers when it says,
            else twice the CPU count); it changes the speed, never the result.
        memory_class: the :class:`mbilqr.Memory` subclass to return.

    A worker failure (an exception other than an ``MbilqrError`` of the solve, a crashed process)
    is logged on the ``mbilqr.builder`` logger, counted in the build log and retried up to
    :data:`MAX_RETRIES` times before ``BuildError``; a broken default pool is replaced.
    """
    _check_arguments(
        system, "n_solutions", n_solutions, seed, executor, max_attempts=max_attempts, batch=batch
    )
    return _build_from(
        memory_class,
        system,
        None,
        int(n_solutions),
        int(seed),
        executor,
        progress,
        max_attempts,
        path,
        batch,
    )


def extend(
    memory: _M,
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
    """``memory`` (made by :func:`build`) with ``n_more`` further kept solutions.

    The attempts continue after the last one tried, with the build's seed unless ``seed`` is
    given, so ``extend(build(s, n), s, m)`` equals ``build(s, n + m)`` (up to the runtime log).
    The other arguments are those of :func:`build`; ``system`` must have the build's settings
    (:func:`system_settings`), else ``BuildMismatchError``.
    """
    build_log = memory.meta.get("build")
    if build_log is None or build_log.get("format") != _BUILD_FORMAT:
        raise BuildMismatchError("the memory has no build log; only built memories can grow")
    chosen = build_log["segments"][-1][0] if seed is None else seed
    _check_arguments(
        system, "n_more", n_more, chosen, executor, max_attempts=max_attempts, batch=batch
    )
    settings = json.loads(json.dumps(system_settings(system)))
    if settings != build_log["settings"]:
        changed = sorted(k for k in settings if settings[k] != build_log["settings"].get(k))
        if changed == ["ti_law"]:
            raise BuildMismatchError(
                "the memory was built by an older mbilqr, whose TI gains are the box-QP's "
                f"(not {TI_LAW!r}); rebuild it to extend it"
            )
        raise BuildMismatchError(f"the system differs from the memory's build in {changed}")
    return _build_from(
        type(memory),
        system,
        memory,
        int(n_more),
        int(chosen),
        executor,
        progress,
        max_attempts,
        path,
        batch,
    )
