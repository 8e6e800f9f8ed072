"""The RealAIGym arena: its simulation against a plain per-step loop of the plant, the
protocols' metrics against loops written out here and against the published leaderboard rows,
the global protocol's schedule against NumPy's global stream, and the score command."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mbilqr.cli import main
from mbilqr.controllers import DoublePendulumController
from mbilqr.controllers.lqr import GoalLqr
from mbilqr.errors import InvalidArgumentError, NonFiniteError, ShapeError
from mbilqr.experiments.realaigym import protocols as P
from mbilqr.experiments.realaigym.recipe import (
    LAW,
    PREDICT,
    PROBE_CHANGES,
    PROBE_FILTER_ABOVE,
    Recipe,
    _probe_law,
    grow_arena,
    robot_law,
    warm_controls,
)
from mbilqr.experiments.realaigym.report import PUBLISHED_PERFORMANCE_TVLQR, check_output
from mbilqr.experiments.realaigym.simulation import Conditions, simulate, time_grid
from mbilqr.experiments.realaigym.validation import passes
from mbilqr.memory import Memory, local_pool
from mbilqr.systems import realaigym as rg


def test_the_anchor_is_the_best_kept_solve_by_the_performance_protocol(tmp_path: Path) -> None:
    """One anchor, no rounds: the saved memory, loaded as the score command loads it, scores
    on the v2 performance protocol exactly what its log says of the best kept solve."""
    path = tmp_path / "one.mbq"
    recipe = Recipe(
        minutes=1e-3, anchor_tries=2, anchor_R=(0.01, 3.0), anchors=1, probes=2, validation=2
    )
    memory = grow_arena("pendubot", path, recipe, progress=False)
    log = memory.meta["realaigym_anchors"]
    assert len(log) >= 2 and {entry["R"] for entry in log} <= {0.01, 3.0}
    scores = [entry["score"] for entry in log]
    assert scores == sorted(scores, reverse=True)
    assert np.unique(memory.solution_ids).size == 1
    metrics, _ = P.performance("pendubot", DoublePendulumController.load(path))
    assert metrics == pytest.approx({k: v for k, v in log[0].items() if k != "R"}, rel=1e-12)


class Recorder:
    """A policy that applies ``gain * sin(t) + x @ w`` on both joints and records what it saw."""

    def __init__(self, w: np.ndarray | None = None) -> None:
        self.w = np.zeros((4, 2)) if w is None else w
        self.seen: list[np.ndarray] = []

    def start(self, runs: int) -> None:
        self.seen = []

    def act(self, X: np.ndarray, t: float) -> np.ndarray:
        self.seen.append(X.copy())
        return np.tile([2.0 * math.sin(3 * t), 3.0 * math.cos(2 * t)], (len(X), 1)) + X @ self.w


def _loop(robot: str, policy: Recorder, steps: int, conditions: Conditions) -> np.ndarray:
    """The benchmark's step order (measure, command, respond, noise, clip, push, RK4) one run,
    one step at a time, with the noise the simulation draws from the run's streams."""
    plant = rg.Plant(robot, conditions.parameters)
    driven = 1 if robot == "acrobot" else 0
    limit = np.zeros(2)
    limit[driven] = 6.0
    nv = conditions.velocity_noise * np.random.default_rng([conditions.seed, 0]).standard_normal(
        (steps, 2)
    )
    nu = conditions.torque_noise * np.random.default_rng([conditions.seed, 1]).standard_normal(
        steps
    )
    delay = int(conditions.delay / rg.BENCHMARK_DT)
    xs = [np.zeros(4)]
    applied = np.zeros(2)
    t = 0.0
    for n in range(steps):
        y = xs[max(n - delay, 0)].copy()
        if conditions.velocity_noise:
            y[2:] += nv[n]
        u = policy.act(y[None], t)[0]
        applied = applied + conditions.response * (u - applied)
        if conditions.torque_noise:
            applied[driven] += nu[n]
        applied = np.clip(applied, -limit, limit)
        if conditions.perturbation is not None:
            applied = applied + conditions.perturbation[int(t / rg.BENCHMARK_DT)]
        xs.append(plant.step(xs[-1][None], applied[None])[0])
        t += rg.BENCHMARK_DT
    return np.array(xs)


