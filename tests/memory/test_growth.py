"""Growth: the stopping rule, solutions only from failures, determinism across executors,
resume after a kill, the acceptance rule, added solutions, and clear errors."""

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

TINY: dict[str, Any] = {
    "target": 0.98,
    "variant": "C-TI",  # C-TI fails often from one solution (about 26 %), so growth has work
    "max_solutions": 4,
    "initial": 1,
    "failures_per_round": 2,
    "max_rounds": 4,
    "seed": 3,
    "progress": False,
}


def system() -> mbilqr.System:
    """The paper's pendulum."""
    return mbilqr.systems.pendulum()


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
    memory = reference()
    log = memory.meta["growth"]
    pendulum = system()
    assert log["rounds"], "no round ran"
    start_solutions = 1
    added = 0
    for entry in log["rounds"]:
        r = entry["round"]
        probes = pendulum.sample_starts(probes_needed(0.98, 0.95), np.random.default_rng([3, 1, r]))
        assert entry["probes"] == len(probes)
        if entry["failures"] == 0:
            assert entry.get("added", 0) == 0
        for origin in entry.get("solutions", []):
            sid = origin["id"]
            x0 = memory.states[(memory.solution_ids == sid) & (memory.steps == 0)][0]
            if origin["kind"].endswith("start"):
                # the solve began at a probe, one that failed
                assert np.min(np.linalg.norm(probes - x0, axis=1)) == 0.0
        added += entry.get("added", 0)
    assert added > 0, "the tiny growth added nothing, so this test checks nothing"
    assert np.unique(memory.solution_ids).size == start_solutions + added


def test_growth_is_the_same_on_any_executor() -> None:
    with WorkerPool(2) as pool:
        assert same(mbilqr.Memory.grow(system(), executor=pool, **TINY), reference())


def test_accepted_rounds_never_lower_success_on_their_probes() -> None:
    with ThreadPoolExecutor(1) as pool:
        memory = mbilqr.Memory.grow(
            system(), executor=pool, validation=0, accept_each=False, **TINY
        )
    rounds = memory.meta["growth"]["rounds"]
    accepted = [entry for entry in rounds if entry.get("accepted")]
    assert accepted, "no round was accepted"
    for entry in accepted:
        assert entry["success_after"] >= entry["success_before"]
    for entry in rounds:
        if entry.get("success_after") is not None and not entry["accepted"]:
            assert entry["success_after"] < entry["success_before"]


def test_with_validation_starts_accepted_rounds_never_lower_their_pass_share() -> None:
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
    checked = 0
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
    assert checked, "no round was accepted on the validation starts"


def test_each_solution_is_accepted_only_when_it_does_not_lower_the_pass_share() -> None:
    with ThreadPoolExecutor(1) as pool:
        memory = mbilqr.Memory.grow(system(), executor=pool, validation=40, **TINY)
    pendulum = system()
    starts = pendulum.sample_starts(40, np.random.default_rng([3, 4, 0]))
    rounds = memory.meta["growth"]["rounds"]
    ids = {int(i) for i in np.unique(memory.solution_ids)}
    for entry in rounds:
        ids -= {origin["id"] for origin in entry.get("solutions", [])}
    checked = 0
    for entry in (e for e in rounds if "judged_each" in e):
        current, accepted = entry["validation_before"], []
        for share in entry["judged_each"]:  # the rule, replayed on the logged shares
            if share >= current:
                current = share
                accepted.append(share)
        assert entry["added"] == len(accepted) and entry["success_after"] == current
        for origin, share in zip(entry["solutions"], accepted, strict=True):
            ids.add(origin["id"])
            part = memory.select(np.flatnonzero(np.isin(memory.solution_ids, sorted(ids))))
            assert (
                mbilqr.evaluate(pendulum, part.controller("C-TI"), starts=starts).held_rate == share
            )
            checked += 1
    assert checked, "no solution was accepted, so this test checks nothing"


def test_without_the_rule_every_kept_solution_stays() -> None:
    with ThreadPoolExecutor(1) as pool:
        memory = mbilqr.Memory.grow(system(), executor=pool, accept=False, **TINY)
    for entry in memory.meta["growth"]["rounds"]:
        kept = sum(entry.get("kept", {}).values())
        assert entry.get("added", 0) == min(kept, entry["solutions_total"])
        assert entry.get("success_after") is None


def test_a_finished_growth_at_its_path_is_returned(tmp_path: Path) -> None:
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
import mbilqr
mbilqr.Memory.grow(mbilqr.systems.pendulum(), target=0.98, variant="C-TI", max_solutions=4,
                   initial=1, failures_per_round=2, max_rounds=4, seed=3, progress=False,
                   path=sys.argv[1])
"""


@pytest.mark.slow
def test_resume_after_a_killed_growth(tmp_path: Path) -> None:
    path = tmp_path / "g.mbq"
    proc = subprocess.Popen([sys.executable, "-c", GROWING, str(path)])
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
    with ThreadPoolExecutor(1) as pool:
        resumed = mbilqr.Memory.grow(system(), executor=pool, path=path, **TINY)
    assert same(resumed, reference())


def test_add_solutions_appends_exemplars_with_new_ids() -> None:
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
    settings = GrowthSettings(variant="C-TI", k=3, selection="value")
    memory = reference()
    controller = settings.controller(memory)
    assert (controller.variant, controller.k, controller.selection) == ("C-TI", 3, "value")
    X = system().sample_starts(50, np.random.default_rng(1))
    np.testing.assert_array_equal(
        controller.batch(X), memory.controller("C-TI", 3, selection="value").batch(X)
    )
    grown = mbilqr.Memory.grow(system(), **{**TINY, "k": 3, "selection": "value"})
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
