"""The experiments family: the paper's reproduction (:mod:`~mbilqr.experiments.reproduction`), its
report (:mod:`~mbilqr.experiments.report`) and figures (:mod:`~mbilqr.experiments.plots`).
Comparisons between controllers go here."""

from __future__ import annotations

from mbilqr.experiments.reproduction import CONTROLLERS, PAPER, QUICK, Scale, reproduce

__all__ = ["CONTROLLERS", "PAPER", "QUICK", "Scale", "reproduce"]
