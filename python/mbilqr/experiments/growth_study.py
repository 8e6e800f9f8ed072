"""The growth study behind ``mbilqr grow``: grow a memory, then measure what growth bought.

:func:`growth_study` grows a memory (:meth:`mbilqr.Memory.grow`) and scores, on a fixed
held-out set of starts drawn from a stream that neither the build nor the growth uses
(``default_rng([seed, 3, 0])``):

- success and held rate (with their 95 % Wilson intervals) after each round, against the
  solutions the memory holds then (a grown memory's solutions are in the order they were
  added, so the memory after a round is a prefix of the final one);
- the same for random sampling: a plain build with the same seed, whose first solutions are the
  growth's starting memory, evaluated at the same sizes;
- the kept share of the growth's iLQR solves by kind (warm or random initial controls, from the
  failed start or mid-run);
- a coverage map: success over a grid of a 2-D slice of the start region, before and after.

It writes ``results.json``, ``report.md``, ``growth_curve.png`` and ``coverage_map.png``.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr.evaluation import evaluate, wilson
from mbilqr.memory import Memory, MemoryStore
from mbilqr.memory.growth import GrowthSettings
from mbilqr.systems import System

__all__ = ["coverage_grid", "growth_study", "prefix"]

FloatArray = npt.NDArray[np.float64]
_HELD_OUT = 3


def prefix(memory: MemoryStore, solutions: int) -> MemoryStore:
    """The memory of the first ``solutions`` solutions of ``memory`` (in id order)."""
    ids = np.unique(memory.solution_ids)[:solutions]
    return memory.select(np.flatnonzero(np.isin(memory.solution_ids, ids)))


def _score(
    system: System,
    memory: MemoryStore,
    choice: GrowthSettings,
    starts: FloatArray,
    steps: int | None,
) -> dict[str, Any]:
    """Success and held rate of ``memory``'s controller of ``choice`` on ``starts``, with 95 %
    intervals."""
    result = evaluate(system, choice.controller(memory), starts=starts, steps=steps)
    n = result.n_tests
    won, held = int(result.success.sum()), int(result.held.sum())
    return {
        "solutions": int(np.unique(memory.solution_ids).size),
        "exemplars": len(memory),
        "tests": n,
        "success_rate": result.success_rate,
        "success_ci95": list(wilson(won, n)),
        "held_rate": result.held_rate,
        "held_ci95": list(wilson(held, n)),
        "unstable": int(np.count_nonzero(result.unstable_step >= 0)),
        "latency_median_us": result.timed.median_us,
    }


def coverage_grid(
    system: System, axes: tuple[int, int], cells: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """A ``cells x cells`` grid over coordinates ``axes`` of the start box ``(qpos, qvel)``,
    the other coordinates at the box's centre: the two axis ticks and the starts as features
    (cells^2, n), row-major over (first axis, second axis)."""
    low, high = system.start_low, system.start_high
    ticks = [np.linspace(low[a], high[a], cells) for a in axes]
    coords = np.repeat(((low + high) / 2)[None], cells * cells, axis=0)
    first, second = np.meshgrid(ticks[0], ticks[1], indexing="ij")
    coords[:, axes[0]], coords[:, axes[1]] = first.ravel(), second.ravel()
    nq = system.model.nq
    return ticks[0], ticks[1], system.to_features(coords[:, :nq], coords[:, nq:])


def _coverage(
    system: System,
    memories: dict[str, MemoryStore],
    choice: GrowthSettings,
    axes: tuple[int, int],
    cells: int,
    steps: int | None,
) -> dict[str, Any]:
    """Success over the coverage grid for each memory."""
    first, second, starts = coverage_grid(system, axes, cells)
    maps = {
        name: evaluate(system, choice.controller(memory), starts=starts, steps=steps)
        .success.reshape(cells, cells)
        .astype(float)
        .tolist()
        for name, memory in memories.items()
    }
    names = [*system.joint_names, *(f"{j}_vel" for j in system.joint_names)]
    return {
        "axes": [names[axes[0]], names[axes[1]]],
        "ticks": [first.tolist(), second.tolist()],
        "maps": maps,
    }


def _kept_shares(rounds: list[dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Tried, kept and the kept share of the growth's solves by kind."""
    tried: dict[str, int] = {}
    kept: dict[str, int] = {}
    for entry in rounds:
        for kind, count in entry.get("tried", {}).items():
            tried[kind] = tried.get(kind, 0) + count
            kept[kind] = kept.get(kind, 0) + entry["kept"][kind]
    return {
        kind: {"tried": tried[kind], "kept": kept[kind], "share": kept[kind] / tried[kind]}
        for kind in tried
    }


