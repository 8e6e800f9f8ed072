"""The arena growth's acceptance, incremental against whole: the last ``--candidates``
solutions of a grown memory are taken out and judged again one by one, as the recipe's
acceptance judges them, by :meth:`Validation.judge` (only the runs a candidate can change are
simulated) and by :func:`passes` on all the validation runs, taking turns, in one run. Each
verdict is checked against the whole batch's.

    .venv/bin/python benches/realaigym_acceptance.py --memory pendubot.mbq [--candidates 12]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mbilqr.experiments.realaigym.recipe import Recipe, _controller, _probes
from mbilqr.experiments.realaigym.validation import Validation, passes
from mbilqr.memory import Memory
from mbilqr.systems.realaigym import robot_system


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--memory", required=True)
    parser.add_argument("--candidates", type=int, default=12)
    args = parser.parse_args()
    grown = Memory.load(args.memory)
    law = dict(grown.meta["realaigym"])
    robot = law.pop("robot")
    settings = grown.meta["realaigym_growth"]["recipe"]
    recipe = Recipe(
        seed=int(settings["seed"]),
        validation=int(settings["validation"]),
        probe_seconds=float(settings["probe_seconds"]),
        catch=float(settings["catch"]),
        law=law,
    )
    system = robot_system(robot)
    ids = grown.solution_ids
    last = np.unique(ids)[-args.candidates :]
    memory = grown.select(np.flatnonzero(~np.isin(ids, last)))
    runs = _probes(
        robot,
        _controller(memory, system, law),
        np.random.default_rng([recipe.seed, 12]),
        recipe.validation,
        recipe,
    )
    validation = Validation(robot, system, law, runs, recipe.probe_seconds, memory)
    incremental, whole, simulated = [], [], []
    for j, solution in enumerate(last):
        part = grown.select(np.flatnonzero(ids == solution))
        candidate = Memory.concat([memory, part])
        timings = {}
        for way in ("incremental", "whole") if j % 2 == 0 else ("whole", "incremental"):
            began = time.perf_counter()
            if way == "incremental":
                verdict = validation.judge(candidate, part.states)
            else:
                ok = passes(robot, _controller(candidate, system, law), runs, recipe.probe_seconds)[
                    0
                ]
            timings[way] = time.perf_counter() - began
        expected = validation.ok.copy()
        expected[verdict.rows] = verdict.ok
        assert np.array_equal(expected, ok), "the incremental verdict is not the whole batch's"
        incremental.append(timings["incremental"])
        whole.append(timings["whole"])
        simulated.append(len(verdict.rows))
        if verdict.score >= validation.passed:
            validation.accept(verdict)
            memory = candidate
    print(f"{robot}, {len(grown):,} exemplars, {len(last)} candidates of {recipe.validation} runs:")
    print("| judged by | median s per candidate | runs simulated (mean) |")
    print("|---|---|---|")
    print(f"| all the runs (`passes`) | {np.median(whole):.3f} | {recipe.validation} |")
    print(
        f"| the runs it can change (`Validation.judge`) | {np.median(incremental):.3f} "
        f"| {np.mean(simulated):.1f} |"
    )
    print(f"ratio {np.median(whole) / np.median(incremental):.2f}x; every verdict the same")


if __name__ == "__main__":
    main()
