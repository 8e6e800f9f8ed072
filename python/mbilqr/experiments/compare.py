"""The comparison behind ``mbilqr compare``: the controllers a user would pick instead of a
memory, side by side on the same starts, undisturbed and under disturbances.

For each system, :func:`compare` makes every requested controller (:data:`CONTROLLERS`), draws
``tests`` starts with ``system.sample_starts(tests, seed)`` (a stateful controller, an MPC, is
run on the first ``slow_tests`` of them), and evaluates each controller on them under each
condition: ``nominal`` and every size of every requested disturbance
(:class:`~mbilqr.evaluation.Disturbance`). A row holds the success and held rates with their
95 % Wilson intervals, the median closed-loop cost, the per-step latency (median and p99, timed
in the nominal condition only, on a fresh copy of a stateful controller replaying its runs) and
the offline compute the controller needed (the memory's build time from its log; the basin
verification for the energy swing-up; the DARE for LQR; none for MPC).

It writes ``results.json``, ``results.csv``, ``report.md``, and per system ``bars_<name>.png``
(success and latency, log scale) and, with disturbances, ``robustness_<name>.png`` (success
against disturbance size, one line per controller). Everything is deterministic given the seed
except the timings.
"""

from __future__ import annotations

import csv
import json
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mbilqr.controllers import (
    BasinSwitch,
    ControllerProtocol,
    GoalLqr,
    IlqrExpert,
    IlqrMpc,
    MemoryWarmMpc,
    MlpPolicy,
    UprightSwitch,
    dagger,
    fit_mlp,
    swing_up,
)
from mbilqr.errors import InvalidArgumentError
from mbilqr.evaluation import KINDS, Disturbance, Evaluation, evaluate, verify_basin, wilson
from mbilqr.experiments.compare_report import write_compare_report
from mbilqr.memory import MemoryStore
from mbilqr.systems import System

__all__ = [
    "CONTROLLERS",
    "DEFAULTS",
    "DEFAULT_SIZES",
    "NOMINAL_SIZE",
    "ControllerSpec",
    "compare",
    "conditions",
    "make_controller",
]

CONTROLLERS = ("lqr", "energy", "mpc", "warm-mpc", "memory", "mlp", "mlp-dagger")
"""The controllers :func:`compare` can make, by name: LQR at the goal, the energy swing-up with
an LQR catch (inside the verified basin, ``catch=basin``, the pendulum's default, or by the
pole's angle and rate, ``catch=upright``, the cart-pole's: :data:`UPRIGHT`), online iLQR MPC,
MPC warm-started from the memory, the memory's own controller, and an MLP fitted to the
memory's controller on its exemplar states, directly or with one DAgger round (these two need
scikit-learn and are not in the default set)."""

DEFAULTS = CONTROLLERS[:5]
"""The controllers compared when none are named."""

UPRIGHT = {"angle": 0.7, "rate": 4.0}
"""The default catch region of ``energy:catch=upright``: the pole within 0.7 rad of upright and
turning slower than 4 rad/s (the best of benches/energy_grid.py's grid on the cart-pole)."""

DEFAULT_SIZES: dict[str, tuple[float, ...]] = {
    "noise": (0.05, 0.1, 0.2),
    "observation": (0.01, 0.03, 0.1),
    "push": (0.5, 1.0, 2.0),
    "mass": (0.8, 1.25, 1.5),
    "length": (0.9, 1.1, 1.2),
    "damping": (0.5, 2.0, 4.0),
}
"""The sizes of each disturbance kind when the command names a kind without sizes."""

NOMINAL_SIZE = {
    "noise": 0.0,
    "observation": 0.0,
    "push": 0.0,
    "mass": 1.0,
    "length": 1.0,
    "damping": 1.0,
}
"""The size of each kind that disturbs nothing (where a robustness curve starts)."""


def _flag(text: str) -> bool:
    """``1``/``true``/``yes`` or ``0``/``false``/``no``; ValueError otherwise."""
    answers = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}
    if text.lower() not in answers:
        raise ValueError(text)
    return answers[text.lower()]


