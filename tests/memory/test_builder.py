"""The memory builder: contents, determinism across executors, resume, retries, growth, errors.

The subject is the build machinery, not the paper's task, so the builds run on the quick
pendulum (``tests.quick``: H = 40, about half its attempts kept); the oracle is a serial build of
the same system and seed, or the attempts themselves rerun one by one."""

from __future__ import annotations

import functools
import io
import logging
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import mbilqr
from mbilqr import memory as memory_family
from mbilqr.errors import (
    AttemptsExhaustedError,
    BuildError,
    BuildMismatchError,
    InvalidArgumentError,
)
from tests.quick import quick_pendulum

SEED = 0
ROOT = Path(__file__).resolve().parents[2]
CRASH_MARKER = "MBILQR_TEST_CRASH_MARKER"


def system() -> mbilqr.System:
    """The quick pendulum (``tests.quick``: a kept solution takes about two 0.05 s attempts)."""
    return quick_pendulum()


def serial() -> ThreadPoolExecutor:
    """One worker thread: the plainest executor."""
    return ThreadPoolExecutor(max_workers=1)


@functools.cache
def reference(n: int) -> mbilqr.Memory:
    """The build of ``n`` solutions with SEED on one thread (computed once per n)."""
    with serial() as pool:
        return mbilqr.Memory.build(system(), n, seed=SEED, executor=pool, progress=False)


def same(a: mbilqr.Memory, b: mbilqr.Memory) -> bool:
    """Bit-for-bit equal up to the wall-clock runtime log."""
    return memory_family.strip_runtime(a).to_bytes() == memory_family.strip_runtime(b).to_bytes()


class FailFirst(Executor):
    """Delegates to ``inner``, but the first ``failures`` submissions fail (as a worker would)."""

    def __init__(self, inner: Executor, failures: int = 1) -> None:
        self.inner = inner
        self.failures = failures
        self.submitted = 0

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        self.submitted += 1
        if self.submitted <= self.failures:
            future: Future[Any] = Future()
            future.set_exception(OSError("worker lost"))
            return future
        return self.inner.submit(fn, *args, **kwargs)


