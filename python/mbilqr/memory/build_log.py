"""The build log of a memory: which attempts a build ran, what each gave, and how it ran.

It is stored as JSON in the memory's metadata (``meta["build"]``, the file format is unchanged)
and read back as the typed :class:`BuildLog`. Everything in it but :class:`Runtime` is the same
bit for bit between builds with the same system and seed, whatever the executor.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from mbilqr.errors import BuildMismatchError
from mbilqr.memory.attempt import Attempt, json_float

__all__ = [
    "BUILD_FORMAT",
    "LOG_FIELDS",
    "AttemptLog",
    "BuildLog",
    "Runtime",
    "Session",
    "changed_settings",
]

BUILD_FORMAT = 1
"""The version of the build log's layout."""

LOG_FIELDS = (
    "index",
    "start",
    "kept",
    "terminal_distance",
    "cost",
    "iterations",
    "converged",
    "error",
)
"""The columns of :class:`AttemptLog`, one value per attempt."""

_FAILURES_LOGGED = 20


@dataclass(frozen=True)
class AttemptLog:
    """One column per field of the attempts, in index order (JSON values)."""

    columns: dict[str, list[Any]] = field(default_factory=lambda: {k: [] for k in LOG_FIELDS})

    @classmethod
    def of(cls, attempts: Sequence[Attempt]) -> AttemptLog:
        """The columns of ``attempts``."""
        return cls(
            {
                "index": [a.index for a in attempts],
                "start": [a.start.tolist() for a in attempts],
                "kept": [a.kept for a in attempts],
                "terminal_distance": [json_float(a.terminal_distance) for a in attempts],
                "cost": [json_float(a.cost) for a in attempts],
                "iterations": [a.iterations for a in attempts],
                "converged": [a.converged for a in attempts],
                "error": [a.error for a in attempts],
            }
        )

    def __add__(self, other: AttemptLog) -> AttemptLog:
        """This log followed by ``other``."""
        return AttemptLog({k: self.columns[k] + other.columns[k] for k in LOG_FIELDS})

    def prefix(self, tried: int) -> AttemptLog:
        """The first ``tried`` attempts."""
        return AttemptLog({k: self.columns[k][:tried] for k in LOG_FIELDS})


@dataclass(frozen=True)
class Runtime:
    """How the build ran (wall clock, failures, executors): the part that varies between runs."""

    seconds: float = 0.0
    solve_seconds: float = 0.0
    attempt_seconds: list[float] = field(default_factory=list)
    worker_failures: int = 0
    failures: list[str] = field(default_factory=list)
    resumed_attempts: int = 0
    executors: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Session:
    """What one build call ran: its attempts in index order and how it ran them."""

    seed: int
    first: int
    attempts: list[Attempt]
    seconds: float
    failures: list[str]
    resumed: int
    executor: str


@dataclass(frozen=True)
class BuildLog:
    """The log of every build call that made a memory.

    ``segments`` are the ``(seed, first, stop)`` ranges of attempt indices; ``kept`` and
    ``tried`` count the attempts; ``attempts`` has one entry per attempt tried; ``settings``
    are the system's :meth:`~mbilqr.systems.System.settings`.
    """

    settings: dict[str, Any]
    segments: list[tuple[int, int, int]] = field(default_factory=list)
    kept: int = 0
    tried: int = 0
    attempts: AttemptLog = field(default_factory=AttemptLog)
    runtime: Runtime | None = field(default_factory=Runtime)

    def merged(self, settings: dict[str, Any], session: Session) -> BuildLog:
        """This log followed by ``session``'s attempts."""
        attempts = session.attempts
        old = self.runtime if self.runtime is not None else Runtime()
        return BuildLog(
            settings=settings,
            segments=_segments(self.segments, session.seed, session.first, len(attempts)),
            kept=self.kept + sum(a.kept for a in attempts),
            tried=self.tried + len(attempts),
            attempts=self.attempts + AttemptLog.of(attempts),
            runtime=Runtime(
                seconds=old.seconds + session.seconds,
                solve_seconds=old.solve_seconds + sum(a.seconds for a in attempts),
                attempt_seconds=old.attempt_seconds + [a.seconds for a in attempts],
                worker_failures=old.worker_failures + len(session.failures),
                failures=(old.failures + session.failures)[:_FAILURES_LOGGED],
                resumed_attempts=old.resumed_attempts + session.resumed,
                executors=[*old.executors, session.executor],
            ),
        )

    def without_runtime(self) -> BuildLog:
        """The log without its wall-clock part."""
        return replace(self, runtime=None)

    def to_json(self) -> dict[str, Any]:
        """The log as the JSON object stored in ``meta["build"]``."""
        out: dict[str, Any] = {
            "format": BUILD_FORMAT,
            "settings": self.settings,
            "segments": [list(s) for s in self.segments],
            "kept": self.kept,
            "tried": self.tried,
            "attempts": self.attempts.columns,
        }
        if self.runtime is not None:
            out["runtime"] = {
                "seconds": self.runtime.seconds,
                "solve_seconds": self.runtime.solve_seconds,
                "attempt_seconds": self.runtime.attempt_seconds,
                "worker_failures": self.runtime.worker_failures,
                "failures": self.runtime.failures,
                "resumed_attempts": self.runtime.resumed_attempts,
                "executors": self.runtime.executors,
            }
        return out

    @classmethod
    def from_json(cls, data: Any) -> BuildLog:
        """The log stored as ``data``; BuildMismatchError when it is none of this format."""
        if not isinstance(data, dict) or data.get("format") != BUILD_FORMAT:
            raise BuildMismatchError("the memory has no build log of this mbilqr's format")
        try:
            runtime = data.get("runtime")
            return cls(
                settings=data["settings"],
                segments=[(int(s), int(a), int(b)) for s, a, b in data["segments"]],
                kept=int(data["kept"]),
                tried=int(data["tried"]),
                attempts=AttemptLog({k: list(data["attempts"][k]) for k in LOG_FIELDS}),
                runtime=None if runtime is None else Runtime(**runtime),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise BuildMismatchError(f"the memory's build log is malformed ({err!r})") from err


def _segments(
    old: list[tuple[int, int, int]], seed: int, first: int, count: int
) -> list[tuple[int, int, int]]:
    """The ``[seed, first, stop)`` attempt ranges with ``count`` more attempts from ``first``,
    merging a continuation with the same seed."""
    stop = first + count
    if old and old[-1][0] == seed and old[-1][2] == first:
        return [*old[:-1], (seed, old[-1][1], stop)]
    return [*old, (seed, first, stop)]


def changed_settings(recorded: dict[str, Any], settings: dict[str, Any]) -> list[str]:
    """The keys, sorted, whose values differ between the settings a memory ``recorded`` and a
    system's ``settings`` (compared as JSON values; a key missing on one side differs)."""
    now = json.loads(json.dumps(settings))
    return sorted(k for k in set(now) | set(recorded) if now.get(k) != recorded.get(k))
