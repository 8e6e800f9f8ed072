"""The arena recipe: one global memory per robot, grown within a wall-time budget where the
arena's own runs fail.

1. **Anchors.** iLQR from the protocols' start ``[0, 0, 0, 0]`` from ``anchor_tries`` initial
   control sequences (uniform random, as the paper's, and sinusoids of random frequency,
   amplitude and phase), the same ones for each control weight of ``anchor_R`` (the task's
   ``R`` replaced: a larger one plans smoother, gentler swing-ups); each kept solution is
   scored by the v2 performance protocol as a memory of its own under the arena law, and
   the ``anchors`` best become the first solutions.
2. **Rounds**, while the longest round so far still fits in the budget. Each round
   simulates ``probes`` runs of the arena controller over the memory so far on the
   benchmark's plant (RK4 at 2 ms, the controller every step,
   :func:`~mbilqr.experiments.realaigym.simulation.simulate`), half of them from
   rest under a random disturbance of the robustness protocol's classes (a model parameter,
   velocity or torque noise, a torque response, a delay, a perturbation profile) and half
   from where the global protocol's resets leave the pendulum under the controller itself:
   the states at the ends of the resets of 60 s runs of the protocol (schedules of fresh
   seeds, the controller over the memory so far), so the probes follow the states that the
   controller's own failures lead the resets to. A run fails when its final state is not
   within the robustness protocol's box around the goal, and a run from a reset state also
   when the end effector is not up (above 0.45 m) over the whole of the run after its first
   ``catch`` seconds: the global protocol scores the time up, and a law that lets the
   pendulum fall from near the top and swings it up again still ends in the box.
3. From the first ``failures_per_round`` failures it solves iLQR on the nominal planning
   model from the run's start and from its state ``replan_at`` seconds in, each warm-started
   from the torques the controller applied there (averaged over each planning step) and from
   random controls; the solutions that end within eps are candidates. A run from rest plans
   with the control weight ``round_R``, a run from a reset state with the weight and horizon
   of ``catch_plan``: iLQR's solutions settle at the goal only at the end of their horizon
   (before it they pass the top and swing on), so the horizon sets how fast they catch.
4. **Acceptance**: in turn, each candidate stays when the memory with it passes at least as
   many of a fixed set of ``validation`` runs (drawn like the probes, from their own seed) as
   the memory without it; only the runs the candidate can change are simulated again
   (:class:`~mbilqr.experiments.realaigym.validation.Validation`), which gives the same
   verdicts as simulating them all.

Round ``r`` draws from ``default_rng([seed, 11, r])``, the validation runs from
``default_rng([seed, 12])`` (their reset states under the anchors' memory); the solves run on
any executor and are used in task order, so the memory depends on the budget only through how
many rounds fit in it.
"""

from __future__ import annotations

import math
import pickle
import sys
import time
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from mbilqr.controllers.double_pendulum import ARENA_DEFAULTS, DoublePendulumController
from mbilqr.errors import InvalidArgumentError
from mbilqr.experiments.realaigym.protocols import (
    MODEL_TESTS,
    global_policy,
    performance,
    perturbation_profile,
)
from mbilqr.experiments.realaigym.simulation import Conditions
from mbilqr.experiments.realaigym.validation import ProbeRuns, Validation, passes
from mbilqr.memory import Memory
from mbilqr.memory.assemble import assemble
from mbilqr.memory.attempt import Attempt, Trajectory, solve_attempt
from mbilqr.memory.build_log import BuildLog
from mbilqr.memory.runner import AttemptRunner
from mbilqr.systems import System
from mbilqr.systems.realaigym import BENCHMARK_DT, NOMINAL, robot_system

__all__ = [
    "BRAKE",
    "CATCH",
    "CATCH_PLAN",
    "FILTER_ABOVE",
    "GOAL_R",
    "GOAL_RHO",
    "LAW",
    "PREDICT",
    "PREDICT_BELOW",
    "PROBE_CHANGES",
    "PROBE_FILTER_ABOVE",
    "ROUND_R",
    "Recipe",
    "grow_arena",
    "robot_law",
    "warm_controls",
]

FloatArray = npt.NDArray[np.float64]

_ROUND, _VALIDATION = 11, 12

