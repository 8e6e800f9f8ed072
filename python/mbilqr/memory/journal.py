"""The journal of a build: every finished attempt, appended durably, so a rerun resumes.

Each record is framed (magic, length, CRC-32) and fsync'ed to ``path + ".partial"``; a reader
drops a torn or corrupt tail. The first record is the build's header (JSON), the others are
:meth:`~mbilqr.memory.attempt.Attempt.to_bytes` archives (NumPy arrays and JSON only, no pickles).
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

from mbilqr.errors import BuildMismatchError
from mbilqr.memory.attempt import Attempt

__all__ = ["JOURNAL_KIND", "Journal", "journal_path", "read_journal"]

_FRAME = struct.Struct("<4sII")
_FRAME_MAGIC = b"MBQJ"
JOURNAL_KIND = "mbilqr-build-journal"
"""The ``kind`` of a journal's header record."""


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
            if not isinstance(header, dict) or header.get("kind") != JOURNAL_KIND:
                raise BuildMismatchError(f"{path} is not an mbilqr build journal")
        else:
            attempts.append(Attempt.from_bytes(payload))
        good = end
    return header, attempts, good


class Journal:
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
