"""mbilqr: memory-based global iterative LQR.

Many locally optimal, control-limited iLQR solutions are stored as exemplars (state, control,
feedback gain); at run time the nearest exemplar's controller is applied. After Nikovski, Zhong
& Yerazunis, "Memory-Based Global Iterative Linear Quadratic Control" (CoDIT 2024).

The package has one subpackage per family, each importing only those below it:
:mod:`mbilqr.systems` (models, features, tasks, simulation), :mod:`mbilqr.memory` (storage,
building, growth), :mod:`mbilqr.controllers` (the controller protocol and the controllers),
:mod:`mbilqr.evaluation` (closed-loop runs, metrics, latency), :mod:`mbilqr.experiments` (the
paper's reproduction) and :mod:`mbilqr.cli`; :mod:`mbilqr._core` is the Rust core and
:mod:`mbilqr.errors` its exceptions.
"""

from __future__ import annotations

from mbilqr import controllers, errors, evaluation, experiments, memory, systems
from mbilqr._core import (
    ILQR,
    AnalyticDoublePendulum,
    AnalyticPendulum,
    Controller,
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
from mbilqr.evaluation import evaluate
from mbilqr.experiments import reproduce
from mbilqr.memory import Memory
from mbilqr.systems import System

__all__ = [
    "ILQR",
    "AnalyticDoublePendulum",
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
    "controllers",
    "errors",
    "evaluate",
    "evaluation",
    "experiments",
    "memory",
    "reproduce",
    "solve_dare",
    "systems",
]
