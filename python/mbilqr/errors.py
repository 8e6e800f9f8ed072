"""The exceptions of mbilqr.

Every error raised by the Rust core is a :class:`MbilqrError`. Classes for bad input also derive
from :class:`ValueError`, so ``except ValueError`` keeps working for callers that do not know
mbilqr. I/O failures are the builtin :class:`OSError` subclasses (``FileNotFoundError``, ...).
"""

from __future__ import annotations

__all__ = [
    "AttemptsExhaustedError",
    "BuildError",
    "BuildMismatchError",
    "ConvergenceError",
    "CorruptFileError",
    "DynamicsError",
    "EmptyMemoryError",
    "FormatError",
    "InvalidArgumentError",
    "MbilqrError",
    "MemoryFileExistsError",
    "ModelError",
    "NonFiniteError",
    "NotPositiveDefiniteError",
    "RenderError",
    "RiccatiError",
    "ShapeError",
    "SimulationError",
    "SpecError",
    "SystemMismatchError",
    "UnstabilizableError",
    "UnsupportedVersionError",
]


class MbilqrError(Exception):
    """The base class of every mbilqr error."""


class ShapeError(MbilqrError, ValueError):
    """An array has the wrong shape, dimension or length."""


class NonFiniteError(MbilqrError, ValueError):
    """An input holds NaN or an infinity where finite numbers are required."""


class InvalidArgumentError(MbilqrError, ValueError):
    """An argument is outside its valid range (e.g. lower > upper, a negative tolerance)."""


class NotPositiveDefiniteError(MbilqrError, ValueError):
    """A matrix that must be symmetric positive (semi)definite is not (R, Q, or Q_uu)."""


class RiccatiError(MbilqrError, ArithmeticError):
    """The DARE has no acceptable stabilizing solution."""


class UnstabilizableError(RiccatiError):
    """(A, B) is not stabilizable: some mode with |lambda| >= 1 is uncontrollable."""


class ConvergenceError(RiccatiError):
    """The Riccati iteration did not converge to a solution that passes its checks."""


class DynamicsError(MbilqrError, RuntimeError):
    """A dynamics model failed or returned bad data; the original exception is the cause."""


class SimulationError(DynamicsError):
    """MuJoCo found a simulation unstable (NaN, Inf or a huge acceleration) and reset it.

    ``step`` is the step (0-based, within the call) at which it happened, ``state`` the
    ``(qpos, qvel)`` the step started from.
    """

    def __init__(self, message: str, *, step: int, state: object) -> None:
        super().__init__(message)
        self.step = step
        self.state = state


class EmptyMemoryError(MbilqrError, ValueError):
    """The operation needs at least one exemplar and the memory has none."""


class FormatError(MbilqrError, ValueError):
    """A memory file cannot be read."""


class CorruptFileError(FormatError):
    """A memory file is truncated, corrupted, or not a memory file at all."""


class UnsupportedVersionError(FormatError):
    """A memory file was written by a newer version of the format."""


class MemoryFileExistsError(MbilqrError, FileExistsError):
    """Saving would overwrite an existing file and ``overwrite=True`` was not given."""


class ModelError(MbilqrError, ValueError):
    """A MuJoCo model does not compile, or cannot be controlled by mbilqr (no actuator, ...)."""


class RenderError(MbilqrError, RuntimeError):
    """MuJoCo cannot render here (no OpenGL backend: ``MUJOCO_GL=egl`` needs libEGL, ``osmesa``
    needs libOSMesa), or the video encoder failed."""


class SpecError(MbilqrError, ValueError):
    """A system spec file is malformed: a missing or unknown key, a wrong type or size."""


class SystemMismatchError(MbilqrError, ValueError):
    """A memory is used with a system it was not built on (another model, task or settings)."""


class BuildError(MbilqrError, RuntimeError):
    """A memory build could not finish (an attempt kept failing on its workers, ...)."""


class BuildMismatchError(BuildError, ValueError):
    """A build's journal, output file or base memory belongs to a different build (another
    system, seed or number of solutions), so it is neither resumed nor overwritten."""


class AttemptsExhaustedError(BuildError):
    """A build reached ``max_attempts`` before keeping enough solutions.

    ``memory`` holds what was kept by then (all attempts tried are in its build log).
    """

    def __init__(self, message: str, *, memory: object = None) -> None:
        super().__init__(message)
        self.memory = memory
