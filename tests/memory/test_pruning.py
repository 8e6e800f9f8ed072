"""Pruning a real (tiny) pendulum memory: the pruned memory is within the tolerance on its
validation starts (rescored here by a direct simulation), its provenance names every removed
exemplar and why (checked against the source memory), the goal tails are those inside the
verified basin, the result is deterministic for any executor, the file round-trips, and bad
arguments are clear errors. The memory is built on ``tests.quick.quick_pendulum`` written as a
spec file (its subject is the machinery; the file finds its system again)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pytest

import mbilqr
from mbilqr.controllers import GoalLqr
from mbilqr.errors import InvalidArgumentError, SystemMismatchError
from mbilqr.evaluation import verify_basin
from mbilqr.memory.pruning import (
    PruneSettings,
    confirmation_starts,
    coverage_scores,
    removed_exemplars,
    validation_starts,
)
from tests.quick import quick_spec

SMALL: dict[str, Any] = {
    "validation": 60,
    "confirmation": 0,
    "seed": 2,
    "basin_samples": 100,
    "tolerance": 0.05,
}
CONFIRMATION = "confirmation: "


Pruner = Callable[..., mbilqr.Memory]


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> mbilqr.System:
    """The quick pendulum, loaded from its spec file."""
    return mbilqr.System.from_spec(quick_spec(tmp_path_factory.mktemp("spec")))


@pytest.fixture(scope="module")
def source(system: mbilqr.System) -> mbilqr.Memory:
    """Eight quick pendulum solutions (320 exemplars)."""
    with ThreadPoolExecutor(1) as pool:
        return mbilqr.Memory.build(system, 8, seed=1, executor=pool, progress=False)


@pytest.fixture(scope="module")
def pruned(system: mbilqr.System, source: mbilqr.Memory) -> Pruner:
    """``pruned(method, tails=True)``: ``source`` pruned with ``method`` at a tolerance of 3 of
    the 60 validation starts, computed once per module."""

    @functools.cache
    def prune(method: str, tails: bool = True) -> mbilqr.Memory:
        return source.prune(system, method=method, basin_tails=tails, **SMALL)

    return prune


def rates(
    system: mbilqr.System,
    memory: mbilqr.MemoryStore,
    variant: str = "C-TI-FF",
    starts: npt.NDArray[np.float64] | None = None,
) -> tuple[int, int]:
    """Successes and held runs on the pruning's validation starts (or ``starts``), simulated
    here."""
    if starts is None:
        starts = validation_starts(system, PruneSettings(validation=60), 2)
    result = mbilqr.evaluate(system, memory.controller(variant), starts=starts, latency_calls=0)
    return int(result.success.sum()), int(result.held.sum())


def entry(memory: mbilqr.MemoryStore) -> dict[str, Any]:
    """The last pruning entry of ``memory``."""
    log: dict[str, Any] = memory.meta["pruning"][-1]
    return log


def index_of(memory: mbilqr.MemoryStore) -> dict[tuple[int, int], int]:
    """Exemplar index by ``(solution_id, step)``."""
    pairs = zip(memory.solution_ids.tolist(), memory.steps.tolist(), strict=True)
    return {pair: i for i, pair in enumerate(pairs)}


@pytest.mark.parametrize("method", ["redundancy", "trajectories"])
def test_the_pruned_memory_is_smaller_and_within_the_tolerance(
    system: mbilqr.System, source: mbilqr.Memory, pruned: Pruner, method: str
) -> None:
    memory = pruned(method)
    assert len(memory) < len(source) / 2
    (won, held), (won0, held0) = rates(system, memory), rates(system, source)
    slack = 0.05 * 60
    assert won >= won0 - slack and held >= held0 - slack
    log = entry(memory)
    assert log["validation"]["reference"] == {"success": won0, "held": held0, "tests": 60}
    taken = [c for c in log["candidates"] if c["taken"]]
    assert taken and all(c["within"] for c in taken)
    # after the goal tails, the method is judged against the better of both memories
    tails, best = log["candidates"][0], log["validation"]["method_reference"]
    assert tails["label"] == "goal tails" and tails["taken"]
    for key in ("success", "held"):
        assert best[key] == max(tails[key], log["validation"]["reference"][key])
        assert all(c[key] >= best[key] - slack for c in taken[1:])
    assert taken[-1]["exemplars"] == len(memory)
    assert (taken[-1]["success"], taken[-1]["held"]) == (won, held)


def test_the_provenance_names_every_removed_exemplar_and_why(
    source: mbilqr.Memory, pruned: Pruner
) -> None:
    for method in ("redundancy", "trajectories"):
        memory, base = pruned(method), source
        log = entry(memory)
        assert log["tails"]["taken"] and log["source"]["exemplars"] == len(base)
        kept = index_of(memory)
        why = removed_exemplars(log, base)
        trimmed = dict(log["tails"]["trimmed"])
        reasons = {"goal tail", "redundant" if method == "redundancy" else "solution dropped"}
        assert set(why.values()) == reasons
        for sid, step in zip(base.solution_ids.tolist(), base.steps.tolist(), strict=True):
            assert ((sid, step) in kept) != ((sid, step) in why), (sid, step)
            if why.get((sid, step)) == "goal tail":
                assert step >= trimmed[sid]
        assert len(kept) == len(base) + 1 - len(why)
        assert (log["tails"]["goal_solution_id"], 0) in kept


def test_redundant_exemplars_are_predicted_within_delta_by_their_nearest_kept_one(
    source: mbilqr.Memory, pruned: Pruner
) -> None:
    memory, base = pruned("redundancy", tails=False), source
    red = entry(memory)["redundancy"]
    why = removed_exemplars(entry(memory), base)
    assert red["delta"] is not None and why and set(why.values()) == {"redundant"}
    where = index_of(base)
    span = base.upper - base.lower
    worst = 0.0
    for sid, step in why:
        x = base.states[where[(sid, step)]]
        (j,), _ = memory.nearest(x, 1)
        own = np.clip(base.ti_controls[where[(sid, step)]], base.lower, base.upper)
        other = np.clip(
            memory.ti_controls[j] + memory.ti_gains[j] @ (x - memory.states[j]),
            memory.lower,
            memory.upper,
        )
        # at x_i itself (one of its probe points) the law the pruned controller applies is
        # within delta of the removed exemplar's own
        worst = max(worst, float(np.max(np.abs(other - own) / span)))
    assert worst <= red["delta"] + 1e-12 and worst <= red["error_max"] + 1e-12


def test_the_goal_tails_are_the_steps_inside_the_verified_basin(
    system: mbilqr.System, source: mbilqr.Memory, pruned: Pruner
) -> None:
    memory, base = pruned("none"), source
    log = entry(memory)["tails"]
    rho = verify_basin(system, samples=100, seed=2).rho
    assert log["rho"] == rho and log["taken"]
    lqr = GoalLqr(system)
    inside = lqr.value(base.states) <= rho
    for sid in np.unique(base.solution_ids):
        rows = base.solution_ids == sid
        steps = base.steps[rows]
        hits = steps[inside[rows]]
        first = dict(log["trimmed"]).get(int(sid))
        assert first == (int(hits.min()) if hits.size else None)
    assert log["removed"] == len(base) + 1 - len(memory)
    # the goal exemplar applies the goal LQR near the goal, for every variant
    near_goal = system.goal + 1e-3 * np.random.default_rng(0).standard_normal((5, 3))
    near_goal = near_goal[lqr.value(near_goal) <= rho]
    for variant in ("C-TD", "C-TI", "C-TI-FF"):
        np.testing.assert_allclose(
            memory.controller(variant).batch(near_goal), lqr.batch(near_goal), atol=1e-12
        )


def confirmed(
    system: mbilqr.System, source: mbilqr.Memory, tolerance: float
) -> tuple[mbilqr.Memory, dict[str, Any], list[dict[str, Any]]]:
    """``source`` pruned by whole trajectories and confirmed on 60 starts at ``tolerance``; its
    entry and its confirmation candidates."""
    settings = {**SMALL, "tolerance": tolerance, "confirmation": 60}
    memory = source.prune(system, method="trajectories", **settings)
    log = entry(memory)
    checked = [c for c in log["candidates"] if c["label"].startswith(CONFIRMATION)]
    return memory, log, checked


def confirmation_reference(
    system: mbilqr.System, source: mbilqr.Memory, pruned: Pruner
) -> tuple[npt.NDArray[np.float64], tuple[int, int]]:
    """The confirmation starts and the best of the unpruned memory's and the goal tails'
    successes and held runs there, simulated here."""
    starts = confirmation_starts(system, PruneSettings(confirmation=60), 2)
    unpruned = rates(system, source, starts=starts)
    tails = rates(system, pruned("none"), starts=starts)
    return starts, (max(unpruned[0], tails[0]), max(unpruned[1], tails[1]))


def test_a_pruning_its_confirmation_holds_keeps_every_step(
    system: mbilqr.System, source: mbilqr.Memory, pruned: Pruner
) -> None:
    memory, log, checked = confirmed(system, source, 0.1)
    starts, (won0, held0) = confirmation_reference(system, source, pruned)
    assert log["confirmation"]["undone"] == 0 and log["confirmation"]["tests"] == 60
    assert log["confirmation"]["reference"] == {"success": won0, "held": held0, "tests": 60}
    (last,) = checked
    assert last["taken"] and last["within"] and last["exemplars"] == len(memory) < len(source)
    won, held = rates(system, memory, starts=starts)
    assert (last["success"], last["held"]) == (won, held)
    assert won >= won0 - 6 and held >= held0 - 6
    assert all(c["taken"] for c in log["candidates"] if c["within"])


def test_the_confirmation_undoes_the_steps_its_starts_refuse(
    system: mbilqr.System, source: mbilqr.Memory, pruned: Pruner
) -> None:
    memory, log, checked = confirmed(system, source, 0.08)
    _, (won0, held0) = confirmation_reference(system, source, pruned)
    validated = [c for c in log["candidates"] if not c["label"].startswith(CONFIRMATION)]
    accepted = [c for c in validated if c["within"]]
    # here every accepted step, the goal tails first, falls short of the best by more than
    # 0.08 * 60 = 4.8 runs on the confirmation starts, so all are undone from the last
    assert log["confirmation"]["undone"] == len(accepted) == len(checked) >= 2
    assert [c["exemplars"] for c in checked] == [c["exemplars"] for c in reversed(accepted)]
    for c in checked:
        assert not c["within"] and not c["taken"]
        assert won0 - c["success"] > 4.8 or held0 - c["held"] > 4.8
    assert not any(c["taken"] for c in validated) and not log["tails"]["taken"]
    assert memory.replace(meta=source.meta).to_bytes() == source.to_bytes()
    assert removed_exemplars(log, source) == {}


def test_pruning_is_deterministic_on_any_executor(
    system: mbilqr.System, source: mbilqr.Memory, pruned: Pruner
) -> None:
    with ThreadPoolExecutor(2) as pool:
        again = source.prune(system, method="redundancy", executor=pool, **SMALL)
    assert again.to_bytes() == pruned("redundancy").to_bytes()


def test_the_pruned_file_round_trips(system: mbilqr.System, pruned: Pruner, tmp_path: Path) -> None:
    memory = pruned("trajectories")
    path = tmp_path / "pruned.mbq"
    memory.save(path)
    loaded = mbilqr.Memory.load(path)
    assert loaded.to_bytes() == memory.to_bytes()
    assert loaded.meta["pruning"] == memory.meta["pruning"]
    assert mbilqr.memory.system_of(loaded).settings() == system.settings()
    with pytest.raises(mbilqr.errors.MemoryFileExistsError):
        memory.save(path)


def test_whole_solutions_are_dropped_by_the_trajectory_method(
    source: mbilqr.Memory, pruned: Pruner
) -> None:
    memory, base = pruned("trajectories", tails=False), source
    dropped = [
        sid for batch in entry(memory)["trajectories"]["batches"] for sid in batch["solutions"]
    ]
    assert dropped
    for sid in np.unique(base.solution_ids):
        count = int((memory.solution_ids == sid).sum())
        assert count == (0 if sid in dropped else int((base.solution_ids == sid).sum()))


def test_each_dropped_batch_is_the_best_covered_of_the_memory_before_it(
    source: mbilqr.Memory, pruned: Pruner
) -> None:
    memory, current = pruned("trajectories", tails=False), source
    log = entry(memory)["trajectories"]
    batches = log["batches"]
    assert batches
    for b, batch in enumerate(batches):
        refused = {sid for sid, after in log["refused"] if after <= b}
        scores = coverage_scores(current, "C-TI-FF")  # checked by brute force elsewhere
        ranked = sorted((s, sid) for sid, s in scores.items() if s < np.inf and sid not in refused)
        lowest = [sid for _, sid in ranked[: len(batch["solutions"])]]
        assert batch["solutions"] == lowest
        assert batch["scores"] == pytest.approx([scores[sid] for sid in lowest])
        current = current.select(np.flatnonzero(~np.isin(current.solution_ids, lowest)))
    assert current.to_bytes() == memory.replace(meta=current.meta).to_bytes()


def ranked_units(
    memory: mbilqr.MemoryStore, labels: npt.NDArray[np.int64], kept: set[int]
) -> list[int]:
    """The units of ``memory`` (by ``labels``) not ``kept``, the best covered first."""
    scores = coverage_scores(memory, "C-TI-FF", units=labels)  # checked by brute force elsewhere
    return [u for s, u in sorted((s, u) for u, s in scores.items() if u not in kept) if s < np.inf]


def test_the_segment_method_drops_the_best_covered_pieces_and_keeps_the_refused(
    system: mbilqr.System, source: mbilqr.Memory
) -> None:
    settings = {**SMALL, "tolerance": 0.0, "basin_tails": False, "segment_steps": 10}
    memory = source.prune(system, method="segments", **settings)
    log = entry(memory)
    current = source
    for batch in log["trajectories"]["batches"]:
        labels = current.solution_ids.astype(np.int64)
        assert batch["solutions"] == ranked_units(current, labels, set())[: len(batch["solutions"])]
        current = current.select(np.flatnonzero(~np.isin(labels, batch["solutions"])))
    segments = log["segments"]
    assert segments["segment_steps"] == 10 and segments["batches"] and segments["refused"]
    refused: set[int] = set()
    for b, batch in enumerate(segments["batches"]):
        labels = current.solution_ids.astype(np.int64) * 1000 + current.steps.astype(np.int64) // 10
        refused |= {
            sid * 1000 + first // 10 for (sid, first, _), after in segments["refused"] if after <= b
        }
        best = ranked_units(current, labels, refused)[: len(batch["segments"])]
        assert batch["segments"] == [[u // 1000, u % 1000 * 10, u % 1000 * 10 + 10] for u in best]
        current = current.select(np.flatnonzero(~np.isin(labels, best)))
    assert current.to_bytes() == memory.replace(meta=current.meta).to_bytes()
    why = removed_exemplars(log, source)
    assert set(why.values()) == {"solution dropped", "segment dropped"}
    kept = index_of(memory)
    assert len(kept) == len(source) - len(why)
    for (sid, first, stop), _ in segments["refused"]:
        assert all(
            (sid, step) in kept for step in range(first, stop) if (sid, step) in index_of(source)
        )


@pytest.mark.parametrize("tolerance", [-0.01, 1.0, 1.5, float("nan"), True, "0.1"])
def test_a_tolerance_outside_0_1_is_a_clear_error(
    system: mbilqr.System, source: mbilqr.Memory, tolerance: Any
) -> None:
    with pytest.raises(InvalidArgumentError, match=r"tolerance must be in \[0, 1\)"):
        source.prune(system, tolerance=tolerance)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"method": "random"}, "method must be one of"),
        ({"variant": "B"}, "variant must be one of"),
        ({"validation": 0}, "validation must be"),
        ({"radius": 20, "candidates": 4}, "radius"),
        ({"deltas": (-0.1,)}, "deltas"),
        ({"unknown": 1}, "unexpected keyword"),
    ],
)
def test_bad_settings_are_clear_errors(
    system: mbilqr.System, source: mbilqr.Memory, change: dict[str, Any], message: str
) -> None:
    with pytest.raises(InvalidArgumentError, match=message):
        source.prune(system, **change)


def test_a_memory_of_another_system_is_refused(source: mbilqr.Memory) -> None:
    with pytest.raises(SystemMismatchError):
        source.prune(mbilqr.systems.cartpole())
