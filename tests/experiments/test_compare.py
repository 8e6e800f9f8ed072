"""mbilqr compare at a tiny scale: its rows are the evaluations run directly, its files are
written, and its command fails with one line and status 2 on bad input."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

import mbilqr
from mbilqr.cli import main
from mbilqr.controllers import IlqrMpc, MemoryWarmMpc, MlpPolicy
from mbilqr.errors import InvalidArgumentError
from mbilqr.evaluation import Disturbance
from mbilqr.experiments.compare import ControllerSpec, compare, make_controller


@pytest.fixture(scope="module")
def memory(pendulum_memory: mbilqr.Memory) -> mbilqr.Memory:
    """Two pendulum solutions (the session's)."""
    return pendulum_memory


def test_rows_are_direct_evaluations(tmp_path: Path, memory: mbilqr.Memory) -> None:
    system = mbilqr.systems.pendulum()
    summary = compare(
        [(system, memory)],
        tmp_path,
        controllers=["lqr", "memory:variant=C-TI", "mpc:horizon=15", "warm-mpc:horizon=10"],
        tests=6,
        slow_tests=2,
        disturbances={"noise": [0.1], "mass": [1.3]},
        steps=40,
    )
    rows = summary["rows"]
    assert len(rows) == 4 * 3
    assert {r["tests"] for r in rows if "mpc" in r["controller"]} == {2}
    starts = system.sample_starts(6, 0)
    direct = mbilqr.evaluate(
        system,
        memory.controller("C-TI"),
        starts=starts,
        steps=40,
        disturbance=Disturbance(mass=1.3),
        latency_calls=0,
    )
    row = next(
        r for r in rows if r["controller"] == "memory:variant=C-TI" and r["condition"] == "mass"
    )
    assert row["success_rate"] == direct.success_rate
    assert row["median_cost"] == float(np.median(direct.cost))
    mpc = mbilqr.evaluate(
        system,
        IlqrMpc(system, 15),
        starts=starts[:2],
        steps=40,
        disturbance=Disturbance(actuator_noise=0.1),
        latency_calls=0,
    )
    row = next(r for r in rows if r["controller"] == "mpc:horizon=15" and r["condition"] == "noise")
    assert row["median_cost"] == float(np.median(mpc.cost))
    assert all(r["latency_median_us"] is None for r in rows if r["condition"] != "nominal")
    assert all(r["latency_median_us"] > 0 for r in rows if r["condition"] == "nominal")
    assert json.loads((tmp_path / "results.json").read_text())["rows"] == rows
    with (tmp_path / "results.csv").open() as f:
        assert len(list(csv.DictReader(f))) == len(rows)
    report = (tmp_path / "report.md").read_text()
    assert "### mass = 1.3" in report and "| mpc:horizon=15 | 2 |" in report
    for name in ("bars_pendulum.png", "robustness_pendulum.png"):
        assert (tmp_path / name).stat().st_size > 1000


def test_defaults_skip_what_does_not_apply(tmp_path: Path) -> None:
    summary = compare(
        [(mbilqr.systems.acrobot(), None)],
        tmp_path,
        controllers=None,
        tests=2,
        slow_tests=1,
        steps=3,
    )
    assert {r["controller"] for r in summary["rows"]} == {"lqr", "mpc"}
    assert {s["controller"] for s in summary["skipped"]} == {"energy", "warm-mpc", "memory"}


def test_an_mlp_row(tmp_path: Path, memory: mbilqr.Memory) -> None:
    summary = compare(
        [(mbilqr.systems.pendulum(), memory)],
        tmp_path,
        controllers=["mlp:max_iter=3"],
        tests=3,
        steps=4,
    )
    (row,) = summary["rows"]
    assert row["controller"] == "mlp:max_iter=3" and row["tests"] == 3
    assert row["offline_s"] > 0


def test_specs() -> None:
    spec = ControllerSpec.parse("mpc:horizon=40,iterations=2")
    assert spec.options == (("horizon", 40), ("iterations", 2))
    assert spec.label == "mpc:horizon=40,iterations=2"
    for bad in ("nope", "mpc:depth=3", "mpc:horizon=x", "lqr:gain=1"):
        with pytest.raises(InvalidArgumentError):
            ControllerSpec.parse(bad)


def test_the_value_terminal_and_the_ilqr_expert_specs(memory: mbilqr.Memory) -> None:
    system = mbilqr.systems.pendulum()
    with_values = memory.replace(
        values=np.zeros(len(memory)),
        value_gradients=np.zeros((len(memory), 3)),
        value_hessians=np.repeat(np.eye(3)[None], len(memory), axis=0),
    )
    spec = ControllerSpec.parse("warm-mpc:horizon=8,terminal=value")
    made = make_controller(spec, system, with_values)
    assert isinstance(made.controller, MemoryWarmMpc)
    assert (made.controller.terminal, made.controller.horizon) == ("value", 8)
    with pytest.raises(InvalidArgumentError, match="value terms"):
        make_controller(spec, system, memory)
    default = make_controller(ControllerSpec.parse("warm-mpc"), system, with_values).controller
    plain = make_controller(ControllerSpec.parse("warm-mpc"), system, memory).controller
    assert isinstance(default, MemoryWarmMpc) and isinstance(plain, MemoryWarmMpc)
    H = system.horizon
    assert (default.terminal, default.horizon) == ("value", H // 16)
    assert (plain.terminal, plain.horizon) == ("qf", H // 4)
    tiny = "mlp-dagger:max_iter=2,starts=1,every=400,iterations=1"
    made = make_controller(ControllerSpec.parse(tiny + ",expert=ilqr"), system, memory)
    assert isinstance(made.controller, MlpPolicy) and made.offline_s > 0
    with pytest.raises(InvalidArgumentError, match="expert"):
        make_controller(ControllerSpec.parse(tiny + ",expert=oracle"), system, memory)


def test_the_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = [
        "compare",
        "--system",
        "pendulum",
        "--controllers",
        "lqr",
        "--tests",
        "3",
        "--steps",
        "5",
        "--disturbance",
        "push=0.5",
        "-o",
        str(tmp_path),
    ]
    assert main(argv) == 0
    assert (tmp_path / "report.md").is_file()
    capsys.readouterr()
    for bad in (
        ["--controllers", "warm-mpc"],
        ["--disturbance", "wind"],
        ["--memory", "a.mbq", "--memory", "b.mbq"],
    ):
        assert main([*argv, *bad]) == 2
        err = capsys.readouterr().err
        assert err.startswith("mbilqr: error:") and err.count("\n") == 1
