"""The evaluation family: closed-loop runs of a controller on a system, their metrics, and the
latency of a control step, and the disturbances of a run (noise, pushes, a wrong model)."""

from __future__ import annotations

from mbilqr.evaluation.basin import Basin, verify_basin
from mbilqr.evaluation.closed_loop import Evaluation, evaluate
from mbilqr.evaluation.disturbance import KINDS, Disturbance, perturbed
from mbilqr.evaluation.latency import Latency, measure_latency
from mbilqr.evaluation.metrics import wilson

__all__ = [
    "KINDS",
    "Basin",
    "Disturbance",
    "Evaluation",
    "Latency",
    "evaluate",
    "measure_latency",
    "perturbed",
    "verify_basin",
    "wilson",
]
