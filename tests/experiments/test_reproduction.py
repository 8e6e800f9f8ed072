"""Tests of mbilqr.reproduce at a tiny scale: every file is written and holds what it should.

The subject is the experiment's machinery (its files, cache and parallel evaluation), not the
paper's numbers, so it runs on the quick pendulum (``tests.quick``: H = 40) instead of the
paper's task."""

from __future__ import annotations

import csv
import json
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest

import mbilqr
from mbilqr.experiments import CONTROLLERS, reproduce
from mbilqr.experiments.report import claims
from tests.pendulum import solved_memory
from tests.quick import quick_pendulum, quick_spec

pytestmark = pytest.mark.slow  # every test shares one small reproduction

FILES = ("results.json", "results.csv", "fig2_phase.png", "fig3_success.png", "report.md")


def small_build(
    system: mbilqr.System,
    n_solutions: int,
    *,
    seed: int,
    executor: Executor | None,
    progress: bool,
    path: Path | None,
) -> mbilqr.Memory:
    """The first ``n_solutions`` successful iLQR solutions from ``seed``, in one process."""
    return solved_memory(system, n_solutions, seed)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """A reproduction with 2 seeds, memories of 1 and 2 solutions, 20 tests."""
    out = tmp_path_factory.mktemp("repro")
    return out, small_reproduce(out, workers=1, build=small_build)


def small_reproduce(out: Path, *, workers: int, build: Any) -> dict[str, Any]:
    """``reproduce`` of the quick pendulum with 2 seeds, memories of 1 and 2 solutions and 20
    tests, into ``out``."""
    return reproduce(
        out,
        system=quick_pendulum(),
        quick=True,
        seeds=2,
        sizes=[1, 2],
        tests=20,
        workers=workers,
        progress=False,
        build=build,
    )


def test_every_file_is_written(run: tuple[Path, dict[str, Any]]) -> None:
    out, _ = run
    for name in FILES:
        assert (out / name).stat().st_size > 0, name
    assert len(list((out / "cache").glob("*.mbq"))) == 2


def test_csv_has_the_columns_and_rates(run: tuple[Path, dict[str, Any]]) -> None:
    out, _ = run
    with (out / "results.csv").open() as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == ["variant", "n_solutions", "seed", "success_rate", "held_rate"]
        rows = list(reader)
    assert len(rows) == len(CONTROLLERS) * 2 * 2
    assert {r["variant"] for r in rows} == set(CONTROLLERS)
    assert {int(r["n_solutions"]) for r in rows} == {1, 2}
    for r in rows:
        assert 0.0 <= float(r["held_rate"]) <= float(r["success_rate"]) <= 1.0


def test_json_matches_the_summary(run: tuple[Path, dict[str, Any]]) -> None:
    out, summary = run
    data = json.loads((out / "results.json").read_text())
    assert data == summary
    assert data["settings"]["sizes"] == [1, 2] and data["settings"]["tests"] == 20
    timing = data["timing"]
    assert timing["s_per_solve"] > 0 and 0 <= timing["kept_share"] <= 1
    assert 0 < timing["latency_median_us"] <= timing["latency_p99_us"]
    assert len(data["claims"]) == 5
    # The verdicts follow from the rows and timings alone, recomputed here.
    assert data["claims"] == claims(data["rows"], timing)
    allowed = {"agrees", "differs", "partly agrees", "differs (faster)", "differs (slower)"}
    assert {c["verdict"] for c in data["claims"]} <= allowed
    a_means = [
        np.mean(
            [
                r["success_rate"]
                for r in data["rows"]
                if (r["variant"], r["n_solutions"]) == ("A", n)
            ]
        )
        for n in data["settings"]["sizes"]
    ]
    assert data["claims"][0]["verdict"] == ("agrees" if max(a_means) <= 0.10 else "differs")


def test_pngs_decode(run: tuple[Path, dict[str, Any]]) -> None:
    out, _ = run
    for name in ("fig2_phase.png", "fig3_success.png"):
        image = matplotlib.image.imread(out / name)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 100


def test_report_names_each_claim(run: tuple[Path, dict[str, Any]]) -> None:
    out, _ = run
    report = (out / "report.md").read_text()
    for phrase in ("almost never", "not monotone", "almost no variance", "0.2 ms", "7.94 s"):
        assert phrase in report
    assert "fig3_success.png" in report


def test_cached_memories_are_reused_and_parallel_evaluation_agrees(
    run: tuple[Path, dict[str, Any]],
) -> None:
    """The second run loads the cached memories and evaluates them on two processes; its rows
    equal the serial first run's."""
    out, first = run

    def no_build(*args: Any, **kwargs: Any) -> mbilqr.Memory:
        raise AssertionError("the cached memory should have been loaded")

    again = small_reproduce(out, workers=2, build=no_build)
    assert again["timing"]["build_wall_s"] == 0.0

    def outcome(summary: dict[str, Any]) -> list[tuple[Any, ...]]:
        keys = ("variant", "n_solutions", "seed", "success_rate", "held_rate")
        return [tuple(r[k] for k in keys) for r in summary["rows"]]

    assert outcome(again) == outcome(first)


def test_cli_evaluate_prints_json(
    run: tuple[Path, dict[str, Any]], tmp_path: Path, capsys: Any
) -> None:
    """``mbilqr evaluate`` of a cached memory (on the quick spec: the memory names no system)."""
    from mbilqr.cli import main

    out, _ = run
    path = sorted((out / "cache").glob("*.mbq"))[0]
    argv = ["evaluate", str(path), "--system", str(quick_spec(tmp_path)), "--variant", "C-TD"]
    assert main([*argv, "--tests", "5", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["n_tests"] == 5 and 0.0 <= data["success_rate"] <= 1.0
