"""Finding a system again from a reference: a built-in name, a spec file, or the ``origin`` that
a :class:`~mbilqr.systems.system.System` records (``"builtin:<name>"``, ``"spec:<path>"``)."""

from __future__ import annotations

from pathlib import Path

from mbilqr.errors import InvalidArgumentError
from mbilqr.systems.builtin import BUILTIN
from mbilqr.systems.system import System

__all__ = ["load_system"]


def load_system(reference: str) -> System:
    """The system that ``reference`` names: a built-in (``"pendulum"`` or
    ``"builtin:pendulum"``), a TOML spec file (``"path/to/spec.toml"`` or ``"spec:<path>"``).

    Raises InvalidArgumentError for anything else (an ``"mjcf:"`` or ``"xml"`` origin names a
    model without its task, so it cannot be rebuilt), FileNotFoundError for a missing spec.
    """
    kind, _, rest = reference.partition(":")
    if reference in BUILTIN or (kind == "builtin" and rest in BUILTIN):
        return BUILTIN[rest if kind == "builtin" else reference]()
    if kind == "spec":
        if not Path(rest).is_file():
            raise FileNotFoundError(f"the spec file {rest} is gone; pass the system explicitly")
        return System.from_spec(rest)
    if Path(reference).is_file():
        return System.from_spec(reference)
    if kind in ("mjcf", "xml"):
        raise InvalidArgumentError(
            f"the system {reference!r} was made in Python from a bare MJCF model, so it cannot be "
            f"found again from its name; pass it explicitly (a spec file or a built-in name)"
        )
    raise InvalidArgumentError(
        f"the system must be one of {sorted(BUILTIN)} or a spec file; no file {reference!r}"
    )
