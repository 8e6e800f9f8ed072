"""iLQR on the RealAIGym robots' planning model: MuJoCo through the System (Python dynamics,
the GIL held) against the core's analytic model (``System.analytic``, Rust, no GIL), the same
problems in one run, taking turns: random starts of the built-in's region and from rest, the
same random initial controls for both.

Prints, per robot and dynamics: ms per iteration, s per solve, iterations per solve, the
share that ends within eps, the largest gap between the two final states, and the ratio of
the solve times.

    .venv/bin/python benches/realaigym_planning.py [--problems 12] [--seed 2026]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mbilqr import ILQR
from mbilqr.systems.realaigym import ROBOTS, robot_system


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=12)
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args()
    print("| robot | dynamics | ms per iteration | s per solve | iterations | kept |")
    print("|---|---|---|---|---|---|")
    for robot in ROBOTS:
        system = robot_system(robot)
        rng = np.random.default_rng([args.seed, ROBOTS.index(robot)])
        starts = [system.to_features(np.zeros(2), np.zeros(2))]
        starts += list(system.sample_starts(args.problems - 1, rng))
        controls = [system.random_controls(rng) for _ in starts]
        solvers = {
            "MuJoCo": ILQR(
                system,
                system.Q,
                system.R,
                system.Qf,
                system.goal,
                lower=system.lower,
                upper=system.upper,
                max_iter=system.iterations,
            ),
            "analytic": system.ilqr(),
        }
        seconds = {name: 0.0 for name in solvers}
        iterations = {name: 0 for name in solvers}
        kept = {name: 0 for name in solvers}
        gap = 0.0
        for x0, U0 in zip(starts, controls, strict=True):
            finals = []
            for name, solver in solvers.items():
                began = time.perf_counter()
                solution = solver.solve(x0, U0, time_independent=True)
                seconds[name] += time.perf_counter() - began
                iterations[name] += solution.iterations
                end = solution.X[-1]
                kept[name] += int(np.linalg.norm(end - system.goal) <= system.eps)
                finals.append(end)
            gap = max(gap, float(np.abs(finals[0] - finals[1]).max()))
        for name in solvers:
            print(
                f"| {robot} | {name} | {1e3 * seconds[name] / iterations[name]:.2f} | "
                f"{seconds[name] / len(starts):.3f} | {iterations[name] / len(starts):.0f} | "
                f"{kept[name]} of {len(starts)} |"
            )
        print(
            f"| {robot} | MuJoCo / analytic | | {seconds['MuJoCo'] / seconds['analytic']:.1f}x | | "
            f"largest final-state gap {gap:.2g} |"
        )


if __name__ == "__main__":
    main()