GOAL_RHO = {"acrobot": 8.0, "pendubot": 20.0}
"""The goal LQR's switching level ``V(x) = dx' P dx <= rho`` by robot: below the smallest
cost-to-go of 400 states near the goal (angles within 0.6 rad, velocities within 3 rad/s)
from which the LQR alone failed at 500 Hz (11.8 and 29.8)."""

LAW = {
    **ARENA_DEFAULTS,
    "k": 16,
    "selection": "value",
    "blend": 0.5,
    "filter": 0.3,
    "velocity": "differenced",
    "predict": None,
}
del LAW["filter_above"], LAW["predict_below"]
"""The arena law the recipe grows for: the memory's C-TI-FF law of the exemplar of least
predicted cost-to-go among the 16 nearest. On a pendubot memory of 10 minutes' growth, over
the global protocol's seeds 1-6 (not the leaderboard's) and v2 robustness, against the
nearest exemplar: mean 0.346 and 0.798 (k 1), 0.388 (k 8), 0.471 and 0.829 (k 16), 0.413
(k 32), 0.323 (k 64, and v2 performance 0.175). The goal switch blends over the upper half
of its level: on a memory of the two best anchors after one round, v2 performance 0.583 to
0.632 (smoothness 0.028 to 0.016: the plain switch made the largest torque jump of the
swing-up, 1.57 N m), robustness 0.713 to 0.708; on the 10-minute memory above 0.488 to 0.492,
robustness 0.829 both, global 0.471 to 0.442 (seeds 1-6). The output filter of gain 0.3 acts
where the goal switch's cost-to-go is above :data:`FILTER_ABOVE` ``rho`` (module docs). The
law sees the velocities differenced from the measured angles; :data:`GOAL_R` and
:data:`PREDICT` set its goal LQR's weight and its prediction by robot."""

FILTER_ABOVE = {"acrobot": 20.0, "pendubot": 1.0}
"""Where the output filter acts, by robot, in units of the switch's level ``rho``:
``filter_above`` is this times ``rho`` unless the recipe's law sets it (None: everywhere).
With the measured velocities (a pendubot memory of 30 minutes, the rounds planned at R = 1),
against no filter, above 20 rho: v2 performance 0.583 to 0.660 (smoothness 0.030 to 0.012),
robustness 0.844 to 0.843, global 0.527 to 0.512 (mean over seeds 1-16); acting everywhere
it cost the robustness 0.07-0.09 (velocity noise 90 % to 43-48 %: the lag near the goal takes
the stabiliser's margin under noise), above 5 rho 0.036. With the velocities differenced and
the prediction, on a pendubot memory of this recipe (259 rounds), above rho against above 20
rho: performance 0.627 to 0.672 (smoothness 0.018 to 0.010: the torque jumped where the
prediction moved the selection between exemplars, between rho and 20 rho), robustness 0.932
to 0.940, global over seeds 1-16 0.698 both; above rho / 2, robustness 0.925. On the last
recipe's acrobot memory, above rho against 20 rho: performance 0.601 both, robustness 0.823
against 0.818, global over seeds 1-16 0.421 against 0.442: the acrobot keeps 20."""

PREDICT_BELOW = 20.0
"""Where the prediction acts (:data:`PREDICT`), in units of ``rho``: ``predict_below`` is this
times ``rho`` unless the recipe's law sets it. On the pendubot memory above (filtered above
20 rho), below 5 rho instead: robustness 0.932 to 0.937 (delay 76 % both), performance 0.627
to 0.649."""

PROBE_FILTER_ABOVE = 20.0
"""Where the output filter acts in the growth's probe and validation runs (with
:data:`PROBE_CHANGES`), in units of ``rho``: the level the measured velocities were grown
with."""

GOAL_R = {"acrobot": None, "pendubot": 0.3}
"""The goal LQR's control weight by robot (None: the task's R = 0.01). On the pendubot memory
of the last recipe (velocities differenced), v2 robustness 0.863 (R = 0.01), 0.917 (0.3),
0.910 (1), 0.894 (3 and 10), the delay test 38 % to 57-71 %, v2 performance 0.652 to
0.665-0.666, the global mean over seeds 1-16 0.697-0.711. On the acrobot's, robustness 0.818
(0.01) to 0.844-0.854 (0.3-3), but the global mean over seeds 1-16 0.442 to 0.386-0.407."""

