"""The memory file: bit-exact round trips, damage detection, atomic and safe saving."""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import mbilqr
from mbilqr.errors import (
    CorruptFileError,
    FormatError,
    InvalidArgumentError,
    MemoryFileExistsError,
    UnsupportedVersionError,
)


def small_memory(count: int = 3, seed: int = 0, values: bool = True) -> mbilqr.Memory:
    rng = np.random.default_rng(seed)
    terms = {
        "values": rng.normal(size=count),
        "value_gradients": rng.normal(size=(count, 2)),
        "value_hessians": rng.normal(size=(count, 2, 2)),
    }
    return mbilqr.Memory.from_arrays(
        rng.normal(size=(count, 2)),
        rng.normal(size=(count, 1)),
        rng.normal(size=(count, 1, 2)),
        ti_gains=rng.normal(size=(count, 1, 2)),
        **(terms if values else {}),
        solution_ids=np.arange(count) * 7,
        steps=np.arange(count),
        lower=[-0.4],
        upper=[0.4],
        weights=[1.0, 0.5],
        goal=[0.0, -1.0],
        meta={"system": "pendulum", "dt": 0.02, "nested": {"q": [1, 2]}},
    )


def assert_same(a: mbilqr.Memory, b: mbilqr.Memory) -> None:
    arrays = ("states", "controls", "gains", "ti_gains", "solution_ids", "steps")
    for name in (*arrays, "values", "value_gradients", "value_hessians", "ti_quu"):
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
            continue
        assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), name
    for name in ("lower", "upper", "weights", "goal"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None and y is None) or x.tobytes() == y.tobytes(), name
    assert a.meta == b.meta


def test_round_trip_is_bit_exact(tmp_path: Path) -> None:
    memory = small_memory(500, seed=3)
    path = tmp_path / "m.mbm"
    memory.save(path)
    back = mbilqr.Memory.load(path)
    assert_same(memory, back)
    assert back.to_bytes() == path.read_bytes() == memory.to_bytes()
    X = np.random.default_rng(1).normal(size=(50, 2))
    np.testing.assert_array_equal(back.controller().batch(X), memory.controller().batch(X))


def test_special_values_round_trip() -> None:
    m = mbilqr.Memory.from_arrays(
        np.array([[-0.0, 5e-324]]), np.array([[1e308]]), np.zeros((1, 1, 2))
    )
    back = mbilqr.Memory.from_bytes(m.to_bytes())
    assert_same(m, back)
    assert np.all(np.isneginf(back.lower)) and np.all(np.isposinf(back.upper))


def test_every_byte_flip_is_detected() -> None:
    data = small_memory(2).to_bytes()
    for at in range(len(data)):
        damaged = bytearray(data)
        damaged[at] ^= 0xFF
        with pytest.raises(FormatError):
            mbilqr.Memory.from_bytes(bytes(damaged))


def test_every_truncation_is_detected() -> None:
    data = small_memory(2).to_bytes()
    for length in range(len(data)):
        with pytest.raises(CorruptFileError):
            mbilqr.Memory.from_bytes(data[:length])
    with pytest.raises(CorruptFileError):
        mbilqr.Memory.from_bytes(data + b"\0")


def test_foreign_and_newer_files(tmp_path: Path) -> None:
    foreign = tmp_path / "foreign.npy"
    np.save(foreign, np.zeros(100))
    with pytest.raises(CorruptFileError):
        mbilqr.Memory.load(foreign)
    newer = bytearray(small_memory().to_bytes())
    (current,) = struct.unpack("<I", newer[8:12])
    newer[8:12] = struct.pack("<I", current + 1)
    with pytest.raises(UnsupportedVersionError):
        mbilqr.Memory.from_bytes(bytes(newer))


def test_huge_counts_fail_before_allocating() -> None:
    data = bytearray(small_memory().to_bytes())
    for offset in (16, 24, 32, 40):
        bad = bytearray(data)
        bad[offset : offset + 8] = struct.pack("<Q", 2**63 - 1)
        with pytest.raises(CorruptFileError):
            mbilqr.Memory.from_bytes(bytes(bad))


def test_save_never_overwrites_unless_asked(tmp_path: Path) -> None:
    path = tmp_path / "m.mbm"
    first, second = small_memory(3, seed=1), small_memory(4, seed=2)
    first.save(str(path))
    with pytest.raises(MemoryFileExistsError):
        second.save(path)
    with pytest.raises(FileExistsError):
        second.save(path)
    assert len(mbilqr.Memory.load(path)) == 3
    second.save(path, overwrite=True)
    assert len(mbilqr.Memory.load(path)) == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.mbm"]


