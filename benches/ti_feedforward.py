"""Does MBiLQR-C-TI's variance come from dropping the TI pass's feed-forward term?

The time-independent gains come from one more backward pass with the terminal value
``V_H = P_G`` (the DARE at the goal). That pass also yields a feed-forward ``k_i^TI``, which the
paper's controller ``u = u_i + K_i^TI (x - x_i)`` drops: at a converged iLQR solution ``k`` is
zero for the original terminal cost, but not for ``V_H = P_G`` when ``x_H`` ends off the goal.
This script recomputes ``k^TI`` for every kept solution of cached reproduction memories (with
``mbilqr.backward_pass``, checking that its gains equal the stored ``K^TI``) and evaluates the
controller ``u = u_i + k_i^TI + K_i^TI (x - x_i)`` next to plain C-TI on the same test starts.

    .venv/bin/mbilqr reproduce -o /tmp/paper3 --workers 2      # builds the cached memories
    .venv/bin/python benches/ti_feedforward.py /tmp/paper3/cache --seeds 3 4 --sizes 20 100 200
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import mbilqr
from mbilqr import systems


def with_ti_feedforward(system: mbilqr.System, memory: mbilqr.Memory) -> mbilqr.Memory:
    """The memory with each control replaced by ``u_i + k_i^TI``."""
    h, p = system.horizon, system.ilqr().goal_riccati()
    controls = memory.controls.copy()
    for sid in np.unique(memory.solution_ids):
        idx = np.flatnonzero(memory.solution_ids == sid)
        idx = idx[np.argsort(memory.steps[idx])]
        U = memory.controls[idx]
        X = system.rollout(memory.states[idx[0]], U)
        A, B = system.linearize(X, U)
        k, K, _ = mbilqr.backward_pass(
            A,
            B,
            2 * (X[:-1] - system.goal) @ system.Q.T,
            2 * U @ system.R.T,
            np.repeat(2 * system.Q[None], h, 0),
            np.repeat(2 * system.R[None], h, 0),
            np.zeros((h, system.control_dim, system.state_dim)),
            2 * p @ (X[-1] - system.goal),
            2 * p,
            U,
            system.lower,
            system.upper,
        )
        np.testing.assert_allclose(K, memory.ti_gains[idx], atol=1e-6)
        controls[idx] = U + k
    return memory.replace(controls=controls)


def main() -> None:
    """Prints success (held) of C-TI and of C-TI with the TI feed-forward, per seed and size."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("cache", type=Path, help="a reproduction's cache folder")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 50, 100, 200])
    parser.add_argument("--tests", type=int, default=1000)
    args = parser.parse_args()
    system = systems.pendulum()
    print("| seed | solutions | C-TI | C-TI with k^TI |\n|---|---|---|---|")
    for seed in args.seeds:
        (path,) = args.cache.glob(f"pendulum-*-seed{seed}-n200.mbq")
        memory = mbilqr.Memory.load(path)
        for size in args.sizes:
            sub = memory.select(np.flatnonzero(memory.solution_ids < size))
            cells = []
            for mem in (sub, with_ti_feedforward(system, sub)):
                r = mbilqr.evaluate(
                    system, mem.controller("C-TI"), n_tests=args.tests, seed=1000 + seed
                )
                cells.append(f"{100 * r.success_rate:.1f} ({100 * r.held_rate:.1f})")
            print(f"| {seed} | {size} | {cells[0]} | {cells[1]} |", flush=True)


if __name__ == "__main__":
    main()
