"""Type stubs of the compiled extension ``mbilqr._core`` (checked with mypy.stubtest).

Arrays: every ``ArrayLike`` argument is read as ``numpy.ascontiguousarray(a, dtype=float64)``
would lay it out, so any layout (C or Fortran order, transposed or strided views, negative
strides, non-native byte order, read-only) and any integer or floating dtype gives the answer
of the C-order float64 array; a C-contiguous native float64 array is read in place. Complex
and boolean arrays raise ``InvalidArgumentError``, object and string arrays ``ShapeError``,
each naming the dtype. Numbers: a Python ``int``/``float`` or a NumPy integer/floating scalar
(``np.int64``, ``np.float32``) is accepted wherever a number is; a bool is not a number
(``TypeError``). Neighbour counts: ``k`` must satisfy ``1 <= k <= len(memory)`` everywhere
(``Controller``, ``Memory.nearest``), else ``InvalidArgumentError`` naming both numbers.
Controls: a non-finite control (NaN or inf from overflowing gains) raises ``NonFiniteError``
and is never clipped into a bound, and so does a state whose weighted distance to the memory
overflows.
"""

from collections.abc import Sequence
from typing import Any, Literal, Protocol, final, overload

import numpy as np
import numpy.typing as npt

__version__: str

VARIANTS: tuple[str, ...]
"""The controller variants' names, ``("A", "C-TD", "C-TI", "C-TI-FF")`` (the one registry)."""

KERNELS: tuple[str, ...]
"""The averaging kernels' names, ``("mean", "gaussian")``."""

SELECTIONS: tuple[str, ...]
"""The neighbour selections' names, ``("nearest", "value")``."""

FORWARD_PASSES: tuple[str, ...]
"""The iLQR forward-pass modes' names, ``("auto", "linear")``."""

FloatArray = npt.NDArray[np.float64]
ArrayLike = npt.ArrayLike
_Int = int | np.integer[Any]
_Real = float | np.floating[Any] | np.integer[Any]

class _WrapsMemory(Protocol):
    """An object that wraps a core memory, as ``mbilqr.Memory`` does."""

    @property
    def core(self) -> Memory: ...

class BatchedDynamics(Protocol):
    """What ``ILQR`` needs of a Python dynamics model (float64 arrays, H steps)."""

    def rollout(self, x0: FloatArray, U: FloatArray, /) -> ArrayLike:
        """X[0] = x0, X[k+1] = f(X[k], U[k]); x0 (n,), U (H, m) -> X (H+1, n)."""

    def linearize(self, X: FloatArray, U: FloatArray, /) -> tuple[ArrayLike, ArrayLike]:
        """A[k] = df/dx, B[k] = df/du; -> A (H, n, n), B (H, n, m)."""

