"""Online iLQR MPC with and without the two per-solve savings of
:class:`mbilqr.controllers.IlqrMpc`: skipping iLQR's last linearization (``final_gains=False``)
and carrying the regularization between steps (``carry_mu=True``).

Usage: ``.venv/bin/python benches/mpc_step.py --system cartpole --horizon 65 [--tests 40]
[--rounds 4] [--seed 0]``. The same ``--tests`` starts (``system.sample_starts(tests, seed)``,
T = 2H) run under each setting, cut into ``--rounds`` slices taken in turn (ABAB...), so both
settings see the same machine load. Prints, per setting: success and held on all the starts
(with the 95 % Wilson interval), the wall time per control step of the closed loop (the MPC
solve dominates it), and the ratio of each setting's time to the plain solve's.
"""

from __future__ import annotations

import argparse

import numpy as np

import mbilqr
from mbilqr.controllers import IlqrMpc
from mbilqr.evaluation import wilson

SETTINGS = {
    "plain (final gains, mu reset)": {"final_gains": True, "carry_mu": False},
    "no final linearization": {"final_gains": False, "carry_mu": False},
    "no final linearization + mu carried": {"final_gains": False, "carry_mu": True},
}


def main() -> None:
    """Run every setting on the same starts and print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--system", choices=sorted(mbilqr.systems.BUILTIN), default="cartpole")
    parser.add_argument("--horizon", type=int, default=65)
    parser.add_argument("--iterations", type=int, default=1)
    parser.add_argument("--tests", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--feedback", action="store_true")
    args = parser.parse_args()
    system = mbilqr.systems.BUILTIN[args.system]()
    starts = system.sample_starts(args.tests, args.seed)
    slices = np.array_split(np.arange(args.tests), args.rounds)
    won = {name: 0 for name in SETTINGS}
    held = {name: 0 for name in SETTINGS}
    wall = {name: 0.0 for name in SETTINGS}
    for part in slices:
        for name, options in SETTINGS.items():
            mpc = IlqrMpc(system, args.horizon, args.iterations, feedback=args.feedback, **options)
            result = mbilqr.evaluate(system, mpc, starts=starts[part], latency_calls=0)
            won[name] += int(result.success.sum())
            held[name] += int(result.held.sum())
            wall[name] += result.wall_s
    steps = args.tests * 2 * system.horizon
    base = wall[next(iter(SETTINGS))]
    print(
        f"{args.system}, MPC h = {args.horizon}, {args.iterations} iteration(s), "
        f"{args.tests} starts (seed {args.seed}), T = 2H"
    )
    for name in SETTINGS:
        lo, hi = wilson(won[name], args.tests)
        print(
            f"{name:38s} success {won[name] / args.tests:6.1%} [{lo:.1%}, {hi:.1%}]  "
            f"held {held[name] / args.tests:6.1%}  {1e3 * wall[name] / steps:6.2f} ms/step  "
            f"x{wall[name] / base:.3f} of plain"
        )


if __name__ == "__main__":
    main()
