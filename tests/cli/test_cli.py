"""The ``mbilqr build`` and ``mbilqr info`` subcommands, run in-process.

Where the subject is the command's plumbing, the memories are built on the quick pendulum's
spec file (``tests.quick.quick_spec``: H = 40, about 0.1 s a kept solution); the oracle is the
memory file itself, or the same build or evaluation called from Python."""

from __future__ import annotations

import json
import struct
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

import mbilqr
from mbilqr import memory as memory_family
from mbilqr.cli import build_parser, main
from tests.quick import quick_pendulum, quick_spec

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


def test_the_quick_spec_is_the_quick_pendulum(tmp_path: Path) -> None:
    """The spec file the tests below build from describes ``tests.quick.quick_pendulum``."""
    spec = quick_spec(tmp_path)
    system = mbilqr.System.from_spec(spec)
    assert system.settings() == quick_pendulum().settings()
    assert system.origin == f"spec:{spec}"


def test_build_then_info(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "quick.mbq"
    spec = str(quick_spec(tmp_path))
    H = quick_pendulum().horizon
    argv = ["build", "--system", spec, "--solutions", "1", "--seed", "3", "-o", str(out)]
    assert main([*argv, "--workers", "1", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "1 quick-pendulum solutions kept" in captured.out and captured.err == ""
    memory = mbilqr.Memory.load(out)
    assert len(memory) == H and memory.meta["build"]["segments"][0][0] == 3
    assert not memory_family.journal_path(out).exists()

    (version,) = struct.unpack("<I", out.read_bytes()[8:12])
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert (
        "quick-pendulum" in text
        and f"format version {version}" in text
        and f"{H} from 1 solutions" in text
    )
    assert "kept of" in text and "s per solve" in text

    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    tried = memory.meta["build"]["tried"]
    assert info["exemplars"] == H and info["solutions"] == 1 and info["format_version"] == version
    assert info["state_dim"] == 3 and info["control_dim"] == 1 and info["ti_gains"] is True
    assert info["value_terms"] is True
    assert info["build"]["kept"] == 1 and info["build"]["tried"] == tried
    assert info["build"]["share_kept"] == pytest.approx(1 / tried)

    assert main([*argv, "--no-progress"]) == 0, "a finished build is returned as it is"


def test_build_on_dask(tmp_path: Path) -> None:
    """A build on a Dask scheduler equals the same build on one thread of this process."""
    import distributed

    out = tmp_path / "dask.mbq"
    spec = quick_spec(tmp_path)
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        # the scheduler's HTTP server on any free port: at its default 8787 it collides
        # with another cluster on the machine (a warning, an error here)
        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
    ) as cluster:
        argv = ["build", "--system", str(spec), "--solutions", "2", "-o", str(out)]
        assert main([*argv, "--dask", cluster.scheduler_address, "--no-progress"]) == 0
    with ThreadPoolExecutor(1) as serial:
        local = mbilqr.Memory.build(
            mbilqr.System.from_spec(spec), 2, executor=serial, progress=False
        )
    assert memory_family.strip_runtime(mbilqr.Memory.load(out)).to_bytes() == (
        memory_family.strip_runtime(local).to_bytes()
    )


def test_info_of_a_plain_memory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "plain.mbq"
    mbilqr.Memory.from_arrays([[0.0, 1.0]], [[0.0]], [[[0.0, 0.0]]]).save(path)
    assert main(["info", str(path)]) == 0
    assert "no build log" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--system", "nonesuch"], "the system must be one of"),
        (["--system", "pendulum", "--workers", "1", "--dask", "x:1"], "not both"),
    ],
)
def test_build_errors(
    extra: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["build", "--solutions", "1", "-o", str(tmp_path / "x.mbq"), *extra]
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert message in captured.err and captured.out == ""


@pytest.mark.parametrize(
    "argv",
    [
        ["build", "--system", "pendulum", "--solutions", "1", "-o", "x.mbq", "--workers", "0"],
        ["build", "--system", "pendulum", "--solutions", "0", "-o", "x.mbq"],
        ["evaluate", "x.mbq", "--tests", "-1"],
        ["demo", "--trials", "0"],
        ["demo", "--dt", "nan"],
        ["reproduce", "--sizes", "0"],
    ],
)
def test_bad_numbers_are_one_line_errors(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.strip().splitlines()) == 1
    assert captured.err.startswith(f"mbilqr {argv[0]}: error: argument")


PAPER_SEED = "2"
"""A build seed whose first attempt on the paper's pendulum (H = 200) is kept, so that a
one-solution build of it solves about once (from seeds 0 and 1 it takes several 0.5 s tries)."""


def test_build_from_a_spec_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The example spec file (the paper's pendulum, its model path relative to the file)
    builds from the command line."""
    spec = Path(__file__).resolve().parents[2] / "examples" / "pendulum_spec.toml"
    out = tmp_path / "spec.mbq"
    argv = ["build", "--system", str(spec), "--solutions", "1", "-o", str(out)]
    argv += ["--seed", PAPER_SEED]
    assert main([*argv, "--workers", "1", "--no-progress"]) == 0
    assert mbilqr.Memory.load(out).meta["build"]["kept"] == 1


def spec_named_pendulum(folder: Path, r: float) -> Path:
    """The example spec, copied to ``folder`` (its model path made absolute) with R = ``r``:
    a spec-built system that happens to be named like the built-in pendulum."""
    example = Path(__file__).resolve().parents[2] / "examples" / "pendulum_spec.toml"
    text = example.read_text().replace(
        'model = "../python/mbilqr/systems/assets/pendulum.xml"',
        f"model = {str(mbilqr.systems.ASSETS / 'pendulum.xml')!r}",
    )
    path = folder / f"pendulum-r{r}.toml"
    path.write_text(text.replace("R = [0.01]", f"R = [{r}]"))
    return path


def test_evaluate_a_spec_built_memory_on_its_spec(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = spec_named_pendulum(tmp_path, r=0.02)
    out = tmp_path / "spec.mbq"
    build = ["build", "--system", str(spec), "--solutions", "1", "-o", str(out), "--workers", "1"]
    assert main([*build, "--seed", PAPER_SEED, "--no-progress"]) == 0
    capsys.readouterr()
    evaluate = ["evaluate", str(out), "--tests", "4", "--steps", "20", "--json"]
    assert main(evaluate) == 0  # no --system: the memory names its spec
    summary = json.loads(capsys.readouterr().out)
    assert summary["n_tests"] == 4 and summary["steps"] == 20
    # The built-in pendulum has the same name but another R: refused, not scored.
    assert main([*evaluate, "--system", "pendulum"]) == 2
    captured = capsys.readouterr()
    assert "not built on the system 'pendulum'" in captured.err and "R" in captured.err
    assert main([*evaluate, "--system", str(spec)]) == 0


def test_evaluate_with_the_value_choice(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``evaluate --selection value -k 3`` scores the controller that Python makes with the
    same choice, on the system the memory records (the quick spec)."""
    out = tmp_path / "p.mbq"
    spec = quick_spec(tmp_path)
    build = ["build", "--system", str(spec), "--solutions", "2", "-o", str(out), "--workers", "1"]
    assert main([*build, "--no-progress"]) == 0
    capsys.readouterr()
    argv = ["evaluate", str(out), "--tests", "6", "--steps", "30", "--json", "-k", "3"]
    assert main([*argv, "--selection", "value"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert (summary["selection"], summary["k"]) == ("value", 3)
    memory = mbilqr.Memory.load(out)
    controller = memory.controller("C-TI", 3, selection="value")
    direct = mbilqr.evaluate(mbilqr.System.from_spec(spec), controller, n_tests=6, steps=30)
    assert summary["success_rate"] == direct.success_rate
    assert summary["held_rate"] == direct.held_rate


def test_errors_go_to_stderr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", str(tmp_path / "missing.mbq")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "mbilqr: error:" in captured.err
    (tmp_path / "junk.mbq").write_bytes(b"not a memory")
    assert main(["evaluate", str(tmp_path / "junk.mbq")]) == 2
    assert "mbilqr: error:" in capsys.readouterr().err
