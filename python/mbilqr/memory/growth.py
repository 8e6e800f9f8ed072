"""Growing a memory where its controller fails, until a stated coverage is shown.

After simulation-based LQR-trees (Reist & Tedrake 2010) and trajectory libraries (Stolle &
Atkeson 2006): each round draws fresh random starts (*probes*) from the system's start region
and runs the memory's controller on them in lockstep (:func:`mbilqr.evaluate`). From the first
failures it runs iLQR again, from the failed start and from the state halfway along the failed
run, each warm-started from the controls the memory applied there and, as in the paper, from
random controls; the solutions that end within eps are added. With the acceptance rule a round's
solutions stay only if they do not lower success on a fixed set of validation starts, drawn
once, which the planning never sees (with ``validation=0``, on the round's own probes, which
favour the solutions planned from them); with ``accept_each`` (the default) each solution in
turn stays only if it does not lower it. A probe succeeds when
its run is *held* (inside eps for the whole last second, which implies the paper's criterion of
ending within eps), or with ``criterion="success"`` when it ends within eps.

**Stopping rule.** Growth stops when every one of a round's ``N`` probes succeeds, with ``N`` the
smallest integer with ``target^N <= 1 - confidence``: were the failing share of the region above
``1 - target``, ``N`` successes in a row would happen with probability below ``1 - confidence``
(for 95 % this is the rule of three, ``N ~ 3 / (1 - target)``). It also stops at
``max_solutions`` or ``max_rounds``.

**Determinism.** Round ``r`` draws its probes from ``default_rng([seed, 1, r])`` and the random
controls of its ``j``-th task from ``default_rng([seed, 2, r, j])``, the validation starts from
``default_rng([seed, 4, 0])``; the solves run on any
executor and are used in task order. So the grown memory is the same bit for bit for any
executor. With ``path``, the memory is saved after every round (its growth log included) and a
rerun of the same call continues from the last saved round.
"""

from __future__ import annotations

import math
import pickle
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from mbilqr.checks import count
from mbilqr.checks import seed as check_seed
from mbilqr.controllers import SELECTIONS, VARIANTS, MemoryController, goal_linearization
from mbilqr.errors import BuildMismatchError, InvalidArgumentError
from mbilqr.evaluation import Evaluation, evaluate
from mbilqr.memory.assemble import assemble, next_solution_id
from mbilqr.memory.attempt import Attempt, Trajectory, solve_attempt
from mbilqr.memory.builder import BuildOptions, build, saved_memory
from mbilqr.memory.identity import check_system
from mbilqr.memory.runner import AttemptRunner
from mbilqr.memory.store import MemoryStore
from mbilqr.systems import System

__all__ = [
    "GROWTH_FORMAT",
    "GrowthSettings",
    "grow",
    "metric_weights",
    "p_weights",
    "probes_needed",
    "q_weights",
]

_M = TypeVar("_M", bound=MemoryStore)
FloatArray = npt.NDArray[np.float64]

GROWTH_FORMAT = 2
"""The version of the growth log's layout (``meta["growth"]``); 2 added the settings
``validation``, ``accept_each``, ``k`` and ``selection``."""

_PROBES, _CONTROLS, _VALIDATION = 1, 2, 4


def probes_needed(target: float, confidence: float) -> int:
    """The smallest ``N`` with ``target^N <= 1 - confidence`` (module docs)."""
    return math.ceil(math.log(1.0 - confidence) / math.log(target))


def q_weights(system: System) -> FloatArray:
    """The metric weights ``diag(Q) / max(diag(Q))``: the state cost's own scaling."""
    diagonal: FloatArray = np.diag(system.Q).astype(np.float64)
    return diagonal / float(diagonal.max())


def p_weights(system: System) -> FloatArray:
    """The metric weights ``diag(P) / max(diag(P))`` of the goal DARE's ``P``: the scaling of
    the LQR cost-to-go at the goal."""
    _, _, P, _ = goal_linearization(system)
    diagonal: FloatArray = np.diag(P).astype(np.float64)
    return diagonal / float(diagonal.max())


def _ones(system: System) -> FloatArray:
    """The plain Euclidean metric's weights."""
    return np.ones(system.state_dim)


