"""mbilqr: memory-based global iterative LQR.

Many locally optimal, control-limited iLQR solutions are stored as exemplars (state, control,
feedback gain); at run time the nearest exemplar's controller is applied. After Nikovski, Zhong
& Yerazunis, "Memory-Based Global Iterative Linear Quadratic Control" (CoDIT 2024).
"""

from __future__ import annotations

from mbilqr import errors, systems
from mbilqr._core import (
    ILQR,
    AnalyticPendulum,
    Solution,
    __version__,
    backward_pass,
    box_qp,
    solve_dare,
)
from mbilqr.errors import (
    DynamicsError,
    MbilqrError,
    NonFiniteError,
    RiccatiError,
    ShapeError,
    UnstabilizableError,
)
from mbilqr.evaluate import evaluate
from mbilqr.memory import Controller, Memory
from mbilqr.reproduce import reproduce
from mbilqr.system import System

__all__ = [
    "ILQR",
    "AnalyticPendulum",
    "Controller",
    "DynamicsError",
    "MbilqrError",
    "Memory",
    "NonFiniteError",
    "RiccatiError",
    "ShapeError",
    "Solution",
    "System",
    "UnstabilizableError",
    "__version__",
    "backward_pass",
    "box_qp",
    "errors",
    "evaluate",
    "reproduce",
    "solve_dare",
    "systems",
]