@pytest.mark.parametrize("robot", rg.ROBOTS)
def test_lockstep_runs_are_the_per_step_loop(robot: str) -> None:
    w = np.array([[0.5, -0.2], [0.1, 0.3], [-0.4, 0.2], [0.2, -0.1]])
    profile = P.perturbation_profile(np.random.default_rng(3), duration=0.4)
    conditions = [
        Conditions(),
        Conditions(velocity_noise=0.3, seed=5),
        Conditions(torque_noise=0.7, seed=6),
        Conditions(response=0.4),
        Conditions(delay=0.01),
        Conditions(perturbation=profile),
        Conditions(parameters=rg.NOMINAL.scaled("m2", 1.2)),
    ]
    runs = simulate(robot, Recorder(w), conditions, duration=0.4)
    assert runs.X.shape == (7, 201, 4) and runs.U.shape == (7, 200, 2)
    for i, c in enumerate(conditions):
        np.testing.assert_allclose(runs.X[i], _loop(robot, Recorder(w), 200, c), atol=1e-12)
    passive = 0 if robot == "acrobot" else 1
    assert np.all(runs.U[:4, :, passive] == 0.0)
    assert np.abs(runs.U[:5]).max() <= 6.0


def test_the_delay_shows_the_state_of_d_steps_ago() -> None:
    policy = Recorder(np.array([[1.0, 0.5], [0, 0], [0, 0], [0.2, 0.1]]))
    runs = simulate("pendubot", policy, [Conditions(delay=0.02)], duration=0.2)
    seen = np.array(policy.seen)[:, 0]
    assert int(0.02 / rg.BENCHMARK_DT) == 10
    np.testing.assert_array_equal(seen[:10], np.zeros((10, 4)))
    np.testing.assert_array_equal(seen[10:], runs.X[0, : len(seen) - 10])


def test_the_clock_is_accumulated_like_the_benchmarks() -> None:
    T = time_grid(10.0)
    assert len(T) == 5001 and T[-1] > 10.0
    t, n = 0.0, 0
    while t < 60.0:
        t += 0.002
        n += 1
    assert len(time_grid(60.0)) == n + 1 == 30001


def test_a_non_finite_policy_is_refused() -> None:
    class Bad(Recorder):
        def act(self, X: np.ndarray, t: float) -> np.ndarray:
            return np.full((len(X), 2), np.nan)

    with pytest.raises(NonFiniteError):
        simulate("acrobot", Bad(), [Conditions()], duration=0.01)
    with pytest.raises(InvalidArgumentError):
        Conditions(response=0.0)


def _metrics_by_loop(T: np.ndarray, X: np.ndarray, U: np.ndarray) -> dict[str, float]:
    """The performance metrics written as loops over the rows."""
    height = [-0.2 * math.cos(x[0]) - 0.3 * math.cos(x[0] + x[1]) for x in X]
    index = len(T) - 1
    i = len(T) - 2
    while i >= 1 and height[i] > 0.45:
        index = i
        i -= 1
    energy = torque = velocity = 0.0
    for k in range(len(T) - 1):
        dt = T[k + 1] - T[k]
        energy += abs((X[k + 1, 0] - X[k, 0]) * U[k, 0]) + abs((X[k + 1, 1] - X[k, 1]) * U[k, 1])
        torque += dt * (U[k, 0] ** 2 + U[k, 1] ** 2)
        velocity += dt * (X[k, 2] ** 2 + X[k, 3] ** 2)
    return {"swingup_time": T[index], "energy": energy, "torque_cost": torque, "vc": velocity}


