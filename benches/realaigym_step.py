"""The arena controller's step at 500 Hz from Python: the memory's own step on features
(``MemoryController.__call__``), the arena law (the memory inside the goal switch) on features,
and the benchmark's call through the adapter (``DoublePendulumController.get_control_output``
on ``[q1, q2, qd1, qd2]``), in one run, taking turns over rounds.

The states are those of the arena's own v2 performance run of the memory (5,000 states), so the
queries are where the controller runs; the adapter is handed them with the run's clock, in
order, from a fresh start each round (its velocity estimate and prediction need the times).

    .venv/bin/python benches/realaigym_step.py --memory pendubot.mbq [--rounds 7]
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from mbilqr.controllers import DoublePendulumController
from mbilqr.controllers.double_pendulum import ARENA_DEFAULTS
from mbilqr.experiments.realaigym.protocols import performance
from mbilqr.memory import Memory


def per_call_us(step: Callable[[np.ndarray], object], states: list[np.ndarray]) -> float:
    """Microseconds per call of ``step`` over ``states``."""
    began = time.perf_counter()
    for x in states:
        step(x)
    return 1e6 * (time.perf_counter() - began) / len(states)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--memory", required=True)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    adapter = DoublePendulumController.load(args.memory)
    memory = Memory.load(args.memory)
    _, runs = performance(adapter.robot, adapter)
    raw = [np.ascontiguousarray(x) for x in runs.X[0, :-1]]
    clock = iter(())
    features = [adapter.system.to_features(x[:2], x[2:]) for x in raw]
    law = {**ARENA_DEFAULTS, **adapter.settings}
    own = memory.controller(law["variant"], law["k"], selection=law["selection"])
    steps = {
        "memory step (features)": (own, features),
        "arena law (features)": (adapter.law, features),
        "adapter get_control_output": (lambda x: adapter.get_control_output(x, next(clock)), raw),
    }
    times: dict[str, list[float]] = {name: [] for name in steps}
    for _ in range(args.rounds):
        for name, (step, states) in steps.items():
            adapter.init()
            clock = iter(runs.T[:-1].tolist())
            times[name].append(per_call_us(step, states))
    for name, values in times.items():
        print(
            f"{name}: median {statistics.median(values):.2f} us per call "
            f"(range {min(values):.2f}-{max(values):.2f}, {args.rounds} rounds of {len(raw)})"
        )


if __name__ == "__main__":
    main()