class NoSubmit(Executor):
    """An executor that must not be used."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        raise AssertionError("nothing should be computed")


class CrashOnce(mbilqr.System):
    """A pendulum whose first solve in any process kills that process (once per marker file)."""

    def ilqr(self, **overrides: Any) -> mbilqr.ILQR:
        marker = os.environ.get(CRASH_MARKER)
        if marker is not None and not os.path.exists(marker):
            Path(marker).touch()
            os._exit(1)
        return super().ilqr(**overrides)


# -- contents -------------------------------------------------------------------------------


def test_contents_follow_the_kept_attempts() -> None:
    sys_ = system()
    memory = reference(2)
    log = memory.meta["build"]
    H = sys_.horizon
    assert len(memory) == 2 * H
    assert log["kept"] == 2 and log["tried"] == len(log["attempts"]["kept"])
    assert log["attempts"]["index"] == list(range(log["tried"]))
    assert log["attempts"]["kept"][-1] is True, "the build stops at the last kept attempt"
    assert log["segments"] == [[SEED, 0, log["tried"]]]
    kept = [i for i, k in enumerate(log["attempts"]["kept"]) if k]
    np.testing.assert_array_equal(memory.solution_ids, np.repeat([0, 1], H))
    np.testing.assert_array_equal(memory.steps, np.tile(np.arange(H), 2))
    for sid, index in enumerate(kept):
        attempt = memory_family.run_attempt(sys_, SEED, index)
        assert attempt.kept and attempt.terminal_distance <= sys_.eps
        assert attempt.trajectory is not None
        rows = slice(sid * H, (sid + 1) * H)
        np.testing.assert_array_equal(memory.states[rows], attempt.trajectory.states)
        np.testing.assert_array_equal(memory.controls[rows], attempt.trajectory.controls)
        np.testing.assert_array_equal(memory.gains[rows], attempt.trajectory.gains)
        assert memory.ti_gains is not None
        np.testing.assert_array_equal(memory.ti_gains[rows], attempt.trajectory.ti_gains)
        np.testing.assert_array_equal(memory.states[rows][0], attempt.start)
    for index, dist in enumerate(log["attempts"]["terminal_distance"]):
        assert (dist is not None and dist <= sys_.eps) == (index in kept)


def test_metadata_describes_the_system() -> None:
    sys_ = system()
    memory = reference(2)
    meta = memory.meta
    assert meta["system"] == sys_.name and meta["H"] == sys_.horizon and meta["eps"] == sys_.eps
    assert meta["dt"] == sys_.timestep
    np.testing.assert_array_equal(meta["Q"], sys_.Q)
    np.testing.assert_array_equal(meta["Qf"], sys_.Qf)
    np.testing.assert_array_equal(memory.lower, sys_.lower)
    np.testing.assert_array_equal(memory.upper, sys_.upper)
    np.testing.assert_array_equal(memory.goal, sys_.goal)
    np.testing.assert_array_equal(memory.weights, np.ones(3))
    assert meta["build"]["settings"] == sys_.settings()
    runtime = meta["build"]["runtime"]
    assert runtime["seconds"] > 0 and len(runtime["attempt_seconds"]) == meta["build"]["tried"]
    assert runtime["worker_failures"] == 0


# -- determinism across executors -----------------------------------------------------------


@pytest.mark.slow
def test_one_and_two_workers_give_the_same_memory() -> None:
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=spawn) as one:
        a = mbilqr.Memory.build(system(), 2, seed=SEED, executor=one, progress=False)
    with ProcessPoolExecutor(2, mp_context=spawn) as two:
        b = mbilqr.Memory.build(system(), 2, seed=SEED, executor=two, progress=False)
    with ThreadPoolExecutor(2) as threads:
        c = mbilqr.Memory.build(system(), 2, seed=SEED, executor=threads, progress=False, batch=7)
    assert same(a, b) and same(a, c) and same(a, reference(2))


@pytest.mark.slow
def test_dask_local_cluster_matches_the_local_build() -> None:
    import distributed

    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            # the scheduler's HTTP server on any free port: at its default 8787 it collides
            # with another cluster on the machine (a warning, an error here)
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        executor = client.get_executor(pure=False)
        memory = mbilqr.Memory.build(system(), 3, seed=SEED, executor=executor, progress=False)
    assert same(memory, reference(3))


@pytest.mark.slow
def test_ray_adapter_matches_the_local_build() -> None:
    import ray

    ray.init(num_cpus=1, include_dashboard=False)  # one worker: the adapter is the subject
    try:
        memory = mbilqr.Memory.build(
            system(), 2, seed=SEED, executor=memory_family.RayExecutor(), progress=False
        )
    finally:
        ray.shutdown()
    assert same(memory, reference(2))


def test_default_pool_and_progress_bar(capsys: pytest.CaptureFixture[str]) -> None:
    memory = mbilqr.Memory.build(system(), 2, seed=SEED)
    assert same(memory, reference(2))
    err = capsys.readouterr().err
    assert "build quick-pendulum" in err and "tried=" in err and "2/2" in err


# -- failures -------------------------------------------------------------------------------


def test_a_failing_worker_is_reported_and_retried(caplog: pytest.LogCaptureFixture) -> None:
    with serial() as pool, caplog.at_level(logging.WARNING, logger="mbilqr.builder"):
        memory = mbilqr.Memory.build(
            system(), 2, seed=SEED, executor=FailFirst(pool), progress=False
        )
    assert same(memory, reference(2))
    assert memory.meta["build"]["runtime"]["worker_failures"] == 1
    assert "worker lost" in memory.meta["build"]["runtime"]["failures"][0]
    assert "worker failed" in caplog.text and "worker lost" in caplog.text


def test_an_attempt_failing_every_time_stops_the_build() -> None:
    failures = memory_family.MAX_RETRIES + 1
    with serial() as pool, pytest.raises(BuildError, match="failed 4 times"):
        mbilqr.Memory.build(
            system(), 2, executor=FailFirst(pool, failures), progress=False, batch=1
        )


def test_a_crashed_default_worker_is_replaced(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    monkeypatch.setenv(CRASH_MARKER, str(tmp_path / "crashed"))
    crashing = CrashOnce(**system().__getstate__())
    with caplog.at_level(logging.WARNING, logger="mbilqr.builder"):
        memory = mbilqr.Memory.build(crashing, 2, seed=SEED, progress=False)
    assert (tmp_path / "crashed").exists()
    assert "BrokenProcessPool" in caplog.text
    assert memory.meta["build"]["runtime"]["worker_failures"] >= 1
    assert same(memory, reference(2))


# -- resume ---------------------------------------------------------------------------------

RESUMED = 100
"""The solutions of the killed build: enough that it is still running when it is killed, once
its third attempt is journaled (274 attempts, about 1.1 s on the project machine: with 10
solutions a loaded CI machine once let the build finish before the poll saw its third attempt)."""

RESUMABLE = """
import sys
from concurrent.futures import ThreadPoolExecutor
import mbilqr
from tests.quick import quick_pendulum
with ThreadPoolExecutor(1) as pool:
    mbilqr.Memory.build(quick_pendulum(), {n}, seed={seed}, executor=pool,
                        progress=False, path=sys.argv[1])
