"""Probe runs, their verdicts, and the growth's validation runs re-simulated only where a
candidate solution can change them.

A probe run starts from a state under a disturbance (:class:`~mbilqr.experiments.realaigym.
simulation.Conditions`) and passes after ``N = round(seconds / 2 ms)`` steps when the state of
row N is within the robustness protocol's box around the goal and the end effector is up in
every row after its catch deadline (:func:`passes`).

**Which runs a candidate can change.** The arena controller's torque at a step depends on
the memory only through the feature state its law is handed (built from the measured state
by the velocity estimate and the prediction, which depend only on the earlier steps'
measurements and outputs: a run unchanged up to a step is unchanged at it), the law's
innermost controller, and only where the law
consults it (:func:`~mbilqr.controllers.double_pendulum.consulted`: outside the goal
switch's LQR-only core, below the brake's level); there it depends only on the ``k`` nearest
exemplars (the k-d tree's order, nearest first, ties to the lower index). A candidate
appends the exemplars of one solution, so at a consulted state ``y`` the ``k`` nearest stay
the same unless a new exemplar is at most as far as the ``k``-th nearest old one,
``min_j d(y, x_new,j) <= d_k(y)``. A run none of whose consulted states sees that gets the
same torques at every step, hence the same states and the same verdict: only the others are
simulated again (each run of a lockstep batch is the run alone, so a smaller batch gives
them exactly). :class:`Validation` keeps each run's verdict, its consulted states and their
``d_k`` for the memory it last accepted.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr.controllers.double_pendulum import ARENA_DEFAULTS, DoublePendulumController, consulted
from mbilqr.experiments.realaigym.protocols import UP_HEIGHT, robustness_success
from mbilqr.experiments.realaigym.simulation import BatchPolicy, Conditions, simulate
from mbilqr.memory import Memory
from mbilqr.systems import System
from mbilqr.systems.realaigym import BENCHMARK_DT, end_effector_height

__all__ = ["ProbeRuns", "Validation", "Verdict", "passes"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

ProbeRuns = tuple[list[Conditions], FloatArray, FloatArray]
"""Probe runs: their conditions, start states (B, 4) and catch deadlines (B,) in seconds."""


class _Recording:
    """A lockstep controller that keeps the feature states its law was handed."""

    def __init__(self, policy: DoublePendulumController) -> None:
        self.policy = policy
        self.seen: list[FloatArray] = []

    def start(self, runs: int) -> None:
        self.seen = []
        self.policy.start(runs)

    def act(self, X: FloatArray, t: float) -> FloatArray:
        out = self.policy.act(X, t)
        self.seen.append(self.policy.last_features)
        return out


def passes(
    robot: str, policy: BatchPolicy, runs: ProbeRuns, seconds: float
) -> tuple[BoolArray, FloatArray, FloatArray]:
    """Which runs pass under ``policy`` after ``N = round(seconds / 2 ms)`` steps: the state
    of row N within the robustness box, and the end effector up in every row after
    ``round(deadline / 2 ms)`` (none for a deadline of ``seconds``); their states and applied
    torques up to then (the accumulated clock runs one step further)."""
    conditions, starts, deadlines = runs
    out = simulate(robot, policy, conditions, duration=seconds, x0=starts)
    steps = round(seconds / BENCHMARK_DT)
    X, U = out.X[:, : steps + 1], out.U[:, :steps]
    up = end_effector_height(X[:, :, :2]) > UP_HEIGHT
    late = np.arange(steps + 1)[None, :] > np.round(deadlines / BENCHMARK_DT)[:, None]
    caught = np.all(up | ~late, axis=1)
    return robustness_success(X[:, -1]) & caught, X, U


@dataclass(frozen=True)
class Verdict:
    """A candidate memory's validation: its ``score`` (runs passed), the runs simulated
    again (``rows``) with their verdicts and consulted states (one array (M_i, 6) per row)."""

    memory: Memory
    score: int
    rows: npt.NDArray[np.int64]
    ok: BoolArray
    consulted: list[FloatArray]


class Validation:
    """The fixed validation runs of a growth, judged incrementally (module docs).

    Args:
        robot: the robot the runs simulate.
        system: the memory's system.
        law: the arena settings the controller is built with
            (:meth:`DoublePendulumController.from_settings`).
        runs: the validation runs.
        seconds: their length.
        memory: the memory they are first judged on.
    """

    def __init__(
        self,
        robot: str,
        system: System,
        law: dict[str, Any],
        runs: ProbeRuns,
        seconds: float,
        memory: Memory,
    ) -> None:
        self.robot, self.system, self.law, self.runs, self.seconds = (
            robot,
            system,
            law,
            runs,
            seconds,
        )
        self.k = int(law.get("k", ARENA_DEFAULTS["k"]))
        self.simulated = 0
        rows = np.arange(len(runs[0]))
        self.ok, self._consulted = self._simulate(memory, rows)
        self._kth = [self._kth_distance(memory, s) for s in self._consulted]

    @property
    def passed(self) -> int:
        """The runs the accepted memory passes."""
        return int(self.ok.sum())

    def _simulate(
        self, memory: Memory, rows: npt.NDArray[np.int64]
    ) -> tuple[BoolArray, list[FloatArray]]:
        """The verdicts of the runs ``rows`` under ``memory``'s controller and the feature
        states at which its law consulted the memory, one array per run."""
        controller = DoublePendulumController.from_settings(memory, self.system, self.law)
        recording = _Recording(controller)
        conditions, starts, deadlines = self.runs
        subset = ([conditions[i] for i in rows], starts[rows], deadlines[rows])
        ok, _, _ = passes(self.robot, recording, subset, self.seconds)
        seen = np.stack(recording.seen, axis=1)  # (rows, steps, 6)
        states = [run[consulted(controller.law, run)] for run in seen]
        self.simulated += len(rows)
        return ok, states

    def _kth_distance(self, memory: Memory, states: FloatArray) -> FloatArray:
        """The distance of the ``k``-th nearest exemplar of ``memory`` to each state (+inf
        where the memory holds fewer than ``k``)."""
        if len(memory) < self.k:
            return np.full(len(states), np.inf)
        if len(states) == 0:
            return np.zeros(0)
        out: FloatArray = memory.nearest(states, self.k)[1][:, -1]
        return out

    def judge(self, candidate: Memory, new_states: FloatArray) -> Verdict:
        """The validation of ``candidate``: the accepted memory followed by exemplars at
        ``new_states`` (N, 6). Only the runs that may change are simulated (module docs)."""
        lengths = np.array([len(s) for s in self._consulted])
        flat = np.concatenate(self._consulted) if lengths.sum() else np.zeros((0, 6))
        owner = np.repeat(np.arange(len(lengths)), lengths)
        rows = np.zeros(0, dtype=np.int64)
        if len(flat) and len(new_states):
            added = Memory.from_arrays(
                new_states,
                np.zeros((len(new_states), 1)),
                np.zeros((len(new_states), 1, 6)),
                weights=candidate.weights,
            )
            nearest = added.nearest(flat, 1)[1][:, 0]
            rows = np.unique(owner[nearest <= np.concatenate(self._kth)])
        ok, states = self._simulate(candidate, rows) if len(rows) else (np.zeros(0, dtype=bool), [])
        score = self.passed - int(self.ok[rows].sum()) + int(ok.sum())
        return Verdict(candidate, score, rows, ok, states)

    def accept(self, verdict: Verdict) -> None:
        """Makes ``verdict``'s memory the accepted one."""
        self.ok = self.ok.copy()
        self.ok[verdict.rows] = verdict.ok
        for row, states in zip(verdict.rows.tolist(), verdict.consulted, strict=True):
            self._consulted[row] = states
            self._kth[row] = self._kth_distance(verdict.memory, states)