def test_missing_file_and_directory(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        mbilqr.Memory.load(tmp_path / "absent.mbm")
    with pytest.raises(FileNotFoundError):
        small_memory().save(tmp_path / "no" / "dir.mbm")


def old_version_bytes(
    memory: mbilqr.Memory, version: int, flags: int, body: list[Any], tail: list[Any]
) -> bytes:
    """``memory`` in the layout of format versions 1 to 4, written field by field here as those
    versions wrote it: the header with ``version`` and ``flags``, the f64 arrays ``body`` (the
    states in exemplar order first), the solution ids and steps, the f64 arrays ``tail``, the
    metadata and the CRC; no stored k-d tree."""
    meta = json.dumps(memory.meta, separators=(",", ":")).encode()
    n, m, count = memory.dim, memory.control_dim, len(memory)
    head = (
        b"\x89MBILQR\n"
        + struct.pack("<II", version, flags)
        + struct.pack("<4Q", n, m, count, len(meta))
    )
    assert all(a is not None for a in body + tail)
    data = (
        head
        + b"".join(np.ascontiguousarray(a, dtype="<f8").tobytes() for a in body)
        + b"".join(
            np.asarray(a, dtype="<u4").tobytes() for a in (memory.solution_ids, memory.steps)
        )
        + b"".join(np.asarray(a, dtype="<f8").tobytes() for a in tail)
        + meta
    )
    return data + struct.pack("<I", zlib.crc32(data))


def version_2_bytes(memory: mbilqr.Memory) -> bytes:
    """``memory`` (TI gains and a goal, no TI controls or value terms) in format version 2."""
    body = [memory.states, memory.controls, memory.gains, memory.ti_gains]
    tail = [memory.lower, memory.upper, memory.weights, memory.goal]
    return old_version_bytes(memory, 2, 0b011, body, tail)


def test_version_2_files_still_read() -> None:
    old = small_memory(4, seed=9, values=False)
    back = mbilqr.Memory.from_bytes(version_2_bytes(old))
    assert_same(old, back)
    assert back.values is None
    assert struct.unpack("<I", back.to_bytes()[8:12]) == (5,), "rewritten as version 5"
    with pytest.raises(InvalidArgumentError, match="value terms"):
        back.controller("C-TI", 2, selection="value")


def version_3_bytes(memory: mbilqr.Memory) -> bytes:
    """``memory`` (TI gains and controls, value terms, a goal; no Q_uu) in format version 3."""
    body = [memory.states, memory.controls, memory.gains, memory.ti_gains, memory.ti_controls]
    body += [memory.values, memory.value_gradients, memory.value_hessians]
    tail = [memory.lower, memory.upper, memory.weights, memory.goal]
    return old_version_bytes(memory, 3, 0b1111, body, tail)


@pytest.mark.parametrize("m", [1, 2])
def test_version_3_files_still_read_and_control_as_before(m: int) -> None:
    """A version 3 file (no Q_uu) loads to the same arrays; its controls are those of the same
    memory built from arrays, bit for bit: for m = 1 the closed form, for m = 2 the clip (the
    controller says it is not exact)."""
    rng = np.random.default_rng(30 + m)
    count = 20
    old = mbilqr.Memory.from_arrays(
        rng.normal(size=(count, 2)),
        rng.uniform(-0.4, 0.4, size=(count, m)),
        rng.normal(size=(count, m, 2)),
        ti_gains=rng.normal(size=(count, m, 2)),
        ti_controls=rng.normal(size=(count, m)),
        values=rng.normal(size=count),
        value_gradients=rng.normal(size=(count, 2)),
        value_hessians=rng.normal(size=(count, 2, 2)),
        lower=[-0.4] * m,
        upper=[0.4] * m,
        goal=[0.0, -1.0],
        meta={"system": "test"},
    )
    back = mbilqr.Memory.from_bytes(version_3_bytes(old))
    assert_same(old, back)
    assert back.ti_quu is None
    X = rng.normal(size=(200, 2)) * 2
    for variant in ("A", "C-TD", "C-TI", "C-TI-FF"):
        for k in (1, 3):
            ctrl = back.controller(variant, k)
            assert not ctrl.exact
            assert ctrl.batch(X).tobytes() == old.controller(variant, k).batch(X).tobytes()


def version_4_bytes(memory: mbilqr.Memory) -> bytes:
    """``memory`` (every optional field) in format version 4: the states in exemplar order and
    no stored k-d tree."""
    body = [memory.states, memory.controls, memory.gains, memory.ti_gains, memory.ti_controls]
    body += [memory.values, memory.value_gradients, memory.value_hessians, memory.ti_quu]
    tail = [memory.lower, memory.upper, memory.weights, memory.goal]
    return old_version_bytes(memory, 4, 0b11111, body, tail)


def test_version_4_files_still_read_to_the_same_tree() -> None:
    """A version 4 file (the states in exemplar order) builds the tree the saved memory had:
    the same arrays, the same version 5 bytes (which store the tree) and the same controls of
    every variant, bit for bit, on a memory large enough for a deep tree."""
    rng = np.random.default_rng(41)
    count, m = 700, 2
    quu = rng.normal(size=(count, m, m))
    old = mbilqr.Memory.from_arrays(
        np.round(rng.normal(size=(count, 3)), 1),
        rng.uniform(-0.4, 0.4, size=(count, m)),
        rng.normal(size=(count, m, 3)),
        ti_gains=rng.normal(size=(count, m, 3)),
        ti_controls=rng.normal(size=(count, m)),
        values=rng.normal(size=count),
        value_gradients=rng.normal(size=(count, 3)),
        value_hessians=rng.normal(size=(count, 3, 3)),
        ti_quu=quu @ quu.transpose(0, 2, 1) + np.eye(m),
        lower=[-0.4] * m,
        upper=[0.4] * m,
        weights=[1.0, 0.5, 2.0],
        goal=[0.0, -1.0, 0.0],
        meta={"system": "test"},
    )
    back = mbilqr.Memory.from_bytes(version_4_bytes(old))
    assert_same(old, back)
    assert back.to_bytes() == old.to_bytes()
    X = rng.normal(size=(300, 3))
    for variant in ("A", "C-TD", "C-TI", "C-TI-FF"):
        for k in (1, 3):
            ours = back.controller(variant, k).batch(X)
            assert ours.tobytes() == old.controller(variant, k).batch(X).tobytes()