def metric_weights(
    system: System, weights: npt.ArrayLike | str | None, default: npt.ArrayLike | None = None
) -> FloatArray:
    """Metric weights from a name (``"q"``: :func:`q_weights`, ``"p"``: :func:`p_weights`,
    ``"ones"``), an array (n,), or None (``default``, ones when None)."""
    if isinstance(weights, str):
        named = {"q": q_weights, "p": p_weights, "ones": _ones}
        if weights not in named:
            raise InvalidArgumentError(
                f"weights must be one of {sorted(named)}, an array or None, got {weights!r}"
            )
        return np.asarray(named[weights](system), dtype=np.float64)
    if weights is None:
        return np.ones(system.state_dim) if default is None else np.asarray(default, float)
    array = np.asarray(weights, dtype=np.float64)
    if array.shape != (system.state_dim,):
        raise InvalidArgumentError(
            f"weights must have shape ({system.state_dim},), got {array.shape}"
        )
    return array


@dataclass(frozen=True)
class GrowthSettings:
    """What growth aims for and how it plans (module docs).

    ``target`` is the success share to show at ``confidence``; ``max_solutions`` and
    ``max_rounds`` are the budgets; ``initial`` random solutions start a growth from nothing;
    ``failures_per_round`` failed probes are planned from per round (from the start and, with
    ``mid_run``, from halfway along the run); ``accept`` turns the acceptance rule on,
    ``accept_each`` applies it to each solution in turn instead of to the round's solutions
    together, and it judges on ``validation`` fixed validation starts (None:
    ``max(300, N)`` with ``N`` the probes per round; 0: on the round's probes instead);
    ``variant``, ``k`` and ``selection`` (``"nearest"``, or ``"value"``: the one of the ``k``
    nearest of lowest predicted cost-to-go) are the controller grown for, the one its probes
    run; ``steps`` the closed-loop length (2H by default);
    ``criterion`` is what a probe must achieve, ``"held"`` or ``"success"``.
    """

    target: float = 0.99
    confidence: float = 0.95
    max_solutions: int = 200
    max_rounds: int = 100
    initial: int = 10
    failures_per_round: int = 8
    mid_run: bool = True
    accept: bool = True
    accept_each: bool = True
    validation: int | None = None
    variant: str = "C-TI-FF"
    k: int = 1
    selection: str = "nearest"
    steps: int | None = None
    criterion: str = "held"

    def check(self) -> None:
        """InvalidArgumentError for a target or confidence outside (0, 1), a budget below 1
        or an unknown variant or selection."""
        for name in ("target", "confidence"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, float | int) or not 0 < value < 1:
                raise InvalidArgumentError(f"{name} must be in (0, 1), got {value!r}")
        for name in ("max_solutions", "max_rounds", "initial", "failures_per_round", "k"):
            count(name, getattr(self, name))
        if self.validation is not None:
            count("validation", self.validation, minimum=0)
        if self.steps is not None:
            count("steps", self.steps)
        if self.initial > self.max_solutions:
            raise InvalidArgumentError(
                f"initial ({self.initial}) must not exceed max_solutions ({self.max_solutions})"
            )
        if self.criterion not in ("held", "success"):
            raise InvalidArgumentError(
                f"criterion must be 'held' or 'success', got {self.criterion!r}"
            )
        if self.variant not in VARIANTS:
            raise InvalidArgumentError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.selection not in SELECTIONS:
            raise InvalidArgumentError(
                f"selection must be one of {SELECTIONS}, got {self.selection!r}"
            )

    def controller(self, memory: MemoryStore) -> MemoryController:
        """The controller grown for, over ``memory``."""
        return memory.controller(self.variant, self.k, selection=self.selection)

    @property
    def probes(self) -> int:
        """``N``, the probes per round (:func:`probes_needed`)."""
        return probes_needed(self.target, self.confidence)

    @property
    def validation_starts(self) -> int:
        """How many validation starts the acceptance rule judges on (0: the probes)."""
        return max(300, self.probes) if self.validation is None else self.validation


@dataclass
class _Plan:
    """The iLQR tasks of one round: start, initial controls and where they come from."""

    starts: list[FloatArray] = field(default_factory=list)
    controls: list[FloatArray] = field(default_factory=list)
    kinds: list[str] = field(default_factory=list)

    def add(self, x0: FloatArray, U0: FloatArray, kind: str) -> None:
        """One more task."""
        self.starts.append(x0)
        self.controls.append(U0)
        self.kinds.append(kind)


