"""Scoring a controller in the RealAIGym arena and writing the report: ``report.md`` (every
score and sub-score beside the published ones), ``results.json`` and ``global_policy.png``
(the end effector's height over the 60 s of each seed, the resets marked).

The folder is written whole or not at all: everything goes to a temporary folder beside it,
which replaces the target only when every file is written.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from mbilqr.errors import InvalidArgumentError
from mbilqr.experiments.realaigym.protocols import global_policy, performance, robustness
from mbilqr.experiments.realaigym.simulation import BatchPolicy

__all__ = ["PROTOCOLS", "PUBLISHED", "SEEDS", "check_output", "score", "write_report"]

PROTOCOLS = ("performance", "robustness", "global")
"""The protocols by their ``--protocol`` names."""

SEEDS = (777, 333)
"""The global protocol's seeds: the leaderboard's acrobot (777) and pendubot (333) seeds."""

PUBLISHED: dict[str, dict[str, dict[str, float]]] = {
    "acrobot": {
        "performance": {"best (History SAC)": 0.655, "TVLQR": 0.504, "iLQR MPC": 0.345},
        "robustness": {"best (History SAC)": 0.751, "TVLQR": 0.607, "iLQR MPC": 0.343},
        "global": {"best (AR-EAPO)": 0.658, "VIMPPI": 0.648, "acados MPC": 0.630},
    },
    "pendubot": {
        "performance": {"best (History SAC)": 0.682, "TVLQR": 0.526, "iLQR MPC": 0.353},
        "robustness": {"best (AR-EAPO)": 0.913, "TVLQR": 0.767, "iLQR MPC": 0.674},
        "global": {"best (VIMPPI)": 0.799, "AR-EAPO": 0.759, "acados MPC": 0.726},
    },
}
"""The published simulation scores of the benchmark's leaderboards (design C.1, model 1.1)."""

PUBLISHED_ROBUSTNESS_TVLQR = {
    "acrobot": {
        "model": 0.481,
        "velocity_noise": 0.190,
        "torque_noise": 1.0,
        "response": 0.952,
        "delay": 0.238,
        "perturbation": 0.780,
    },
    "pendubot": {
        "model": 0.629,
        "velocity_noise": 0.905,
        "torque_noise": 1.0,
        "response": 1.0,
        "delay": 0.429,
        "perturbation": 0.640,
    },
}
"""TVLQR's published robustness sub-scores."""

PUBLISHED_PERFORMANCE_TVLQR = {
    "acrobot": {
        "swingup_time": 4.05,
        "energy": 10.43,
        "torque_cost": 1.87,
        "smoothness": 0.016,
        "velocity_cost": 105.83,
    },
    "pendubot": {
        "swingup_time": 4.13,
        "energy": 9.53,
        "torque_cost": 1.26,
        "smoothness": 0.007,
        "velocity_cost": 211.12,
    },
}
"""TVLQR's published performance metrics."""


def score(
    robot: str,
    policy: BatchPolicy,
    protocols: tuple[str, ...] = PROTOCOLS,
    seeds: tuple[int, ...] = SEEDS,
    robustness_seed: int = 0,
) -> dict[str, Any]:
    """Every asked protocol's results for ``policy`` on ``robot``, with wall times."""
    unknown = set(protocols) - set(PROTOCOLS)
    if unknown:
        raise InvalidArgumentError(f"unknown protocols {sorted(unknown)}; known: {PROTOCOLS}")
    results: dict[str, Any] = {"robot": robot, "seconds": {}}
    if "performance" in protocols:
        began = time.perf_counter()
        metrics, _runs = performance(robot, policy)
        results["performance"] = metrics
        results["seconds"]["performance"] = time.perf_counter() - began
    if "robustness" in protocols:
        began = time.perf_counter()
        results["robustness"] = robustness(robot, policy, seed=robustness_seed)
        results["seconds"]["robustness"] = time.perf_counter() - began
    if "global" in protocols:
        began = time.perf_counter()
        results["global"] = [global_policy(robot, policy, s) for s in seeds]
        results["seconds"]["global"] = time.perf_counter() - began
    return results


