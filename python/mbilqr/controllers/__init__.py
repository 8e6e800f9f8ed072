"""The controllers family: one protocol (:mod:`~mbilqr.controllers.base`) and the controllers
that implement it: the memory's variants (:mod:`~mbilqr.controllers.memory`), LQR at the goal
with its basin switch (:mod:`~mbilqr.controllers.lqr`), and the baselines: energy-based
swing-up (:mod:`~mbilqr.controllers.energy`) and online iLQR MPC, plain or warm-started from a
memory (:mod:`~mbilqr.controllers.mpc`), and an MLP fitted to a memory, with one DAgger round
(:mod:`~mbilqr.controllers.neural`, fitting needs scikit-learn). One module per kind."""

from __future__ import annotations

from mbilqr.controllers.base import BaseController, BatchController, ControllerProtocol, lockstep
from mbilqr.controllers.double_pendulum import DoublePendulumController
from mbilqr.controllers.energy import CartPoleSwingUp, PendulumSwingUp, pole_parameters, swing_up
from mbilqr.controllers.lqr import BasinSwitch, GoalLqr, UprightSwitch, goal_linearization
from mbilqr.controllers.memory import KERNELS, SELECTIONS, VARIANTS, MemoryController
from mbilqr.controllers.mpc import IlqrMpc, MemoryWarmMpc, memory_rollout
from mbilqr.controllers.neural import IlqrExpert, MlpPolicy, dagger, fit_mlp

__all__ = [
    "KERNELS",
    "SELECTIONS",
    "VARIANTS",
    "BaseController",
    "BasinSwitch",
    "BatchController",
    "CartPoleSwingUp",
    "ControllerProtocol",
    "DoublePendulumController",
    "GoalLqr",
    "IlqrExpert",
    "IlqrMpc",
    "MemoryController",
    "MemoryWarmMpc",
    "MlpPolicy",
    "PendulumSwingUp",
    "UprightSwitch",
    "dagger",
    "fit_mlp",
    "goal_linearization",
    "lockstep",
    "memory_rollout",
    "pole_parameters",
    "swing_up",
]