_MPC: dict[str, Callable[[str], Any]] = {
    "horizon": int,
    "iterations": int,
    "first_iterations": int,
    "feedback": _flag,
    "final_gains": _flag,
    "carry_mu": _flag,
}
_OPTIONS: dict[str, dict[str, Callable[[str], Any]]] = {
    "lqr": {},
    "energy": {
        "gain": float,
        "energy_gain": float,
        "centring": float,
        "damping": float,
        "samples": int,
        "catch": str,
        "angle": float,
        "rate": float,
    },
    "mpc": _MPC,
    "warm-mpc": {**_MPC, "variant": str, "terminal": str},
    "memory": {"variant": str},
    "mlp": {"max_iter": int, "variant": str},
    "mlp-dagger": {
        "max_iter": int,
        "variant": str,
        "starts": int,
        "expert": str,
        "every": int,
        "iterations": int,
    },
}
_LATENCY_CALLS = {False: 1000, True: 300}


@dataclass(frozen=True)
class ControllerSpec:
    """A controller by name with its options, written ``name[:key=value,...]``, e.g.
    ``mpc:horizon=40,iterations=1``; ``label`` is that text."""

    name: str
    options: tuple[tuple[str, Any], ...] = ()

    @classmethod
    def parse(cls, text: str) -> ControllerSpec:
        """The spec of ``text``; InvalidArgumentError for an unknown name, option or value."""
        name, _, rest = text.partition(":")
        if name not in _OPTIONS:
            raise InvalidArgumentError(
                f"unknown controller {name!r}; known: {', '.join(CONTROLLERS)}"
            )
        options = []
        for item in filter(None, rest.split(",")):
            key, equals, value = item.partition("=")
            if not equals or key not in _OPTIONS[name]:
                known = ", ".join(_OPTIONS[name]) or "none"
                raise InvalidArgumentError(
                    f"{text!r}: expected key=value with a key of {name} ({known}), got {item!r}"
                )
            try:
                options.append((key, _OPTIONS[name][key](value)))
            except ValueError:
                raise InvalidArgumentError(f"{text!r}: bad value for {key}: {value!r}") from None
        return cls(name, tuple(options))

    @property
    def label(self) -> str:
        """``name[:key=value,...]``."""
        if not self.options:
            return self.name
        return self.name + ":" + ",".join(f"{k}={v}" for k, v in self.options)


@dataclass(frozen=True)
class Made:
    """A controller made for a comparison, and the offline seconds that making it took (or
    that the memory it uses took to build)."""

    label: str
    controller: ControllerProtocol
    offline_s: float


def _memory_seconds(memory: MemoryStore) -> float:
    """The build (and growth) time that the memory's logs record, 0 when they record none."""
    build = memory.meta.get("build", {}).get("runtime", {}).get("seconds", 0.0)
    growth = memory.meta.get("growth", {}).get("runtime", {}).get("seconds", [])
    return float(build) + float(sum(growth))


def _needs(memory: MemoryStore | None, name: str) -> MemoryStore:
    """``memory``, or InvalidArgumentError naming the controller that needs one."""
    if memory is None:
        raise InvalidArgumentError(f"the controller {name!r} needs a memory (--memory)")
    return memory


_WARM_SHARE = {"qf": 4, "value": 16}
"""The default horizon of ``warm-mpc`` as a share of H, by terminal: with the value terminal,
1/16 kept plain MPC's success on both built-in systems (docs/compare.md)."""


