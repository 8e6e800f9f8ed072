"""Online iLQR model-predictive control, plain and warm-started from a memory.

At every control step :class:`IlqrMpc` solves the finite-horizon problem

    min_U  sum_{k<h} (x_k - x_G)'Q(x_k - x_G) + u_k'R u_k + (x_h - x_G)'Qf(x_h - x_G),
    x_0 = x (the current state), x_{k+1} = f(x_k, u_k), lower <= u_k <= upper,

with the Rust iLQR (:meth:`mbilqr.System.ilqr`, at most ``iterations`` iterations) from the
previous step's plan shifted by one step, ``U0 = [u*_1, ..., u*_{h-1}, u_tail]``, and applies
the first control ``u*_0``. The first plan and the tail are zeros for :class:`IlqrMpc`. When a
solve fails (MuJoCo finds a trial unstable), the shifted plan's first control is applied.

With ``feedback=True`` the warm start is the shifted plan's feedback law rolled out from the
current state instead of its open-loop controls: ``U0_k = clip(u*_{k+1} + K_{k+1} (x^_k -
x*_{k+1}))``, ``x^_0 = x``, ``x^_{k+1} = f(x^_k, U0_k)`` (``K`` the solve's gains). On an
unstable plant a disturbed state makes the open-loop controls diverge over a long horizon, and
one iteration from that diverged rollout can lose the plant (docs/compare.md); the feedback
warm start costs one more simulated rollout a step.

Each solve skips iLQR's last linearization (``solve(final_gains=False)``): ``iterations = k``
linearizes the horizon k times, not k + 1, and the gains of the feedback warm start are those
of the solve's last backward pass. Each solve after the first starts from the regularization
the previous one ended with (``mu_init = solution.mu``), so a step that needed a large ``mu``
does not make the next step rediscover it. ``final_gains=True`` and ``carry_mu=False`` restore
the plain solve (benches/mpc_step.py measures both).

:class:`MemoryWarmMpc` takes its first plan, its tail and its fallback from a memory's
controller: the first plan is the memory's closed-loop rollout over the horizon from the
current state, the tail is the memory's control at the plan's last predicted state, and the
fallback is the memory's control at the current state. With ``terminal="value"`` its solves
price the final state by the memory's local value instead of ``Qf``: before each solve it
predicts the plan's last state ``x^_h`` (the warm start ``U0`` rolled out from the current
state), takes the exemplar ``i`` nearest to it (the memory's metric) and solves with the TI
pass's quadratic model of the cost-to-go around ``x_i`` (``mbilqr.ILQR.solve(terminal=...)``),

    V_T(x) = V_i + V_x,i'(x - x_i) + 1/2 (x - x_i)' V_xx,i (x - x_i),

so that a short horizon still sees what lies beyond it (Zhong et al. 2013).

Both are stateful (the plan is run state): evaluation gives each run a :meth:`fresh` copy.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.controllers.base import BaseController, ControllerProtocol
from mbilqr.errors import DynamicsError, InvalidArgumentError
from mbilqr.systems import System

__all__ = ["TERMINALS", "ExemplarValues", "IlqrMpc", "MemoryWarmMpc", "memory_rollout"]

FloatArray = npt.NDArray[np.float64]
Terminal = tuple[float, FloatArray, FloatArray, FloatArray]
"""``(v, g, H, c)`` of ``mbilqr.ILQR.solve(terminal=...)``:
``V_T(x) = v + g'(x - c) + 1/2 (x - c)' H (x - c)``."""

TERMINALS = ("qf", "value")
"""The terminal costs of :class:`MemoryWarmMpc`: the task's ``Qf`` around the goal, or the
memory's local value around the exemplar nearest to the plan's end (module docs)."""


class ExemplarValues(Protocol):
    """What ``terminal="value"`` reads of a memory (a :class:`mbilqr.MemoryStore` has it): the
    exemplar states ``x_i`` (N, n), the TI value terms ``V_i`` (N), ``V_x,i`` (N, n),
    ``V_xx,i`` (N, n, n) or None, and the nearest exemplars of a state."""

    @property
    def states(self) -> FloatArray:
        """``x_i``, (N, n)."""

    @property
    def values(self) -> FloatArray | None:
        """``V_i``, (N), or None."""

    @property
    def value_gradients(self) -> FloatArray | None:
        """``V_x,i``, (N, n), or None."""

    @property
    def value_hessians(self) -> FloatArray | None:
        """``V_xx,i``, (N, n, n), or None."""

    def nearest(
        self, X: npt.ArrayLike, k: int = 1
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """The indices and distances of the ``k`` exemplars nearest to ``X``."""


class IlqrMpc(BaseController):
    """Receding-horizon iLQR (module docs): ``horizon`` steps (h), ``iterations`` iLQR
    iterations a step, ``first_iterations`` for the first solve of a run (default:
    ``iterations``), ``feedback`` the warm start by the shifted feedback law, ``final_gains``
    and ``carry_mu`` the solve's options (module docs)."""

    stateful = True

    def __init__(
        self,
        system: System,
        horizon: int,
        iterations: int = 1,
        *,
        first_iterations: int | None = None,
        feedback: bool = False,
        final_gains: bool = False,
        carry_mu: bool = True,
    ) -> None:
        self.system = system
        self.feedback = bool(feedback)
        self.final_gains = bool(final_gains)
        self.carry_mu = bool(carry_mu)
        self.horizon = count("horizon", horizon)
        self.iterations = count("iterations", iterations)
        self.first_iterations = (
            self.iterations
            if first_iterations is None
            else count("first_iterations", first_iterations)
        )
        self._solver = system.ilqr(max_iter=self.iterations)
        self._first_solver = system.ilqr(max_iter=self.first_iterations)
        self.plan: FloatArray | None = None
        self._law: tuple[FloatArray, FloatArray] | None = None
        self._mu: float | None = None

    def __call__(self, x: npt.ArrayLike, /) -> FloatArray:
        """Solves from ``x`` warm-started from the shifted plan; returns the plan's first
        control (the fallback's when the solve fails)."""
        state = np.asarray(x, dtype=np.float64)
        first = self.plan is None
        U0 = self._first_plan(state) if self.plan is None else self._warm_start(state, self.plan)
        solver = self._first_solver if first else self._solver
        try:
            terminal = self._terminal(state, U0)
            solution = solver.solve(
                state, U0, final_gains=self.final_gains, mu_init=self._mu, terminal=terminal
            )
        except DynamicsError:
            self.plan, self._law = _shifted(U0, U0[-1]), None
            return self._fallback(state, U0)
        self._mu = solution.mu if self.carry_mu else None
        self.plan = _shifted(solution.U, self._tail(solution.X[-1]))
        self._law = (np.asarray(solution.X)[1:-1], np.asarray(solution.K)[1:])
        return np.array(solution.U[0])

    def __getstate__(self) -> dict[str, Any]:
        """The settings and the run state, without the solvers (rebuilt on unpickling), so that
        an MPC can run on a process pool's workers."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_solver", "_first_solver")}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """The pickled state, with the solvers rebuilt from the system."""
        self.__dict__.update(state)
        self._solver = self.system.ilqr(max_iter=self.iterations)
        self._first_solver = self.system.ilqr(max_iter=self.first_iterations)

    def reset(self) -> None:
        """Forgets the plan and the carried regularization."""
        self.plan, self._law, self._mu = None, None, None

    def _warm_start(self, x: FloatArray, plan: FloatArray) -> FloatArray:
        """The initial controls of a solve after the first: the shifted plan, or with
        ``feedback`` its feedback law rolled out from ``x`` (module docs)."""
        if not self.feedback or self._law is None:
            return plan
        states, gains = self._law
        system = self.system
        physics = system.features.physics(x[None])
        U0: FloatArray = plan.copy()
        for k in range(len(gains)):
            dx = system.features.of_physics(physics)[0] - states[k]
            U0[k] = np.clip(plan[k] + gains[k] @ dx, system.lower, system.upper)
            physics, _ = system.simulator.step(physics, U0[k][None])
        return U0

    def fresh(self) -> IlqrMpc:
        """A controller with the same settings and no plan."""
        return IlqrMpc(
            self.system,
            self.horizon,
            self.iterations,
            first_iterations=self.first_iterations,
            feedback=self.feedback,
            final_gains=self.final_gains,
            carry_mu=self.carry_mu,
        )

    def _first_plan(self, x: FloatArray) -> FloatArray:
        """The initial controls (h, m) of a run: zeros."""
        return np.zeros((self.horizon, self.system.control_dim))

    def _tail(self, x_end: FloatArray) -> FloatArray:
        """The control appended to the shifted plan: zero."""
        return np.zeros(self.system.control_dim)

    def _fallback(self, x: FloatArray, plan: FloatArray) -> FloatArray:
        """The control applied when a solve fails: the plan's first."""
        u: FloatArray = np.clip(plan[0], self.system.lower, self.system.upper)
        return u

    def _terminal(self, x: FloatArray, U0: FloatArray) -> Terminal | None:
        """The terminal value of the solve from ``x`` warm-started by ``U0``: None, the
        task's ``Qf`` term."""
        return None


