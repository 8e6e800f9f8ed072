"""Batched MuJoCo simulation of a system: rollouts, one-step transitions of many states in
lockstep, and forward-difference transition derivatives.

Every call is one ``mujoco.rollout`` over a batch of full-physics states ``(time, qpos, qvel)``.
The derivatives are those of ``mujoco.mjd_transitionFD`` with ``eps = 1e-6``, bit for bit:
``A^mj = d(q, v)'/d(q, v)`` and ``B^mj = d(q, v)'/du`` by forward differences, a control within
1e-6 of its upper bound differenced backwards.

**Unstable simulations.** When an acceleration is NaN, infinite or huge, MuJoCo prints a warning
and resets the simulation to ``qpos0`` at rest and time 0, then goes on. Every batch here starts
its clock at :data:`CLOCK` (time enters none of the dynamics mbilqr accepts), so a reset shows
as a time below it: :meth:`Simulator.simulate` raises :class:`~mbilqr.errors.SimulationError`
with the step and the state, and :meth:`Simulator.step` reports the rows it reset.
"""

from __future__ import annotations

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
from mujoco import rollout as mj_rollout

from mbilqr.errors import ShapeError, SimulationError

__all__ = ["CLOCK", "FD_EPS", "Simulator"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

FD_EPS = 1e-6
"""The finite-difference step of :meth:`Simulator.transition_fd`."""

CLOCK = 1000.0
"""The simulation time every batch starts from; a reset by MuJoCo brings it below."""


class Simulator:
    """Batched steps of one MuJoCo model (not shared between threads: it keeps buffers)."""

    def __init__(self, model: mujoco.MjModel, upper: FloatArray) -> None:
        """A simulator of ``model``, whose controls are bounded above by ``upper`` (nu,)."""
        self.model = model
        self._upper = upper
        self._data = mujoco.MjData(model)
        self._roller = mj_rollout.Rollout(nthread=0)
        self._model_lists: dict[int, list[mujoco.MjModel]] = {}

    def simulate(
        self, state0: FloatArray, controls: FloatArray, nstep: int, *, check: bool = True
    ) -> FloatArray:
        """state0 (B, 1+nq+nv), controls (B, nstep, nu) -> the states after each step
        (B, nstep, 1+nq+nv), their clocks started at :data:`CLOCK`. ``check``: raise
        SimulationError when MuJoCo reset any row (see the module docs). ShapeError for an
        empty batch (MuJoCo's rollout would crash on it)."""
        nbatch = state0.shape[0]
        if nbatch == 0 or nstep < 1:
            raise ShapeError(
                f"a simulation needs at least one state and one step, got {nbatch} and {nstep}"
            )
        start = np.array(state0, dtype=np.float64, order="C")
        start[:, 0] = CLOCK
        models = self._model_lists.setdefault(nbatch, [self.model] * nbatch)
        state = np.empty((nbatch, nstep, state0.shape[1]))
        sensordata = np.empty((nbatch, nstep, self.model.nsensordata))
        self._roller.rollout(
            models,
            [self._data],
            start,
            np.ascontiguousarray(controls),
            skip_checks=True,
            nstep=nstep,
            state=state,
            sensordata=sensordata,
        )
        if check:
            _raise_on_reset(start, state)
        return state

    def step(self, physics: FloatArray, controls: FloatArray) -> tuple[FloatArray, BoolArray]:
        """The full-physics states (B, 1+nq+nv) after one step of each of ``physics``
        (B, 1+nq+nv) under ``controls`` (B, nu), the lockstep of a closed-loop evaluation, and
        which rows MuJoCo reset as unstable in that step (B,)."""
        states = self.simulate(physics, controls[:, None, :], 1, check=False)[:, 0]
        return states, states[:, 0] < CLOCK

    def transition_fd(
        self, base: FloatArray, controls: FloatArray, nominal: FloatArray | None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Forward differences of one step at the full-physics states ``base`` (H, 1+nq+nv)
        under ``controls`` (H, nu), in one batched rollout. ``nominal`` (H, nq+nv) are the
        unperturbed successors when known (else they are simulated too). Returns
        ``A^mj`` (H, 2nv, 2nv), ``B^mj`` (H, 2nv, nu) and the successors (H, 2nv)."""
        horizon, nv, nu = base.shape[0], self.model.nv, self.model.nu
        extra = 1 if nominal is None else 0
        npert = extra + 2 * nv + nu
        state0 = np.repeat(base[:, None, :], npert, axis=1)
        coords = np.arange(2 * nv)
        state0[:, extra + coords, 1 + coords] += FD_EPS
        ctrl = np.repeat(controls[:, None, :], npert, axis=1)
        du = np.where(controls + FD_EPS > self._upper, -FD_EPS, FD_EPS)
        j = np.arange(nu)
        ctrl[:, extra + 2 * nv + j, j] += du
        nxt = self.simulate(state0.reshape(-1, base.shape[1]), ctrl.reshape(-1, 1, nu), 1)
        nxt = nxt[:, 0, 1:].reshape(horizon, npert, 2 * nv)
        successors = nxt[:, 0] if nominal is None else nominal
        diff = nxt[:, extra:] - successors[:, None]
        a_mj = diff[:, : 2 * nv].transpose(0, 2, 1) / FD_EPS
        b_mj = diff[:, 2 * nv :].transpose(0, 2, 1) / du[:, None, :]
        return a_mj, b_mj, successors


def _raise_on_reset(start: FloatArray, states: FloatArray) -> None:
    """SimulationError naming the first row and step of ``states`` (B, nstep, 1+nq+nv) whose
    clock fell below :data:`CLOCK`, and the state that step started from."""
    reset = states[:, :, 0] < CLOCK
    if not reset.any():
        return
    row = int(np.argmax(reset.any(axis=1)))
    step = int(np.argmax(reset[row]))
    before = start[row, 1:] if step == 0 else states[row, step - 1, 1:]
    raise SimulationError(
        f"MuJoCo found the simulation unstable and reset it at step {step} (of batch row {row}), "
        f"from (qpos, qvel) = {before.tolist()}",
        step=step,
        state=before.copy(),
    )
