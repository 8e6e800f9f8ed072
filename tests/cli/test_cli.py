"""The ``mbilqr build`` and ``mbilqr info`` subcommands, run in-process."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import pytest

import mbilqr
from mbilqr import memory
from mbilqr.cli import build_parser, main

SUBCOMMANDS = ["build", "info"]


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_help_exits_zero(command: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0
    assert f"usage: mbilqr {command}" in capsys.readouterr().out


def test_every_subcommand_has_help(capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    choices = parser._subparsers._group_actions[0].choices  # type: ignore[union-attr]
    for command in choices:
        with pytest.raises(SystemExit) as exit_:
            main([command, "--help"])
        assert exit_.value.code == 0
    assert set(SUBCOMMANDS) <= set(choices)


def test_build_then_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "pendulum.mbq"
    argv = ["build", "--system", "pendulum", "--solutions", "1", "--seed", "3", "-o", str(out)]
    assert main([*argv, "--workers", "1", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "1 pendulum solutions kept" in captured.out and captured.err == ""
    memory = mbilqr.Memory.load(out)
    assert len(memory) == 200 and memory.meta["build"]["segments"][0][0] == 3
    assert not memory.journal_path(out).exists()

    (version,) = struct.unpack("<I", out.read_bytes()[8:12])
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert (
        "pendulum" in text
        and f"format version {version}" in text
        and "200 from 1 solutions" in text
    )
    assert "kept of" in text and "s per solve" in text

    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    tried = memory.meta["build"]["tried"]
    assert info["exemplars"] == 200 and info["solutions"] == 1 and info["format_version"] == version
    assert info["state_dim"] == 3 and info["control_dim"] == 1 and info["ti_gains"] is True
    assert info["build"]["kept"] == 1 and info["build"]["tried"] == tried
    assert info["build"]["share_kept"] == pytest.approx(1 / tried)

    assert main([*argv, "--no-progress"]) == 0, "a finished build is returned as it is"


def test_build_on_dask(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "dask.mbq"
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        argv = ["build", "--system", "pendulum", "--solutions", "1", "-o", str(out)]
        assert main([*argv, "--dask", cluster.scheduler_address, "--no-progress"]) == 0
    local = mbilqr.Memory.build(mbilqr.systems.pendulum(), 1, progress=False)
    assert memory.strip_runtime(mbilqr.Memory.load(out)).to_bytes() == (
        memory.strip_runtime(local).to_bytes()
    )


def test_info_of_a_plain_memory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "plain.mbq"
    mbilqr.Memory.from_arrays([[0.0, 1.0]], [[0.0]], [[[0.0, 0.0]]]).save(path)
    assert main(["info", str(path)]) == 0
    assert "no build log" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--system", "nonesuch"], "--system must be one of"),
        (["--system", "pendulum", "--workers", "0"], "--workers must be >= 1"),
        (["--system", "pendulum", "--workers", "1", "--dask", "x:1"], "not both"),
        (["--system", "pendulum", "--solutions", "0"], "n_solutions"),
    ],
)
def test_build_errors(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["build", "--solutions", "1", "-o", str(tmp_path / "x.mbq"), *extra]
    assert main(argv) == 2
    assert message in capsys.readouterr().out


def test_build_from_a_spec_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = Path(__file__).resolve().parents[2] / "examples" / "pendulum_spec.toml"
    out = tmp_path / "spec.mbq"
    argv = ["build", "--system", str(spec), "--solutions", "1", "-o", str(out)]
    assert main([*argv, "--workers", "1", "--no-progress"]) == 0
    assert mbilqr.Memory.load(out).meta["build"]["kept"] == 1