class MemoryWarmMpc(IlqrMpc):
    """:class:`IlqrMpc` whose first plan, tail and fallback come from ``memory_controller``
    (a stateless controller, e.g. :meth:`mbilqr.Memory.controller`): module docs.
    ``terminal`` is one of :data:`TERMINALS`; ``"value"`` needs ``memory``, a memory with
    value terms (InvalidArgumentError otherwise)."""

    def __init__(
        self,
        system: System,
        memory_controller: ControllerProtocol,
        horizon: int,
        iterations: int = 1,
        *,
        first_iterations: int | None = None,
        feedback: bool = False,
        final_gains: bool = False,
        carry_mu: bool = True,
        terminal: str = "qf",
        memory: ExemplarValues | None = None,
    ) -> None:
        super().__init__(
            system,
            horizon,
            iterations,
            first_iterations=first_iterations,
            feedback=feedback,
            final_gains=final_gains,
            carry_mu=carry_mu,
        )
        self.memory_controller = memory_controller
        self.terminal = terminal
        self.memory = memory
        self._values = _value_terms(terminal, memory)

    def fresh(self) -> MemoryWarmMpc:
        """A controller with the same settings and no plan."""
        return MemoryWarmMpc(
            self.system,
            self.memory_controller,
            self.horizon,
            self.iterations,
            first_iterations=self.first_iterations,
            feedback=self.feedback,
            final_gains=self.final_gains,
            carry_mu=self.carry_mu,
            terminal=self.terminal,
            memory=self.memory,
        )

    def _terminal(self, x: FloatArray, U0: FloatArray) -> Terminal | None:
        """With ``terminal="value"``, the local value of the exemplar nearest to the last
        state of ``U0`` rolled out from ``x`` (module docs); else None."""
        if self._values is None or self.memory is None:
            return None
        end = self.system.rollout(x, U0)[-1]
        i = int(self.memory.nearest(end, 1)[0][0])
        V, Vx, Vxx, X = self._values
        return float(V[i]), Vx[i], Vxx[i], X[i]

    def _first_plan(self, x: FloatArray) -> FloatArray:
        """The memory's closed-loop controls over the horizon from ``x``:
        ``u_k = memory(x_k)``, ``x_{k+1} = f(x_k, u_k)``."""
        return memory_rollout(self.system, self.memory_controller, x, self.horizon)[1]

    def _tail(self, x_end: FloatArray) -> FloatArray:
        """The memory's control at the plan's last predicted state."""
        return np.asarray(self.memory_controller(x_end), dtype=np.float64)

    def _fallback(self, x: FloatArray, plan: FloatArray) -> FloatArray:
        """The memory's control at ``x``."""
        return np.asarray(self.memory_controller(x), dtype=np.float64)