PREDICT = {"acrobot": 0, "pendubot": 4}
"""The outputs over which the law's state is carried forward, by robot (the law's
``predict``, None in :data:`LAW`; 0: no prediction), below the level ``predict_below`` of the
switch's cost-to-go (``filter_above``: where the output filter does not act). On the pendubot
memory of the last recipe, with :data:`GOAL_R`: v2 robustness 0.917 to 0.948 (the delay test
71 % to 90 %), performance 0.665 to 0.660, the global mean over seeds 1-16 0.697 to 0.702; 7
outputs gave 0.960 (delay 100 %) but performance 0.616; predicting everywhere made the
swing-up chatter (smoothness 0.011 to 0.09, performance 0.53). On the acrobot's, 4 and 7
outputs: robustness 0.818 to 0.835 and 0.848, the perturbation test 98 % to 80-82 %, global
over seeds 1-16 0.442 to 0.412-0.417."""

PROBE_CHANGES: dict[str, Any] = {"velocity": "measured", "predict": 0, "lqr_R": None}
"""What the growth's probe and validation runs change in the recorded law: the measured
velocities, no prediction, the task's goal LQR (R = 0.01). The run law's estimates hold the
pendulum better under the disturbances, so probing with them fails fewer runs and accepts
fewer solutions: one 30-minute pendubot growth with the recorded law in its probes (198
rounds, 333 solutions, 39,500 exemplars) scored v2 performance 0.628, robustness 0.924 and
global 0.552 / 0.616 (seeds 777 / 333), where the memory grown by the measured law (288
rounds, 1,651 solutions) scored 0.672, 0.941 and 0.773 / 0.752 under the same run law."""

BRAKE = {"acrobot": (3.0, 10.0), "pendubot": (3.0, 10.0)}
"""The energy brake's level (J above the upright state) and gain by robot
(:class:`~mbilqr.controllers.double_pendulum.EnergyBrake`): on a pendubot memory grown
without it, the global protocol's mean score over seeds 1-6 rose from 0.216 to 0.317 (levels
1, 2, 3, 5 J and gains 1, 3, 10 tried: 0.213-0.317)."""


ROUND_R = {"acrobot": 1.0, "pendubot": 1.0}
"""The control weight the rounds plan with, by robot (the goal LQR and the memory's system
keep the task's R = 0.01): the task's weight plans bang-bang swing-ups that, under the value
selection, take the path from rest over from the gentle anchors. On one 30-minute pendubot
growth, R = 1 against 0.01: v2 performance 0.583 against 0.479, robustness 0.844 against
0.832, global 0.536 against 0.507 (mean over seeds 1-6); on the acrobot, performance 0.638
against 0.509, robustness 0.656 against 0.679, global 0.299 / 0.334 against 0.195 / 0.175
(seeds 777 / 333)."""


CATCH = {"acrobot": 1.5, "pendubot": 1.0}
"""The seconds by which a probe from a reset state must be up for good, by robot (module
docs). From 4,000 states near the top (angle errors within 0.8 and 1.2 rad, velocities within
6 and 10 rad/s), a pendubot memory grown without it ended 93-97 % of 3 s runs in the box, but
was up only about 60 % of the time: it let the pendulum fall and swung it up again."""


CATCH_PLAN = {"acrobot": (0.01, 150), "pendubot": (0.01, 100)}
"""The control weight and horizon (planning steps of 0.01 s) of the solves from reset
states, by robot. From the states where 6 resets of a global-protocol run ended, the best
of 4 solves (zero and random initial controls) settled up for good (above 0.45 m) at 2.6-2.9 s
with the built-in's H = 300 (pendubot, R = 0.01, 5 of 6 kept; R = 1 at 2.9 s), though they
first passed the top at 0.15-1.3 s; with H = 150 at 1.37-1.44 s (5 kept), with H = 100 at
0.93-0.97 s (4 kept; R = 1: 2 kept). The acrobot kept 2 of 6 at H = 100 and 150 (settled at
0.92-1.45 s), 5 at H = 200 (1.5-2.0 s)."""


