"""The paper's experiment end to end (section III): memories, success rates, figures, report.

:func:`reproduce` builds one memory of iLQR solutions per seed for the paper's pendulum, evaluates
MBiLQR-A, -C-TD and -C-TI on nested prefixes of it (the exemplars of the first 1, 2, 5, ... kept
solutions), and writes ``results.json``, ``results.csv``, ``fig2_phase.png``, ``fig3_success.png``
and ``report.md`` (which puts each measured number next to the paper's claim) to a folder.
Memories are cached in ``<out>/cache`` under a name that encodes the system's settings, the
seed and the number of solutions, and reused unless ``fresh``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mbilqr import systems
from mbilqr.evaluation import evaluate
from mbilqr.experiments.report import claims, write_report
from mbilqr.memory import Memory, local_pool
from mbilqr.systems import System

__all__ = ["CONTROLLERS", "PAPER", "QUICK", "Scale", "reproduce"]

CONTROLLERS: dict[str, dict[str, Any]] = {
    "A": {"variant": "A"},
    "C-TD": {"variant": "C-TD"},
    "C-TI": {"variant": "C-TI"},
    # The paper's remedy for switching (section II-C): each exemplar serves once per run.
    "C-TI-single-use": {"variant": "C-TI", "single_use": True},
    # Not in the paper: the TI backward pass's whole law, with its feed-forward.
    "C-TI-FF": {"variant": "C-TI-FF"},
}
"""The evaluated controllers (and those compared in Fig. 3): name -> ``Memory.controller``
arguments (the variants are those of :data:`mbilqr.controllers.VARIANTS`)."""

Builder = Callable[..., Memory]
"""``build(system, n_solutions, *, seed, executor, progress, path) -> Memory``."""


@dataclass(frozen=True)
class Scale:
    """How much of the experiment to run."""

    seeds: int
    sizes: tuple[int, ...]
    tests: int
    timing_solves: int

    @property
    def n_solutions(self) -> int:
        """The solutions built per seed: the largest size."""
        return max(self.sizes)


PAPER = Scale(seeds=5, sizes=(1, 2, 5, 10, 20, 50, 100, 200), tests=1000, timing_solves=30)
"""The paper's scale: 5 seeds, memories of 1 to 200 solutions, 1000 tests each."""

QUICK = Scale(seeds=2, sizes=(1, 2, 5, 10, 20), tests=200, timing_solves=10)
"""The newcomer's and CI's scale (about a minute on 2 cores)."""


def _settings_key(system: System, seed: int, n_solutions: int) -> str:
    """A file name that changes whenever anything that shapes the memory does (the build
    settings, :meth:`mbilqr.System.settings`)."""
    text = json.dumps(system.settings(), sort_keys=True)
    digest = hashlib.sha256(text.encode()).hexdigest()[:10]
    return f"{system.name}-{digest}-seed{seed}-n{n_solutions}.mbq"


def _memory(
    system: System,
    seed: int,
    n_solutions: int,
    cache: Path,
    fresh: bool,
    build: Builder,
    executor: Executor | None,
    progress: bool,
) -> tuple[Memory, float]:
    """The seed's memory and the seconds spent building it (0 when loaded from the cache)."""
    path = cache / _settings_key(system, seed, n_solutions)
    if fresh and path.exists():
        path.unlink()
    if path.exists():
        return Memory.load(path), 0.0
    t0 = time.perf_counter()
    memory = build(system, n_solutions, seed=seed, executor=executor, progress=progress, path=path)
    if not path.exists():
        memory.save(path)
    return memory, time.perf_counter() - t0


def _prefix(memory: Memory, n_solutions: int) -> Memory:
    """The exemplars of the first ``n_solutions`` kept solutions."""
    return memory.select(np.flatnonzero(memory.solution_ids < n_solutions))


