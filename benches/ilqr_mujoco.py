"""iLQR on the MuJoCo pendulum of the paper (H = 200): mbilqr against the plain NumPy reference.

Usage: ``.venv/bin/python benches/ilqr_mujoco.py [--problems 20] [--closed-loop 30] [--share 300]``
or, for the success share of another built-in system only,
``.venv/bin/python benches/ilqr_mujoco.py --share-only cartpole --share 100``.

1. The same ``--problems`` random problems (start in the paper's region, uniformly random initial
   controls) are solved by ``mbilqr.System.solve`` (the Rust iLQR over batched MuJoCo calls) and
   by ``benches/numpy_ilqr.py`` (the same algorithm in NumPy, one MuJoCo call per step), in
   alternation. Both run at most 100 iterations and stop on the same tests, so their iteration
   counts agree; time per iteration = total time / total iterations.
2. The cost of one batched rollout and one linearization, and how many of each an iteration
   makes.
3. The closed-loop line search that ``mbilqr.System`` does not offer: ``--closed-loop``
   problems solved with a ``rollout_policy`` (one ``mj_step`` per step in Python) against the
   default linear-model line search (one batched rollout per step size).
4. The share of ``--share`` random problems whose solution ends within eps = 0.2 of the goal
   (the paper's keep rule), with a 95 % Wilson interval, solved as a memory build would (with the
   time-independent gains).

Prints Markdown tables (docs/benchmarks.md, "iLQR on MuJoCo").
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from pathlib import Path
from typing import Any

import mujoco  # type: ignore[import-untyped]
import numpy as np
import numpy.typing as npt

import mbilqr
from mbilqr import systems

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy_ilqr

FloatArray = npt.NDArray[np.float64]
PAPER_SECONDS_PER_SOLVE = 7.94


class Counting:
    """Forwards ``rollout``/``linearize`` to a System and counts the calls."""

    def __init__(self, system: mbilqr.System) -> None:
        self.system = system
        self.state_dim, self.control_dim = system.state_dim, system.control_dim
        self.lower, self.upper = system.lower, system.upper
        self.rollouts = 0
        self.linearizations = 0

    def rollout(self, x0: FloatArray, U: FloatArray) -> FloatArray:
        """The system's rollout, counted."""
        self.rollouts += 1
        return self.system.rollout(x0, U)

    def linearize(self, X: FloatArray, U: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The system's linearization, counted."""
        self.linearizations += 1
        return self.system.linearize(X, U)


class ClosedLoop(mbilqr.System):
    """The pendulum with a closed-loop ``rollout_policy`` for the iLQR line search."""

    def rollout_policy(
        self,
        x0: FloatArray,
        X_nom: FloatArray,
        U_nom: FloatArray,
        k: FloatArray,
        K: FloatArray,
        alpha: float,
        lower: FloatArray,
        upper: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """``u_t = clip(U_nom[t] + alpha k[t] + K[t](x_t - X_nom[t]))``, one mj_step each."""
        data = mujoco.MjData(self.model)
        data.qpos[:], data.qvel[:] = self.from_features(x0)
        X, U = np.empty_like(X_nom), np.empty_like(U_nom)
        X[0] = x0
        feedforward = U_nom + alpha * k
        for t in range(U.shape[0]):
            U[t] = np.clip(feedforward[t] + K[t] @ (X[t] - X_nom[t]), lower, upper)
            data.ctrl[:] = U[t]
            mujoco.mj_step(self.model, data)
            X[t + 1] = np.sin(data.qpos[0]), np.cos(data.qpos[0]), data.qvel[0]
        return X, U


def problem(system: mbilqr.System, seed: int, i: int) -> tuple[FloatArray, FloatArray]:
    """The i-th random problem: a start and initial controls, each from its own seed."""
    rng = np.random.default_rng([seed, i])
    return system.sample_starts(1, rng)[0], system.random_controls(rng)


def head_to_head(system: mbilqr.System, problems: int, seed: int) -> dict[str, Any]:
    """Times mbilqr and the NumPy reference on the same problems, alternating."""
    reference = numpy_ilqr.Problem(system.Q, float(system.R[0, 0]), system.Qf, system.goal)
    stepper = numpy_ilqr.MujocoPendulum(system.model)
    solver = system.ilqr()
    t_ours = t_ref = 0.0
    it_ours = it_ref = same = 0
    for i in range(problems):
        x0, U0 = problem(system, seed, i)
        start = time.perf_counter()
        ours = solver.solve(x0, U0)
        t_ours += time.perf_counter() - start
        start = time.perf_counter()
        ref = numpy_ilqr.solve(reference, stepper, x0, U0[:, 0])
        t_ref += time.perf_counter() - start
        it_ours += ours.iterations
        it_ref += ref.iterations
        same += ours.iterations == ref.iterations and math.isclose(
            ours.cost, ref.cost, rel_tol=1e-6
        )
    return {
        "problems": problems,
        "same": same,
        "ours_iter_ms": 1e3 * t_ours / it_ours,
        "ref_iter_ms": 1e3 * t_ref / it_ref,
        "ours_solve_s": t_ours / problems,
        "ref_solve_s": t_ref / problems,
        "ours_iters": it_ours / problems,
        "ref_iters": it_ref / problems,
    }


def best_of(fn: Any, repeats: int = 7, number: int = 50) -> float:
    """The fastest mean time of ``fn()`` over ``repeats`` batches of ``number`` calls (s)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - start) / number)
    return min(times)


def components(system: mbilqr.System, seed: int) -> dict[str, float]:
    """Per-call costs of rollout and linearize, and the calls an iteration makes."""
    x0, U0 = problem(system, seed, 0)
    X = system.rollout(x0, U0)
    t_roll = best_of(lambda: system.rollout(x0, U0))
    t_lin_hit = best_of(lambda: (system.rollout(x0, U0), system.linearize(X, U0))) - t_roll
    other = np.zeros_like(U0)

    def cold() -> None:
        system.rollout(x0, other)
        system.linearize(X, U0)

    t_lin_cold = best_of(cold) - t_roll
    counting = Counting(system)
    solver = mbilqr.ILQR(
        counting, system.Q, system.R, system.Qf, system.goal, max_iter=system.iterations
    )
    iterations = 0
    for i in range(10):
        iterations += solver.solve(*problem(system, seed, i)).iterations
    return {
        "rollout_ms": 1e3 * t_roll,
        "linearize_ms": 1e3 * t_lin_hit,
        "linearize_cold_ms": 1e3 * t_lin_cold,
        "rollouts_per_iter": counting.rollouts / iterations,
        "linearizations_per_iter": counting.linearizations / iterations,
    }


def line_searches(system: mbilqr.System, problems: int, seed: int) -> list[dict[str, Any]]:
    """Linear-model against closed-loop line search on the same problems."""
    rows = []
    for label, model in (
        ("linear model", system),
        ("closed loop", ClosedLoop(**system.__getstate__())),
    ):
        kept = iterations = 0
        start = time.perf_counter()
        for i in range(problems):
            solution = model.ilqr().solve(*problem(system, seed + 2, i))
            kept += solution.terminal_distance <= system.eps
            iterations += solution.iterations
        elapsed = time.perf_counter() - start
        rows.append(
            {
                "label": label,
                "kept": kept,
                "iter_ms": 1e3 * elapsed / iterations,
                "solve_s": elapsed / problems,
            }
        )
    return rows


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The 95 % Wilson score interval of a share k / n."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def success_share(system: mbilqr.System, starts: int, seed: int) -> dict[str, float]:
    """The share of random problems whose iLQR solution ends within eps (TI gains included)."""
    solver = system.ilqr()
    kept = 0
    start = time.perf_counter()
    for i in range(starts):
        x0, U0 = problem(system, seed + 1, i)
        kept += solver.solve(x0, U0, time_independent=True).terminal_distance <= system.eps
    elapsed = time.perf_counter() - start
    low, high = wilson(kept, starts)
    return {"kept": kept, "starts": starts, "low": low, "high": high, "solve_s": elapsed / starts}


def main() -> None:
    """Runs the three measurements and prints them as Markdown."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=20, help="head-to-head problems")
    parser.add_argument("--closed-loop", type=int, default=30, help="line-search problems")
    parser.add_argument("--share", type=int, default=300, help="problems for the success share")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--share-only",
        choices=sorted(systems.BUILTIN),
        help="measure only the success share, of this built-in system",
    )
    args = parser.parse_args()
    if args.share_only:
        print_share(systems.BUILTIN[args.share_only](), args.share, args.seed)
        return
    system = systems.pendulum()
    print(
        f"mbilqr {mbilqr.__version__}, mujoco {mujoco.__version__}, numpy {np.__version__}, "
        f"Python {platform.python_version()}, {platform.processor() or platform.machine()}\n"
    )
    h = head_to_head(system, args.problems, args.seed)
    print(f"Head to head, {h['problems']} problems ({h['same']} with equal iterations and cost):\n")
    print("| | ms per iteration | s per solve | iterations per solve |")
    print("|---|---|---|---|")
    print(
        f"| mbilqr (Rust iLQR, batched MuJoCo) | {h['ours_iter_ms']:.2f} | "
        f"{h['ours_solve_s']:.3f} | {h['ours_iters']:.1f} |"
    )
    print(
        f"| NumPy reference (per-step MuJoCo) | {h['ref_iter_ms']:.2f} | "
        f"{h['ref_solve_s']:.3f} | {h['ref_iters']:.1f} |"
    )
    print(
        f"| ratio | {h['ref_iter_ms'] / h['ours_iter_ms']:.1f}x | "
        f"{h['ref_solve_s'] / h['ours_solve_s']:.1f}x | |"
    )
    print(
        f"\nThe paper's 7.94 s per solve: {PAPER_SECONDS_PER_SOLVE / h['ours_solve_s']:.0f}x "
        f"slower than mbilqr's {h['ours_solve_s']:.3f} s.\n"
    )
    c = components(system, args.seed)
    print("| per call (H = 200) | ms |")
    print("|---|---|")
    print(f"| rollout (one mujoco.rollout of 200 steps) | {c['rollout_ms']:.3f} |")
    print(f"| linearize, after the rollout of the same trajectory | {c['linearize_ms']:.3f} |")
    print(f"| linearize, any other trajectory | {c['linearize_cold_ms']:.3f} |")
    print(
        f"\nPer iteration: {c['rollouts_per_iter']:.2f} rollouts and "
        f"{c['linearizations_per_iter']:.2f} linearizations (10 problems).\n"
    )
    if args.closed_loop:
        print(f"Line search, {args.closed_loop} problems:\n")
        print("| line search | ms per iteration | s per solve | kept |")
        print("|---|---|---|---|")
        for row in line_searches(system, args.closed_loop, args.seed):
            print(
                f"| {row['label']} | {row['iter_ms']:.2f} | {row['solve_s']:.3f} | "
                f"{row['kept']}/{args.closed_loop} |"
            )
        print()
    print_share(system, args.share, args.seed)


def print_share(system: mbilqr.System, starts: int, seed: int) -> None:
    """Prints the success share of random problems of ``system``."""
    s = success_share(system, starts, seed)
    print(
        f"Success share ({system.name}): {s['kept']}/{s['starts']} = "
        f"{100 * s['kept'] / s['starts']:.1f} % "
        f"(95 % interval {100 * s['low']:.1f}-{100 * s['high']:.1f} %) end within eps = "
        f"{system.eps}; {s['solve_s']:.3f} s per solve with TI gains."
    )


if __name__ == "__main__":
    main()
