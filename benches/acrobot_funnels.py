"""Why the acrobot's nearest-neighbour memory fails, in three measurements.

1. The goal LQR (the DARE gain at the goal, clipped) from the upright acrobot perturbed by
   Gaussian noise of std ``s`` on the angles and velocities: the held share, against the
   feature distance of those starts to the goal (the task's eps is 0.2).
2. One stored solution's own time-dependent law ``u_t + K_t (x - x_t)`` followed step by step
   from its start perturbed likewise: the share within eps at the solution's last step.
3. The memory's 1-NN controllers (every variant) from random starts.

    .venv/bin/python benches/acrobot_funnels.py --solutions 40 --tests 400
"""

from __future__ import annotations

import argparse

import numpy as np
import numpy.typing as npt

import mbilqr
from mbilqr.controllers import BaseController, GoalLqr
from mbilqr.evaluation.metrics import wilson
from mbilqr.memory.growth import q_weights

FloatArray = npt.NDArray[np.float64]


def features(q: FloatArray) -> FloatArray:
    """Acrobot features of (B, 4) angles and velocities."""
    return np.column_stack(
        [np.sin(q[:, 0]), np.cos(q[:, 0]), np.sin(q[:, 1]), np.cos(q[:, 1]), q[:, 2], q[:, 3]]
    )


class Follow(BaseController):
    """Exemplars ``rows`` of one solution in turn, with their TD law."""

    stateful = True

    def __init__(self, memory: mbilqr.Memory, rows: npt.NDArray[np.intp]) -> None:
        self.memory, self.rows, self.t = memory, rows, 0

    def reset(self) -> None:
        """Back to the solution's first step."""
        self.t = 0

    def __call__(self, x: FloatArray, /) -> FloatArray:
        """``clip(u_t + K_t (x - x_t))`` of step t, the last step's past the end."""
        i = self.rows[min(self.t, len(self.rows) - 1)]
        self.t += 1
        m = self.memory
        u = m.controls[i] + m.gains[i] @ (x - m.states[i])
        return np.clip(u, m.lower, m.upper)


def share(hits: int, n: int) -> str:
    """``hits / n`` with its 95 % Wilson interval."""
    low, high = wilson(hits, n)
    return f"{100 * hits / n:.1f} % [{100 * low:.1f}, {100 * high:.1f}] of {n}"


def goal_lqr(system: mbilqr.System, rng: np.random.Generator, tests: int) -> None:
    """Measurement 1."""
    lqr = GoalLqr(system)
    for s in (0.01, 0.03, 0.1):
        X = features(np.array([np.pi, 0.0, 0.0, 0.0]) + s * rng.standard_normal((tests, 4)))
        result = mbilqr.evaluate(system, lqr, starts=X, latency_calls=0)
        distance = np.median(np.linalg.norm(X - system.goal, axis=1))
        print(f"goal LQR, std {s}: median distance {distance:.3f}, held", end=" ")
        print(share(int(result.held.sum()), tests))


def tracking(system: mbilqr.System, memory: mbilqr.Memory, rng: np.random.Generator) -> None:
    """Measurement 2, over the memory's solutions."""
    ids = np.unique(memory.solution_ids)
    for s in (0.0, 0.1, 0.2, 0.3, 0.5):
        hits = 0
        for sid in ids:
            rows = np.flatnonzero(memory.solution_ids == sid)
            rows = rows[np.argsort(memory.steps[rows])]
            x0 = memory.states[rows[0]]
            q = np.array([np.arctan2(x0[0], x0[1]), np.arctan2(x0[2], x0[3]), x0[4], x0[5]])
            start = features((q + s * rng.standard_normal(4))[None])
            run = mbilqr.evaluate(
                system, Follow(memory, rows), starts=start, steps=len(rows), latency_calls=0
            )
            hits += int(run.final_distance[0] <= system.eps)
        print(f"own TD law from its start, std {s}: within eps at step H {share(hits, len(ids))}")


def nearest(system: mbilqr.System, memory: mbilqr.Memory, tests: int) -> None:
    """Measurement 3."""
    for variant in ("A", "C-TD", "C-TI", "C-TI-FF"):
        result = mbilqr.evaluate(
            system, memory.controller(variant), n_tests=tests, seed=12345, latency_calls=0
        )
        print(f"1-NN {variant}: success {share(int(result.success.sum()), tests)}")


def main() -> None:
    """Builds a random memory and prints the three measurements."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solutions", type=int, default=40)
    parser.add_argument("--tests", type=int, default=400)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    system = mbilqr.systems.acrobot()
    memory = mbilqr.Memory.build(system, args.solutions, seed=args.seed, progress=False)
    memory = memory.replace(weights=q_weights(system))
    rng = np.random.default_rng([args.seed, 7])
    goal_lqr(system, rng, args.tests)
    tracking(system, memory, rng)
    nearest(system, memory, args.tests)


if __name__ == "__main__":
    main()
