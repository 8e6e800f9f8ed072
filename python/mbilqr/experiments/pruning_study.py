"""The pruning study behind ``mbilqr prune``: prune a memory, then measure what it kept.

:func:`pruning_study` prunes a memory (:func:`mbilqr.memory.pruning.prune`), saves it, and
scores on held-out starts from ``default_rng([seed, 7, 0])``, a stream that neither the build,
the growth nor the pruning's validation uses:

- success and held rate (95 % Wilson intervals) of the unpruned memory and of every candidate
  the pruning tried, against its exemplars (the curve), all on the same starts; of more than
  24 candidates (a long greedy), the taken ones, at most 24 evenly spaced;
- the same rates for every memory variant of the unpruned and the pruned memory (the goal
  tails' effect on held against success);
- the latency of one control step of the unpruned and the pruned controller, measured in the
  same run, alternating, on the same states (those of the held-out runs);
- the file size before and after.

It writes ``results.json``, ``report.md`` and ``pruning_curve.png``.
"""

from __future__ import annotations

import json
import pickle
import time
from collections.abc import Sequence
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr.controllers import VARIANTS
from mbilqr.evaluation import evaluate, measure_latency, wilson
from mbilqr.memory import MemoryStore
from mbilqr.memory.pruning import Candidate, PruneSettings, prune
from mbilqr.systems import System, on_copy

__all__ = ["pruning_study", "write_pruning_report"]

FloatArray = npt.NDArray[np.float64]
_HELD_OUT = 7
_LATENCY_ROUNDS = 5
_CURVE_POINTS = 24


def _score(
    system: System, memory: MemoryStore, variant: str, starts: FloatArray, steps: int | None
) -> dict[str, Any]:
    """Success and held rate of ``memory``'s ``variant`` on ``starts`` with 95 % intervals."""
    result = evaluate(
        system, memory.controller(variant), starts=starts, steps=steps, latency_calls=0
    )
    n, won, held = result.n_tests, int(result.success.sum()), int(result.held.sum())
    return {
        "exemplars": len(memory),
        "solutions": int(np.unique(memory.solution_ids).size),
        "tests": n,
        "success_rate": won / n,
        "success_ci95": list(wilson(won, n)),
        "held_rate": held / n,
        "held_ci95": list(wilson(held, n)),
    }


def _curve_points(candidates: Sequence[Candidate]) -> list[Candidate]:
    """The candidates on the curve: all when at most :data:`_CURVE_POINTS`, else the taken
    ones, at most :data:`_CURVE_POINTS` evenly spaced, the first and the last among them."""
    if len(candidates) <= _CURVE_POINTS:
        return list(candidates)
    taken = [c for c in candidates if c.taken]
    if len(taken) <= _CURVE_POINTS:
        return taken
    picks = np.unique(np.linspace(0, len(taken) - 1, _CURVE_POINTS).round().astype(int))
    return [taken[i] for i in picks]


def _curve(
    system: System,
    candidates: Sequence[Candidate],
    starts: FloatArray,
    settings: PruneSettings,
    executor: Executor | None,
) -> list[dict[str, Any]]:
    """The held-out rates of :func:`_curve_points`, each on the executor when given."""
    points = _curve_points(candidates)
    variant, steps = settings.variant, settings.steps
    if executor is None:
        scores = [_score(system, c.memory, variant, starts, steps) for c in points]
    else:
        blob = pickle.dumps(system)
        futures = [
            executor.submit(on_copy, blob, _score, c.memory, variant, starts, steps) for c in points
        ]
        scores = [f.result() for f in futures]
    return [{"label": c.label, "taken": c.taken, **s} for c, s in zip(points, scores, strict=True)]


def _latency(
    system: System, memories: dict[str, MemoryStore], variant: str, starts: FloatArray, calls: int
) -> dict[str, dict[str, float]]:
    """The median and p99 of one control step of each memory's controller, timed in
    :data:`_LATENCY_ROUNDS` alternating rounds on the states of the first memory's runs from
    ``starts``; the median of the rounds' medians (and p99s)."""
    first = next(iter(memories.values()))
    run = evaluate(
        system, first.controller(variant), starts=starts, latency_calls=0, keep_trajectories=True
    )
    assert run.trajectories is not None
    states = run.trajectories.reshape(-1, system.state_dim)
    controllers = {name: memory.controller(variant) for name, memory in memories.items()}
    rounds: dict[str, list[tuple[float, float]]] = {name: [] for name in memories}
    for r in range(_LATENCY_ROUNDS):
        for name, controller in controllers.items():
            timed = measure_latency(controller, states, calls=calls, seed=r)
            rounds[name].append((timed.median_us, timed.p99_us))
    return {
        name: {
            "median_us": float(np.median([m for m, _ in values])),
            "p99_us": float(np.median([p for _, p in values])),
            "calls": calls * _LATENCY_ROUNDS,
        }
        for name, values in rounds.items()
    }


