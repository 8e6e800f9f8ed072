"""How much of MBiLQR-C-TI's success comes from the TI pass's unclamped law?

The time-independent gains come from one more backward pass with the terminal value
``V_H = P_G`` (the DARE at the goal). Its box-QP zeroes the gain rows of controls clamped on the
nominal (Tassa et al. 2014), so along the bang-bang stretches of a torque-limited swing-up that
gain ignores every deviation. mbilqr stores the pass's unclamped law instead,
``K~ = -Q_uu^-1 Q_ux`` and ``k~ = -Q_uu^-1 Q_u`` (``Solution.K_ti``, ``Solution.k_ti``).

This script recomputes the box-QP (zeroed-row) law of every kept solution of cached
reproduction memories with the separately tested ``mbilqr.backward_pass`` (checking the stored
arrays, and that ``clip(u_i + k~_i)`` is the box-QP step, an identity for m = 1), and evaluates on
the same test starts C-TI and C-TI-FF with the stored unclamped law and with the box-QP law, and
C-TD with the iLQR's own (box-QP) gains and with the unclamped gains of that same final pass.

    .venv/bin/mbilqr reproduce -o runs/paper --workers 2      # builds the cached memories
    .venv/bin/python benches/ti_gains.py runs/paper/cache --sizes 20 50 100 200
    .venv/bin/mbilqr build --system cartpole --solutions 50 --seed 0 -o runs/cp0.mbq
    .venv/bin/python benches/ti_gains.py runs/cp0.mbq --system cartpole --sizes 20 50
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import mbilqr
from mbilqr import systems


def _pass(
    system: mbilqr.System, X: np.ndarray, U: np.ndarray, terminal: np.ndarray
) -> tuple[np.ndarray, ...]:
    """``backward_pass(..., unclamped=True)`` along (X, U) with ``V_H = (x - x_G)' P (x - x_G)``
    for ``P = terminal``: (k, K, dV, k~, K~)."""
    h = system.horizon
    A, B = system.linearize(X, U)
    return mbilqr.backward_pass(
        A,
        B,
        2 * (X[:-1] - system.goal) @ system.Q.T,
        2 * U @ system.R.T,
        np.repeat(2 * system.Q[None], h, 0),
        np.repeat(2 * system.R[None], h, 0),
        np.zeros((h, system.control_dim, system.state_dim)),
        2 * terminal @ (X[-1] - system.goal),
        2 * terminal,
        U,
        system.lower,
        system.upper,
        unclamped=True,
    )


def recomputed_laws(
    system: mbilqr.System, memory: mbilqr.Memory
) -> tuple[mbilqr.Memory, mbilqr.Memory]:
    """The memory with the TI pass's box-QP law (zeroed gain rows for clamped controls, TI
    controls ``u_i + k_i`` inside the bounds), and the memory with the unclamped gains of the
    iLQR's own final pass (``V_H`` from Qf) as its TD gains. Checks the stored arrays on the way:
    the TD gains are that pass's box-QP gains, the TI arrays its unclamped law with ``V_H = P_G``,
    and ``clip(u_i + k~_i)`` is the box-QP step."""
    p_goal = system.ilqr().goal_riccati()
    ti_gains, ti_controls = memory.ti_gains.copy(), memory.ti_controls.copy()
    td_free = memory.gains.copy()
    for sid in np.unique(memory.solution_ids):
        idx = np.flatnonzero(memory.solution_ids == sid)
        idx = idx[np.argsort(memory.steps[idx])]
        U = memory.controls[idx]
        X = system.rollout(memory.states[idx[0]], U)
        k, K, _, k_free, K_free = _pass(system, X, U, p_goal)
        np.testing.assert_allclose(U + k_free, memory.ti_controls[idx], atol=1e-6)
        np.testing.assert_allclose(K_free, memory.ti_gains[idx], atol=1e-6)
        clipped = np.clip(U + k_free, system.lower, system.upper)
        np.testing.assert_allclose(clipped, U + k, atol=1e-9)
        ti_gains[idx], ti_controls[idx] = K, U + k
        _, K_td, _, _, K_td_free = _pass(system, X, U, system.Qf)
        np.testing.assert_allclose(K_td, memory.gains[idx], atol=1e-6)
        td_free[idx] = K_td_free
    return memory.replace(ti_gains=ti_gains, ti_controls=ti_controls), memory.replace(gains=td_free)


def main() -> None:
    """Prints success (held) per controller, mean +- std over the seeds, per size."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "memories", type=Path, nargs="+", help="memory files, or folders of them (a cache)"
    )
    parser.add_argument("--system", default="pendulum", help="the built-in system they are for")
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 50, 100, 200])
    parser.add_argument("--tests", type=int, default=1000)
    args = parser.parse_args()
    system = getattr(systems, args.system)()
    paths = [q for p in args.memories for q in (sorted(p.glob("*.mbq")) if p.is_dir() else [p])]
    memories = [mbilqr.Memory.load(path) for path in paths]
    # Test starts drawn with 1000 + the build seed, as mbilqr reproduce does.
    seeds = [int(m.meta["build"]["segments"][0][0]) for m in memories]
    columns = [
        "C-TI",
        "C-TI, box-QP law",
        "C-TI-FF",
        "C-TI-FF, box-QP law",
        "C-TD",
        "C-TD, unclamped gains",
    ]
    print("| solutions | " + " | ".join(columns) + " |\n" + "|---" * (len(columns) + 1) + "|")
    for size in args.sizes:
        cells: dict[str, list[tuple[float, float]]] = {c: [] for c in columns}
        for seed, memory in zip(seeds, memories, strict=True):
            sub = memory.select(np.flatnonzero(memory.solution_ids < size))
            box, td_free = recomputed_laws(system, sub)
            for column, mem, variant in [
                (columns[0], sub, "C-TI"),
                (columns[1], box, "C-TI"),
                (columns[2], sub, "C-TI-FF"),
                (columns[3], box, "C-TI-FF"),
                (columns[4], sub, "C-TD"),
                (columns[5], td_free, "C-TD"),
            ]:
                r = mbilqr.evaluate(
                    system, mem.controller(variant), n_tests=args.tests, seed=1000 + seed
                )
                cells[column].append((r.success_rate, r.held_rate))
        text = []
        for column in columns:
            success, held = np.array(cells[column]).T
            text.append(
                f"{100 * success.mean():.1f} ± {100 * success.std():.1f} ({100 * held.mean():.1f})"
            )
        print(f"| {size} | " + " | ".join(text) + " |", flush=True)


if __name__ == "__main__":
    main()