"""


def records(journal: Path) -> int:
    """The number of intact attempts in a journal (0 while it does not exist)."""
    return len(memory_family.read_journal(journal)[1]) if journal.exists() else 0


@pytest.mark.slow
def test_resume_after_a_killed_build(tmp_path: Path) -> None:
    path = tmp_path / "pendulum.mbq"
    journal = memory_family.journal_path(path)
    script = RESUMABLE.format(n=RESUMED, seed=SEED)
    proc = subprocess.Popen([sys.executable, "-c", script, str(path)], cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while records(journal) < 3 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert not path.exists(), "the build finished before it could be killed"
    done = records(journal)
    assert done >= 3
    with serial() as pool:
        memory = mbilqr.Memory.build(
            system(), RESUMED, seed=SEED, executor=pool, progress=False, path=path
        )
    assert same(memory, reference(RESUMED))
    assert memory.meta["build"]["runtime"]["resumed_attempts"] >= 3
    assert same(mbilqr.Memory.load(path), memory) and not journal.exists()


@pytest.mark.slow
def test_a_torn_journal_tail_is_dropped(tmp_path: Path) -> None:
    path = tmp_path / "m.mbq"
    journal = memory_family.journal_path(path)
    with serial() as pool, pytest.raises(AttemptsExhaustedError):
        mbilqr.Memory.build(system(), 3, executor=pool, progress=False, path=path, max_attempts=4)
    header, attempts = memory_family.read_journal(journal)
    assert header is not None and header["seed"] == SEED and len(attempts) >= 4
    whole = journal.read_bytes()
    journal.write_bytes(whole[: len(whole) - 10])
    assert records(journal) == len(attempts) - 1
    with serial() as pool:
        memory = mbilqr.Memory.build(system(), 3, executor=pool, progress=False, path=path)
    assert same(memory, reference(3))


def test_a_finished_memory_at_path_is_returned(tmp_path: Path) -> None:
    path = tmp_path / "m.mbq"
    reference(2).save(path)
    memory = mbilqr.Memory.build(system(), 2, executor=NoSubmit(), progress=False, path=path)
    assert memory.to_bytes() == reference(2).to_bytes()
    with pytest.raises(BuildMismatchError, match="different build"):
        mbilqr.Memory.build(system(), 3, executor=NoSubmit(), progress=False, path=path)
    with pytest.raises(BuildMismatchError, match="different build"):
        mbilqr.Memory.build(system(), 2, seed=1, executor=NoSubmit(), progress=False, path=path)


def test_unrelated_files_are_never_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "notes.mbq"
    path.write_text("my notes")
    with pytest.raises(BuildMismatchError, match="not a memory file"):
        mbilqr.Memory.build(system(), 1, executor=NoSubmit(), progress=False, path=path)
    assert path.read_text() == "my notes"
    other = tmp_path / "other.mbq"
    memory_family.journal_path(other).write_text("something else")
    with pytest.raises(BuildMismatchError, match="not an mbilqr build journal"):
        mbilqr.Memory.build(system(), 1, executor=NoSubmit(), progress=False, path=other)


def test_a_journal_of_another_build_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "m.mbq"
    with serial() as pool, pytest.raises(AttemptsExhaustedError):
        mbilqr.Memory.build(
            system(), 3, seed=5, executor=pool, progress=False, path=path, max_attempts=1
        )
    with pytest.raises(BuildMismatchError, match="belongs to a different build"):
        mbilqr.Memory.build(system(), 3, seed=6, executor=NoSubmit(), progress=False, path=path)


# -- growth and limits ----------------------------------------------------------------------


@pytest.mark.slow
def test_extend_equals_a_bigger_build(tmp_path: Path) -> None:
    with serial() as pool:
        grown = reference(2).extend(system(), 1, executor=pool, progress=False)
        assert same(grown, reference(3))
        saved = reference(2).extend(
            system(), 1, executor=pool, progress=False, path=tmp_path / "g.mbq"
        )
    assert same(saved, reference(3))
    again = reference(2).extend(
        system(), 1, executor=NoSubmit(), progress=False, path=tmp_path / "g.mbq"
    )
    assert again.to_bytes() == saved.to_bytes()
    assert grown.meta["build"]["segments"] == reference(3).meta["build"]["segments"]


def test_extend_with_another_seed_starts_a_segment() -> None:
    with serial() as pool:
        grown = reference(2).extend(system(), 1, seed=9, executor=pool, progress=False)
    tried2 = reference(2).meta["build"]["tried"]
    segments = grown.meta["build"]["segments"]
    assert segments[0] == [SEED, 0, tried2] and segments[1][:2] == [9, tried2]
    H = system().horizon
    assert grown.meta["build"]["kept"] == 3 and len(grown) == 3 * H
    np.testing.assert_array_equal(grown.states[: 2 * H], reference(2).states)


@pytest.mark.slow
def test_max_attempts_raises_with_the_partial_memory() -> None:
    tried3 = reference(3).meta["build"]["tried"]
    cap = tried3 - 1
    with serial() as pool, pytest.raises(AttemptsExhaustedError, match="kept only 2") as info:
        mbilqr.Memory.build(system(), 3, executor=pool, progress=False, max_attempts=cap)
    partial = info.value.memory
    assert isinstance(partial, mbilqr.Memory)
    assert partial.meta["build"]["tried"] == cap and partial.meta["build"]["kept"] == 2
    np.testing.assert_array_equal(partial.states, reference(3).states[: 2 * system().horizon])


def test_subclasses_are_returned() -> None:
    class Mine(mbilqr.Memory):
        __slots__ = ()

    with serial() as pool:
        memory = Mine.build(system(), 1, executor=pool, progress=False)
        assert type(memory) is Mine
        assert type(memory.extend(system(), 1, executor=pool, progress=False)) is Mine


# -- bad input ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_solutions": 0}, "n_solutions"),
        ({"n_solutions": -2}, "n_solutions"),
        ({"n_solutions": 1.5}, "n_solutions"),
        ({"n_solutions": True}, "n_solutions"),
        ({"seed": -1}, "seed"),
        ({"seed": "0"}, "seed"),
        ({"max_attempts": 0}, "max_attempts"),
        ({"batch": 0}, "batch"),
        ({"executor": "pool"}, "Executor"),
        ({"system": "pendulum"}, r"mbilqr\.System"),
    ],
)
def test_bad_arguments(kwargs: dict[str, Any], match: str) -> None:
    args: dict[str, Any] = {"system": system(), "n_solutions": 1, "progress": False}
    args.update(kwargs)
    with pytest.raises(InvalidArgumentError, match=match):
        mbilqr.Memory.build(**args)


def test_extend_needs_a_built_memory_of_the_same_system() -> None:
    plain = mbilqr.Memory.from_arrays(np.zeros((1, 3)), np.zeros((1, 1)), np.zeros((1, 1, 3)))
    with pytest.raises(BuildMismatchError, match="no build log"):
        plain.extend(system(), 1)
    state = system().__getstate__()
    state["eps"] = 0.3
    with pytest.raises(BuildMismatchError, match="eps"):
        reference(2).extend(mbilqr.System(**state), 1)
    old = reference(2)
    meta = old.meta
    del meta["build"]["settings"]["ti_law"]
    with pytest.raises(BuildMismatchError, match="older mbilqr"):
        old.replace(meta=meta).extend(system(), 1)
    bare = reference(2).replace(values=None, value_gradients=None, value_hessians=None)
    with pytest.raises(BuildMismatchError, match="value terms"):
        bare.extend(system(), 1, executor=NoSubmit())
    with pytest.raises(InvalidArgumentError, match="n_more"):
        reference(2).extend(system(), 0)
    with pytest.raises(InvalidArgumentError, match=r"mbilqr\.System"):
        reference(2).extend("pendulum", 1)  # type: ignore[arg-type]


def test_a_journal_entry_without_value_terms_is_refused() -> None:
    kept = memory_family.run_attempt(system(), SEED, reference(1).meta["build"]["tried"] - 1)
    assert kept.trajectory is not None
    with np.load(io.BytesIO(kept.to_bytes())) as archive:
        old = {name: archive[name] for name in archive.files if not name.startswith("value")}
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **old)
    with pytest.raises(BuildMismatchError, match="older mbilqr"):
        memory_family.Attempt.from_bytes(buffer.getvalue())


def test_attempts_round_trip_through_bytes() -> None:
    kept = memory_family.run_attempt(system(), SEED, reference(1).meta["build"]["tried"] - 1)
    rejected = memory_family.run_attempt(system(), SEED, 0 if not kept.index == 0 else 1)
    for attempt in (kept, rejected):
        back = memory_family.Attempt.from_bytes(attempt.to_bytes())
        assert back.index == attempt.index and back.kept == attempt.kept
        np.testing.assert_array_equal(back.start, attempt.start)
        assert (back.trajectory is None) == (attempt.trajectory is None)
