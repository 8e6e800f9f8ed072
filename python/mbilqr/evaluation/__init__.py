"""The evaluation family: closed-loop runs of a controller on a system, their metrics, and the
latency of a control step. Robustness studies (noise, pushes, model errors) go here."""

from __future__ import annotations

from mbilqr.evaluation.basin import Basin, verify_basin
from mbilqr.evaluation.closed_loop import Evaluation, evaluate
from mbilqr.evaluation.latency import Latency, measure_latency
from mbilqr.evaluation.metrics import wilson

__all__ = [
    "Basin",
    "Evaluation",
    "Latency",
    "evaluate",
    "measure_latency",
    "verify_basin",
    "wilson",
]
