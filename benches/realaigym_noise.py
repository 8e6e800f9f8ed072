"""Why the velocity-noise test fails: 10 runs from rest at each noise level (noise seeds
1000-1009, not the protocol's), counted by the test's final-state box and by being up (above
0.45 m) for the whole of the last 5 s, under the memory's recorded law, and under the law
with the measured velocities and no prediction: with its own goal LQR, with gentler ones
(``lqr_R``), and with the velocities differenced from the angles instead.

    .venv/bin/python benches/realaigym_noise.py --memory pendubot.mbq
"""

from __future__ import annotations

import argparse
from typing import Any

from mbilqr.controllers import DoublePendulumController
from mbilqr.experiments.realaigym.protocols import UP_HEIGHT, robustness_success
from mbilqr.experiments.realaigym.simulation import Conditions, simulate
from mbilqr.memory import Memory
from mbilqr.systems.realaigym import end_effector_height, robot_system

LEVELS = (0.2, 0.3, 0.4, 0.5)


def _counts(robot: str, controller: DoublePendulumController) -> list[tuple[int, int]]:
    """(in the box, up for the last 5 s) of 10 runs at each of :data:`LEVELS`."""
    out = []
    for sigma in LEVELS:
        conditions = [Conditions(velocity_noise=sigma, seed=1000 + i) for i in range(10)]
        runs = simulate(robot, controller, conditions, duration=10.0)
        up = end_effector_height(runs.X[:, -2500:, :2]) > UP_HEIGHT
        boxed = robustness_success(runs.X[:, -1])
        out.append((int(boxed.sum()), int(up.all(axis=1).sum())))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--memory", required=True)
    args = parser.parse_args()
    memory = Memory.load(args.memory)
    law: dict[str, Any] = dict(memory.meta["realaigym"])
    robot = law.pop("robot")
    system = robot_system(robot)
    plain = {"velocity": "measured", "predict": 0}
    variants: list[tuple[str, dict[str, Any]]] = [("the recorded law", {})]
    variants += [("measured velocities", plain)]
    variants += [(f"measured, lqr_R {r:g}", {**plain, "lqr_R": r}) for r in (0.1, 1.0, 10.0)]
    variants += [("differenced velocities", {**plain, "velocity": "differenced"})]
    print(f"{robot}: runs of 10 at velocity noise {' / '.join(map(str, LEVELS))}")
    print("| law | in the box | up for the last 5 s |")
    print("|---|---|---|")
    for name, change in variants:
        controller = DoublePendulumController.from_settings(memory, system, {**law, **change})
        counts = _counts(robot, controller)
        boxed = " / ".join(str(b) for b, _ in counts)
        up = " / ".join(str(u) for _, u in counts)
        print(f"| {name} | {boxed} | {up} |")


if __name__ == "__main__":
    main()