def make_controller(
    spec: ControllerSpec,
    system: System,
    memory: MemoryStore | None,
    seed: int = 0,
    executor: Executor | None = None,
) -> Made:
    """The controller of ``spec`` on ``system`` (module docs). MPC horizons default to H / 2
    (plain) and, warm-started, to H / 16 with the memory's value as the terminal cost
    (``terminal=value``) where the memory stores value terms, else H / 4 with the task's
    ``Qf``; one iteration a step; the memory's variant is C-TI-FF;
    ``executor`` runs the iLQR expert's solves of ``mlp-dagger:expert=ilqr``."""
    options = dict(spec.options)
    began = time.perf_counter()
    controller: ControllerProtocol
    offline = 0.0
    if spec.name == "lqr":
        controller = GoalLqr(system)
    elif spec.name == "energy":
        controller = _energy(system, options, seed)
    elif spec.name == "mpc":
        controller = IlqrMpc(system, **{"horizon": max(1, system.horizon // 2), **options})
    elif spec.name == "warm-mpc":
        stored = _needs(memory, spec.name)
        variant = options.pop("variant", "C-TI-FF")
        terminal = options.pop("terminal", "value" if stored.values is not None else "qf")
        horizon = options.pop("horizon", max(1, system.horizon // _WARM_SHARE.get(terminal, 4)))
        controller = MemoryWarmMpc(
            system, stored.controller(variant), horizon, terminal=terminal, memory=stored, **options
        )
        offline = _memory_seconds(stored)
    elif spec.name == "memory":
        stored = _needs(memory, spec.name)
        controller = stored.controller(options.get("variant", "C-TI-FF"))
        offline = _memory_seconds(stored)
    else:
        stored = _needs(memory, spec.name)
        controller = _mlp(spec.name, system, stored, options, seed, executor)
        offline = _memory_seconds(stored)
    return Made(spec.label, controller, offline + time.perf_counter() - began)


def _energy(system: System, options: dict[str, Any], seed: int) -> BasinSwitch:
    """The energy swing-up of ``system`` with its LQR catch (:data:`CONTROLLERS`)."""
    kinds = system.joint_names  # one hinge: the pendulum; a slide and a hinge: the cart-pole
    catch = options.pop("catch", "upright" if len(kinds) == 2 else "basin")
    region = {key: options.pop(key, UPRIGHT[key]) for key in UPRIGHT}
    samples = options.pop("samples", 500)
    swing = swing_up(system, **options)
    if catch == "upright":
        return UprightSwitch(GoalLqr(system), swing, system, kinds[-1], **region)
    if catch != "basin":
        raise InvalidArgumentError(f"energy: catch must be basin or upright, got {catch!r}")
    basin = verify_basin(system, samples=samples, seed=seed)
    return BasinSwitch(GoalLqr(system), basin.rho, swing)


def _mlp(
    name: str,
    system: System,
    memory: MemoryStore,
    options: dict[str, Any],
    seed: int,
    executor: Executor | None,
) -> MlpPolicy:
    """The MLP fitted to the memory's controller on its exemplar states; with ``mlp-dagger``,
    after one DAgger round from ``starts`` (default 100) starts of ``default_rng([seed, 7])``
    whose visited states (every ``every``-th step's, default 1) are labelled by the memory's
    controller (``expert=memory``, the default) or by :class:`IlqrExpert` guided by it
    (``expert=ilqr``, ``iterations`` per solve, the task's cap by default)."""
    expert = memory.controller(options.pop("variant", "C-TI-FF"))
    if name == "mlp":
        return fit_mlp(
            memory.states,
            expert.batch(memory.states),
            system.lower,
            system.upper,
            seed=seed,
            **options,
        )
    starts = system.sample_starts(options.pop("starts", 100), np.random.default_rng([seed, 7]))
    labels = expert.batch(memory.states)
    teacher = _dagger_expert(system, expert, options, executor)
    return dagger(system, teacher, memory.states, starts, labels=labels, seed=seed, **options)


def _dagger_expert(
    system: System,
    memory_law: ControllerProtocol,
    options: dict[str, Any],
    executor: Executor | None,
) -> ControllerProtocol:
    """The expert of ``mlp-dagger``'s round: ``expert=memory`` (the memory's law) or
    ``expert=ilqr`` (:class:`IlqrExpert` guided by it); InvalidArgumentError otherwise."""
    kind = options.pop("expert", "memory")
    iterations = options.pop("iterations", None)
    if kind == "memory":
        return memory_law
    if kind != "ilqr":
        raise InvalidArgumentError(f"mlp-dagger: expert must be memory or ilqr, got {kind!r}")
    return IlqrExpert(system, guide=memory_law, iterations=iterations, executor=executor)


def conditions(disturbances: Mapping[str, Sequence[float]]) -> list[tuple[str, float]]:
    """``("nominal", 0)`` then ``(kind, size)`` for every requested size."""
    out: list[tuple[str, float]] = [("nominal", 0.0)]
    for kind, sizes in disturbances.items():
        if kind not in KINDS:
            raise InvalidArgumentError(f"unknown disturbance {kind!r}; known: {', '.join(KINDS)}")
        out += [(kind, float(size)) for size in sizes]
    return out


def _row(system: System, made: Made, kind: str, size: float, result: Evaluation) -> dict[str, Any]:
    """One row of results.json."""
    n = result.n_tests
    won, held = int(result.success.sum()), int(result.held.sum())
    latency = result.latency
    return {
        "system": system.name,
        "controller": made.label,
        "condition": kind,
        "size": size,
        "tests": n,
        "steps": result.steps,
        "success_rate": result.success_rate,
        "success_ci95": list(wilson(won, n)),
        "held_rate": result.held_rate,
        "held_ci95": list(wilson(held, n)),
        "median_cost": result.summary()["median_cost"],
        "latency_median_us": None if latency is None else latency.median_us,
        "latency_p99_us": None if latency is None else latency.p99_us,
        "latency_calls": 0 if latency is None else latency.calls,
        "offline_s": made.offline_s,
        "unstable": int((result.unstable_step >= 0).sum()),
        "wall_s": result.wall_s,
    }


def _evaluate_all(
    system: System,
    made: Made,
    todo: list[tuple[str, float]],
    tests: int,
    slow_tests: int,
    seed: int,
    steps: int | None,
    progress: bool,
    executor: Executor | None,
) -> list[dict[str, Any]]:
    """The rows of one controller on one system under every condition (a stateful
    controller's episodes on ``executor`` when one is given)."""
    slow = bool(made.controller.stateful)
    starts = system.sample_starts(min(tests, slow_tests) if slow else tests, seed)
    rows = []
    for kind, size in todo:
        disturbance = None if kind == "nominal" else Disturbance.of(kind, size)
        result = evaluate(
            system,
            made.controller,
            starts=starts,
            seed=seed,
            steps=steps,
            latency_calls=_LATENCY_CALLS[slow] if kind == "nominal" else 0,
            disturbance=disturbance,
            progress=progress,
            executor=executor,
        )
        rows.append(_row(system, made, kind, size, result))
    return rows


def compare(
    systems: Sequence[tuple[System, MemoryStore | None]],
    out: str | Path,
    *,
    controllers: Sequence[str] | None = None,
    tests: int = 1000,
    slow_tests: int = 200,
    disturbances: Mapping[str, Sequence[float]] | None = None,
    seed: int = 0,
    steps: int | None = None,
    progress: bool = False,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Compares controllers on each ``(system, memory)`` and writes the results to ``out``
    (module docs). ``controllers`` are :class:`ControllerSpec` texts (default: every one of
    :data:`DEFAULTS` that applies: the memory's two only with a memory, the energy swing-up only
    where one is derived); ``disturbances`` maps a kind of :data:`~mbilqr.evaluation.KINDS` to
    its sizes; ``executor`` runs the stateful controllers' (MPC's) episodes on its workers
    (:func:`mbilqr.evaluate`; the same results as without). Returns the content of
    results.json."""
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    todo = conditions(disturbances or {})
    began = time.perf_counter()
    rows: list[dict[str, Any]] = []
    skipped: list[dict[str, str]] = []
    for system, memory in systems:
        for made in _made(system, memory, controllers, seed, skipped, executor):
            rows += _evaluate_all(
                system, made, todo, tests, slow_tests, seed, steps, progress, executor
            )
    summary = {
        "seed": seed,
        "tests": tests,
        "slow_tests": slow_tests,
        "disturbances": {kind: list(sizes) for kind, sizes in (disturbances or {}).items()},
        "rows": rows,
        "skipped": skipped,
        "wall_s": time.perf_counter() - began,
    }
    (folder / "results.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    _write_csv(folder / "results.csv", rows)
    _figures(folder, summary)
    write_compare_report(folder / "report.md", summary)
    return summary


def _made(
    system: System,
    memory: MemoryStore | None,
    controllers: Sequence[str] | None,
    seed: int,
    skipped: list[dict[str, str]],
    executor: Executor | None = None,
) -> list[Made]:
    """The controllers to compare on ``system``: the requested ones, or every one that applies
    (an inapplicable default is recorded in ``skipped`` with its reason)."""
    if controllers is not None:
        return [
            make_controller(ControllerSpec.parse(c), system, memory, seed, executor)
            for c in controllers
        ]
    made = []
    for name in DEFAULTS:
        try:
            made.append(make_controller(ControllerSpec(name), system, memory, seed))
        except InvalidArgumentError as err:
            skipped.append({"system": system.name, "controller": name, "reason": str(err)})
    return made


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """results.csv: one line per row, the intervals as two columns each."""
    columns = [k for k in rows[0] if not k.endswith("_ci95")] if rows else []
    header = [*columns, "success_low", "success_high", "held_low", "held_high"]
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow([row[c] for c in columns] + [*row["success_ci95"], *row["held_ci95"]])


def _figures(folder: Path, summary: dict[str, Any]) -> None:
    """bars_<system>.png and robustness_<system>.png (matplotlib imported here only)."""
    from mbilqr.experiments import plots

    for name in dict.fromkeys(row["system"] for row in summary["rows"]):
        rows = [row for row in summary["rows"] if row["system"] == name]
        plots.compare_bars(
            [r for r in rows if r["condition"] == "nominal"], folder / f"bars_{name}.png"
        )
        if summary["disturbances"]:
            plots.robustness_curves(rows, NOMINAL_SIZE, folder / f"robustness_{name}.png")
