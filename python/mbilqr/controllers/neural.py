"""A neural policy fitted to a memory's controller: direct imitation of its (x, u) pairs
(GPS-style), and one DAgger round (Ross et al. 2011) against it.

:class:`MlpPolicy` is ``u = clip(lo + (hi - lo) / 2 (1 + y))`` with
``y = W_L h_{L-1} + b_L``, ``h_l = tanh(W_l h_{l-1} + b_l)``, ``h_0 = (x - mean) / std``: an
MLP on standardized states whose output is mapped onto the control range. It runs in NumPy;
only fitting needs scikit-learn (``pip install scikit-learn``; ``OPENBLAS_NUM_THREADS=1`` makes
the fit much faster on a small machine).

:func:`fit_mlp` fits it to states and controls by least squares (Adam, scikit-learn's
``MLPRegressor``). :func:`dagger` runs the fitted policy in closed loop from given starts,
labels every visited state (or every ``every``-th step's) with the expert's control, and refits
on the old and the new pairs. The expert is any stateless controller: the memory's, or
:class:`IlqrExpert`, which labels a state with the first control of an offline iLQR solve from
it (so that a label off the memory's trajectories does not extrapolate the memory's law).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from concurrent.futures import Executor
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.checks import seed as check_seed
from mbilqr.controllers.base import BatchController, ControllerProtocol, rows_times
from mbilqr.controllers.mpc import memory_rollout
from mbilqr.errors import CorruptFileError, ShapeError
from mbilqr.systems import System

__all__ = ["IlqrExpert", "MlpPolicy", "dagger", "fit_mlp"]

SLICES = 16
"""An :class:`IlqrExpert` with an executor solves a batch in this many slices (at most)."""

FloatArray = npt.NDArray[np.float64]


class MlpPolicy(BatchController):
    """The MLP policy of the module docs: ``weights[l]`` (in, out) and ``biases[l]`` (out,)
    per layer, the state standardization ``mean``, ``std`` (n,), the bounds (m,)."""

    def __init__(
        self,
        weights: Sequence[npt.ArrayLike],
        biases: Sequence[npt.ArrayLike],
        mean: npt.ArrayLike,
        std: npt.ArrayLike,
        lower: npt.ArrayLike,
        upper: npt.ArrayLike,
    ) -> None:
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]
        self.mean, self.std = np.asarray(mean, np.float64), np.asarray(std, np.float64)
        self.lower, self.upper = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
        if len(self.weights) != len(self.biases) or not self.weights:
            raise ShapeError("an MLP needs as many bias vectors as weight matrices, at least one")

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The controls (B, m) for states (B, n)."""
        h = (np.asarray(X, dtype=np.float64) - self.mean) / self.std
        for w, b in zip(self.weights[:-1], self.biases[:-1], strict=True):
            h = np.tanh(rows_times(h, w) + b)
        y = rows_times(h, self.weights[-1]) + self.biases[-1]
        U: FloatArray = np.clip(
            self.lower + 0.5 * (self.upper - self.lower) * (1.0 + y), self.lower, self.upper
        )
        return U

    def save(self, path: str | os.PathLike[str]) -> None:
        """Writes the policy to an ``.npz`` file."""
        arrays: dict[str, Any] = {f"w{i}": w for i, w in enumerate(self.weights)}
        arrays.update({f"b{i}": b for i, b in enumerate(self.biases)})
        arrays.update(mean=self.mean, std=self.std, lower=self.lower, upper=self.upper)
        np.savez(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> MlpPolicy:
        """The policy saved at ``path``; CorruptFileError when it holds no policy."""
        with np.load(path) as data:
            layers = sum(1 for key in data.files if key.startswith("w"))
            try:
                return cls(
                    [data[f"w{i}"] for i in range(layers)],
                    [data[f"b{i}"] for i in range(layers)],
                    data["mean"],
                    data["std"],
                    data["lower"],
                    data["upper"],
                )
            except KeyError as err:
                raise CorruptFileError(f"{path} holds no MLP policy: {err}") from err


def _regressor(hidden: Sequence[int], max_iter: int, seed: int) -> Any:
    """scikit-learn's MLPRegressor (tanh, Adam), or ImportError saying how to get it."""
    try:
        from sklearn.neural_network import MLPRegressor  # type: ignore[import-untyped]
    except ImportError as err:
        raise ImportError(
            "fitting an MLP policy needs scikit-learn: pip install scikit-learn"
        ) from err
    return MLPRegressor(
        hidden_layer_sizes=tuple(hidden), activation="tanh", max_iter=max_iter, random_state=seed
    )


def fit_mlp(
    states: npt.ArrayLike,
    controls: npt.ArrayLike,
    lower: npt.ArrayLike,
    upper: npt.ArrayLike,
    *,
    hidden: Sequence[int] = (64, 64),
    max_iter: int = 200,
    seed: int = 0,
) -> MlpPolicy:
    """The MLP policy fitted to ``states`` (N, n) and ``controls`` (N, m) inside
    ``[lower, upper]``: least squares on ``y = 2 (u - lo) / (hi - lo) - 1`` from standardized
    states, at most ``max_iter`` Adam epochs (stopping at the last one is not reported as a
    warning), deterministic given ``seed``."""
    X = np.asarray(states, dtype=np.float64)
    U = np.asarray(controls, dtype=np.float64).reshape(len(X), -1)
    lo, hi = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
    mean, std = X.mean(axis=0), X.std(axis=0) + 1e-12
    regressor = _regressor(
        [count("hidden", h) for h in hidden], count("max_iter", max_iter), check_seed("seed", seed)
    )
    target = 2.0 * (U - lo) / (hi - lo) - 1.0
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Stochastic Optimizer: Maximum iterations")
        regressor.fit((X - mean) / std, target[:, 0] if target.shape[1] == 1 else target)
    weights = [np.asarray(w) for w in regressor.coefs_]
    return MlpPolicy(weights, regressor.intercepts_, mean, std, lo, hi)


class IlqrExpert(BatchController):
    """The iLQR expert: the label of a state ``x`` is the first control ``u*_0`` of the
    offline control-limited iLQR solve of the task from ``x``,

        min_U  sum_{k<H} (x_k - x_G)'Q(x_k - x_G) + u_k'R u_k + (x_H - x_G)'Qf(x_H - x_G),
        x_0 = x,  lower <= u_k <= upper,

    over the task's horizon H with ``system.ilqr(max_iter=iterations)`` (the task's cap by
    default), from zero controls or, with ``guide`` (a stateless controller, e.g. the memory's),
    from the guide's closed-loop controls over H (:func:`~mbilqr.controllers.mpc.memory_rollout`).
    A batch runs row by row, or with ``executor`` in at most :data:`SLICES` slices on its
    workers; each label depends on its state only, so the labels are the same either way."""

    def __init__(
        self,
        system: System,
        *,
        guide: ControllerProtocol | None = None,
        iterations: int | None = None,
        executor: Executor | None = None,
    ) -> None:
        self.system = system
        self.guide = guide
        self.iterations = (
            system.iterations if iterations is None else count("iterations", iterations)
        )
        self.executor = executor

    def batch(self, X: npt.ArrayLike, /) -> FloatArray:
        """The labels (B, m) of states (B, n) (class docs)."""
        states = np.asarray(X, dtype=np.float64).reshape(-1, self.system.state_dim)
        if self.executor is None or len(states) < 2:
            return _ilqr_labels(self.system, self.guide, self.iterations, states)
        slices = np.array_split(states, min(SLICES, len(states)))
        futures = [
            self.executor.submit(_ilqr_labels, self.system, self.guide, self.iterations, part)
            for part in slices
        ]
        return np.concatenate([future.result() for future in futures])

    def __getstate__(self) -> dict[str, Any]:
        """The settings without the executor (a worker labels its slice in its own process)."""
        return {**self.__dict__, "executor": None}


def _ilqr_labels(
    system: System, guide: ControllerProtocol | None, iterations: int, states: FloatArray
) -> FloatArray:
    """``u*_0`` of the iLQR solve from each row of ``states`` (:class:`IlqrExpert`)."""
    solver = system.ilqr(max_iter=iterations)
    shape = (system.horizon, system.control_dim)
    labels = np.empty((len(states), system.control_dim))
    for row, x in enumerate(states):
        U0 = np.zeros(shape) if guide is None else memory_rollout(system, guide, x, shape[0])[1]
        labels[row] = solver.solve(x, U0).U[0]
    return labels


def _visited(
    system: System, policy: ControllerProtocol, starts: FloatArray, steps: int, every: int = 1
) -> FloatArray:
    """The states (B * ceil(steps / every), n) that ``policy`` visits from ``starts`` at the
    steps ``0, every, 2 every, ...`` of ``steps``."""
    physics = system.features.physics(starts)
    seen = []
    for step in range(steps):
        X = system.features.of_physics(physics)
        if step % every == 0:
            seen.append(X)
        U = np.asarray(policy.batch(X), dtype=np.float64).reshape(len(X), -1)
        physics, _ = system.simulator.step(physics, np.ascontiguousarray(U))
    return np.concatenate(seen)


def dagger(
    system: System,
    expert: ControllerProtocol,
    states: npt.ArrayLike,
    starts: npt.ArrayLike,
    *,
    labels: npt.ArrayLike | None = None,
    steps: int | None = None,
    every: int = 1,
    **fit: Any,
) -> MlpPolicy:
    """One DAgger round: fit on ``states`` (N, n) with the controls ``labels`` (N, m; by
    default ``expert``'s), run that policy from ``starts`` (B, n) for ``steps`` (2H by
    default), label the states visited at every ``every``-th step by ``expert``, and refit on
    all of them (``fit``: the options of :func:`fit_mlp`). ``expert`` must be stateless (its
    labels are independent calls)."""
    X = np.asarray(states, dtype=np.float64)
    U = np.asarray(expert.batch(X) if labels is None else labels, dtype=np.float64)
    if len(U) != len(X):
        raise ShapeError(f"dagger: {len(U)} labels for {len(X)} states")
    U = U.reshape(len(X), -1)
    first = fit_mlp(X, U, system.lower, system.upper, **fit)
    horizon = 2 * system.horizon if steps is None else count("steps", steps)
    starts = np.asarray(starts, dtype=np.float64)
    visited = _visited(system, first, starts, horizon, count("every", every))
    new = np.asarray(expert.batch(visited), dtype=np.float64).reshape(len(visited), -1)
    both, controls = np.concatenate((X, visited)), np.concatenate((U, new))
    return fit_mlp(both, controls, system.lower, system.upper, **fit)
