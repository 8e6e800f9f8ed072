"""The growth study at a tiny scale, on ``tests.quick.quick_growth_pendulum`` (the growth tests'
system and settings): files, the curves against direct evaluations, the coverage grid, and the
CLI."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest

import mbilqr
from mbilqr.cli import main
from mbilqr.experiments.growth_study import coverage_grid, growth_study, prefix
from tests.quick import quick_growth_pendulum

pytestmark = pytest.mark.slow

SETTINGS: dict[str, Any] = {
    "target": 0.9,
    "variant": "C-TI",
    "max_solutions": 6,
    "initial": 1,
    "failures_per_round": 1,
    "max_rounds": 4,
}


@pytest.fixture(scope="module")
def study(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """One tiny study of the quick growth pendulum, its solves on one thread."""
    out = tmp_path_factory.mktemp("growth")
    with ThreadPoolExecutor(1) as pool:
        summary = growth_study(
            quick_growth_pendulum(),
            out / "report",
            output=out / "grown.mbq",
            seed=3,
            tests=150,
            cells=4,
            executor=pool,
            progress=False,
            **SETTINGS,
        )
    return out, summary


def test_every_file_is_written_and_decodes(study: tuple[Path, dict[str, Any]]) -> None:
    out, summary = study
    report = out / "report"
    assert json.loads((report / "results.json").read_text()) == summary
    for name in ("growth_curve.png", "coverage_map.png"):
        assert matplotlib.image.imread(report / name).ndim == 3
    text = (report / "report.md").read_text()
    assert "Held-out starts: 150" in text and "| warm-start |" in text


def test_the_curve_is_the_prefixes_scored_directly(study: tuple[Path, dict[str, Any]]) -> None:
    out, summary = study
    grown = mbilqr.Memory.load(out / "grown.mbq")
    system = quick_growth_pendulum()
    starts = system.sample_starts(150, np.random.default_rng([3, 3, 0]))
    for row in summary["growth"]:
        direct = mbilqr.evaluate(
            system, prefix(grown, row["solutions"]).controller("C-TI"), starts=starts
        )
        assert row["success_rate"] == direct.success_rate and row["held_rate"] == direct.held_rate
        low, high = row["success_ci95"]
        assert low <= row["success_rate"] <= high


def test_random_sampling_starts_where_growth_started(study: tuple[Path, dict[str, Any]]) -> None:
    _, summary = study
    growth, sampled = summary["growth"], summary["random"]
    assert [r["solutions"] for r in growth] == [r["solutions"] for r in sampled]
    assert growth[0]["success_rate"] == sampled[0]["success_rate"]  # the same first solution


def test_the_coverage_grid_cells_match_single_runs(study: tuple[Path, dict[str, Any]]) -> None:
    out, summary = study
    system = quick_growth_pendulum()
    grown = mbilqr.Memory.load(out / "grown.mbq")
    _, _, starts = coverage_grid(system, (0, 1), 4)
    after = np.asarray(summary["coverage"]["maps"]["after"]).ravel()
    for i in (0, 5, 15):
        alone = mbilqr.evaluate(system, grown.controller("C-TI"), starts=starts[i][None])
        assert after[i] == float(alone.success[0])
    assert summary["coverage"]["axes"] == ["hinge", "hinge_vel"]


def test_kept_shares_add_up(study: tuple[Path, dict[str, Any]]) -> None:
    out, summary = study
    rounds = mbilqr.Memory.load(out / "grown.mbq").meta["growth"]["rounds"]
    for kind, share in summary["kept_share"].items():
        assert share["tried"] == sum(r.get("tried", {}).get(kind, 0) for r in rounds)
        assert share["share"] == share["kept"] / share["tried"]


def test_cli_grow_errors_are_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["grow", "--system", "pendulum", "--target", "1.5", "-o", "x.mbq"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip().startswith("mbilqr grow: error: argument --target")
    argv = ["grow", "--system", "pendulum", "--max-solutions", "2", "-o", "x.mbq"]
    assert main(argv) == 2  # initial (10) > max_solutions (2)
    assert "must not exceed max_solutions" in capsys.readouterr().err
