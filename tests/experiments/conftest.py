"""Fixtures of the experiments' tests: a small arena memory grown once per test process."""

from __future__ import annotations

from pathlib import Path

import pytest

from mbilqr.experiments.realaigym.recipe import Recipe, grow_arena


@pytest.fixture(scope="session")
def arena_memory(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A pendubot arena memory of its anchors alone (two tries from rest, no rounds)."""
    path = tmp_path_factory.mktemp("arena") / "pendubot.mbq"
    recipe = Recipe(minutes=1e-3, anchor_tries=2, anchor_R=(0.01, 3.0), probes=2, validation=2)
    grow_arena("pendubot", path, recipe, progress=False)
    return path
