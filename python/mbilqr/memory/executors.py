"""Executors for builds: a pool of worker processes that works from any script, and Ray.

:class:`WorkerPool` is the default. Its workers are fresh Python processes that run
:func:`serve`; they never import the caller's ``__main__`` (as ``multiprocessing``'s spawn and
forkserver do), so a build works from a script without an ``if __name__ == "__main__":`` guard,
from stdin, from ``python -c`` and from a Jupyter kernel, on Linux and macOS alike. A task is a
pickled ``(fn, args, kwargs)``: ``fn`` must be importable by name (a module-level function). A
worker that dies fails only its own task, with ``BrokenProcessPool``, and is replaced for the
next one. :func:`local_pool` is the one factory of local pools in mbilqr.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Callable
from concurrent.futures import Executor, Future, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import IO, Any, ParamSpec, TypeVar

__all__ = ["RayExecutor", "WorkerPool", "local_pool", "serve"]

_P = ParamSpec("_P")
_T = TypeVar("_T")
_LENGTH = struct.Struct("<Q")
_BOOT = (
    "import pickle, struct, sys; "
    "n = struct.unpack('<Q', sys.stdin.buffer.read(8))[0]; "
    "sys.path[:] = pickle.loads(sys.stdin.buffer.read(n)); "
    "from mbilqr.memory.executors import serve; serve({parent})"
)
_WATCH_S = 0.25
_WARNED: set[str] = set()


def _write(stream: IO[bytes], payload: bytes) -> None:
    """One length-prefixed message."""
    stream.write(_LENGTH.pack(len(payload)) + payload)
    stream.flush()


def _read(stream: IO[bytes]) -> bytes | None:
    """One length-prefixed message, or None at a clean end of the stream; EOFError when the
    stream ends inside a message."""
    head = stream.read(_LENGTH.size)
    if not head:
        return None
    if len(head) < _LENGTH.size:
        raise EOFError("the stream ended inside a message")
    (length,) = _LENGTH.unpack(head)
    payload = stream.read(length)
    if len(payload) < length:
        raise EOFError("the stream ended inside a message")
    return payload


def serve(parent: int) -> None:
    """The loop of a worker process: read a pickled ``(fn, args, kwargs)`` from stdin, write
    the pickled ``(True, result)`` or ``(False, exception)`` to stdout, until stdin closes.

    Ctrl-C is left to the parent (which stops the workers); whatever the tasks print goes to
    stderr, so that stdout carries only the answers. The worker ends itself within
    ``_WATCH_S`` seconds when its ``parent`` process is gone (killed, or ended by SIGTERM), even
    in the middle of a task, so that no worker outlives the process that started it.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_watch, args=(parent,), name="mbilqr-watch", daemon=True).start()
    inbox = sys.stdin.buffer
    outbox = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    while (payload := _read(inbox)) is not None:
        try:
            fn, args, kwargs = pickle.loads(payload)
            outcome: tuple[bool, Any] = (True, fn(*args, **kwargs))
        except Exception as err:
            outcome = (False, err)
        try:
            answer = pickle.dumps(outcome)
        except Exception as err:
            answer = pickle.dumps((False, RuntimeError(f"the result does not pickle: {err!r}")))
        _write(outbox, answer)


def _watch(parent: int) -> None:
    """Ends this process as soon as ``parent`` is no longer its parent."""
    while os.getppid() == parent:
        time.sleep(_WATCH_S)
    os._exit(1)