def _applied_controls(system: System, controller: Any, run: FloatArray, first: int) -> FloatArray:
    """The controls (H, m) the memory applied along ``run`` (steps + 1, n) from step
    ``first``, recomputed (the controller is stateless), the last repeated past the run."""
    states = run[first : first + system.horizon]
    U = np.asarray(controller.batch(np.ascontiguousarray(states)), dtype=np.float64)
    U = U.reshape(len(states), system.control_dim)
    if len(U) < system.horizon:
        U = np.vstack([U, np.repeat(U[-1:], system.horizon - len(U), axis=0)])
    return U


def _plan(
    system: System,
    controller: Any,
    result: Evaluation,
    settings: GrowthSettings,
    seed: int,
    round_index: int,
) -> _Plan:
    """The tasks from the first ``failures_per_round`` failed probes of ``result``."""
    plan = _Plan()
    assert result.trajectories is not None
    failed = np.flatnonzero(~_passed(result, settings))[: settings.failures_per_round]
    for i in failed:
        run = result.trajectories[i]
        x0 = run[0]
        plan.add(x0, _applied_controls(system, controller, run, 0), "warm-start")
        rng = np.random.default_rng([seed, _CONTROLS, round_index, len(plan.kinds)])
        plan.add(x0, system.random_controls(rng), "random-start")
        if settings.mid_run:
            middle = system.horizon // 2
            plan.add(run[middle], _applied_controls(system, controller, run, middle), "warm-mid")
    return plan


def _passed(result: Evaluation, settings: GrowthSettings) -> npt.NDArray[np.bool_]:
    """Which runs of ``result`` meet the growth's criterion."""
    return result.held if settings.criterion == "held" else result.success


def _evaluate(
    system: System, memory: MemoryStore, settings: GrowthSettings, probes: FloatArray
) -> Evaluation:
    """The grown-for controller of ``memory`` on ``probes``, with the runs kept."""
    return evaluate(
        system,
        settings.controller(memory),
        starts=probes,
        steps=settings.steps,
        latency_calls=1,
        keep_trajectories=True,
    )


def _log_header(
    system: System, settings: GrowthSettings, seed: int, weights: FloatArray
) -> dict[str, Any]:
    """What a growth depends on: a saved growth with another header is not resumed."""
    return {
        "format": GROWTH_FORMAT,
        "seed": seed,
        "settings": asdict(settings),
        "system": system.settings(),
        "weights": weights.tolist(),
    }


def _resume(
    memory_class: type[_M], path: Path | None, header: dict[str, Any]
) -> tuple[_M, list[dict[str, Any]], list[float], bool] | None:
    """The memory saved at ``path`` by this very growth, its rounds, their wall times and
    whether it finished; None when there is none; BuildMismatchError when ``path`` holds
    something else."""
    memory = saved_memory(memory_class, path)
    if memory is None:
        return None
    log = memory.meta.get("growth")
    if not isinstance(log, dict) or {k: log.get(k) for k in header} != header:
        raise BuildMismatchError(
            f"{path} already holds a memory that is not this growth (another system, seed or "
            f"settings); remove it or choose another path"
        )
    return memory, list(log["rounds"]), list(log["runtime"]["seconds"]), bool(log["finished"])


def _with_log(
    memory: _M,
    header: dict[str, Any],
    rounds: list[dict[str, Any]],
    seconds: list[float],
    finished: bool,
) -> _M:
    """``memory`` with its growth log in ``meta["growth"]``: the rounds, whether it finished,
    and the wall time of each round under ``runtime`` (the one part that varies between runs,
    dropped by :func:`mbilqr.memory.strip_runtime`)."""
    log = {**header, "rounds": rounds, "finished": finished, "runtime": {"seconds": seconds}}
    return memory.replace(meta={**memory.meta, "growth": log})


def _start(
    memory_class: type[_M],
    system: System,
    start: MemoryStore | None,
    settings: GrowthSettings,
    seed: int,
    options: BuildOptions,
) -> _M:
    """The memory growth begins from: ``start``, or a build of ``initial`` solutions."""
    if start is not None:
        check_system(start, system)
        return memory_class.from_bytes(start.to_bytes())
    quiet = BuildOptions(options.executor, options.progress, None, None, options.batch)
    return build(system, settings.initial, memory_class=memory_class, seed=seed, options=quiet)


