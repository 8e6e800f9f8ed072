"""Files: loading reads only regular memory files of the length their header declares, and
every OSError of the binding carries its errno, strerror and file name, as ``open`` raises it.

A FIFO and ``/dev/zero`` are loaded in a subprocess with a timeout, so that a regression (a
FIFO waits for a writer forever, ``/dev/zero`` reads until memory runs out) fails the test
instead of hanging the run.
"""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

import mbilqr
from mbilqr import _core
from mbilqr.errors import CorruptFileError

LOAD_SPECIAL = """
import json, sys, time
from mbilqr import _core
out = {}
for path in sys.argv[1:]:
    t = time.perf_counter()
    try:
        _core.Memory.load(path)
        out[path] = ["loaded", 0.0]
    except Exception as e:
        out[path] = [type(e).__name__ + ": " + str(e), time.perf_counter() - t]
print(json.dumps(out))
"""


def small_memory() -> _core.Memory:
    """A memory of three exemplars of two states and one control."""
    rng = np.random.default_rng(3)
    return _core.Memory.from_arrays(
        rng.normal(size=(3, 2)), rng.normal(size=(3, 1)), rng.normal(size=(3, 1, 2))
    )


def load_in_subprocess(*paths: str) -> dict[str, list[object]]:
    """What `Memory.load` does with each path, in a fresh interpreter; the child times each
    load itself, so a busy machine's slow start and exit count only against the 120 s that
    stop a hang."""
    done = subprocess.run(
        [sys.executable, "-c", LOAD_SPECIAL, *paths],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    result: dict[str, list[object]] = json.loads(done.stdout)
    return result


@pytest.mark.timed
def test_a_fifo_and_dev_zero_are_refused_before_reading(tmp_path: Path) -> None:
    fifo = tmp_path / "memory.mbq"
    os.mkfifo(fifo)
    special = [str(fifo), "/dev/zero"]
    results = load_in_subprocess(*special)
    for path in special:
        message, took = results[path]
        assert isinstance(message, str) and message.startswith("CorruptFileError"), message
        assert path in message and "not a memory file" in message
        assert isinstance(took, float) and took < 0.5
    assert "a FIFO" in str(results[str(fifo)][0])


def test_a_directory_is_refused_as_open_refuses_it(tmp_path: Path) -> None:
    with pytest.raises(IsADirectoryError) as info:
        _core.Memory.load(tmp_path)
    assert (info.value.errno, info.value.filename) == (errno.EISDIR, str(tmp_path))


@pytest.mark.parametrize("change", ["shorter", "longer"])
def test_a_file_of_another_length_than_its_header_says_is_corrupt(
    tmp_path: Path, change: str
) -> None:
    data = small_memory().to_bytes()
    path = tmp_path / "m.mbq"
    path.write_bytes(data[:-1] if change == "shorter" else data + b"\0")
    with pytest.raises(CorruptFileError, match="implies"):
        _core.Memory.load(path)


def check_os_error(error: OSError, kind: type[OSError], code: int, path: Path) -> None:
    """`error` is `kind(code, os.strerror(code), str(path))`, as `open` would raise it."""
    assert type(error) is kind
    assert (error.errno, error.strerror, error.filename) == (code, os.strerror(code), str(path))
    assert str(path) in str(error)


LOADERS: list[Callable[[Path], object]] = [_core.Memory.load, mbilqr.Memory.load]


@pytest.mark.parametrize("load", LOADERS, ids=["core", "package"])
def test_load_of_a_missing_file_names_it(tmp_path: Path, load: Callable[[Path], object]) -> None:
    path = tmp_path / "missing.mbq"
    with pytest.raises(FileNotFoundError) as info:
        load(path)
    check_os_error(info.value, FileNotFoundError, errno.ENOENT, path)


@pytest.mark.parametrize("package", [False, True], ids=["core", "package"])
@pytest.mark.parametrize("overwrite", [False, True])
def test_save_errors_name_the_path(tmp_path: Path, package: bool, overwrite: bool) -> None:
    core = small_memory()
    memory: _core.Memory | mbilqr.Memory = mbilqr.Memory(core) if package else core
    missing = tmp_path / "no" / "folder" / "m.mbq"
    with pytest.raises(FileNotFoundError) as info:
        memory.save(missing, overwrite)
    check_os_error(info.value, FileNotFoundError, errno.ENOENT, missing)
    with pytest.raises(IsADirectoryError) as dir_info:
        memory.save(tmp_path, overwrite)
    check_os_error(dir_info.value, IsADirectoryError, errno.EISDIR, tmp_path)
    assert list(tmp_path.iterdir()) == [], "no file left behind"


def test_save_under_a_file_is_a_not_a_directory_error(tmp_path: Path) -> None:
    # (a read-only folder would not stop root, who runs CI; a file as a folder stops anyone)
    blocker = tmp_path / "plain"
    blocker.write_text("not a folder")
    with pytest.raises(NotADirectoryError) as info:
        small_memory().save(blocker / "m.mbq")
    check_os_error(info.value, NotADirectoryError, errno.ENOTDIR, blocker / "m.mbq")
    assert blocker.read_text() == "not a folder"


def test_save_and_load_round_trip_through_the_streams(tmp_path: Path) -> None:
    memory = small_memory()
    path = tmp_path / "m.mbq"
    memory.save(path)
    assert path.read_bytes() == memory.to_bytes()
    np.testing.assert_array_equal(_core.Memory.load(path).states, memory.states)
