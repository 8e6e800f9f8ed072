"""The single step and the batch of the Python baselines that multiply by numpy: ``GoalLqr``
on the pendulum and the cart-pole, and an MLP policy (64, 64) fitted to a memory's controls.

Usage: ``.venv/bin/python benches/baseline_step.py --memory pendulum.mbq [--rounds 7]``
(a pendulum memory; the MLP is fitted to its C-TI controls, 20 iterations, seed 0). Each
figure is the best of ``--rounds`` repeats of the mean over many calls, on states
``system.sample_starts(1000, 3)``: one state for the single step, all 1,000 for the batch.
"""

from __future__ import annotations

import argparse
import timeit
import warnings
from collections.abc import Callable

import mbilqr
from mbilqr.controllers import GoalLqr
from mbilqr.controllers.neural import fit_mlp


def best(call: Callable[[], object], number: int, rounds: int) -> float:
    """The best over ``rounds`` of the mean time of ``number`` calls, in seconds."""
    return min(timeit.repeat(call, number=number, repeat=rounds)) / number


def main() -> None:
    """Time each baseline's single step and batch and print one line each."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--memory", required=True)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    pendulum = mbilqr.systems.pendulum()
    memory = mbilqr.Memory.load(args.memory)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the fit stops at its iteration cap on purpose
        controls = memory.controller("C-TI").batch(memory.states)
        mlp = fit_mlp(
            memory.states,
            controls,
            pendulum.lower,
            pendulum.upper,
            hidden=(64, 64),
            max_iter=20,
            seed=0,
        )
    cartpole = mbilqr.systems.cartpole()
    cases = [
        ("GoalLqr, pendulum", GoalLqr(pendulum), pendulum),
        ("GoalLqr, cartpole", GoalLqr(cartpole), cartpole),
        ("MLP (64, 64), pendulum", mlp, pendulum),
    ]
    for name, controller, system in cases:
        X = system.sample_starts(1000, 3)
        one = best(lambda c=controller, x=X[7]: c(x), 2000, args.rounds)
        many = best(lambda c=controller, X=X: c.batch(X), 50, args.rounds)
        print(f"{name}: single step {one * 1e6:.2f} us, batch of 1,000 {many * 1e6:.1f} us")


if __name__ == "__main__":
    main()
