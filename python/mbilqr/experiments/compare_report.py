"""report.md of :func:`mbilqr.experiments.compare.compare`: one table per system and
condition, with the test counts, 95 % Wilson intervals, latency and offline compute."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["write_compare_report"]

_HEADER = [
    "| controller | tests | success | held | median cost | step median | step p99 | offline |",
    "|---|---|---|---|---|---|---|---|",
]


def _rate(row: dict[str, Any], key: str) -> str:
    """``rate [low, high]`` in percent."""
    low, high = row[f"{key}_ci95"]
    return f"{100 * row[f'{key}_rate']:.1f} % [{100 * low:.1f}, {100 * high:.1f}]"


def _time_us(value: float | None) -> str:
    """A latency in us, ms or s; "-" when not timed."""
    if value is None:
        return "-"
    if value >= 1e6:
        return f"{value / 1e6:.2f} s"
    if value >= 1e3:
        return f"{value / 1e3:.2f} ms"
    return f"{value:.2f} us"


def _line(row: dict[str, Any]) -> str:
    """One table line."""
    return (
        f"| {row['controller']} | {row['tests']} | {_rate(row, 'success')} | "
        f"{_rate(row, 'held')} | {row['median_cost']:.4g} | {_time_us(row['latency_median_us'])} "
        f"| {_time_us(row['latency_p99_us'])} | {row['offline_s']:.1f} s |"
    )


def _condition(kind: str, size: float) -> str:
    """A condition's heading."""
    return "nominal (no disturbance)" if kind == "nominal" else f"{kind} = {size:g}"


def write_compare_report(path: Path, summary: dict[str, Any]) -> None:
    """Writes report.md of a comparison's results (module docs)."""
    lines = [
        "# Controllers compared",
        "",
        f"Seed {summary['seed']}; {summary['tests']} test starts per controller, the first "
        f"{summary['slow_tests']} of them for stateful controllers (MPC). Rates with 95 % "
        "Wilson intervals; success is ||x_T - x_G|| <= eps at the last step, held also asks for "
        "the whole last second inside eps. Median cost is the closed-loop cost over the episode. "
        "The control step is one call from Python, timed in the nominal condition only (for MPC "
        "on a fresh copy replaying its runs). Offline is the compute the controller needed "
        "before running: the memory's build time from its log, the basin verification of the "
        "energy swing-up, the DARE of LQR.",
        "",
        f"Wall time {summary['wall_s']:.0f} s.",
    ]
    rows = summary["rows"]
    for system in dict.fromkeys(row["system"] for row in rows):
        lines += ["", f"## {system}", "", f"![success and latency](bars_{system}.png)"]
        if summary["disturbances"]:
            lines.append(f"![robustness](robustness_{system}.png)")
        mine = [row for row in rows if row["system"] == system]
        for kind, size in dict.fromkeys((row["condition"], row["size"]) for row in mine):
            lines += ["", f"### {_condition(kind, size)}", "", *_HEADER]
            lines += [_line(r) for r in mine if (r["condition"], r["size"]) == (kind, size)]
    if summary["skipped"]:
        lines += ["", "## Not compared", ""]
        lines += [f"- {s['system']}, {s['controller']}: {s['reason']}" for s in summary["skipped"]]
    path.write_text("\n".join(lines) + "\n")
