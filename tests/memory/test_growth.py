"""Growth: the stopping rule, solutions only from failures, determinism across executors,
resume after a kill, the acceptance rule, added solutions, and clear errors.

The growths run on ``tests.quick.quick_growth_pendulum`` (the built-in pendulum on a short task):
their subject is the machinery, not the paper task's numbers. Each test asserts that the growth
exercised the branch it checks."""

from __future__ import annotations

import functools
import math
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg

import mbilqr
from mbilqr.errors import InvalidArgumentError, SystemMismatchError
from mbilqr.memory import WorkerPool, strip_runtime
from mbilqr.memory.growth import GrowthSettings, p_weights, probes_needed, q_weights
from tests.quick import quick_growth_pendulum

TINY: dict[str, Any] = {
    "target": 0.9,  # 29 probes a round
    "variant": "C-TI",  # C-TI of one solution fails on about 60 % of the starts: growth has work
    "max_solutions": 6,
    "initial": 1,
    "failures_per_round": 1,
    "max_rounds": 4,  # from seed 3: a round rejected, two that keep nothing, one accepted
    "seed": 3,
    "progress": False,
}


def system() -> mbilqr.System:
    """The quick growth pendulum (``tests.quick``)."""
    return quick_growth_pendulum()


@functools.cache
def reference() -> mbilqr.Memory:
    """A tiny growth on one thread."""
    with ThreadPoolExecutor(1) as pool:
        return mbilqr.Memory.grow(system(), executor=pool, **TINY)


def same(a: mbilqr.Memory, b: mbilqr.Memory) -> bool:
    """Bit-for-bit equal up to the wall-clock logs."""
    return strip_runtime(a).to_bytes() == strip_runtime(b).to_bytes()


@pytest.mark.parametrize(("target", "confidence"), [(0.99, 0.95), (0.995, 0.95), (0.9, 0.99)])
def test_probes_needed_is_the_smallest_n_with_target_to_the_n_below_the_risk(
    target: float, confidence: float
) -> None:
    n = next(k for k in range(1, 100_000) if target**k <= 1 - confidence)
    assert probes_needed(target, confidence) == n
    if confidence == 0.95:
        assert abs(n - 3 / (1 - target)) / n < 0.01  # the rule of three


def test_solutions_are_added_only_from_failed_probes() -> None:
    """Each added solution's log entry is checked against the probes redrawn from the
    round's seed: one planned from a start began exactly at a probe's simulated state, and
    the solution count is the initial one plus those added."""
    memory = reference()
    log = memory.meta["growth"]
    pendulum = system()
    assert log["rounds"], "no round ran"
    start_solutions = 1
    added = from_probes = 0
    for entry in log["rounds"]:
        r = entry["round"]
        n_probes = probes_needed(TINY["target"], 0.95)
        probes = pendulum.sample_starts(n_probes, np.random.default_rng([3, 1, r]))
        # a probe's run begins at its simulated state: the features of its (qpos, qvel)
        simulated = pendulum.to_features(*pendulum.from_features(probes))
        assert entry["probes"] == len(probes)
        if entry["failures"] == 0:
            assert entry.get("added", 0) == 0
        for origin in entry.get("solutions", []):
            sid = origin["id"]
            x0 = memory.states[(memory.solution_ids == sid) & (memory.steps == 0)][0]
            if origin["kind"].endswith("start"):
                # the solve began at a probe, one that failed
                assert np.min(np.linalg.norm(simulated - x0, axis=1)) == 0.0
                from_probes += 1
        added += entry.get("added", 0)
    assert added > 0, "the tiny growth added nothing, so this test checks nothing"
    assert from_probes > 0, "no added solution began at a probe"
    assert np.unique(memory.solution_ids).size == start_solutions + added


def test_growth_is_the_same_on_any_executor() -> None:
    """A growth on a two-process pool equals the one-thread reference bit for bit."""
    with WorkerPool(2) as pool:
        assert same(mbilqr.Memory.grow(system(), executor=pool, **TINY), reference())


def test_accepted_rounds_never_lower_success_on_their_probes() -> None:
    """Judged on its own probes (``validation=0``), an accepted round's logged success after
    is at least the one before, a rejected round's below it."""
    with ThreadPoolExecutor(1) as pool:
        memory = mbilqr.Memory.grow(
            system(), executor=pool, validation=0, accept_each=False, **TINY
        )
    rounds = memory.meta["growth"]["rounds"]
    accepted = [entry for entry in rounds if entry.get("accepted")]
    assert accepted, "no round was accepted"
    for entry in accepted:
        assert entry["success_after"] >= entry["success_before"]
    rejected = [e for e in rounds if e.get("success_after") is not None and not e["accepted"]]
    assert rejected, "no round was rejected"
    for entry in rejected:
        assert entry["success_after"] < entry["success_before"]


