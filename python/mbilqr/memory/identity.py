"""The system of a memory: found from what the memory recorded, and checked against it.

A built memory records its system's :meth:`~mbilqr.systems.System.settings` (the compiled
model's digest among them) in its build log, and where the system came from in
``meta["origin"]``. :func:`system_of` loads that system, or the one given instead, and refuses
it unless its settings are the recorded ones, so a memory is never scored on another model.
"""

from __future__ import annotations

from mbilqr.errors import InvalidArgumentError, SystemMismatchError
from mbilqr.memory.build_log import BuildLog, changed_settings
from mbilqr.memory.store import MemoryStore
from mbilqr.systems import BUILTIN, System, load_system

__all__ = ["check_system", "system_of"]


def check_system(memory: MemoryStore, system: System) -> None:
    """SystemMismatchError unless ``system`` has the settings recorded in ``memory``'s build
    log; a memory with no build log is checked on its dimensions only."""
    if "build" not in memory.meta:
        if (system.state_dim, system.control_dim) != (memory.dim, memory.control_dim):
            raise SystemMismatchError(
                f"the memory has n = {memory.dim}, m = {memory.control_dim}; the system "
                f"{system.name!r} has n = {system.state_dim}, m = {system.control_dim}"
            )
        return
    changed = changed_settings(BuildLog.from_json(memory.meta["build"]).settings, system.settings())
    if changed:
        raise SystemMismatchError(
            f"the memory was not built on the system {system.name!r} ({system.origin}): they "
            f"differ in {', '.join(changed)}"
        )


def system_of(memory: MemoryStore, system: str | System | None = None) -> System:
    """The system ``memory`` was built on, checked by :func:`check_system`.

    ``system`` overrides what the memory records: a :class:`System`, a built-in name or a spec
    file. Otherwise the memory's ``meta["origin"]`` is loaded (``"builtin:<name>"``,
    ``"spec:<path>"``); a memory from before origins were recorded falls back on its built-in
    ``meta["system"]`` name. InvalidArgumentError when nothing names a system that can be loaded.
    """
    if isinstance(system, System):
        found = system
    elif system is not None:
        found = load_system(system)
    else:
        found = load_system(_recorded_origin(memory))
    check_system(memory, found)
    return found


def _recorded_origin(memory: MemoryStore) -> str:
    """The origin the memory records; InvalidArgumentError when it records none."""
    meta = memory.meta
    origin = meta.get("origin")
    if isinstance(origin, str):
        return origin
    name = meta.get("system")
    if isinstance(name, str) and name in BUILTIN:
        return f"builtin:{name}"
    raise InvalidArgumentError(
        "the memory does not record which system it was built on; pass the system "
        "(a built-in name or a spec file)"
    )