def _evaluate_cell(
    system: System, memory: Memory, seed: int, size: int, tests: int
) -> list[dict[str, Any]]:
    """One row per variant for ``memory``, the first ``size`` solutions of the memory of
    ``seed``; the tests are drawn with 1000 + seed."""
    rows = []
    for variant, options in CONTROLLERS.items():
        result = evaluate(system, memory.controller(**options), n_tests=tests, seed=1000 + seed)
        rows.append(
            {
                "variant": variant,
                "n_solutions": size,
                "seed": seed,
                "success_rate": result.success_rate,
                "held_rate": result.held_rate,
                "latency_median_us": result.timed.median_us,
                "latency_p99_us": result.timed.p99_us,
                "eval_wall_s": result.wall_s,
            }
        )
    return rows


def _ilqr_timing(system: System, solves: int, seed: int) -> dict[str, float]:
    """Time per iLQR solve and per iteration, and the kept share, over ``solves`` random starts
    (one process, the paper's random initial controls)."""
    rng = np.random.default_rng(seed)
    seconds, iterations, kept = 0.0, 0, 0
    for _ in range(solves):
        x0 = system.sample_starts(1, rng)[0]
        t0 = time.perf_counter()
        sol = system.solve(x0, seed=rng)
        seconds += time.perf_counter() - t0
        iterations += sol.iterations
        kept += sol.terminal_distance <= system.eps
    return {
        "solves": solves,
        "s_per_solve": seconds / solves,
        "ms_per_iteration": 1e3 * seconds / max(iterations, 1),
        "kept_share": kept / solves,
    }


def _phase_run(system: System, memory: Memory, seed: int) -> tuple[list[Any], Any]:
    """The training trajectories of ``memory`` and one C-TI run, both as feature arrays."""
    ids, states = memory.solution_ids, memory.states
    trajectories = [states[ids == i] for i in np.unique(ids)]
    run = evaluate(
        system, memory.controller("C-TI"), n_tests=1, seed=seed, keep_trajectories=True
    ).trajectories
    assert run is not None
    return trajectories, run[0]