def test_with_validation_starts_accepted_rounds_never_lower_their_pass_share() -> None:
    """With 40 validation starts, the logged shares before and after each judged round equal
    the held shares of the memories of its solutions, rescored here by direct evaluation."""
    with ThreadPoolExecutor(1) as pool:
        memory = mbilqr.Memory.grow(
            system(), executor=pool, validation=40, accept_each=False, **TINY
        )
    pendulum = system()
    starts = pendulum.sample_starts(40, np.random.default_rng([3, 4, 0]))

    def held_share(ids: set[int]) -> float:
        """The held share on the validation starts of the memory of solutions ``ids``."""
        part = memory.select(np.flatnonzero(np.isin(memory.solution_ids, sorted(ids))))
        return mbilqr.evaluate(pendulum, part.controller("C-TI"), starts=starts).held_rate

    ids = {int(i) for i in np.unique(memory.solution_ids)}
    for entry in memory.meta["growth"]["rounds"]:
        ids -= {origin["id"] for origin in entry.get("solutions", [])}
    checked = rejected = 0
    for entry in memory.meta["growth"]["rounds"]:
        if "validation_before" not in entry:
            continue
        assert entry["validation_before"] == held_share(ids)
        if entry["accepted"]:
            ids |= {origin["id"] for origin in entry["solutions"]}
            assert entry["success_after"] == held_share(ids) >= entry["validation_before"]
            checked += 1
        else:
            assert entry["success_after"] < entry["validation_before"]
            rejected += 1
    assert checked, "no round was accepted on the validation starts"
    assert rejected, "no round was rejected on the validation starts"


def test_each_solution_is_accepted_only_when_it_does_not_lower_the_pass_share() -> None:
    """The per-solution rule replayed on the logged shares gives the logged additions, and
    each accepted share equals a direct evaluation of the memory up to that solution."""
    with ThreadPoolExecutor(1) as pool:
        memory = mbilqr.Memory.grow(system(), executor=pool, validation=40, **TINY)
    pendulum = system()
    starts = pendulum.sample_starts(40, np.random.default_rng([3, 4, 0]))
    rounds = memory.meta["growth"]["rounds"]
    ids = {int(i) for i in np.unique(memory.solution_ids)}
    for entry in rounds:
        ids -= {origin["id"] for origin in entry.get("solutions", [])}
    checked = rejected = 0
    for entry in (e for e in rounds if "judged_each" in e):
        current, accepted = entry["validation_before"], []
        for share in entry["judged_each"]:  # the rule, replayed on the logged shares
            if share >= current:
                current = share
                accepted.append(share)
        rejected += len(entry["judged_each"]) - len(accepted)
        assert entry["added"] == len(accepted) and entry["success_after"] == current
        for origin, share in zip(entry["solutions"], accepted, strict=True):
            ids.add(origin["id"])
            part = memory.select(np.flatnonzero(np.isin(memory.solution_ids, sorted(ids))))
            assert (
                mbilqr.evaluate(pendulum, part.controller("C-TI"), starts=starts).held_rate == share
            )
            checked += 1
    assert checked, "no solution was accepted, so this test checks nothing"
    assert rejected, "no solution was rejected"


def test_without_the_rule_every_kept_solution_stays() -> None:
    """With ``accept=False`` every kept solve is added (up to the budget), none judged."""
    with ThreadPoolExecutor(1) as pool:
        memory = mbilqr.Memory.grow(system(), executor=pool, accept=False, **TINY)
    kept_any = 0
    for entry in memory.meta["growth"]["rounds"]:
        kept = sum(entry.get("kept", {}).values())
        assert entry.get("added", 0) == min(kept, entry["solutions_total"])
        assert entry.get("success_after") is None
        kept_any += kept
    assert kept_any, "no planned solve was kept"


def test_a_finished_growth_at_its_path_is_returned(tmp_path: Path) -> None:
    """A growth saved at its path equals the reference and its file; a rerun returns it,
    and another seed at that path is refused."""
    path = tmp_path / "g.mbq"
    with ThreadPoolExecutor(1) as pool:
        first = mbilqr.Memory.grow(system(), executor=pool, path=path, **TINY)
    assert same(first, reference()) and same(mbilqr.Memory.load(path), first)
    with ThreadPoolExecutor(1) as pool:
        again = mbilqr.Memory.grow(system(), executor=pool, path=path, **TINY)
    assert same(again, first)
    with pytest.raises(mbilqr.errors.BuildMismatchError, match="not this growth"):
        mbilqr.Memory.grow(system(), path=path, **{**TINY, "seed": 4})