def memory_rollout(
    system: System, controller: ControllerProtocol, x0: FloatArray, steps: int
) -> tuple[FloatArray, FloatArray]:
    """The closed loop ``u_k = controller(x_k)``, ``x_{k+1} = f(x_k, u_k)`` from ``x0`` for
    ``steps`` steps: states (steps + 1, n) and clipped controls (steps, m). A step that MuJoCo
    finds unstable keeps the state it reset to."""
    physics = system.features.physics(x0[None])
    X = np.empty((steps + 1, system.state_dim))
    U = np.empty((steps, system.control_dim))
    X[0] = x0
    for k in range(steps):
        U[k] = np.clip(np.asarray(controller(X[k]), dtype=np.float64), system.lower, system.upper)
        physics, _ = system.simulator.step(physics, U[k][None])
        X[k + 1] = system.features.of_physics(physics)[0]
    return X, U


def _value_terms(
    terminal: str, memory: ExemplarValues | None
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None:
    """The memory's ``(V, V_x, V_xx, x)`` for ``terminal="value"`` (read once: the memory is
    immutable and its ``states`` is a fresh copy per access), None for ``"qf"``;
    InvalidArgumentError for another name or a missing memory or value terms."""
    if terminal not in TERMINALS:
        raise InvalidArgumentError(
            f"terminal must be one of {', '.join(TERMINALS)}, got {terminal!r}"
        )
    if terminal == "qf":
        return None
    if memory is None:
        raise InvalidArgumentError('terminal="value" needs the memory (memory=...)')
    V, Vx, Vxx = memory.values, memory.value_gradients, memory.value_hessians
    if V is None or Vx is None or Vxx is None:
        raise InvalidArgumentError(
            'terminal="value" needs a memory with value terms (the TI pass\'s V, V_x, V_xx)'
        )
    return V, Vx, Vxx, memory.states


def _shifted(U: Any, tail: FloatArray) -> FloatArray:
    """``[U_1, ..., U_{h-1}, tail]``."""
    controls = np.asarray(U, dtype=np.float64)
    return np.vstack((controls[1:], tail[None]))