def _write_tables(out: Path, rows: list[dict[str, Any]], summary: dict[str, Any]) -> None:
    """results.json (everything) and results.csv (one row per variant, size and seed)."""
    (out / "results.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    with (out / "results.csv").open("w", newline="") as f:
        fields = ["variant", "n_solutions", "seed", "success_rate", "held_rate"]
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def _success_by_size(rows: list[dict[str, Any]]) -> dict[str, dict[int, list[float]]]:
    """``rates[variant][n_solutions]`` = the seeds' success rates."""
    rates: dict[str, dict[int, list[float]]] = {v: {} for v in CONTROLLERS}
    for row in rows:
        rates[row["variant"]].setdefault(row["n_solutions"], []).append(row["success_rate"])
    return rates


def _draw_figures(folder: Path, system: System, memory: Memory, rows: list[dict[str, Any]]) -> None:
    """fig2_phase.png from ``memory`` and one C-TI run, fig3_success.png from ``rows``.

    matplotlib is imported here, not with the package, to keep ``import mbilqr`` light.
    """
    from mbilqr.experiments import plots

    plots.fig2_phase(*_phase_run(system, memory, seed=2000), folder / "fig2_phase.png")
    plots.fig3_success(_success_by_size(rows), folder / "fig3_success.png")


def _executor(workers: int | None) -> Executor | None:
    """mbilqr's local pool of ``workers`` (all cores when None), or None for one process."""
    count = (os.cpu_count() or 1) if workers is None else workers
    if count <= 1:
        return None
    return local_pool(count)


def _default_builder() -> Builder:
    """``Memory.build``, the paper's builder."""
    build: Builder = Memory.build
    return build


def reproduce(
    out: str | os.PathLike[str] = "reproduction",
    *,
    quick: bool = False,
    seeds: int | None = None,
    sizes: Sequence[int] | None = None,
    tests: int | None = None,
    fresh: bool = False,
    workers: int | None = None,
    progress: bool = True,
    system: System | None = None,
    build: Builder | None = None,
) -> dict[str, Any]:
    """Runs the paper's experiment and writes its results, figures and report to ``out``.

    Args:
        out: the output folder (created); memories are cached in ``out/cache``.
        quick: start from :data:`QUICK` instead of :data:`PAPER`.
        seeds, sizes, tests: override the scale's number of seeds, ladder of memory sizes and
            tests per (seed, size, variant).
        fresh: rebuild the memories even when cached ones match.
        workers: processes for building and evaluating (all cores by default; 1 runs
            everything in this process). The results do not depend on it.
        progress: show progress bars.
        system: the system, :func:`mbilqr.systems.pendulum` by default.
        build: the memory builder, ``Memory.build`` by default.

    Returns:
        The content of ``results.json``: settings, one row per (variant, size, seed), timing
        and the verdict on each of the paper's claims.
    """
    base = QUICK if quick else PAPER
    scale = Scale(
        seeds=base.seeds if seeds is None else seeds,
        sizes=tuple(base.sizes if sizes is None else sorted(sizes)),
        tests=base.tests if tests is None else tests,
        timing_solves=base.timing_solves,
    )
    system = systems.pendulum() if system is None else system
    folder = Path(out)
    (folder / "cache").mkdir(parents=True, exist_ok=True)
    executor = _executor(workers)
    try:
        memories, build_s = _build_all(system, scale, folder, fresh, build, executor, progress)
        rows, eval_s = _evaluate_all(system, memories, scale, executor, progress)
    finally:
        if executor is not None:
            executor.shutdown()
    timing = _ilqr_timing(system, scale.timing_solves, seed=10_000)
    timing.update(_latency_summary(rows), build_wall_s=build_s, eval_wall_s=eval_s)
    summary = {
        "settings": {
            **asdict(scale),
            "sizes": list(scale.sizes),
            "system": system.name,
            "steps": 2 * system.horizon,
        },
        "rows": rows,
        "timing": timing,
        "claims": claims(rows, timing),
    }
    _write_tables(folder, rows, summary)
    _draw_figures(folder, system, memories[0], rows)
    write_report(folder / "report.md", summary)
    return summary


def _build_all(
    system: System,
    scale: Scale,
    folder: Path,
    fresh: bool,
    build: Builder | None,
    executor: Executor | None,
    progress: bool,
) -> tuple[list[Memory], float]:
    """One memory per seed (built or loaded) and the total build wall time."""
    builder = _default_builder() if build is None else build
    memories, total = [], 0.0
    for seed in range(scale.seeds):
        memory, seconds = _memory(
            system, seed, scale.n_solutions, folder / "cache", fresh, builder, executor, progress
        )
        memories.append(memory)
        total += seconds
    return memories, total


def _evaluate_all(
    system: System,
    memories: list[Memory],
    scale: Scale,
    executor: Executor | None,
    progress: bool,
) -> tuple[list[dict[str, Any]], float]:
    """Every row of the experiment (ordered by seed, size, variant) and the evaluation wall
    time; the (seed, size) cells run on ``executor`` when given."""
    from tqdm.auto import tqdm  # type: ignore[import-untyped]

    t0 = time.perf_counter()
    cells = [
        (system, _prefix(memory, size), seed, size, scale.tests)
        for seed, memory in enumerate(memories)
        for size in scale.sizes
    ]
    results: list[list[dict[str, Any]]] = []
    with tqdm(total=len(cells) * len(CONTROLLERS), desc="evaluating", disable=not progress) as bar:
        if executor is None:
            for cell in cells:
                results.append(_evaluate_cell(*cell))
                bar.update(len(CONTROLLERS))
        else:
            futures = [executor.submit(_evaluate_cell, *cell) for cell in cells]
            for future in as_completed(futures):
                future.result()
                bar.update(len(CONTROLLERS))
            results = [future.result() for future in futures]
    return [row for cell in results for row in cell], time.perf_counter() - t0


def _latency_summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    """The median control-step latency over all evaluations and the worst p99."""
    return {
        "latency_median_us": float(np.median([r["latency_median_us"] for r in rows])),
        "latency_p99_us": float(max(r["latency_p99_us"] for r in rows)),
    }