def _round(
    system: System,
    memory: _M,
    runner: AttemptRunner,
    tasks: dict[int, tuple[Any, ...]],
    settings: GrowthSettings,
    seed: int,
    round_index: int,
) -> tuple[_M, dict[str, Any], bool]:
    """One round: probe, plan from the failures, solve, accept. The memory after it, its
    log entry, and whether the probes all succeeded."""
    rng = np.random.default_rng([seed, _PROBES, round_index])
    probes = system.sample_starts(settings.probes, rng)
    before = _evaluate(system, memory, settings, probes)
    entry: dict[str, Any] = {
        "round": round_index,
        "probes": len(probes),
        "failures": int(np.count_nonzero(~_passed(before, settings))),
        "unstable": int(np.count_nonzero(before.unstable_step >= 0)),
        "success_before": float(np.mean(_passed(before, settings))),
    }
    if _passed(before, settings).all():
        return memory, entry, True
    controller = settings.controller(memory)
    plan = _plan(system, controller, before, settings, seed, round_index)
    first = max(tasks, default=-1) + 1
    blob = pickle.dumps(system)
    for j, (x0, U0) in enumerate(zip(plan.starts, plan.controls, strict=True)):
        tasks[first + j] = (blob, first + j, x0, U0)
    attempts = runner.run_all(range(first, first + len(plan.kinds)))
    judge, judged = probes, int(np.count_nonzero(_passed(before, settings)))
    if settings.validation_starts and settings.accept and any(a.kept for a in attempts):
        judge, judged = _validation(system, memory, settings, seed)
        entry["validation_before"] = judged / len(judge)
    memory, added = _accepted(system, memory, attempts, plan.kinds, settings, judge, judged)
    entry.update(added)
    return memory, entry, False


def _validation(
    system: System, memory: MemoryStore, settings: GrowthSettings, seed: int
) -> tuple[FloatArray, int]:
    """The validation starts and how many of them ``memory`` passes."""
    rng = np.random.default_rng([seed, _VALIDATION, 0])
    starts = system.sample_starts(settings.validation_starts, rng)
    passed = _passed(_evaluate(system, memory, settings, starts), settings)
    return starts, int(np.count_nonzero(passed))


def _accepted(
    system: System,
    memory: _M,
    attempts: Sequence[Attempt],
    kinds: Sequence[str],
    settings: GrowthSettings,
    judge: FloatArray,
    judged: int,
) -> tuple[_M, dict[str, Any]]:
    """``memory`` with the kept solutions of ``attempts`` (within the budget) when the
    acceptance rule lets them in (the candidate passes at least the ``judged`` starts of
    ``judge`` that ``memory`` passes), and what the round's log records of it."""
    room = settings.max_solutions - _solutions(memory)
    kept = [(a.trajectory, kind) for a, kind in zip(attempts, kinds, strict=True) if a.kept]
    kept = kept[: max(room, 0)]
    tried = {kind: kinds.count(kind) for kind in dict.fromkeys(kinds)}
    kept_by = {kind: sum(k == kind for _, k in kept) for kind in tried}
    log: dict[str, Any] = {"tried": tried, "kept": kept_by, "accepted": False, "added": 0}
    if not kept:
        return memory, log
    if settings.accept and settings.accept_each:
        return _accepted_each(system, memory, kept, settings, judge, judged, log)
    trajectories: list[Trajectory] = [t for t, _ in kept if t is not None]
    first_id = next_solution_id(memory)
    candidate = assemble(type(memory), system, memory, trajectories, memory.meta, memory.weights)
    after = _evaluate(system, candidate, settings, judge) if settings.accept else None
    log["success_after"] = None if after is None else float(np.mean(_passed(after, settings)))
    if after is not None and np.count_nonzero(_passed(after, settings)) < judged:
        return memory, log
    origins = [{"id": first_id + j, "kind": kind} for j, (_, kind) in enumerate(kept)]
    log.update(accepted=True, added=len(trajectories), solutions=origins)
    return candidate, log


