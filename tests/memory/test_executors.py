"""The default worker pool: tasks, errors, a dead worker, shutdown, and builds from scripts that
have no ``__main__`` guard (a file, stdin, ``python -c``) of the quick pendulum (``tests.quick``),
against the same build on one thread."""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import CancelledError, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest

import mbilqr
from mbilqr.memory import WorkerPool, local_pool, strip_runtime
from tests.quick import quick_pendulum

ROOT = Path(__file__).resolve().parents[2]

SCRIPT = """\
import mbilqr
from tests.quick import quick_pendulum
memory = mbilqr.Memory.build(quick_pendulum(), 2, seed=4, progress=False, path={path!r})
print(len(memory))
"""


@functools.cache
def serial_build() -> bytes:
    """SCRIPT's build on one thread of this process, without its runtime log (computed once)."""
    with ThreadPoolExecutor(1) as serial:
        memory = mbilqr.Memory.build(quick_pendulum(), 2, seed=4, executor=serial, progress=False)
    return strip_runtime(memory).to_bytes()


def with_tests_importable() -> dict[str, str]:
    """This process's environment with the repository root first on PYTHONPATH, so that a
    script run from elsewhere imports ``tests.quick``."""
    paths = [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


def square(x: int) -> int:
    """x squared, in a worker."""
    return x * x


def pid() -> int:
    """The worker's process id."""
    return os.getpid()


def die() -> None:
    """Ends the worker process at once, as a crash would."""
    os._exit(3)


def test_tasks_return_their_results_in_other_processes() -> None:
    with WorkerPool(2) as pool:
        futures = [pool.submit(square, i) for i in range(20)]
        assert [f.result() for f in futures] == [i * i for i in range(20)]
        pids = {pool.submit(pid).result() for _ in range(4)}
    assert os.getpid() not in pids


def test_an_exception_reaches_the_caller_with_its_type() -> None:
    with WorkerPool(1) as pool:
        with pytest.raises(ValueError, match="invalid literal"):
            pool.submit(int, "not a number").result()
        assert pool.submit(square, 3).result() == 9  # the worker survives it


def test_a_dead_worker_fails_its_task_only_and_is_replaced() -> None:
    with WorkerPool(1) as pool:
        first = pool.submit(pid).result()
        with pytest.raises(BrokenProcessPool, match="died"):
            pool.submit(die).result()
        assert pool.submit(square, 5).result() == 25
        assert pool.submit(pid).result() != first


def open_descriptors() -> int:
    """How many file descriptors this process holds open (Linux)."""
    return len(os.listdir("/proc/self/fd"))


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="counts descriptors in /proc")
def test_a_worker_killed_while_idle_is_replaced_and_its_pipes_closed() -> None:
    before = open_descriptors()
    pool = WorkerPool(1)
    worker = pool.submit(pid).result()
    os.kill(worker, signal.SIGKILL)
    while os.waitid(os.P_PID, worker, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None:
        time.sleep(0.01)  # dead, and left for the pool to reap
    assert pool.submit(square, 6).result() == 36
    assert pool.submit(pid).result() != worker
    pool.shutdown(wait=True)
    assert open_descriptors() == before


def test_shutdown_cancels_what_is_queued() -> None:
    pool = WorkerPool(1)
    futures = [pool.submit(square, i) for i in range(50)]
    pool.shutdown(wait=True, cancel_futures=True)
    cancelled = [f for f in futures if f.cancelled()]
    assert cancelled, "every task ran before the shutdown"
    with pytest.raises(CancelledError):
        cancelled[-1].result()
    with pytest.raises(RuntimeError, match="after shutdown"):
        pool.submit(square, 1)


def test_local_pool_falls_back_on_threads_without_an_executable(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(sys, "executable", "")
    with pytest.warns(RuntimeWarning, match="threads"), local_pool(1) as pool:
        assert isinstance(pool, ThreadPoolExecutor)
        assert pool.submit(square, 4).result() == 16


@pytest.mark.slow
@pytest.mark.parametrize("how", ["file", "stdin", "-c"])
def test_a_script_without_a_main_guard_builds(how: str, tmp_path: Path) -> None:
    out = tmp_path / "memory.mbq"
    script = SCRIPT.format(path=str(out))
    (tmp_path / "build.py").write_text(script)
    argv = {"file": [str(tmp_path / "build.py")], "stdin": ["-"], "-c": ["-c", script]}[how]
    done = subprocess.run(
        [sys.executable, *argv],
        input=script if how == "stdin" else None,
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env=with_tests_importable(),
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str(2 * quick_pendulum().horizon)
    assert strip_runtime(mbilqr.Memory.load(out)).to_bytes() == serial_build()


LONG_BUILD = """\
import signal, sys
import mbilqr
# Ctrl-C as in a foreground shell, also where the test runs in a background job (which
# starts its children with SIGINT ignored, and Python then installs no handler for it).
signal.signal(signal.SIGINT, signal.default_int_handler)
mbilqr.Memory.build(mbilqr.systems.acrobot(), 500, seed=0, progress=False, path=sys.argv[1])
"""


def workers_of(parent: int) -> list[int]:
    """The pids of the worker processes that ``parent`` started (from ``ps``)."""
    listing = subprocess.run(
        ["ps", "-ww", "-eo", "pid=,args="], capture_output=True, text=True, check=True
    ).stdout
    marker = f"serve({parent})"
    return [int(line.split()[0]) for line in listing.splitlines() if marker in line]


@contextlib.contextmanager
def long_build(tmp_path: Path) -> Iterator[subprocess.Popen[bytes]]:
    """A build of many acrobot solutions in a child process, once its workers run; killed on
    leaving (its workers then end themselves) if the test left it running."""
    proc = subprocess.Popen([sys.executable, "-c", LONG_BUILD, str(tmp_path / "a.mbq")])
    try:
        deadline = time.monotonic() + 60
        while len(workers_of(proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.1)
        if len(workers_of(proc.pid)) != 2:
            raise AssertionError("the workers did not start")
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def gone_within(parent: int, seconds: float) -> bool:
    """Whether every worker of ``parent`` has ended within ``seconds``."""
    deadline = time.monotonic() + seconds
    while workers_of(parent) and time.monotonic() < deadline:
        time.sleep(0.05)
    return not workers_of(parent)


@pytest.mark.slow
@pytest.mark.timed
@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL])
def test_no_worker_outlives_a_killed_build(how: signal.Signals, tmp_path: Path) -> None:
    with long_build(tmp_path) as proc:
        proc.send_signal(how)
        proc.wait(timeout=10)
    # a worker's watcher polls every _WATCH_S, but at a load of 12 on 2 cores it waited 2 s for
    # the CPU; 10 s still tells a worker that ends itself from one that computes on
    assert gone_within(proc.pid, 10.0)


@pytest.mark.slow
@pytest.mark.timed
def test_ctrl_c_stops_a_build_and_its_workers_and_keeps_the_journal(tmp_path: Path) -> None:
    with long_build(tmp_path) as proc:
        time.sleep(1.0)  # let some attempts finish
        began = time.monotonic()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=10)
    assert time.monotonic() - began < 3.0
    assert proc.returncode != 0
    assert gone_within(proc.pid, 1.0)
    assert (tmp_path / "a.mbq.partial").exists() and not (tmp_path / "a.mbq").exists()
