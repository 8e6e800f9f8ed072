"""The tuning grid of the energy swing-up's gains (mbilqr.controllers.energy), with the goal LQR
catching inside its verified basin, on one built-in system.

Usage: ``.venv/bin/python benches/energy_grid.py --system cartpole [--tests 100] [--seed 0]``.
Prints one line per grid point: the gains, success and held rate on the same ``--tests`` starts
(``system.sample_starts(tests, seed)``, T = 2H), best last. The grids are small on purpose:
pendulum k in {2, 5, 10, 20}, caught inside the goal LQR's verified basin; cart-pole
k_E in {5, 10, 20} x k_x in {0.5, 1} x k_v in {1, 2} x the catch region (angle, rate) in
{(0.5, 3), (0.7, 4)} of :class:`~mbilqr.controllers.UprightSwitch` (inside the verified basin,
no point of a 27-point grid of k_E, k_x, k_v caught more than 4 %).
"""

from __future__ import annotations

import argparse
import itertools
from typing import Any

import mbilqr
from mbilqr.controllers import BasinSwitch, GoalLqr, UprightSwitch, swing_up
from mbilqr.evaluation import verify_basin

GRIDS: dict[str, list[dict[str, Any]]] = {
    "pendulum": [{"gain": k} for k in (2.0, 5.0, 10.0, 20.0)],
    "cartpole": [
        {"energy_gain": e, "centring": x, "damping": v, "angle": a, "rate": r}
        for e, x, v, (a, r) in itertools.product(
            (5.0, 10.0, 20.0), (0.5, 1.0), (1.0, 2.0), ((0.5, 3.0), (0.7, 4.0))
        )
    ],
}


def main() -> None:
    """Run the grid and print it."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--system", choices=sorted(GRIDS), default="cartpole")
    parser.add_argument("--tests", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    system = mbilqr.systems.BUILTIN[args.system]()
    rho = verify_basin(system, seed=args.seed).rho
    starts = system.sample_starts(args.tests, args.seed)
    rows = []
    lqr = GoalLqr(system)
    for point in GRIDS[args.system]:
        gains = dict(point)
        region = {key: gains.pop(key) for key in ("angle", "rate") if key in gains}
        swing = swing_up(system, **gains)
        controller = (
            UprightSwitch(lqr, swing, system, system.joint_names[-1], **region)
            if region
            else BasinSwitch(lqr, rho, swing)
        )
        result = mbilqr.evaluate(system, controller, starts=starts, latency_calls=0)
        rows.append((result.success_rate, result.held_rate, point))
        print(
            f"{point}: success {result.success_rate:.3f}, held {result.held_rate:.3f}", flush=True
        )
    best = max(rows, key=lambda row: (row[0], row[1]))
    print(
        f"best of {len(rows)} on {args.tests} starts (rho {rho:.3g}): {best[2]}, "
        f"success {best[0]:.3f}, held {best[1]:.3f}"
    )


if __name__ == "__main__":
    main()
