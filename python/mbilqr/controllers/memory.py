"""The memory's controllers (paper section II-C): the variants and their one registry.

:class:`MemoryController` is :class:`mbilqr._core.Controller`, made by
:meth:`mbilqr.Memory.controller`: the nearest exemplar's law, ``A`` (u = u_i), ``C-TD``
(u = u_i + K_i (x - x_i)), ``C-TI`` (the TI gains) or ``C-TI-FF`` (u = u_i + k^TI_i +
K^TI_i (x - x_i)), clipped to the bounds, averaged over k neighbours when asked, or, with
``selection="value"``, the law of the one of the k nearest of lowest predicted cost-to-go
``c_i(x) = V_i + V_x,i'dx + dx'V_xx,i dx / 2``. It implements the protocol of
:mod:`~mbilqr.controllers.base` in Rust. :data:`VARIANTS`, :data:`KERNELS` and
:data:`SELECTIONS` are the core's names, the one list that the CLI, the experiments and the
docs read.
"""

from __future__ import annotations

from mbilqr._core import KERNELS, SELECTIONS, VARIANTS
from mbilqr._core import Controller as MemoryController

__all__ = ["KERNELS", "SELECTIONS", "VARIANTS", "MemoryController"]
