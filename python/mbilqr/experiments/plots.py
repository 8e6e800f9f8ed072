"""The paper's figures: Fig. 2 (phase portrait) and Fig. 3 (success against memory size).

Both draw on bare :class:`matplotlib.figure.Figure` objects (no pyplot, so no GUI and no change
to the caller's backend) into PNG files.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure

__all__ = [
    "compare_bars",
    "coverage_map",
    "fig2_phase",
    "fig3_success",
    "growth_curve",
    "pruning_curve",
    "robustness_curves",
    "wrapped_angle",
]

FloatArray = npt.NDArray[np.float64]
_COLORS = {
    "A": "tab:orange",
    "C-TD": "tab:blue",
    "C-TI": "tab:green",
    "C-TI-single-use": "tab:purple",
    "C-TI-FF": "tab:red",
}


def wrapped_angle(x: npt.ArrayLike) -> FloatArray:
    """The pendulum angle of features ``[sin th, cos th, ...]`` in [0, 2 pi), so that the
    upright goal th = pi sits in the middle of the plot."""
    features = np.asarray(x, dtype=np.float64)
    return np.mod(np.arctan2(features[..., 0], features[..., 1]), 2 * math.pi)


def _broken(th: FloatArray, thd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The polyline with NaN gaps where the wrapped angle jumps across 0 / 2 pi."""
    cut = np.flatnonzero(np.abs(np.diff(th)) > math.pi) + 1
    return np.insert(th, cut, np.nan), np.insert(thd, cut, np.nan)