@dataclass(frozen=True)
class Recipe:
    """The arena growth's settings (module docs): the wall-time budget in ``minutes`` (and
    at most ``max_rounds`` rounds when given), the seed, the anchor solves (tries per control
    weight, the weights, how many are kept), the probes and
    validation runs per round and their length, the failures planned from per round, when
    into a failed run to plan again, the control weight the rounds plan with (``round_R``,
    None: :data:`ROUND_R`), the seconds by which a run from a reset state must be up for good
    (``catch``, None: :data:`CATCH`), the control weight and horizon its solves plan with
    (``catch_plan``, None: :data:`CATCH_PLAN`), the arena law grown for and recorded
    (:data:`LAW`, completed by robot by :func:`robot_law`; the anchors are scored under it)
    and what the probe and validation runs change in it (``probe_changes``:
    :data:`PROBE_CHANGES`)."""

    minutes: float = 30.0
    seed: int = 0
    anchor_tries: int = 6
    anchor_R: tuple[float, ...] = (0.01, 0.3, 1.0, 3.0, 10.0)
    anchors: int = 2
    probes: int = 24
    validation: int = 48
    failures_per_round: int = 4
    probe_seconds: float = 3.0
    replan_at: float = 1.0
    round_R: float | None = None
    catch: float | None = None
    catch_plan: tuple[float, int] | None = None
    max_rounds: int | None = None
    law: dict[str, Any] = field(default_factory=lambda: dict(LAW))
    probe_changes: dict[str, Any] = field(default_factory=lambda: dict(PROBE_CHANGES))

    def check(self) -> None:
        """InvalidArgumentError for a budget or a count that is not positive."""
        if not (math.isfinite(self.minutes) and self.minutes > 0):
            raise InvalidArgumentError(f"minutes must be a positive number, got {self.minutes!r}")
        for name in ("anchor_tries", "anchors", "probes", "validation", "failures_per_round"):
            if int(getattr(self, name)) < 1:
                raise InvalidArgumentError(f"{name} must be >= 1")
        if not self.anchor_R or not all(math.isfinite(r) and r > 0 for r in self.anchor_R):
            raise InvalidArgumentError(f"anchor_R must be positive numbers, got {self.anchor_R!r}")
        if self.round_R is not None and not (math.isfinite(self.round_R) and self.round_R > 0):
            raise InvalidArgumentError(f"round_R must be a positive number, got {self.round_R!r}")
        if self.catch_plan is not None:
            weight, horizon = self.catch_plan
            if not (math.isfinite(weight) and weight > 0) or int(horizon) < 1:
                raise InvalidArgumentError(
                    f"catch_plan must be (a positive R, a horizon >= 1), got {self.catch_plan!r}"
                )
        if self.catch is not None and not (0 <= self.catch <= self.probe_seconds):
            raise InvalidArgumentError(
                f"catch must be within [0, probe_seconds = {self.probe_seconds}], "
                f"got {self.catch!r}"
            )


def robot_law(robot: str, law: dict[str, Any]) -> dict[str, Any]:
    """The arena law ``law`` with its settings by robot filled in: ``rho``, ``lqr_R``,
    ``brake`` (and ``brake_gain``) and ``predict`` None from :data:`GOAL_RHO`,
    :data:`GOAL_R`, :data:`BRAKE` and :data:`PREDICT`; ``filter_above`` and
    ``predict_below``, when missing, :data:`FILTER_ABOVE` and :data:`PREDICT_BELOW` times
    ``rho``."""
    out = dict(law)
    if out.get("rho") is None:
        out["rho"] = GOAL_RHO[robot]
    out.setdefault("filter_above", FILTER_ABOVE[robot] * float(out["rho"]))
    out.setdefault("predict_below", PREDICT_BELOW * float(out["rho"]))
    if out.get("lqr_R") is None:
        out["lqr_R"] = GOAL_R[robot]
    if out.get("predict") is None:
        out["predict"] = PREDICT[robot]
    if out.get("brake") is None:
        out["brake"], out["brake_gain"] = BRAKE[robot]
    return out


def _anchor_controls(system: System, rng: np.random.Generator, index: int) -> FloatArray:
    """Initial controls (H, 1): uniform random for even ``index``, a sinusoid otherwise."""
    if index % 2 == 0:
        return system.random_controls(rng)
    t = system.timestep * np.arange(system.horizon)
    frequency, amplitude = rng.uniform(0.8, 2.5), rng.uniform(2.0, float(system.upper[0]))
    wave = amplitude * np.sin(2 * np.pi * frequency * t + rng.uniform(0, 2 * np.pi))
    out: FloatArray = wave[:, None]
    return out


