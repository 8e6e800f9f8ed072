"""The controllers family: one protocol (:mod:`~mbilqr.controllers.base`) and the controllers
that implement it: the memory's variants (:mod:`~mbilqr.controllers.memory`) and LQR at the
goal with its basin switch (:mod:`~mbilqr.controllers.lqr`). Baselines (energy shaping, MPC,
neural policies) go here, one module each."""

from __future__ import annotations

from mbilqr.controllers.base import BaseController, ControllerProtocol, lockstep
from mbilqr.controllers.lqr import BasinSwitch, GoalLqr, goal_linearization
from mbilqr.controllers.memory import KERNELS, SELECTIONS, VARIANTS, MemoryController

__all__ = [
    "KERNELS",
    "SELECTIONS",
    "VARIANTS",
    "BaseController",
    "BasinSwitch",
    "ControllerProtocol",
    "GoalLqr",
    "MemoryController",
    "goal_linearization",
    "lockstep",
]