def fig2_phase(
    trajectories: Iterable[npt.ArrayLike], run: npt.ArrayLike, path: str | os.PathLike[str]
) -> None:
    """Fig. 2: the training trajectories (blue) and one controller run (red) in (th, thdot).

    ``trajectories`` are feature arrays (T, 3) of the stored solutions, ``run`` the features of
    the closed-loop run. The stable equilibria (th = 0 and 2 pi, hanging) are solid dots and the
    unstable goal (th = pi, upright) is hollow.
    """
    fig = Figure(figsize=(7, 4.5), dpi=110)
    ax = fig.subplots()
    for X in trajectories:
        states = np.asarray(X)
        ax.plot(*_broken(wrapped_angle(states), states[:, 2]), color="tab:blue", lw=0.6, alpha=0.5)
    states = np.asarray(run)
    ax.plot(*_broken(wrapped_angle(states), states[:, 2]), color="red", lw=1.6, label="MBiLQR run")
    ax.plot([0.0, 2 * math.pi], [0.0, 0.0], "ko", ms=7, label="stable equilibria")
    ax.plot([math.pi], [0.0], "o", mfc="white", mec="k", mew=1.5, ms=9, label="goal (unstable)")
    ax.set_xlim(-0.1, 2 * math.pi + 0.1)
    ax.set_xticks([0, math.pi / 2, math.pi, 3 * math.pi / 2, 2 * math.pi])
    ax.set_xticklabels(["0", "π/2", "π", "3π/2", "2π"])
    ax.set_xlabel("θ (rad, wrapped to [0, 2π))")
    ax.set_ylabel("θ̇ (rad/s)")
    ax.set_title("Training iLQR solutions (blue) and one MBiLQR-C-TI run (red)")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def fig3_success(
    rates: Mapping[str, Mapping[int, Sequence[float]]], path: str | os.PathLike[str]
) -> None:
    """Fig. 3: success rate against the number of solutions, mean +- std over seeds (shaded).

    ``rates[variant][n_solutions]`` lists the success rate of each seed.
    """
    fig = Figure(figsize=(6.5, 4.2), dpi=110)
    ax = fig.subplots()
    for variant, by_size in rates.items():
        sizes = np.array(sorted(by_size))
        values = [np.asarray(by_size[s], dtype=np.float64) for s in sizes]
        mean = np.array([v.mean() for v in values])
        std = np.array([v.std() for v in values])
        color = _COLORS.get(variant)
        ax.plot(sizes, mean, "o-", color=color, label=f"MBiLQR-{variant}")
        ax.fill_between(sizes, mean - std, mean + std, color=color, alpha=0.2)
    ax.set_xscale("log")
    ax.set_ylim(-0.03, 1.03)
    ax.set_xlabel("number of iLQR solutions in memory")
    ax.set_ylabel("success rate")
    ax.set_title("Success rate vs memory size (mean ± std over seeds)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="center right")
    fig.tight_layout()
    fig.savefig(path)


def growth_curve(
    growth: Sequence[Mapping[str, Any]],
    sampled: Sequence[Mapping[str, Any]],
    path: str | os.PathLike[str],
) -> None:
    """Success and held rate on the held-out starts against the solutions in the memory, for
    growth and for random sampling, with the 95 % intervals as bands."""
    fig = Figure(figsize=(7, 4.5), dpi=110)
    ax = fig.subplots()
    for rows, label, color in ((growth, "growth", "tab:green"), (sampled, "random", "tab:gray")):
        if not rows:
            continue
        n = [row["solutions"] for row in rows]
        for key, style in (("success", "-"), ("held", "--")):
            rate = [100 * row[f"{key}_rate"] for row in rows]
            low = [100 * row[f"{key}_ci95"][0] for row in rows]
            high = [100 * row[f"{key}_ci95"][1] for row in rows]
            ax.plot(n, rate, style, color=color, marker="o", ms=3, label=f"{label}: {key}")
            ax.fill_between(n, low, high, color=color, alpha=0.15, lw=0)
    ax.set_xlabel("solutions in the memory")
    ax.set_ylabel("held-out starts (%)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def pruning_curve(summary: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Success and held rate on the held-out starts against the exemplars of every memory the
    pruning tried (the unpruned one a star, the one taken a ring), with the 95 % intervals as
    error bars; the exemplar axis is logarithmic."""
    fig = Figure(figsize=(7, 4.5), dpi=110)
    ax = fig.subplots()
    rows = [summary["unpruned"], *summary["curve"]]
    n = np.array([row["exemplars"] for row in rows], dtype=float)
    for key, color, shift in (("success", "tab:green", 0.98), ("held", "tab:blue", 1.02)):
        rate = np.array([100 * row[f"{key}_rate"] for row in rows])
        band = np.array(
            [[100 * row[f"{key}_ci95"][0], 100 * row[f"{key}_ci95"][1]] for row in rows]
        )
        errors = np.abs(band.T - rate)
        ax.errorbar(n * shift, rate, yerr=errors, fmt="o", ms=4, color=color, capsize=2, label=key)
        ax.plot(n[:1] * shift, rate[:1], "*", ms=12, color=color)
        taken = [i for i, row in enumerate(rows) if row.get("taken")]
        ax.plot(n[taken] * shift, rate[taken], "o", ms=11, mfc="none", mec=color, mew=1.5)
    ax.set_xscale("log")
    ax.set_xlabel("exemplars in the memory (star: unpruned; ring: taken)")
    ax.set_ylabel("held-out starts (%)")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)


def coverage_map(coverage: Mapping[str, Any], path: str | os.PathLike[str]) -> None:
    """Success (green) and failure (red) over the coverage grid, before and after growth."""
    maps = coverage["maps"]
    fig = Figure(figsize=(4 * len(maps), 3.8), dpi=110)
    axes = fig.subplots(1, len(maps), squeeze=False)[0]
    first, second = coverage["ticks"]
    extent = (second[0], second[-1], first[0], first[-1])
    for ax, (name, grid) in zip(axes, maps.items(), strict=True):
        image = np.asarray(grid, dtype=float)
        ax.imshow(
            image, origin="lower", extent=extent, aspect="auto", cmap="RdYlGn", vmin=0, vmax=1
        )
        ax.set_title(f"{name}: {100 * image.mean():.1f} % of the grid")
        ax.set_xlabel(coverage["axes"][1])
        ax.set_ylabel(coverage["axes"][0])
    fig.tight_layout()
    fig.savefig(path)


def compare_bars(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str]) -> None:
    """Two bar panels over the controllers of one system: success (%) with its 95 % interval,
    and the median control-step latency (us, log scale) with its p99 as a whisker."""
    labels = [row["controller"] for row in rows]
    at = np.arange(len(rows))
    fig = Figure(figsize=(max(6.0, 1.6 * len(rows) + 2), 4.2), dpi=110)
    left, right = fig.subplots(1, 2)
    rate = np.array([100 * row["success_rate"] for row in rows])
    low = np.array([100 * row["success_ci95"][0] for row in rows])
    high = np.array([100 * row["success_ci95"][1] for row in rows])
    spread = np.maximum(0.0, [rate - low, high - rate])  # rounding may cross 0 at 0 % or 100 %
    left.bar(at, rate, yerr=spread, color="tab:green", capsize=3)
    left.set_ylabel("success (%), 95 % interval")
    left.set_ylim(0, 105)
    median = np.array([row["latency_median_us"] or np.nan for row in rows], dtype=float)
    p99 = np.array([row["latency_p99_us"] or np.nan for row in rows], dtype=float)
    whisker = [np.zeros_like(median), np.maximum(0.0, p99 - median)]
    right.bar(at, median, yerr=whisker, color="tab:blue", capsize=3)
    right.set_yscale("log")
    right.set_ylabel("control step (us): median, p99 whisker")
    for ax in (left, right):
        ax.set_xticks(at)
        ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(
        f"{rows[0]['system'] if rows else ''}: {rows[0]['tests'] if rows else 0} tests "
        "(fewer for MPC; see report.md)",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(path)


def robustness_curves(
    rows: Sequence[Mapping[str, Any]],
    nominal_size: Mapping[str, float],
    path: str | os.PathLike[str],
) -> None:
    """One panel per disturbance kind: success (%) against its size, one line per controller
    (the nominal run drawn at the size that disturbs nothing), the 95 % intervals as bands."""
    kinds = list(dict.fromkeys(r["condition"] for r in rows if r["condition"] != "nominal"))
    fig = Figure(figsize=(4.2 * max(1, len(kinds)), 3.8), dpi=110)
    axes = fig.subplots(1, max(1, len(kinds)), squeeze=False)[0]
    for ax, kind in zip(axes, kinds, strict=False):
        for label in dict.fromkeys(r["controller"] for r in rows):
            mine = [r for r in rows if r["controller"] == label]
            points = sorted(
                [(nominal_size[kind], r) for r in mine if r["condition"] == "nominal"]
                + [(r["size"], r) for r in mine if r["condition"] == kind],
                key=lambda p: p[0],
            )
            size = [p[0] for p in points]
            line = ax.plot(
                size, [100 * p[1]["success_rate"] for p in points], marker="o", ms=3, label=label
            )[0]
            ax.fill_between(
                size,
                [100 * p[1]["success_ci95"][0] for p in points],
                [100 * p[1]["success_ci95"][1] for p in points],
                color=line.get_color(),
                alpha=0.12,
                lw=0,
            )
        ax.set_xlabel(kind)
        ax.set_ylabel("success (%)")
        ax.set_ylim(0, 105)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path)
