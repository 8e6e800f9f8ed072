"""The system of a memory: found from what the memory records, and refused when it differs
(another task, another compiled model, an edited ``<include>``d file)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

import mbilqr
from mbilqr.errors import BuildMismatchError, InvalidArgumentError, SystemMismatchError
from mbilqr.memory import check_system, system_of
from mbilqr.systems import ASSETS

PENDULUM = (ASSETS / "pendulum.xml").read_text()
BODY_START, BODY_END = PENDULUM.index("  <worldbody>"), PENDULUM.index("  <actuator>")


def split_pendulum(folder: Path, mass: str = "0.15") -> Path:
    """The built-in pendulum written as main.xml that includes body.xml (its worldbody), with
    the bob's mass replaced by ``mass``."""
    body = PENDULUM[BODY_START:BODY_END].replace('mass="0.15"', f'mass="{mass}"')
    (folder / "body.xml").write_text(f"<mujoco>\n{body}</mujoco>\n")
    main = PENDULUM[:BODY_START] + '  <include file="body.xml"/>\n' + PENDULUM[BODY_END:]
    (folder / "main.xml").write_text(main)
    return folder / "main.xml"


def split_system(folder: Path) -> mbilqr.System:
    """The built-in pendulum's task on the model of :func:`split_pendulum` at ``folder``."""
    state = mbilqr.systems.pendulum().__getstate__()
    state.update(model=folder / "main.xml", origin=None)
    return mbilqr.System(**state)


def build(system: mbilqr.System, n: int = 1) -> mbilqr.Memory:
    """A memory of ``n`` solutions, built on one thread."""
    with ThreadPoolExecutor(1) as pool:
        return mbilqr.Memory.build(system, n, seed=0, executor=pool, progress=False)


@pytest.fixture(scope="module")
def built() -> mbilqr.Memory:
    """A one-solution memory of the built-in pendulum."""
    return build(mbilqr.systems.pendulum())


def test_a_builtin_memory_finds_its_system(built: mbilqr.Memory) -> None:
    assert built.meta["origin"] == "builtin:pendulum"
    found = system_of(built)
    assert found.origin == "builtin:pendulum"
    assert found.settings() == built.meta["build"]["settings"]


def test_an_older_memory_falls_back_on_its_builtin_name(built: mbilqr.Memory) -> None:
    meta = built.meta
    del meta["origin"]
    assert system_of(built.replace(meta=meta)).name == "pendulum"


def test_another_task_is_refused(built: mbilqr.Memory) -> None:
    state = mbilqr.systems.pendulum().__getstate__()
    state["Q"] = np.diag([10.0, 100.0, 2.0])
    with pytest.raises(SystemMismatchError, match="Q"):
        system_of(built, mbilqr.System(**state))
    with pytest.raises(SystemMismatchError, match="features, goal"):
        system_of(built, "cartpole")


def test_the_same_model_split_into_included_files_is_accepted(
    tmp_path: Path, built: mbilqr.Memory
) -> None:
    split_pendulum(tmp_path)
    check_system(built, split_system(tmp_path))  # the same compiled model: no error


def test_an_edited_include_changes_the_settings_and_is_refused(tmp_path: Path) -> None:
    split_pendulum(tmp_path)
    memory = build(split_system(tmp_path))
    assert memory.meta["origin"] == f"mjcf:{tmp_path / 'main.xml'}"
    split_pendulum(tmp_path, mass="0.2")  # only the included file changes
    heavier = split_system(tmp_path)
    assert heavier.settings()["model_sha256"] != memory.meta["build"]["settings"]["model_sha256"]
    with pytest.raises(SystemMismatchError, match="model_sha256"):
        check_system(memory, heavier)
    with pytest.raises(BuildMismatchError, match="model_sha256"):
        memory.extend(heavier, 1, progress=False)
    with pytest.raises(InvalidArgumentError, match="bare MJCF"):
        system_of(memory)  # a model without a spec cannot be found again by its path


def test_a_memory_without_a_build_log(built: mbilqr.Memory) -> None:
    plain = mbilqr.Memory.from_arrays(built.states, built.controls, built.gains)
    with pytest.raises(InvalidArgumentError, match="does not record"):
        system_of(plain)
    assert system_of(plain, "pendulum").name == "pendulum"  # checked on its dimensions
    with pytest.raises(SystemMismatchError, match="n = 3"):
        system_of(plain, "cartpole")