def _probe_conditions(rng: np.random.Generator) -> Conditions:
    """A random disturbance of one of the robustness protocol's classes."""
    kind = int(rng.integers(6))
    if kind == 0:
        name = list(MODEL_TESTS)[int(rng.integers(len(MODEL_TESTS)))]
        scale, grid = MODEL_TESTS[name]
        value = float(rng.choice(grid))
        params = (
            NOMINAL.scaled(name, value)
            if scale == "factor"
            else type(NOMINAL)(**{**NOMINAL.to_dict(), name: value})
        )
        return Conditions(parameters=params)
    seed = int(rng.integers(2**31))
    if kind == 1:
        return Conditions(velocity_noise=float(rng.uniform(0, 0.5)), seed=seed)
    if kind == 2:
        return Conditions(torque_noise=float(rng.uniform(0, 1.1)), seed=seed)
    if kind == 3:
        return Conditions(response=float(rng.uniform(0.1, 2.0)))
    if kind == 4:
        return Conditions(delay=float(rng.uniform(0, 0.04)))
    return Conditions(perturbation=perturbation_profile(rng))


def _reset_starts(
    robot: str, controller: DoublePendulumController, rng: np.random.Generator, count: int
) -> FloatArray:
    """``count`` states (count, 4) where the global protocol's resets leave the pendulum under
    ``controller``: the state at the end of each reset of 60 s runs of the protocol, their
    schedules drawn from seeds of ``rng``, in order."""
    states: list[FloatArray] = []
    while len(states) < count:
        run = global_policy(robot, controller, int(rng.integers(2**31)))
        ends = [end for _, end in run["resets"] if math.isfinite(end)]
        states.extend(run["X"][np.searchsorted(run["T"], ends)])
    return np.array(states[:count])