def test_the_performance_metrics_are_the_loops() -> None:
    rng = np.random.default_rng(11)
    T = time_grid(10.0)[:-1]
    q1 = np.where(T < 3.0, 0.0, math.pi) + 0.05 * rng.standard_normal(len(T))
    q1[4000] = 0.0  # one dip: the swing-up counts from after it
    X = np.column_stack((q1, 0.05 * rng.standard_normal(len(T)), rng.standard_normal((len(T), 2))))
    U = np.column_stack((np.zeros(len(T)), rng.uniform(-6, 6, len(T))))
    m = P.perf_metrics(T, X, U)
    loop = _metrics_by_loop(T, X, U)
    assert m["success"] == 1.0 and m["swingup_time"] == pytest.approx(T[4001])
    assert m["swingup_time"] == loop["swingup_time"]
    assert m["energy"] == pytest.approx(loop["energy"], rel=1e-12)
    assert m["torque_cost"] == pytest.approx(loop["torque_cost"], rel=1e-12)
    assert m["velocity_cost"] == pytest.approx(loop["vc"], rel=1e-12)
    smooth = float(np.std(np.diff(U[:, 1])))
    assert m["smoothness"] == pytest.approx(smooth, rel=1e-12)
    X[-2, 0] = 0.0  # down in the last examined row: a failure, score 0
    assert P.perf_metrics(T, X, U)["score"] == 0.0


@pytest.mark.parametrize(("robot", "published"), [("acrobot", 0.504), ("pendubot", 0.526)])
def test_the_score_formula_gives_tvlqrs_published_score(robot: str, published: float) -> None:
    metrics = PUBLISHED_PERFORMANCE_TVLQR[robot]
    penalty = sum(math.tanh(math.pi * metrics[k] / n) for k, n in P.NORMALIZATION.items())
    # the leaderboard's inputs are rounded to 2-3 digits, the score computed from the exact ones
    assert 1 - penalty / 5 == pytest.approx(published, abs=0.004)


def test_robustness_success_wraps_the_angles() -> None:
    final = np.array(
        [
            [math.pi + 0.3, 0.3, 0.9, -0.9],
            [-math.pi + 0.3, 2 * math.pi - 0.3, 0.0, 0.0],
            [3 * math.pi, 0.0, 0.0, 0.0],
            [math.pi + 0.36, 0.0, 0.0, 0.0],
            [math.pi, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 0.0],
        ]
    )
    assert P.robustness_success(final).tolist() == [True, True, True, False, False, False]


def test_the_robustness_runs_are_the_protocols_grids() -> None:
    cases = P.robustness_conditions(0)
    tests = [c.test for c in cases]
    assert len(cases) == 210 + 210 + 210 + 21 + 21 + 50
    assert sum(t.startswith("model:") for t in tests) == 210
    assert tests.count("velocity_noise") == tests.count("torque_noise") == 210
    b1 = [c.conditions.parameters.b1 for c in cases if c.test == "model:b1"]
    np.testing.assert_allclose(b1, np.linspace(-0.1, 0.1, 21))
    r1 = [c.conditions.parameters.r1 for c in cases if c.test == "model:m1r1"]
    np.testing.assert_allclose(
        np.array(r1) * rg.NOMINAL.m1, np.linspace(0.75, 1.25, 21) * 0.2 * rg.NOMINAL.m1
    )
    delays = [int(c.conditions.delay / rg.BENCHMARK_DT) for c in cases if c.test == "delay"]
    assert delays == list(range(21))


def test_a_perturbation_profile_has_three_separated_pulses_a_joint() -> None:
    rng = np.random.default_rng(4)
    for _ in range(20):
        profile = P.perturbation_profile(rng)
        assert profile.shape == (5000, 2)
        t = np.arange(0, 10, rg.BENCHMARK_DT)
        peaks = [t[np.argmax(np.abs(profile[:, j]))] for j in range(2)]
        assert all(1.0 <= p <= 9.0 for p in peaks)
        assert 0.5 <= np.abs(profile).max() <= 5.0 + 1e-9


