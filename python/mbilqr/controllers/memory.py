"""The memory's controllers (paper section II-C): the variants and their one registry.

:class:`MemoryController` is :class:`mbilqr._core.Controller`, made by
:meth:`mbilqr.Memory.controller`: the nearest exemplar's law, ``A`` (u = u_i), ``C-TD``
(u = u_i + K_i (x - x_i)), ``C-TI`` (the TI gains) or ``C-TI-FF`` (u = u_i + k^TI_i +
K^TI_i (x - x_i)), clipped to the bounds, averaged over k neighbours when asked. It implements
the protocol of :mod:`~mbilqr.controllers.base` in Rust. :data:`VARIANTS` and :data:`KERNELS`
are the core's names, the one list that the CLI, the experiments and the docs read.
"""

from __future__ import annotations

from mbilqr._core import KERNELS, VARIANTS
from mbilqr._core import Controller as MemoryController

__all__ = ["KERNELS", "VARIANTS", "MemoryController"]
