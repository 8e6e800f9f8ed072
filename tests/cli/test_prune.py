"""``mbilqr prune``, run in-process on a tiny memory of ``tests.quick.quick_pendulum`` (from its
spec file, which the command finds again from the memory): the pruned file, its report, and the
refusals (an existing output, a tolerance outside [0, 1))."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import mbilqr
from mbilqr.cli import main
from tests.quick import quick_spec


@pytest.fixture(scope="module")
def memory_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A file of eight quick pendulum solutions, solved on one thread."""
    folder = tmp_path_factory.mktemp("prune")
    system = mbilqr.System.from_spec(quick_spec(folder))
    with ThreadPoolExecutor(1) as pool:
        memory = mbilqr.Memory.build(system, 8, seed=5, executor=pool, progress=False)
    memory.save(folder / "pendulum.mbq")
    return folder / "pendulum.mbq"


@pytest.mark.slow
def test_prune_writes_the_memory_and_the_report(
    memory_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "small.mbq"
    argv = ["prune", str(memory_file), "-o", str(out), "--validation", "40", "--tests", "40"]
    options = ["--method", "segments", "--segment-steps", "10", "--confirmation", "40"]
    assert main([*argv, *options, "--tolerance", "0.05", "--no-basin-tails"]) == 0
    line = capsys.readouterr().out
    pruned = mbilqr.Memory.load(out)
    source = mbilqr.Memory.load(memory_file)
    assert f"{len(pruned)} of {len(source)} exemplars kept" in line
    report = tmp_path / "small"
    results = json.loads((report / "results.json").read_text())
    assert results["pruned"]["exemplars"] == len(pruned)
    assert results["unpruned"]["exemplars"] == len(source)
    assert results["bytes"] == {
        "unpruned": len(source.to_bytes()),
        "pruned": len(pruned.to_bytes()),
    }
    assert set(results["latency"]) == {"unpruned", "pruned"}
    assert (report / "pruning_curve.png").stat().st_size > 0
    assert "exemplars" in (report / "report.md").read_text()
    log = pruned.meta["pruning"][-1]
    assert log["settings"]["tolerance"] == 0.05 and log["settings"]["segment_steps"] == 10
    assert log["confirmation"]["tests"] == 40 and "segments" in log


def test_an_existing_output_is_not_overwritten(
    memory_file: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "taken.mbq"
    out.write_bytes(b"keep me")
    assert main(["prune", str(memory_file), "-o", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert out.read_bytes() == b"keep me"


@pytest.mark.parametrize("tolerance", ["1", "-0.5", "nan"])
def test_a_tolerance_outside_0_1_is_refused(
    memory_file: Path, tmp_path: Path, tolerance: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "never.mbq"
    assert main(["prune", str(memory_file), "-o", str(out), "--tolerance", tolerance]) == 2
    assert "tolerance must be in [0, 1)" in capsys.readouterr().err
    assert not out.exists()