GROWING = """
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import mbilqr
from tests.quick import quick_growth_pendulum

PATH = Path(sys.argv[1])


class Stalling(ThreadPoolExecutor):
    \"\"\"Takes no more solves once a round is saved, so that the kill lands mid-growth.\"\"\"

    def submit(self, fn, /, *args, **kwargs):
        while PATH.exists():
            time.sleep(1)
        return super().submit(fn, *args, **kwargs)


with Stalling(1) as pool:
    mbilqr.Memory.grow(quick_growth_pendulum(), executor=pool, path=PATH, **TINY)
"""
ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_resume_after_a_killed_growth(tmp_path: Path) -> None:
    """A growth killed (in its own process) after its first saved round, resumed here, equals
    the growth run whole on one thread."""
    path = tmp_path / "g.mbq"
    script = f"TINY = {TINY!r}\n{GROWING}"
    proc = subprocess.Popen([sys.executable, "-c", script, str(path)], cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if path.exists() and mbilqr.Memory.load(path).meta["growth"]["rounds"]:
                break
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait()
    saved = mbilqr.Memory.load(path)
    assert saved.meta["growth"]["rounds"], "no round was saved before the kill"
    assert not saved.meta["growth"]["finished"], "the growth finished before the kill"
    with ThreadPoolExecutor(1) as pool:
        resumed = mbilqr.Memory.grow(system(), executor=pool, path=path, **TINY)
    assert same(resumed, reference())


def test_add_solutions_appends_exemplars_with_new_ids() -> None:
    """``add_solutions`` appends every step of each solution, field by field equal to the
    solution, under the next ids; a solution of another system is refused."""
    pendulum = system()
    memory = reference()
    rng = np.random.default_rng(0)
    solutions = [pendulum.solve(pendulum.sample_starts(1, rng)[0], seed=rng) for _ in range(2)]
    grown = memory.add_solutions(pendulum, solutions)
    H = pendulum.horizon
    assert len(grown) == len(memory) + 2 * H
    new_ids = np.unique(grown.solution_ids[len(memory) :])
    assert list(new_ids) == [memory.solution_ids.max() + 1, memory.solution_ids.max() + 2]
    np.testing.assert_array_equal(grown.states[len(memory) : len(memory) + H], solutions[0].X[:H])
    np.testing.assert_array_equal(grown.ti_controls[-H:], solutions[1].U + solutions[1].k_ti)
    np.testing.assert_array_equal(grown.steps[-H:], np.arange(H))
    np.testing.assert_array_equal(grown.values[-H:], solutions[1].V_ti)
    np.testing.assert_array_equal(grown.value_hessians[-H:], solutions[1].Vxx_ti)
    assert grown.meta["added"] == 2
    with pytest.raises(SystemMismatchError):
        memory.add_solutions(mbilqr.systems.cartpole(), solutions)


def test_a_value_growth_probes_with_the_value_choice() -> None:
    """A value growth's probe controller is the memory's value-choice controller (same
    controls on 50 starts), and the grown memory keeps its value terms."""
    settings = GrowthSettings(variant="C-TI", k=3, selection="value")
    memory = reference()
    controller = settings.controller(memory)
    assert (controller.variant, controller.k, controller.selection) == ("C-TI", 3, "value")
    X = system().sample_starts(50, np.random.default_rng(1))
    np.testing.assert_array_equal(
        controller.batch(X), memory.controller("C-TI", 3, selection="value").batch(X)
    )
    with ThreadPoolExecutor(1) as pool:
        grown = mbilqr.Memory.grow(
            system(), executor=pool, **{**TINY, "k": 3, "selection": "value"}
        )
    assert grown.meta["growth"]["settings"]["selection"] == "value"
    assert grown.values is not None and len(grown.values) == len(grown)


def test_q_and_p_weights_scale_the_metric() -> None:
    cartpole = mbilqr.systems.cartpole()
    np.testing.assert_array_equal(q_weights(cartpole), [0.1, 0.1, 1.0, 0.01, 0.01])
    A, B = cartpole.linearize(np.array([cartpole.goal] * 2), np.zeros((1, 1)))
    P = scipy.linalg.solve_discrete_are(A[0], B[0], cartpole.Q, cartpole.R)
    np.testing.assert_allclose(p_weights(cartpole), np.diag(P) / np.diag(P).max(), rtol=1e-7)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"target": 1.0}, "target must be in"),
        ({"target": 0.0}, "target must be in"),
        ({"confidence": 1.5}, "confidence must be in"),
        ({"max_solutions": 0}, "max_solutions must be"),
        ({"validation": -1}, "validation must be"),
        ({"variant": "B"}, "variant must be one of"),
        ({"selection": "best"}, "selection must be one of"),
        ({"k": 0}, "k must be"),
        ({"weights": "euclid"}, "weights must be"),
        ({"nonsense": 1}, "nonsense"),
    ],
)
def test_bad_arguments(change: dict[str, Any], message: str) -> None:
    with pytest.raises(InvalidArgumentError, match=message):
        mbilqr.Memory.grow(system(), **{**TINY, **change})


def test_a_start_memory_of_another_system_is_refused() -> None:
    with pytest.raises(SystemMismatchError):
        mbilqr.Memory.grow(mbilqr.systems.cartpole(), start=reference(), **TINY)


def test_probes_and_budget_arithmetic() -> None:
    assert probes_needed(0.995, 0.95) == math.ceil(math.log(0.05) / math.log(0.995))


def test_the_default_validation_set_is_at_least_a_round_of_probes() -> None:
    for target in (0.9, 0.95, 0.99, 0.995):
        n = probes_needed(target, 0.95)
        assert GrowthSettings(target=target).validation_starts == max(300, n)
    assert GrowthSettings(validation=0).validation_starts == 0
