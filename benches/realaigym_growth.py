"""Where the arena growth spends its time: the recipe's first rounds (``mbilqr realaigym grow``'s
recipe with ``max_rounds``), the anchors' wall time and the mean wall time of each round's three
phases (the probes, the iLQR solves on the executor, the acceptance's validation runs), and
the share of the candidates' validation runs that the acceptance simulated again.

    .venv/bin/python benches/realaigym_growth.py --robot pendubot [--rounds 5] [--workers 2]
    .venv/bin/python benches/realaigym_growth.py --memory pendubot.mbq   # a grown memory's log
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from mbilqr.experiments.realaigym.recipe import Recipe, grow_arena
from mbilqr.memory import Memory, local_pool


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="pendubot")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--memory", help="summarize this grown memory's log instead")
    args = parser.parse_args()
    if args.memory:
        memory = Memory.load(args.memory)
        total = float(memory.meta["realaigym_growth"]["seconds"])
        args.robot = memory.meta["realaigym"]["robot"]
    else:
        with tempfile.TemporaryDirectory() as folder, local_pool(args.workers) as pool:
            began = time.perf_counter()
            memory = grow_arena(
                args.robot,
                Path(folder) / "memory.mbq",
                Recipe(minutes=60.0, max_rounds=args.rounds),
                executor=pool,
                progress=False,
            )
            total = time.perf_counter() - began
    rounds = memory.meta["realaigym_growth"]["rounds"]
    phases = {k: [r["phase_seconds"][k] for r in rounds] for k in rounds[0]["phase_seconds"]}
    in_rounds = sum(sum(v) for v in phases.values())
    print(
        f"{args.robot}: {total:.1f} s in all, anchors and the first "
        f"validation {total - in_rounds:.1f} s, {len(rounds)} rounds"
    )
    print("| phase | mean s per round | share of the rounds |")
    print("|---|---|---|")
    for name, values in phases.items():
        print(f"| {name} | {np.mean(values):.2f} | {100 * sum(values) / in_rounds:.0f} % |")
    simulated = [r["validation_runs_simulated"] for r in rounds if "validation_runs_simulated" in r]
    if simulated:
        runs = int(memory.meta["realaigym_growth"]["recipe"]["validation"])
        judged = runs * sum(r["kept"] for r in rounds if "validation_runs_simulated" in r)
        print(
            f"the acceptance simulated {sum(simulated):,} of the {judged:,} validation runs of its "
            f"{judged // runs:,} candidates ({100 * sum(simulated) / max(judged, 1):.0f} %)"
        )


if __name__ == "__main__":
    main()