def _probes(
    robot: str,
    controller: DoublePendulumController,
    rng: np.random.Generator,
    count: int,
    recipe: Recipe,
) -> ProbeRuns:
    """``count`` probe runs (module docs): the even ones from rest under a random disturbance
    (no catch deadline: ``probe_seconds``), the odd ones from reset states (``catch``)."""
    conditions, starts = [], np.zeros((count, 4))
    deadlines = np.full(count, recipe.probe_seconds)
    resets = _reset_starts(robot, controller, rng, count // 2)
    for i in range(count):
        if i % 2 == 0:
            conditions.append(_probe_conditions(rng))
        else:
            conditions.append(Conditions())
            starts[i] = resets[i // 2]
            deadlines[i] = float(recipe.catch if recipe.catch is not None else CATCH[robot])
    return conditions, starts, deadlines


def _features(system: System, x: FloatArray) -> FloatArray:
    """The features of a benchmark state (4,)."""
    return system.to_features(x[:2], x[2:])


def warm_controls(system: System, torques: FloatArray, first: int) -> FloatArray:
    """The driven torques a run applied from 2 ms step ``first``, averaged over each planning
    step (H, 1), the last repeated past the run's end."""
    per = round(system.timestep / BENCHMARK_DT)
    driven = int(system.model.actuator_trnid[0, 0])
    part = torques[first:, driven]
    usable = (len(part) // per) * per
    blocks = part[:usable].reshape(-1, per).mean(axis=1)[: system.horizon]
    if len(blocks) < system.horizon:
        fill = blocks[-1] if len(blocks) else 0.0
        blocks = np.concatenate((blocks, np.full(system.horizon - len(blocks), fill)))
    out: FloatArray = blocks[:, None]
    return out


def _solve_all(
    runner: AttemptRunner, tasks: dict[int, tuple[Any, ...]], plans: list[tuple[Any, ...]]
) -> list[Attempt]:
    """The attempts of ``plans`` (each ``(blob, x0, U0)``), run on the runner in order."""
    first = max(tasks, default=-1) + 1
    for j, (blob, x0, U0) in enumerate(plans):
        tasks[first + j] = (blob, first + j, x0, U0)
    return runner.run_all(range(first, first + len(plans)))


def _probe_law(recipe: Recipe) -> dict[str, Any]:
    """The law of the growth's probe and validation runs: the recipe's (completed by
    :func:`robot_law`), with its ``probe_changes`` and the filter above
    :data:`PROBE_FILTER_ABOVE` ``rho``."""
    above = PROBE_FILTER_ABOVE * float(recipe.law["rho"])
    return {**recipe.law, "filter_above": above, **recipe.probe_changes}


def _controller(memory: Memory, system: System, law: dict[str, Any]) -> DoublePendulumController:
    """The arena controller of ``law`` over ``memory``."""
    return DoublePendulumController.from_settings(memory, system, law)


def grow_arena(
    robot: str,
    path: str | Path,
    recipe: Recipe,
    *,
    executor: Executor | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> Memory:
    """The arena memory of ``robot`` grown by ``recipe`` (module docs), saved to ``path``
    after every round with its settings in ``meta["realaigym"]`` and the rounds in
    ``meta["realaigym_growth"]``. FileExistsError when ``path`` exists and not
    ``overwrite`` (checked before any work)."""
    recipe.check()
    recipe = replace(recipe, law=robot_law(robot, recipe.law))
    if recipe.round_R is None:
        recipe = replace(recipe, round_R=ROUND_R[robot])
    if recipe.catch is None:
        recipe = replace(recipe, catch=CATCH[robot])
    if recipe.catch_plan is None:
        recipe = replace(recipe, catch_plan=CATCH_PLAN[robot])
    target = Path(path)
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target} exists; pass --overwrite to replace it")
    if not target.resolve().parent.is_dir():
        raise FileNotFoundError(f"the folder {target.resolve().parent} does not exist")
    began = time.perf_counter()
    deadline = began + 60.0 * recipe.minutes
    system = robot_system(robot)
    weight, horizon = recipe.catch_plan or CATCH_PLAN[robot]
    planners = tuple(
        (model, pickle.dumps(model))
        for model in (
            robot_system(robot, R=[recipe.round_R]),
            robot_system(robot, R=[weight], horizon=int(horizon)),
        )
    )
    tasks: dict[int, tuple[Any, ...]] = {}
    runner = AttemptRunner(lambda i: (solve_attempt, tasks[i]), executor, None)
    log: list[dict[str, Any]] = []
    meta: dict[str, Any] = {"origin": system.origin, "realaigym": {"robot": robot, **recipe.law}}
    try:
        kept, anchor_log = _anchors(robot, system, runner, tasks, recipe)
        meta["realaigym_anchors"] = anchor_log
        memory = _with_meta(assemble(Memory, system, None, kept, meta), system, recipe, log, began)
        runs = _probes(
            robot,
            _controller(memory, system, _probe_law(recipe)),
            np.random.default_rng([recipe.seed, _VALIDATION]),
            recipe.validation,
            recipe,
        )
        validation = Validation(
            robot, system, _probe_law(recipe), runs, recipe.probe_seconds, memory
        )
        best = ", ".join(f"{a['score']:.3f} (R {a['R']:g})" for a in anchor_log[: recipe.anchors])
        _say(
            progress,
            f"anchors: {len(anchor_log)} of {recipe.anchor_tries * len(recipe.anchor_R)} kept, "
            f"performance {best}; "
            f"validation {validation.passed}/{recipe.validation}",
        )
        round_index = 0
        longest = 0.0
        while time.perf_counter() + longest < deadline and (
            recipe.max_rounds is None or round_index < recipe.max_rounds
        ):
            started = time.perf_counter()
            memory, entry = _round(
                robot, system, planners, memory, runner, tasks, recipe, round_index, validation
            )
            entry["seconds"] = time.perf_counter() - began
            longest = max(longest, time.perf_counter() - started)
            log.append(entry)
            memory = _with_meta(memory, system, recipe, log, began)
            memory.save(target, overwrite=True)
            _say(
                progress,
                f"round {round_index}: {entry['failures']} of {recipe.probes} probes failed, "
                f"{entry['kept']} kept, {entry['added']} added; validation {validation.passed}/"
                f"{recipe.validation}; {_solutions(memory)} solutions, {entry['seconds']:.0f} s",
            )
            round_index += 1
    finally:
        runner.close()
    memory = _with_meta(memory, system, recipe, log, began)
    memory.save(target, overwrite=True)
    return memory


def _anchors(
    robot: str,
    system: System,
    runner: AttemptRunner,
    tasks: dict[int, tuple[Any, ...]],
    recipe: Recipe,
) -> tuple[list[Trajectory], list[dict[str, float]]]:
    """The ``anchors`` best kept solves from rest (module docs) and the log of every kept one,
    best first: its control weight and its v2 performance metrics."""
    rest = _features(system, np.zeros(4))
    plans, weights = [], []
    for R in recipe.anchor_R:
        rng = np.random.default_rng([recipe.seed, 10])
        blob = pickle.dumps(robot_system(robot, R=[R]))
        plans += [
            (blob, rest, _anchor_controls(system, rng, j)) for j in range(recipe.anchor_tries)
        ]
        weights += [R] * recipe.anchor_tries
    solved = _solve_all(runner, tasks, plans)
    scored = []
    for R, attempt in zip(weights, solved, strict=True):
        if attempt.kept and attempt.trajectory is not None:
            alone = assemble(Memory, system, None, [attempt.trajectory], {})
            metrics, _ = performance(robot, _controller(alone, system, recipe.law))
            scored.append(({"R": R, **metrics}, attempt.trajectory))
    scored.sort(key=lambda pair: -pair[0]["score"])
    return [t for _, t in scored[: recipe.anchors]], [entry for entry, _ in scored]


def _round(
    robot: str,
    system: System,
    planners: tuple[tuple[System, bytes], ...],
    memory: Memory,
    runner: AttemptRunner,
    tasks: dict[int, tuple[Any, ...]],
    recipe: Recipe,
    round_index: int,
    validation: Validation,
) -> tuple[Memory, dict[str, Any]]:
    """One round (module docs): the memory after it (``validation`` accepts it) and its log
    entry (with the wall time of its three phases: the probes, the solves, the acceptance,
    and the validation runs the acceptance simulated).
    ``planners`` are the planning systems (and their pickles) of the runs from rest and of
    those from reset states."""
    clock = [time.perf_counter()]
    rng = np.random.default_rng([recipe.seed, _ROUND, round_index])
    controller = _controller(memory, system, _probe_law(recipe))
    probes = _probes(robot, controller, rng, recipe.probes, recipe)
    ok, X, U = passes(robot, controller, probes, recipe.probe_seconds)
    clock.append(time.perf_counter())
    failed = np.flatnonzero(~ok)[: recipe.failures_per_round]
    later = round(recipe.replan_at / BENCHMARK_DT)
    plans = []
    for i in failed:
        planner, blob = planners[int(i) % 2]
        for first in (0, later):
            x0 = _features(system, X[i, first])
            plans.append((blob, x0, warm_controls(planner, U[i], first)))
            plans.append((blob, x0, planner.random_controls(rng)))
    attempts = _solve_all(runner, tasks, plans) if plans else []
    clock.append(time.perf_counter())
    candidates = [a.trajectory for a in attempts if a.kept and a.trajectory is not None]
    added, simulated = 0, validation.simulated
    for trajectory in candidates:
        candidate = assemble(Memory, system, memory, [trajectory], memory.meta, memory.weights)
        verdict = validation.judge(candidate, trajectory.states)
        if verdict.score >= validation.passed:
            validation.accept(verdict)
            memory, added = candidate, added + 1
    clock.append(time.perf_counter())
    entry = {
        "round": round_index,
        "failures": int(np.count_nonzero(~ok)),
        "solves": len(plans),
        "kept": len(candidates),
        "added": added,
        "validation": validation.passed,
        "validation_runs_simulated": validation.simulated - simulated,
        "phase_seconds": dict(
            zip(("probes", "solves", "acceptance"), np.diff(clock).tolist(), strict=True)
        ),
    }
    return memory, entry


def _solutions(memory: Memory) -> int:
    """The number of distinct solutions in ``memory``."""
    return int(np.unique(memory.solution_ids).size) if len(memory) else 0


def _with_meta(
    memory: Memory, system: System, recipe: Recipe, log: list[dict[str, Any]], began: float
) -> Memory:
    """``memory`` with its arena settings, recipe and rounds in its metadata."""
    recipe_json = {k: v for k, v in asdict(recipe).items() if k != "minutes"}
    meta = {
        **memory.meta,
        "origin": system.origin,
        "build": BuildLog(settings=system.settings()).to_json(),
        "realaigym": {
            "robot": "acrobot" if int(system.model.actuator_trnid[0, 0]) == 1 else "pendubot",
            **recipe.law,
        },
        "realaigym_growth": {
            "recipe": recipe_json,
            "minutes": recipe.minutes,
            "rounds": log,
            "seconds": time.perf_counter() - began,
        },
    }
    return memory.replace(meta=meta)


def _say(progress: bool, line: str) -> None:
    """One progress line on stderr."""
    if progress:
        print(f"realaigym grow: {line}", file=sys.stderr, flush=True)
