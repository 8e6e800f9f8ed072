"""The controllers family: one protocol (:mod:`~mbilqr.controllers.base`) and the controllers
that implement it, the memory's variants first (:mod:`~mbilqr.controllers.memory`). Baselines
(LQR, energy shaping, MPC, neural policies) go here, one module each."""

from __future__ import annotations

from mbilqr.controllers.base import BaseController, ControllerProtocol, lockstep
from mbilqr.controllers.memory import KERNELS, VARIANTS, MemoryController

__all__ = [
    "KERNELS",
    "VARIANTS",
    "BaseController",
    "ControllerProtocol",
    "MemoryController",
    "lockstep",
]