def test_the_reset_schedule_is_numpys_global_stream_after_seeding() -> None:
    saved = np.random.get_state()  # noqa: NPY002 (the benchmark's legacy global stream)
    for seed in (777, 333):
        np.random.seed(seed)  # noqa: NPY002
        targets = np.random.uniform(0, 2 * np.pi, (151, 4)) - np.pi  # noqa: NPY002
        targets[:, 2:] = 0
        times = np.linspace(3.75, 56.25, 15) + 2 * (np.random.rand(15) - 0.5)  # noqa: NPY002
        got_targets, got_times = P.reset_schedule(seed)
        np.testing.assert_array_equal(got_targets, targets)
        np.testing.assert_array_equal(got_times, times)
    np.random.set_state(saved)  # noqa: NPY002


def test_a_reset_is_the_pid_for_0_2_s_and_the_inner_controller_is_not_called() -> None:
    inner = Recorder()
    targets = np.zeros((151, 4))
    targets[:, :2] = [1.0, -0.5]
    wrapper = P.ResetWrapper(inner, targets, np.array([0.1]))
    runs = simulate("acrobot", wrapper, [Conditions()], duration=0.5, both_driven=True)
    ((start, end),) = wrapper.resets
    assert start == pytest.approx(0.1, abs=0.0021) and end - start == pytest.approx(0.2, abs=0.005)
    assert len(inner.seen) == 250 - round((end - start) / rg.BENCHMARK_DT)
    k = round(start / rg.BENCHMARK_DT)
    x = runs.X[0, k]
    error = np.array([1.0, -0.5]) - x[:2]
    p = rg.NOMINAL
    gravity = np.array(
        [
            p.g * (p.m1 * p.r1 + p.m2 * p.l1) * math.sin(x[0])
            + p.g * p.m2 * p.r2 * math.sin(x[0] + x[1]),
            p.g * p.m2 * p.r2 * math.sin(x[0] + x[1]),
        ]
    )
    first = np.clip(10 * error + 0.1 * error * 0.001, -6, 6) + gravity
    np.testing.assert_allclose(runs.U[0, k], np.clip(first, -6, 6), atol=1e-12)
    assert np.abs(runs.U[0, k + 1 : k + 90, 0]).max() > 0  # the passive joint is driven


def test_an_existing_report_folder_is_kept_without_overwrite(tmp_path: Path) -> None:
    folder = tmp_path / "report"
    folder.mkdir()
    (folder / "mine.txt").write_text("keep")
    with pytest.raises(FileExistsError):
        check_output(folder, overwrite=False)
    with pytest.raises(FileNotFoundError):
        check_output(tmp_path / "no" / "report", overwrite=False)


def test_the_memory_records_the_run_law_and_the_probes_measure(arena_memory: Path) -> None:
    """The memory records the recipe's law completed by robot, which ``load`` runs (the
    velocities differenced, the prediction); the growth's probes and validation run it with
    the measured velocities, no prediction, the task's goal LQR and the probes' filter
    level."""
    meta = Memory.load(arena_memory).meta
    law = robot_law("pendubot", LAW)
    assert meta["realaigym"] == {"robot": "pendubot", **law}
    assert meta["realaigym_growth"]["recipe"]["probe_changes"] == PROBE_CHANGES
    loaded = DoublePendulumController.load(arena_memory)
    assert (loaded.velocity, loaded.predict) == ("differenced", PREDICT["pendubot"])
    probe = _probe_law(Recipe(law=law))
    assert {k: probe[k] for k in PROBE_CHANGES} == PROBE_CHANGES
    assert probe["velocity"] == "measured" and probe["predict"] == 0 and probe["lqr_R"] is None
    assert probe["filter_above"] == PROBE_FILTER_ABOVE * law["rho"] != law["filter_above"]


