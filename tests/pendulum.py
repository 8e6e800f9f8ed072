"""The paper's pendulum problem and a memory solved from it one solution at a time: shared by
the tests of several families."""

from __future__ import annotations

import numpy as np

import mbilqr

__all__ = ["GOAL", "QF", "Q", "R", "features", "solved_memory"]

Q = np.diag([10.0, 100.0, 1.0])
R = np.array([[0.01]])
QF = np.diag([10.0, 1000.0, 1000.0])
GOAL = np.array([0.0, -1.0, 0.0])


def solved_memory(system: mbilqr.System, n_solutions: int, seed: int) -> mbilqr.Memory:
    """A memory of the first ``n_solutions`` iLQR solutions from ``seed`` that end within eps,
    solved one by one in this process (TD and TI gains, TI controls)."""
    rng = np.random.default_rng(seed)
    solutions: list[mbilqr.Solution] = []
    while len(solutions) < n_solutions:
        sol = system.solve(system.sample_starts(1, rng)[0], seed=rng)
        if sol.terminal_distance <= system.eps:
            solutions.append(sol)
    H = system.horizon
    return mbilqr.Memory.from_arrays(
        np.concatenate([s.X[:H] for s in solutions]),
        np.concatenate([s.U for s in solutions]),
        np.concatenate([s.K for s in solutions]),
        ti_gains=np.concatenate([s.K_ti for s in solutions]),
        ti_controls=np.concatenate([s.U + s.k_ti for s in solutions]),
        solution_ids=np.repeat(np.arange(n_solutions), H),
        lower=system.lower,
        upper=system.upper,
        goal=system.goal,
        meta={"system": system.name},
    )


def features(th: float, thd: float) -> np.ndarray:
    """[sin th, cos th, thdot]."""
    return np.array([np.sin(th), np.cos(th), thd])