class WorkerPool(Executor):
    """A :class:`concurrent.futures.Executor` over ``max_workers`` worker processes (see the
    module docs); one CPU each by default."""

    def __init__(self, max_workers: int | None = None) -> None:
        self._max_workers = max_workers if max_workers is not None else (os.cpu_count() or 1)
        if self._max_workers < 1:
            raise ValueError(f"max_workers must be >= 1, got {self._max_workers}")
        self._tasks: queue.SimpleQueue[tuple[Future[Any], bytes] | None] = queue.SimpleQueue()
        self._processes: set[subprocess.Popen[bytes]] = set()
        self._lock = threading.Lock()
        self._closed = False
        self._threads = [
            threading.Thread(target=self._drive, name=f"mbilqr-worker-{i}", daemon=True)
            for i in range(self._max_workers)
        ]
        for thread in self._threads:
            thread.start()

    def submit(self, fn: Callable[_P, _T], /, *args: _P.args, **kwargs: _P.kwargs) -> Future[_T]:
        """``fn(*args, **kwargs)`` on a worker; pickling errors raise here."""
        if self._closed:
            raise RuntimeError("cannot schedule new futures after shutdown")
        payload = pickle.dumps((fn, args, kwargs))
        future: Future[_T] = Future()
        self._tasks.put((future, payload))
        return future

    def _spawn(self) -> subprocess.Popen[bytes]:
        """A new worker process, handed this process's ``sys.path``."""
        process = subprocess.Popen(
            [sys.executable, "-c", _BOOT.format(parent=os.getpid())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
        )
        with self._lock:
            self._processes.add(process)
        assert process.stdin is not None
        try:
            _write(process.stdin, pickle.dumps(list(sys.path)))
        except OSError:
            self._retire(process)
            raise
        return process

    def _drive(self) -> None:
        """One thread per worker: hands it tasks one at a time and resolves their futures."""
        process: subprocess.Popen[bytes] | None = None
        while (item := self._tasks.get()) is not None:
            future, payload = item
            if not future.set_running_or_notify_cancel():
                continue
            try:
                if process is None or process.poll() is not None:
                    self._retire(process)  # a worker killed while idle (a cancelling shutdown)
                    process = None
                    process = self._spawn()
                assert process.stdin is not None and process.stdout is not None
                _write(process.stdin, payload)
                answer = _read(process.stdout)
                if answer is None:
                    raise EOFError("the worker closed its output")
            except (OSError, EOFError) as err:
                self._retire(process)
                process = None
                future.set_exception(BrokenProcessPool(f"an mbilqr worker process died ({err})"))
                continue
            try:
                ok, value = pickle.loads(answer)
            except Exception as err:
                ok, value = False, RuntimeError(f"the worker's answer does not unpickle: {err!r}")
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)
        self._retire(process, gently=True)

    def _retire(self, process: subprocess.Popen[bytes] | None, gently: bool = False) -> None:
        """Ends ``process``: closes its input and waits up to 10 s (gently), else kills it;
        then closes its pipes."""
        if process is None:
            return
        with self._lock:
            self._processes.discard(process)
        if gently and process.stdin is not None:
            process.stdin.close()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
        else:
            process.kill()
        process.wait()
        for pipe in (process.stdin, process.stdout):
            if pipe is not None:
                with contextlib.suppress(OSError):  # a broken pipe may hold unflushed bytes
                    pipe.close()

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stops the pool. With ``cancel_futures`` the queued tasks are cancelled and the
        running ones abandoned (their workers are killed); otherwise every task finishes."""
        self._closed = True
        if cancel_futures:
            while True:
                try:
                    item = self._tasks.get_nowait()
                except queue.Empty:
                    break
                if item is not None:
                    item[0].cancel()
            with self._lock:
                running = list(self._processes)
            for process in running:
                process.kill()
        for _ in self._threads:
            self._tasks.put(None)
        if wait:
            for thread in self._threads:
                thread.join()


def local_pool(workers: int | None = None) -> Executor:
    """The local pool of mbilqr: a :class:`WorkerPool` of ``workers`` processes (one per CPU by
    default). Where no Python executable can be started (an embedded interpreter), a thread
    pool instead, with a warning, once."""
    count = workers if workers is not None else (os.cpu_count() or 1)
    if not sys.executable:
        if "threads" not in _WARNED:
            _WARNED.add("threads")
            warnings.warn(
                "mbilqr: no Python executable to start worker processes; building on threads",
                RuntimeWarning,
                stacklevel=2,
            )
        return ThreadPoolExecutor(count)
    return WorkerPool(count)


class RayExecutor(Executor):
    """A :class:`concurrent.futures.Executor` over Ray tasks (``pip install mbilqr[ray]``).

    ``submit(fn, *args)`` runs ``ray.remote(fn).options(**options).remote(*args).future()``.
    Ray is imported when the executor is made; call ``ray.init(...)`` first to join a cluster
    (otherwise Ray starts a local one on the first task).
    """

    def __init__(self, **options: Any) -> None:
        """``options`` are Ray task options (``num_cpus``, ``max_retries``, ...)."""
        import ray  # type: ignore[import-not-found, unused-ignore]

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