@pytest.mark.slow
def test_the_score_command_writes_the_report(tmp_path: Path, arena_memory: Path) -> None:
    out = tmp_path / "score"
    code = main(
        ["realaigym", "score", "--robot", "pendubot", "--memory", str(arena_memory), "-o", str(out)]
    )
    assert code == 0
    data = json.loads((out / "results.json").read_text())
    assert set(data) >= {"performance", "robustness", "global"}
    assert [g["seed"] for g in data["global"]] == [777, 333]
    shares = data["robustness"]["shares"]
    assert data["robustness"]["score"] == pytest.approx(np.mean(list(shares.values())))
    assert (out / "global_policy.png").stat().st_size > 1000
    assert "v3 global policy" in (out / "report.md").read_text()
    assert data["law"]["velocity"] == "differenced"  # the recipe's law, the adapter's part too
    assert data["law"]["predict"] == PREDICT["pendubot"] > 0
    # --velocity replaces the memory's setting; the report runs what load gives with it
    measured = tmp_path / "measured"
    argv = ["realaigym", "score", "--robot", "pendubot", "--memory", str(arena_memory)]
    assert main([*argv, "-o", str(measured), "--protocol", "performance",
                 "--velocity", "measured"]) == 0  # fmt: skip
    other = json.loads((measured / "results.json").read_text())
    assert other["law"]["velocity"] == "measured"
    loaded = DoublePendulumController.load(arena_memory, velocity="measured")
    assert other["performance"] == pytest.approx(P.performance("pendubot", loaded)[0], rel=1e-12)
    # a second run refuses the folder, and leaves it as it was
    before = (out / "results.json").read_bytes()
    assert (
        main(
            [
                "realaigym",
                "score",
                "--robot",
                "pendubot",
                "--memory",
                str(arena_memory),
                "-o",
                str(out),
            ]
        )
        == 2
    )
    assert (out / "results.json").read_bytes() == before
    assert (
        main(
            [
                "realaigym",
                "score",
                "--robot",
                "acrobot",
                "--memory",
                str(arena_memory),
                "-o",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )


def testwarm_controls_average_each_planning_step() -> None:
    system = rg.robot_system("acrobot")
    torques = np.column_stack((np.zeros(2003), np.arange(2003.0)))
    U = warm_controls(system, torques, 3)
    assert U.shape == (system.horizon, 1)
    # 2,000 steps of 2 ms from step 3: 400 planning steps of five, the last held to H = 300
    expected = [np.mean(np.arange(3 + 5 * j, 8 + 5 * j)) for j in range(300)]
    np.testing.assert_allclose(U[:, 0], expected)
    short = warm_controls(system, torques[:13], 3)
    np.testing.assert_allclose(short[:, 0], [5.0, 10.0] + [10.0] * 298)


@pytest.mark.parametrize(
    "bad",
    [
        {"round_R": 0.0},
        {"round_R": math.inf},
        {"catch": -0.5},
        {"catch": 3.5},
        {"catch_plan": (0.0, 100)},
        {"catch_plan": (0.01, 0)},
        {"anchor_R": ()},
        {"validation": 0},
    ],
)
def test_the_recipe_refuses_settings_it_cannot_grow_with(
    tmp_path: Path, bad: dict[str, Any]
) -> None:
    """Refused before any work: nothing is written."""
    with pytest.raises(InvalidArgumentError):
        grow_arena("pendubot", tmp_path / "m.mbq", Recipe(**bad), progress=False)
    assert not (tmp_path / "m.mbq").exists()


def test_a_probe_passes_in_the_box_and_up_for_good_after_its_deadline() -> None:
    """``passes`` against a loop over the run's rows written out here: the final state
    within (0.35, 0.35, 1, 1) of the goal (angles wrapped), and the height
    ``-0.2 cos q1 - 0.3 cos(q1 + q2)`` above 0.45 m in every row after the deadline's."""
    system = rg.robot_system("pendubot")
    controller = DoublePendulumController(GoalLqr(system), system)
    pi = math.pi
    starts = np.array(
        [
            [pi, 0, 0, 0],
            [pi - 0.1, 0.7, 0, -2],
            [pi + 0.2, 0, 0.5, -1],
            [pi, 0, 0, 3],
            [0.3, 0, 0, 0],
        ]
    )
    seconds, outcomes = 1.0, set()
    for deadline in (0.0, 0.01, 0.5, 1.0):
        runs = ([Conditions()] * len(starts), starts, np.full(len(starts), deadline))
        ok, X, _ = passes("pendubot", controller, runs, seconds)
        assert X.shape == (len(starts), 501, 4)
        for i in range(len(starts)):
            q1, q2, v1, v2 = X[i, -1]
            off = (abs(q1 % (2 * math.pi) - math.pi), abs((q2 + math.pi) % (2 * math.pi) - math.pi))
            boxed = off[0] < 0.35 and off[1] < 0.35 and abs(v1) < 1 and abs(v2) < 1
            heights = [-0.2 * math.cos(a) - 0.3 * math.cos(a + b) for a, b in X[i, :, :2]]
            up = all(h > 0.45 for k, h in enumerate(heights) if k > round(deadline / 0.002))
            assert bool(ok[i]) == (boxed and up)
            outcomes.add((i, bool(ok[i])))
    assert (1, False) in outcomes and (1, True) in outcomes  # caught after 0 s, before 0.5 s


@pytest.mark.slow
def test_the_arena_growth_is_the_same_on_any_executor(tmp_path: Path) -> None:
    recipe = Recipe(
        minutes=30,
        anchor_tries=1,
        anchor_R=(0.01, 3.0),
        probes=2,
        validation=2,
        failures_per_round=1,
        max_rounds=1,
    )
    serial = grow_arena("pendubot", tmp_path / "a.mbq", recipe, progress=False)
    with local_pool(2) as pool:
        pooled = grow_arena("pendubot", tmp_path / "b.mbq", recipe, executor=pool, progress=False)
    for name in ("states", "controls", "ti_gains", "ti_controls", "solution_ids"):
        np.testing.assert_array_equal(getattr(serial, name), getattr(pooled, name))
    rounds = serial.meta["realaigym_growth"]["rounds"]
    assert len(rounds) == 1 and rounds[0]["solves"] == 4 * min(1, rounds[0]["failures"])
    assert DoublePendulumController.load(tmp_path / "a.mbq").robot == "pendubot"
    with pytest.raises(FileExistsError):
        grow_arena("pendubot", tmp_path / "a.mbq", recipe, progress=False)


class Elementwise(Recorder):
    """A feedback law of elementwise products only (a matrix product's rounding depends on the
    batch size)."""

    def act(self, X: np.ndarray, t: float) -> np.ndarray:
        return np.column_stack((-X[:, 0] - 0.3 * X[:, 2], 0.5 * X[:, 1] - 0.2 * X[:, 3]))


def test_a_start_per_run_is_each_run_alone() -> None:
    starts = np.random.default_rng(8).uniform(-2, 2, (3, 4))
    conditions = [Conditions(), Conditions(velocity_noise=0.2, seed=1), Conditions(delay=0.004)]
    together = simulate("acrobot", Elementwise(), conditions, duration=0.2, x0=starts)
    for i in range(3):
        alone = simulate("acrobot", Elementwise(), [conditions[i]], duration=0.2, x0=starts[i])
        np.testing.assert_array_equal(together.X[i], alone.X[0])
    with pytest.raises(ShapeError):
        simulate("acrobot", Elementwise(), conditions, duration=0.2, x0=starts[:2])