def _accepted_each(
    system: System,
    memory: _M,
    kept: Sequence[tuple[Trajectory | None, str]],
    settings: GrowthSettings,
    judge: FloatArray,
    judged: int,
    log: dict[str, Any],
) -> tuple[_M, dict[str, Any]]:
    """The acceptance rule per solution: in task order, each kept solution is added to the
    memory so far when that passes at least as many starts of ``judge`` as it did without it
    (``judged`` at first); ``log["judged_each"]`` holds each candidate's pass share."""
    origins: list[dict[str, Any]] = []
    shares: list[float] = []
    for trajectory, kind in kept:
        if trajectory is None:
            continue
        first_id = next_solution_id(memory)
        candidate = assemble(
            type(memory), system, memory, [trajectory], memory.meta, memory.weights
        )
        passes = int(
            np.count_nonzero(_passed(_evaluate(system, candidate, settings, judge), settings))
        )
        shares.append(passes / len(judge))
        if passes >= judged:
            memory, judged = candidate, passes
            origins.append({"id": first_id, "kind": kind})
    log.update(
        judged_each=shares,
        success_after=judged / len(judge),
        accepted=bool(origins),
        added=len(origins),
        solutions=origins,
    )
    return memory, log


def _solutions(memory: MemoryStore) -> int:
    """The number of distinct solutions in ``memory``."""
    return int(np.unique(memory.solution_ids).size)


def grow(
    system: System,
    *,
    memory_class: type[_M],
    start: MemoryStore | None = None,
    seed: int,
    settings: GrowthSettings,
    weights: npt.ArrayLike | str | None,
    options: BuildOptions,
) -> _M:
    """A ``memory_class`` grown on ``system`` until the stopping rule holds (module docs);
    :meth:`mbilqr.Memory.grow` documents the arguments."""
    if not isinstance(system, System):
        raise InvalidArgumentError(f"system must be an mbilqr.System, got {type(system).__name__}")
    seed = check_seed("seed", seed)
    settings.check()
    options.check()
    path = Path(options.path) if options.path is not None else None
    metric = metric_weights(system, weights, None if start is None else start.weights)
    header = _log_header(system, settings, seed, metric)
    resumed = _resume(memory_class, path, header)
    if resumed is not None and resumed[3]:
        return resumed[0]
    if resumed is not None:
        memory, rounds, seconds = resumed[0], resumed[1], resumed[2]
    else:
        memory = _start(memory_class, system, start, settings, seed, options).replace(
            weights=metric
        )
        rounds, seconds = [], []
    return _loop(system, memory, (rounds, seconds), header, settings, seed, options, path)


def _loop(
    system: System,
    memory: _M,
    log: tuple[list[dict[str, Any]], list[float]],
    header: dict[str, Any],
    settings: GrowthSettings,
    seed: int,
    options: BuildOptions,
    path: Path | None,
) -> _M:
    """The rounds after those of ``log`` (rounds, their seconds), until the stopping rule or a
    budget ends them."""
    rounds, seconds = log
    tasks: dict[int, tuple[Any, ...]] = {}
    runner = AttemptRunner(lambda i: (solve_attempt, tasks[i]), options.executor, options.batch)
    finished = False
    try:
        while not finished:
            covered = False
            if len(rounds) < settings.max_rounds:
                began = time.perf_counter()
                memory, entry, covered = _round(
                    system, memory, runner, tasks, settings, seed, len(rounds)
                )
                rounds.append({**entry, "solutions_total": _solutions(memory)})
                seconds.append(time.perf_counter() - began)
            finished = (
                covered
                or len(rounds) >= settings.max_rounds
                or _solutions(memory) >= settings.max_solutions
            )
            memory = _with_log(memory, header, rounds, seconds, finished)
            if path is not None:
                memory.save(path, overwrite=True)
            if options.progress:
                _report(rounds[-1] if rounds else {}, settings)
    finally:
        runner.close()
    return memory


def _report(entry: dict[str, Any], settings: GrowthSettings) -> None:
    """One line per round on stderr."""
    if not entry:
        return
    print(
        f"grow round {entry['round']}: {entry['failures']} of {entry['probes']} probes failed "
        f"(success {100 * entry['success_before']:.1f} %), added {entry.get('added', 0)}, "
        f"{entry['solutions_total']} solutions (target {settings.target} over "
        f"{settings.probes} probes)",
        file=sys.stderr,
    )
