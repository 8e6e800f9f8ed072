"""Batched MuJoCo simulation of a system: rollouts, one-step transitions of many states in
lockstep, and forward-difference transition derivatives.

Every call is one ``mujoco.rollout`` over a batch of full-physics states ``(time, qpos, qvel)``.
The derivatives are those of ``mujoco.mjd_transitionFD`` with ``eps = 1e-6``, bit for bit:
``A^mj = d(q, v)'/d(q, v)`` and ``B^mj = d(q, v)'/du`` by forward differences, a control within
1e-6 of its upper bound differenced backwards.
"""

from __future__ import annotations

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt
from mujoco import rollout as mj_rollout

__all__ = ["FD_EPS", "Simulator"]

FloatArray = npt.NDArray[np.float64]

FD_EPS = 1e-6
"""The finite-difference step of :meth:`Simulator.transition_fd`."""


class Simulator:
    """Batched steps of one MuJoCo model (not shared between threads: it keeps buffers)."""

    def __init__(self, model: mujoco.MjModel, upper: FloatArray) -> None:
        """A simulator of ``model``, whose controls are bounded above by ``upper`` (nu,)."""
        self.model = model
        self._upper = upper
        self._data = mujoco.MjData(model)
        self._roller = mj_rollout.Rollout(nthread=0)
        self._model_lists: dict[int, list[mujoco.MjModel]] = {}

    def simulate(self, state0: FloatArray, controls: FloatArray, nstep: int) -> FloatArray:
        """state0 (B, 1+nq+nv), controls (B, nstep, nu) -> the states after each step
        (B, nstep, 1+nq+nv)."""
        nbatch = state0.shape[0]
        models = self._model_lists.setdefault(nbatch, [self.model] * nbatch)
        state = np.empty((nbatch, nstep, state0.shape[1]))
        sensordata = np.empty((nbatch, nstep, self.model.nsensordata))
        self._roller.rollout(
            models,
            [self._data],
            np.ascontiguousarray(state0),
            np.ascontiguousarray(controls),
            skip_checks=True,
            nstep=nstep,
            state=state,
            sensordata=sensordata,
        )
        return state

    def step(self, physics: FloatArray, controls: FloatArray) -> FloatArray:
        """The full-physics states (B, 1+nq+nv) after one step of each of ``physics``
        (B, 1+nq+nv) under ``controls`` (B, nu): the lockstep of a closed-loop evaluation."""
        states: FloatArray = self.simulate(physics, controls[:, None, :], 1)[:, 0]
        return states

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