def pruning_study(
    system: System,
    memory: MemoryStore,
    out: str | Path,
    *,
    output: str | Path,
    overwrite: bool = False,
    seed: int = 0,
    tests: int = 2000,
    latency_calls: int = 2000,
    executor: Executor | None = None,
    settings: PruneSettings | None = None,
) -> dict[str, Any]:
    """Prunes ``memory`` of ``system`` with ``settings`` and ``seed``, saves it to ``output``
    (MemoryFileExistsError there unless ``overwrite``) and writes the study to ``out`` (module
    docs). Returns the content of ``results.json``."""
    settings = PruneSettings() if settings is None else settings
    folder = Path(out)
    began = time.perf_counter()
    result = prune(system, memory, settings=settings, seed=seed, executor=executor)
    prune_s = time.perf_counter() - began
    result.memory.save(output, overwrite=overwrite)
    folder.mkdir(parents=True, exist_ok=True)
    held_out = system.sample_starts(tests, np.random.default_rng([seed, _HELD_OUT, 0]))
    variant, steps = settings.variant, settings.steps
    curve = _curve(system, result.candidates, held_out, settings, executor)
    pair = {"unpruned": memory, "pruned": result.memory}
    summary = {
        "system": system.name,
        "seed": seed,
        "settings": result.entry["settings"],
        "prune_wall_s": prune_s,
        "held_out": {"tests": tests, "stream": [seed, _HELD_OUT, 0]},
        "validation": result.entry["validation"],
        "unpruned": _score(system, memory, variant, held_out, steps),
        "pruned": _score(system, result.memory, variant, held_out, steps),
        "curve": curve,
        "variants": {
            name: {v: _score(system, m, v, held_out, steps) for v in VARIANTS}
            for name, m in pair.items()
        },
        "latency": _latency(system, pair, variant, held_out[:200], latency_calls),
        "bytes": {name: len(m.to_bytes()) for name, m in pair.items()},
        "tails": result.entry["tails"],
        "memory": str(output),
    }
    (folder / "results.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    from mbilqr.experiments import plots

    plots.pruning_curve(summary, folder / "pruning_curve.png")
    write_pruning_report(folder / "report.md", summary)
    return summary


def _rate(row: dict[str, Any], key: str) -> str:
    """``rate [low, high]`` in percent."""
    low, high = row[f"{key}_ci95"]
    return f"{100 * row[f'{key}_rate']:.2f} % [{100 * low:.2f}, {100 * high:.2f}]"


def write_pruning_report(path: Path, summary: dict[str, Any]) -> None:
    """report.md of :func:`pruning_study`."""
    settings, before, after = summary["settings"], summary["unpruned"], summary["pruned"]
    latency, size = summary["latency"], summary["bytes"]
    lines = [
        f"# Pruning a memory for {summary['system']}",
        "",
        f"Method {settings['method']}, tolerance {settings['tolerance']}, controller "
        f"{settings['variant']}, goal tails {'treated' if settings['basin_tails'] else 'kept'}; "
        f"{summary['prune_wall_s']:.1f} s. Held-out starts: {summary['held_out']['tests']}, "
        "from a stream neither the build nor the pruning used; rates with 95 % Wilson "
        "intervals, every memory on the same starts.",
        "",
        "| memory | exemplars | solutions | success | held |",
        "|---|---|---|---|---|",
        f"| unpruned | {before['exemplars']} | {before['solutions']} | "
        f"{_rate(before, 'success')} | {_rate(before, 'held')} |",
    ]
    for row in summary["curve"]:
        mark = " (taken)" if row["taken"] else ""
        lines.append(
            f"| {row['label']}{mark} | {row['exemplars']} | {row['solutions']} | "
            f"{_rate(row, 'success')} | {_rate(row, 'held')} |"
        )
    lines += [
        "",
        "| variant | unpruned: success | unpruned: held | pruned: success | pruned: held |",
        "|---|---|---|---|---|",
    ]
    for variant, row in summary["variants"]["unpruned"].items():
        other = summary["variants"]["pruned"][variant]
        lines.append(
            f"| {variant} | {_rate(row, 'success')} | {_rate(row, 'held')} | "
            f"{_rate(other, 'success')} | {_rate(other, 'held')} |"
        )
    ratio = before["exemplars"] / max(after["exemplars"], 1)
    lines += [
        "",
        f"Exemplars {before['exemplars']} -> {after['exemplars']} ({ratio:.1f}x fewer); file "
        f"{size['unpruned']} -> {size['pruned']} bytes; control step median "
        f"{latency['unpruned']['median_us']:.2f} -> {latency['pruned']['median_us']:.2f} us "
        f"(p99 {latency['unpruned']['p99_us']:.2f} -> {latency['pruned']['p99_us']:.2f} us; "
        "one Python call, same run, alternating).",
        "",
        "![pruning curve](pruning_curve.png)",
        "",
    ]
    path.write_text("\n".join(lines))