def check_output(folder: str | os.PathLike[str], overwrite: bool) -> Path:
    """The report folder, checked before any work: its parent must exist and be writable, and
    an existing non-empty folder is replaced only with ``overwrite`` (FileExistsError)."""
    path = Path(folder)
    parent = path.resolve().parent
    if not parent.is_dir():
        raise FileNotFoundError(f"the folder {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise PermissionError(f"cannot write in {parent}")
    if path.exists() and (not path.is_dir() or any(path.iterdir())) and not overwrite:
        raise FileExistsError(f"{path} exists; pass --overwrite to replace it")
    return path


def write_report(
    folder: str | os.PathLike[str], results: dict[str, Any], about: dict[str, Any]
) -> Path:
    """Writes report.md, results.json and (with the global protocol) global_policy.png to
    ``folder``, all or nothing (module docs)."""
    target = Path(folder)
    stage = Path(tempfile.mkdtemp(prefix=f".{target.name}-", dir=target.resolve().parent))
    try:
        data = {**about, **_jsonable(results)}
        (stage / "results.json").write_text(json.dumps(data, indent=2) + "\n")
        if "global" in results:
            _plot_global(stage / "global_policy.png", results["global"])
        (stage / "report.md").write_text(_markdown(results, about))
        if target.exists():
            old = target.with_name(f".{target.name}-old-{os.getpid()}")
            target.rename(old)
            stage.rename(target)
            shutil.rmtree(old)
        else:
            stage.rename(target)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    return target


def _jsonable(results: dict[str, Any]) -> dict[str, Any]:
    """The results without the global protocol's time series."""
    out = dict(results)
    if "global" in out:
        out["global"] = [
            {k: v for k, v in run.items() if k not in ("T", "height", "X")} for run in out["global"]
        ]
    return out


def _plot_global(path: Path, runs: list[dict[str, Any]]) -> None:
    """The height over the 60 s of each seed, the 0.45 m line and the reset windows."""
    figure = Figure(figsize=(10, 2.2 * len(runs)), layout="constrained")
    axes = figure.subplots(len(runs), 1, squeeze=False)[:, 0]
    for ax, run in zip(axes, runs, strict=True):
        ax.plot(run["T"], run["height"], lw=0.8, color="tab:blue")
        ax.axhline(0.45, color="tab:green", lw=0.8, ls="--")
        for start, end in run["resets"]:
            stop = end if math.isfinite(end) else run["T"][-1]
            ax.axvspan(start, stop, color="tab:red", alpha=0.3, lw=0)
        ax.set_xlim(0, 60)
        ax.set_ylim(-0.55, 0.55)
        ax.set_ylabel("height (m)")
        ax.set_title(f"seed {run['seed']}: score {run['score']:.3f}", fontsize=9)
    axes[-1].set_xlabel("time (s); red: the 0.2 s resets; dashed: 0.45 m")
    figure.savefig(path, dpi=110)


def _row(cells: list[Any]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _beside(ours: str, published: dict[str, float], name: str = "**mbilqr**") -> list[str]:
    """A table of our score, bold, above the published ones."""
    rows = ["", _row(["", "score"]), _row(["---", "---"]), _row([name, f"**{ours}**"])]
    return rows + [_row([k, v]) for k, v in published.items()]


def _markdown(results: dict[str, Any], about: dict[str, Any]) -> str:
    """The report's text."""
    robot = results["robot"]
    published = PUBLISHED[robot]
    lines = [
        f"# RealAIGym arena: {robot}",
        "",
        f"Memory: `{about.get('memory')}` ({about.get('exemplars')} exemplars, "
        f"{about.get('solutions')} solutions); law: {about.get('law')}.",
        "Simulation: the benchmark's plant (design C.1, model 1.1), RK4 at 2 ms, the controller "
        "called every step, from [0, 0, 0, 0].",
        "",
    ]
    if "performance" in results:
        m = results["performance"]
        tv = PUBLISHED_PERFORMANCE_TVLQR[robot]
        lines += [
            "## v2 performance",
            "",
            _row(["", "mbilqr", "TVLQR (published)"]),
            _row(["---", "---", "---"]),
            _row(["success", int(m["success"]), 1]),
        ]
        for key in ("swingup_time", "energy", "torque_cost", "smoothness", "velocity_cost"):
            lines.append(_row([key, f"{m[key]:.4g}", tv[key]]))
        lines += [*_beside(f"{m['score']:.3f}", published["performance"]), ""]
    if "robustness" in results:
        r = results["robustness"]
        tv = PUBLISHED_ROBUSTNESS_TVLQR[robot]
        lines += [
            "## v2 robustness",
            "",
            _row(["test", "mbilqr", "TVLQR (published)"]),
            _row(["---", "---", "---"]),
        ]
        for key, share in r["shares"].items():
            lines.append(_row([key, f"{100 * share:.1f} %", f"{100 * tv[key]:.1f} %"]))
        lines += ["", "Model test by parameter (share of its 21 runs):", ""]
        lines.append(_row(list(r["model_by_parameter"])))
        lines.append(_row(["---"] * len(r["model_by_parameter"])))
        lines.append(_row([f"{100 * v:.0f} %" for v in r["model_by_parameter"].values()]))
        lines += [*_beside(f"{r['score']:.3f}", published["robustness"]), ""]
    if "global" in results:
        lines += [
            "## v3 global policy",
            "",
            _row(["seed", "score", "uptime (s)", "swing-ups", "max speed (rad/s)"]),
            _row(["---", "---", "---", "---", "---"]),
        ]
        for run in results["global"]:
            lines.append(
                _row(
                    [
                        run["seed"],
                        f"**{run['score']:.3f}**",
                        f"{run['uptime']:.2f}",
                        run["swingups"],
                        f"{run['max_speed']:.1f}",
                    ]
                )
            )
        mean = sum(run["score"] for run in results["global"]) / len(results["global"])
        lines += _beside(f"{mean:.3f}", published["global"], "**mbilqr**, mean of the seeds")
        lines += ["", "![height over the 60 s](global_policy.png)", ""]
    lines += _anchors(about.get("anchors", []))
    seconds = ", ".join(f"{k} {v:.1f} s" for k, v in results["seconds"].items())
    lines += [f"Wall time: {seconds}.", ""]
    return "\n".join(lines)


def _anchors(log: list[dict[str, float]]) -> list[str]:
    """The growth's anchors by control weight: how many were kept and the best one's v2
    performance as a memory of its own (none when the memory has no anchor log)."""
    if not log:
        return []
    lines = [
        "## The growth's anchors",
        "",
        "Kept solves from rest by control weight R, each scored alone by v2 performance:",
        "",
        _row(["R", "kept", "best score", "swing-up (s)", "torque cost", "smoothness"]),
        _row(["---"] * 6),
    ]
    for weight in sorted({entry["R"] for entry in log}):
        mine = [entry for entry in log if entry["R"] == weight]
        best = max(mine, key=lambda entry: entry["score"])
        cells = [f"{best[k]:.3g}" for k in ("swingup_time", "torque_cost", "smoothness")]
        lines.append(_row([f"{weight:g}", len(mine), f"{best['score']:.3f}", *cells]))
    return [*lines, ""]