def growth_study(
    system: System,
    out: str | Path,
    *,
    output: str | Path,
    start: MemoryStore | None = None,
    seed: int = 0,
    tests: int = 2000,
    baseline: bool = True,
    weights: npt.ArrayLike | str | None = "q",
    axes: tuple[int, int] | None = None,
    cells: int = 25,
    executor: Executor | None = None,
    progress: bool = True,
    **grow: Any,
) -> dict[str, Any]:
    """Grows a memory of ``system`` to ``output`` and writes the study of it to ``out``
    (module docs). ``grow`` holds the :meth:`mbilqr.Memory.grow` settings (``target``,
    ``confidence``, ``max_solutions``, ...); ``axes`` the two ``(qpos, qvel)`` coordinates of
    the coverage map (default: the last joint's position and velocity). Returns the content of
    ``results.json``."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    grown = Memory.grow(
        system,
        start=start,
        seed=seed,
        weights=weights,
        executor=executor,
        progress=progress,
        path=output,
        **grow,
    )
    log = grown.meta["growth"]
    grow_s = _grow_seconds(grown.meta, time.perf_counter() - began)
    choice = GrowthSettings(**log["settings"])
    steps = log["settings"]["steps"]
    held_out = system.sample_starts(tests, np.random.default_rng([seed, _HELD_OUT, 0]))
    total = int(np.unique(grown.solution_ids).size)
    sizes = sorted({_start_size(log, total), *(int(e["solutions_total"]) for e in log["rounds"])})
    curve = [_score(system, prefix(grown, n), choice, held_out, steps) for n in sizes]
    random_curve = (
        _random_curve(system, grown, sizes, seed, choice, held_out, steps, executor, progress)
        if baseline and start is None
        else []
    )
    nq = system.model.nq
    coverage = _coverage(
        system,
        {"before": prefix(grown, sizes[0]), "after": grown},
        choice,
        axes if axes is not None else (nq - 1, nq + system.model.nv - 1),
        cells,
        steps,
    )
    summary = {
        "system": system.name,
        "origin": system.origin,
        "settings": log["settings"],
        "seed": seed,
        "probes_per_round": _probes(log),
        "finished": log["finished"],
        "covered": bool(log["rounds"] and log["rounds"][-1]["failures"] == 0),
        "rounds": len(log["rounds"]),
        "grow_wall_s": grow_s,
        "held_out": {"tests": tests, "stream": [seed, _HELD_OUT, 0]},
        "growth": curve,
        "random": random_curve,
        "kept_share": _kept_shares(log["rounds"]),
        "coverage": coverage,
        "memory": str(output),
    }
    (folder / "results.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    _figures(folder, summary)
    write_growth_report(folder / "report.md", summary)
    return summary


def _grow_seconds(meta: dict[str, Any], fallback: float) -> float:
    """The growth's own wall time from its logs (its rounds, and the build it started from),
    which stays right when the growth was resumed or returned finished; ``fallback`` when the
    logs have no runtime."""
    rounds = meta["growth"].get("runtime", {}).get("seconds")
    if rounds is None:
        return fallback
    build = meta.get("build", {}).get("runtime", {}).get("seconds", 0.0)
    return float(sum(rounds)) + float(build)


def _start_size(log: dict[str, Any], total: int) -> int:
    """The solutions the growth started from: before its first round's additions (``total``
    when no round ran)."""
    rounds = log["rounds"]
    if not rounds:
        return total
    return int(rounds[0]["solutions_total"]) - int(rounds[0].get("added", 0))


def _probes(log: dict[str, Any]) -> int:
    """The probes per round of the growth."""
    return int(log["rounds"][0]["probes"]) if log["rounds"] else 0


def _random_curve(
    system: System,
    grown: MemoryStore,
    sizes: list[int],
    seed: int,
    choice: GrowthSettings,
    held_out: FloatArray,
    steps: int | None,
    executor: Executor | None,
    progress: bool,
) -> list[dict[str, Any]]:
    """Random sampling at the growth's sizes: one build of the largest, scored by prefix."""
    sampled = Memory.build(system, max(sizes), seed=seed, executor=executor, progress=progress)
    sampled = sampled.replace(weights=grown.weights)
    return [_score(system, prefix(sampled, n), choice, held_out, steps) for n in sizes]


def _figures(folder: Path, summary: dict[str, Any]) -> None:
    """growth_curve.png and coverage_map.png (matplotlib is imported here, not with mbilqr)."""
    from mbilqr.experiments import plots

    plots.growth_curve(summary["growth"], summary["random"], folder / "growth_curve.png")
    plots.coverage_map(summary["coverage"], folder / "coverage_map.png")


def _rate(row: dict[str, Any], key: str) -> str:
    """``rate [low, high]`` in percent."""
    low, high = row[f"{key}_ci95"]
    return f"{100 * row[f'{key}_rate']:.1f} % [{100 * low:.1f}, {100 * high:.1f}]"


def write_growth_report(path: Path, summary: dict[str, Any]) -> None:
    """report.md of :func:`growth_study`."""
    settings = summary["settings"]
    tests = summary["held_out"]["tests"]
    lines = [
        f"# Growth of a memory for {summary['system']}",
        "",
        f"Target {settings['target']} at confidence {settings['confidence']}: "
        f"{summary['probes_per_round']} probes a round; {summary['rounds']} rounds, "
        f"{'covered (a round with no failed probe)' if summary['covered'] else 'not covered'}"
        f"; {summary['grow_wall_s']:.0f} s. Controller {settings['variant']}.",
        "",
        f"Held-out starts: {tests}, from a stream the growth never used. Rates with 95 % "
        "Wilson intervals.",
        "",
        "| solutions | growth: success | growth: held | random: success | random: held |",
        "|---|---|---|---|---|",
    ]
    random_by_size = {row["solutions"]: row for row in summary["random"]}
    for row in summary["growth"]:
        other = random_by_size.get(row["solutions"])
        lines.append(
            f"| {row['solutions']} | {_rate(row, 'success')} | {_rate(row, 'held')} | "
            + (f"{_rate(other, 'success')} | {_rate(other, 'held')} |" if other else "- | - |")
        )
    lines += ["", "| solves | tried | kept | share |", "|---|---|---|---|"]
    for kind, share in summary["kept_share"].items():
        lines.append(
            f"| {kind} | {share['tried']} | {share['kept']} | {100 * share['share']:.1f} % |"
        )
    last = summary["growth"][-1]
    lines += [
        "",
        f"Final memory: {last['solutions']} solutions, {last['exemplars']} exemplars, control "
        f"step median {last['latency_median_us']:.2f} us (Python call).",
        "",
        "![growth curve](growth_curve.png)",
        "![coverage map](coverage_map.png)",
        "",
    ]
    path.write_text("\n".join(lines))
