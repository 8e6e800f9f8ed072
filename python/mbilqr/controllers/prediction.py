"""The measured state carried forward over the controller's own last outputs: a predictor for
a plant whose measurements arrive late.

With outputs ``u_{n-P} .. u_{n-1}`` of the last P calls, at times ``t_{n-P} .. t_{n-1}``, the
prediction at a call at time ``t_n`` with measured state ``y_n`` is the nominal plant's

    x_hat_n = Phi(y_n; (u_{n-P}, h_{n-P}), .., (u_{n-1}, h_{n-1})),    h_j = t_{j+1} - t_j,

RK4 over each held output in turn (:meth:`mbilqr.systems.realaigym.Plant.advance` for a
batch, the core's ``DelayPredictor`` for one run's calls): the
measurement taken as ``h_{n-P} + .. + h_{n-1}`` seconds old (8 ms for P = 4 at 500 Hz) and
the torques applied since replayed on it. Fewer than P calls reach back at the first calls
and after a gap: a call more than ``max_gap`` after the one before (the global protocol's
resets skip the controller for 0.2 s, and drive the plant with torques the controller never
saw), a clock that goes back or no clock at all start the history again.

Where the measurement is not late the prediction runs ahead of the plant by those seconds,
and around the controller's own outputs it closes a loop: the outputs move the prediction,
which moves the outputs. Near the goal, under the LQR, that loop is benign; in a swing-up
over a memory it switches between exemplars and makes the torque chatter, so the arena's
adapter predicts only below a level of the goal switch's cost-to-go
(:class:`~mbilqr.controllers.DoublePendulumController`, ``predict_below``).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from mbilqr._core import DelayPredictor
from mbilqr.checks import positive
from mbilqr.errors import InvalidArgumentError
from mbilqr.systems.realaigym import BENCHMARK_DT, NOMINAL, Parameters, Plant, analytic_model

__all__ = ["DelayPrediction"]

FloatArray = npt.NDArray[np.float64]


class DelayPrediction:
    """The prediction of the module docs over the last ``calls`` outputs, for B runs of
    ``robot`` in lockstep (one clock), on the plant of ``parameters``."""

    def __init__(
        self,
        robot: str,
        calls: int,
        parameters: Parameters = NOMINAL,
        max_gap: float = 0.005,
    ) -> None:
        if isinstance(calls, bool) or not isinstance(calls, (int, np.integer)) or calls < 1:
            raise InvalidArgumentError(f"calls must be an integer >= 1, got {calls!r}")
        self.robot, self.calls, self.parameters = robot, int(calls), parameters
        self.max_gap = positive("max_gap", max_gap)
        self._plant = Plant(robot, parameters, 1)
        self._actuation = self._plant.actuation.tolist()
        model = analytic_model(robot, parameters, BENCHMARK_DT)
        self._single = DelayPredictor(model, self.calls, self.max_gap)
        self.start(1)

    def start(self, runs: int) -> None:
        """Forgets the calls before and sizes the plant for ``runs`` runs."""
        if runs != self._plant.batch:
            self._plant = Plant(self.robot, self.parameters, runs)
        self._u: list[FloatArray] = []
        self._t: list[float] = []
        self._pending: float | None = None
        self._single.clear()

    def states(self, X: FloatArray, t: float | None) -> FloatArray:
        """The predicted states (B, 4) for measured states ``X`` (B, 4) at time ``t`` (module
        docs); the measured ones at the first call and after a gap."""
        out = np.array(X, dtype=np.float64)
        if out.shape[0] != self._plant.batch:
            self.start(out.shape[0])
        if t is None or not math.isfinite(t):
            self.start(out.shape[0])
            return out
        if self._t and not 0.0 < t - self._t[-1] <= self.max_gap:
            self._u, self._t = [], []
        self._pending = t
        if not self._t:
            return out
        times = [*self._t, t]
        predicted: FloatArray = self._plant.advance(out, np.stack(self._u), np.diff(times))
        return predicted

    def state(
        self, x: tuple[float, float, float, float], t: float | None
    ) -> tuple[float, float, float, float]:
        """:meth:`states` for one run's call, in plain floats, by the core's
        ``DelayPredictor`` on the same plant (its own calls, recorded by :meth:`record_one`)."""
        return self._single.predict(x, t)

    def record_one(self, u1: float, u2: float) -> None:
        """The two torques of the call :meth:`state` was last asked for."""
        a1, a2 = self._actuation
        self._single.record(a1 * u1, a2 * u2)

    def record(self, U: FloatArray) -> None:
        """The outputs (B, 2) of the call :meth:`states` was last asked for; a call without a
        clock is not recorded."""
        if self._pending is None:
            return
        self._u.append(np.array(U, dtype=np.float64))
        self._t.append(self._pending)
        self._pending = None
        if len(self._u) > self.calls:
            del self._u[0], self._t[0]