def solve_dare(
    a: ArrayLike, b: ArrayLike, q: ArrayLike, r: ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Stabilizing P of P = Q + A'PA - A'PB (R + B'PB)^-1 B'PA and K = (R + B'PB)^-1 B'PA."""

@overload
def backward_pass(
    A: ArrayLike,
    B: ArrayLike,
    lx: ArrayLike,
    lu: ArrayLike,
    lxx: ArrayLike,
    luu: ArrayLike,
    lux: ArrayLike,
    Vx: ArrayLike,
    Vxx: ArrayLike,
    U: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    mu: _Real | None = None,
    unclamped: Literal[False] | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """One control-limited backward pass; returns (k (H, m), K (H, m, n), dV (2,)). mu and
    unclamped default (None) to the core's: 0 and False."""

@overload
def backward_pass(
    A: ArrayLike,
    B: ArrayLike,
    lx: ArrayLike,
    lu: ArrayLike,
    lxx: ArrayLike,
    luu: ArrayLike,
    lux: ArrayLike,
    Vx: ArrayLike,
    Vxx: ArrayLike,
    U: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    *,
    mu: _Real | None = None,
    unclamped: Literal[True],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Also each step's unconstrained minimizer k~ (H, m), K~ (H, m, n)."""

def box_qp(
    H: ArrayLike,
    g: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
    x0: ArrayLike | None = None,
) -> tuple[FloatArray, list[bool]]:
    """min 1/2 x'Hx + g'x s.t. lower <= x <= upper; returns (x, free), free[i] False where x_i
    is clamped at a bound.

    Only a solution is returned: with grad = g + Hx, the KKT violation (|grad_i| on free
    variables, the inward part of grad_i at a bound) is at most 1e-6 max(1, |g|, m |H| |x|)
    (max norms). When the solver gives up short of that (iteration
    limit, a step that underflows, huge gradients, a near-singular H) it raises
    ``ConvergenceError``. H must be symmetric up to 1e-10 max|H| (``NotPositiveDefiniteError``
    "must be symmetric") and positive definite on the free set; the bounds need lower <= upper,
    no NaN, lower < inf and upper > -inf (``InvalidArgumentError``)."""

@final
class AnalyticPendulum:
    """The paper's torque-limited pendulum in features [sin th, cos th, thdot]."""

    def __new__(
        cls,
        dt: _Real | None = None,
        mass: _Real | None = None,
        length: _Real | None = None,
        damping: _Real | None = None,
        gravity: _Real | None = None,
        torque_limit: _Real | None = None,
    ) -> AnalyticPendulum:
        """Table I of the paper by default: dt 0.02, mass 0.15, length 0.61, damping 0.05,
        gravity 9.81, torque_limit 0.4."""
    @property
    def dt(self) -> float: ...
    @property
    def mass(self) -> float: ...
    @property
    def length(self) -> float: ...
    @property
    def damping(self) -> float: ...
    @property
    def gravity(self) -> float: ...
    @property
    def torque_limit(self) -> float: ...
    @property
    def lower(self) -> FloatArray: ...
    @property
    def upper(self) -> FloatArray: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def control_dim(self) -> int: ...
    def rollout(self, x0: ArrayLike, u: ArrayLike) -> FloatArray: ...
    def linearize(self, x: ArrayLike, u: ArrayLike) -> tuple[FloatArray, FloatArray]: ...
    def __reduce__(self) -> tuple[Any, tuple[float, float, float, float, float, float]]: ...

@final
class AnalyticDoublePendulum:
    """The RealAIGym double pendulum in features [sin q1, cos q1, sin q2, cos q2, qd1, qd2],
    one torque on joint ``driven`` (0 the shoulder, 1 the elbow), RK4 of ``dt``."""

    def __new__(
        cls,
        driven: _Int,
        dt: _Real,
        m1: _Real,
        m2: _Real,
        l1: _Real,
        r1: _Real,
        r2: _Real,
        I1: _Real,
        I2: _Real,
        g: _Real,
        b1: _Real,
        b2: _Real,
        cf1: _Real,
        cf2: _Real,
        Ir: _Real,
        gr: _Real,
    ) -> AnalyticDoublePendulum: ...
    @property
    def driven(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def control_dim(self) -> int: ...
    def rollout(self, x0: ArrayLike, u: ArrayLike) -> FloatArray: ...
    def linearize(self, x: ArrayLike, u: ArrayLike) -> tuple[FloatArray, FloatArray]: ...
    def __reduce__(self) -> tuple[Any, tuple[float, ...]]: ...

@final
class DelayPredictor:
    def __new__(
        cls, model: AnalyticDoublePendulum, calls: _Int, max_gap: _Real
    ) -> DelayPredictor: ...
    def predict(
        self, x: tuple[float, float, float, float], t: float | None
    ) -> tuple[float, float, float, float]: ...
    def record(self, f1: float, f2: float) -> None: ...
    def clear(self) -> None: ...

@final
class DoublePendulumBatch:
    """Many AnalyticDoublePendulum models stepped at once, one a row."""

    def __new__(cls, models: Sequence[AnalyticDoublePendulum]) -> DoublePendulumBatch: ...
    def __len__(self) -> int: ...
    def step(self, x: ArrayLike, forces: ArrayLike, dt: _Real) -> FloatArray: ...
    def advance(self, x: ArrayLike, forces: ArrayLike, dts: ArrayLike) -> FloatArray: ...
    def acceleration(self, x: ArrayLike, forces: ArrayLike) -> FloatArray: ...

@final
class Solution:
    """An iLQR solution: X (H+1, n), U (H, m), K (H, m, n), K_ti (H, m, n) or None.

    K is the final backward pass's box-QP gain (rows of clamped controls zero). K_ti and k_ti
    (H, m) are the unclamped law ``-(Q_uu)^-1 [Q_ux, Q_u]`` of one more pass with V_H = P_G;
    V_ti (H,), Vx_ti (H, n) and Vxx_ti (H, n, n) are that pass's value terms:
    ``V_i = sum_{i<=k<H} l(x_k, u_k) + (x_H - x_G)' P_G (x_H - x_G)`` and its V_x, V_xx.
    Quu_ti (H, m, m) is that pass's control Hessian ``Q_uu,k + mu I`` (what the memory's exact
    box law for m >= 2 projects with).
    """

    def __new__(
        cls,
        X: ArrayLike,
        U: ArrayLike,
        K: ArrayLike,
        K_ti: ArrayLike | None,
        cost: float,
        cost_history: Sequence[float],
        iterations: int,
        converged: bool,
        terminal_distance: float,
        k_ti: ArrayLike | None = None,
        V_ti: ArrayLike | None = None,
        Vx_ti: ArrayLike | None = None,
        Vxx_ti: ArrayLike | None = None,
        Quu_ti: ArrayLike | None = None,
        mu: float = 0.0,
    ) -> Solution: ...
    @property
    def X(self) -> FloatArray: ...
    @property
    def U(self) -> FloatArray: ...
    @property
    def K(self) -> FloatArray: ...
    @property
    def K_ti(self) -> FloatArray | None: ...
    @property
    def k_ti(self) -> FloatArray | None: ...
    @property
    def V_ti(self) -> FloatArray | None: ...
    @property
    def Vx_ti(self) -> FloatArray | None: ...
    @property
    def Vxx_ti(self) -> FloatArray | None: ...
    @property
    def Quu_ti(self) -> FloatArray | None: ...
    @property
    def cost(self) -> float: ...
    @property
    def cost_history(self) -> list[float]: ...
    @property
    def iterations(self) -> int: ...
    @property
    def converged(self) -> bool: ...
    @property
    def terminal_distance(self) -> float: ...
    @property
    def mu(self) -> float: ...
    @property
    def horizon(self) -> int: ...
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...

@final
class ILQR:
    """Control-limited iLQR over an AnalyticPendulum, an AnalyticDoublePendulum or a
    BatchedDynamics object."""

    def __new__(
        cls,
        dynamics: AnalyticPendulum | AnalyticDoublePendulum | BatchedDynamics,
        Q: ArrayLike,
        R: ArrayLike,
        Qf: ArrayLike,
        goal: ArrayLike,
        *,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        u_goal: ArrayLike | None = None,
        max_iter: _Int | None = None,
        tol: _Real | None = None,
        grad_tol: _Real | None = None,
        mu_init: _Real | None = None,
        mu_min: _Real | None = None,
        mu_max: _Real | None = None,
        mu_factor: _Real | None = None,
        alphas: ArrayLike | None = None,
        forward: Literal["auto", "linear"] | None = None,
    ) -> ILQR:
        """Omitted options take the core's defaults (max_iter 100, tol 1e-9, grad_tol 1e-6,
        mu_init 1, mu_min 1e-6, mu_max 1e10, mu_factor 1.6, alphas 10^(-0.3 i) for i < 11,
        forward "auto")."""
    def solve(
        self,
        x0: ArrayLike,
        U0: ArrayLike,
        *,
        time_independent: bool = False,
        final_gains: bool | None = None,
        mu_init: _Real | None = None,
        terminal: tuple[_Real, ArrayLike, ArrayLike, ArrayLike] | None = None,
    ) -> Solution:
        """``terminal=(v, g, H, c)`` prices the final state by
        ``V_T(x) = v + g'(x - c) + 1/2 (x - c)' H (x - c)`` instead of the Qf term."""
    def goal_riccati(self) -> FloatArray: ...
    @property
    def dynamics(self) -> Any: ...
    @property
    def state_dim(self) -> int: ...
    @property
    def control_dim(self) -> int: ...
    @property
    def lower(self) -> FloatArray: ...
    @property
    def upper(self) -> FloatArray: ...
    @property
    def goal(self) -> FloatArray: ...
    @property
    def Q(self) -> FloatArray: ...
    @property
    def R(self) -> FloatArray: ...
    @property
    def Qf(self) -> FloatArray: ...

# --- Memory -----------------------------------------------------------------------------------

import os  # noqa: E402

_UIntArray = npt.NDArray[np.uint32]
_IntArray = npt.NDArray[np.int64]

@final
class Memory:
    """A memory of exemplars with an exact k-d tree over its states (immutable)."""

    @staticmethod
    def from_arrays(
        states: ArrayLike,
        controls: ArrayLike,
        gains: ArrayLike,
        *,
        ti_gains: ArrayLike | None = None,
        ti_controls: ArrayLike | None = None,
        values: ArrayLike | None = None,
        value_gradients: ArrayLike | None = None,
        value_hessians: ArrayLike | None = None,
        ti_quu: ArrayLike | None = None,
        solution_ids: ArrayLike | None = None,
        steps: ArrayLike | None = None,
        lower: ArrayLike | None = None,
        upper: ArrayLike | None = None,
        weights: ArrayLike | None = None,
        goal: ArrayLike | None = None,
        meta: str | None = None,
    ) -> Memory:
        """Builds a memory; ``meta`` is a JSON object as text; the value terms V_i (N),
        V_x,i (N, n) and V_xx,i (N, n, n) come all three or none."""
    @staticmethod
    def from_bytes(data: bytes) -> Memory:
        """Parses the bytes of a memory file."""
    def to_bytes(self) -> bytes:
        """The memory in the versioned, checksummed file format."""
    @staticmethod
    def load(path: str | os.PathLike[str]) -> Memory:
        """Reads a memory file."""
    def save(self, path: str | os.PathLike[str], overwrite: bool = False) -> None:
        """Writes the memory file atomically."""
    @staticmethod
    def concat(memories: Sequence[Memory]) -> Memory:
        """The memories in order, with the metadata of the first."""
    def select(self, indices: ArrayLike) -> Memory:
        """The memory of the exemplars ``indices``."""
    def nearest(self, X: ArrayLike, k: int = 1) -> tuple[_IntArray, FloatArray]:
        """Indices and weighted distances of the k nearest exemplars (1 <= k <= len, else
        ``InvalidArgumentError``; a distance that overflows raises ``NonFiniteError``)."""
    def controller(
        self,
        variant: str | None = None,
        k: int | None = None,
        *,
        kernel: str | None = None,
        bandwidth: float | None = None,
        single_use: bool | None = None,
        selection: str | None = None,
    ) -> Controller:
        """A controller over this memory (defaults: "C-TI", k 1, "mean", reusable,
        "nearest")."""
    def __len__(self) -> int: ...
    @property
    def dim(self) -> int:
        """n, the state dimension."""
    @property
    def control_dim(self) -> int:
        """m, the control dimension."""
    @property
    def states(self) -> FloatArray:
        """The states x_i, (N, n), read-only: a new copy at each access."""
    @property
    def controls(self) -> FloatArray:
        """The controls u_i, (N, m), read-only."""
    @property
    def gains(self) -> FloatArray:
        """The TD gains K_i, (N, m, n), read-only."""
    @property
    def ti_gains(self) -> FloatArray | None:
        """The TI gains, (N, m, n), read-only, or None."""
    @property
    def ti_controls(self) -> FloatArray | None:
        """The TI controls u_i + k^TI_i, (N, m), read-only, or None."""
    @property
    def ti_quu(self) -> FloatArray | None:
        """The TI pass's control Hessians Q^TI_uu,i + mu I, (N, m, m), read-only, or None."""
    @property
    def values(self) -> FloatArray | None:
        """The costs-to-go V_i, (N,), read-only, or None."""
    @property
    def value_gradients(self) -> FloatArray | None:
        """The value gradients V_x,i, (N, n), read-only, or None."""
    @property
    def value_hessians(self) -> FloatArray | None:
        """The value Hessians V_xx,i, (N, n, n), read-only, or None."""
    @property
    def solution_ids(self) -> _UIntArray:
        """The solution id of each exemplar, (N,)."""
    @property
    def steps(self) -> _UIntArray:
        """The time index of each exemplar, (N,)."""
    @property
    def lower(self) -> FloatArray:
        """The lower control bound, (m,)."""
    @property
    def upper(self) -> FloatArray:
        """The upper control bound, (m,)."""
    @property
    def weights(self) -> FloatArray:
        """The state weights of the metric, (n,)."""
    @property
    def goal(self) -> FloatArray | None:
        """The goal state, (n,), or None."""
    @property
    def meta_json(self) -> str:
        """The free-form metadata as JSON text."""
    def __reduce__(self) -> tuple[Any, tuple[bytes]]: ...

@final
class Controller:
    """A memory-based controller x -> u (variants A, C-TD, C-TI, C-TI-FF; k-NN or Gaussian
    LWL average, or the value-based choice of one of the k nearest)."""

    def __new__(
        cls,
        memory: Memory | _WrapsMemory,
        variant: str | None = None,
        k: _Int | None = None,
        kernel: str | None = None,
        bandwidth: _Real | None = None,
        single_use: bool | None = None,
        used: ArrayLike | None = None,
        selection: str | None = None,
    ) -> Controller:
        """Defaults: variant "C-TI", k 1, kernel "mean" (no bandwidth), reusable exemplars,
        selection "nearest" (the average of the k nearest; "value" takes the one of them of
        lowest c_i(x) = V_i + V_x,i'dx + dx'V_xx,i dx / 2 and needs a memory with value terms
        and kernel "mean", else ``InvalidArgumentError``).

        ``memory`` is an ``mbilqr._core.Memory`` or an ``mbilqr.Memory`` (its ``.core``);
        anything else is a ``TypeError``. ``1 <= k <= len(memory)``; a Gaussian bandwidth h
        needs 2 h^2 to be a normal positive float (not 0, subnormal or inf); ``used`` are
        indices or a boolean mask of length len(memory) (``InvalidArgumentError`` for floats,
        negative or out-of-range indices)."""
    def __call__(self, x: ArrayLike) -> FloatArray:
        """The control u (m,) for one state x (n,)."""
    def batch(self, X: ArrayLike) -> FloatArray:
        """The controls U (B, m) for the states X (B, n), without the GIL, on threads."""
    def reset(self) -> None:
        """Forgets the single-use marks (a no-op for a controller without state)."""
    def fresh(self) -> Controller:
        """A new controller over the same memory with the same settings and no spent exemplars."""
    @property
    def exact(self) -> bool:
        """Whether the controller applies the exact box-QP law (m >= 2, C-TI or C-TI-FF, and a
        memory with the TI pass's Q_uu) rather than the clip of the averaged proposal."""
    @property
    def stateful(self) -> bool:
        """True exactly when ``single_use``: each control run needs ``fresh()`` or ``reset()``."""
    @property
    def used(self) -> _IntArray:
        """The exemplars spent since the last reset."""
    @property
    def memory(self) -> Memory:
        """The memory."""
    @property
    def variant(self) -> Literal["A", "C-TD", "C-TI", "C-TI-FF"]:
        """The variant."""
    @property
    def k(self) -> int:
        """The number of neighbours."""
    @property
    def kernel(self) -> Literal["mean", "gaussian"]:
        """The averaging kernel."""
    @property
    def bandwidth(self) -> float | None:
        """The Gaussian bandwidth, or None."""
    @property
    def single_use(self) -> bool:
        """Whether each exemplar serves once until reset()."""
    @property
    def selection(self) -> Literal["nearest", "value"]:
        """The neighbour selection."""
    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]: ...
