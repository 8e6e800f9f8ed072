"""The memory that users hold: the exemplar storage of :mod:`~mbilqr.memory.store` plus the
ways to make it (:meth:`Memory.build`), extend it (:meth:`Memory.extend`), grow it where it
fails (:meth:`Memory.grow`), add solutions computed elsewhere (:meth:`Memory.add_solutions`) and
prune it (:meth:`Memory.prune`)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import Executor
from typing import Any, TypeVar

import numpy.typing as npt

from mbilqr._core import Solution
from mbilqr.errors import InvalidArgumentError
from mbilqr.memory import builder, growth, pruning
from mbilqr.memory.assemble import assemble
from mbilqr.memory.attempt import Trajectory
from mbilqr.memory.build_log import BuildLog
from mbilqr.memory.identity import check_system
from mbilqr.memory.store import MemoryStore
from mbilqr.systems import System

__all__ = ["Memory"]

_M = TypeVar("_M", bound="Memory")


class Memory(MemoryStore):
    """An immutable memory of exemplars (see :class:`~mbilqr.memory.store.MemoryStore`) that
    can be built from a system and grown."""

    __slots__ = ()

    @classmethod
    def build(
        cls: type[_M],
        system: System,
        n_solutions: int,
        *,
        seed: int = 0,
        executor: Executor | None = None,
        progress: bool = True,
        max_attempts: int | None = None,
        path: str | os.PathLike[str] | None = None,
        batch: int | None = None,
    ) -> _M:
        """The memory of the first ``n_solutions`` iLQR solutions of ``system`` that reach the
        goal within eps, from seeded random starts (:mod:`mbilqr.memory.builder`).

        Args:
            system: the :class:`mbilqr.System` (it must pickle, as every System does).
            n_solutions: how many kept solutions (>= 1).
            seed: an integer >= 0; attempt ``i`` uses ``default_rng([seed, i])``.
            executor: any ``concurrent.futures.Executor`` (Dask:
                ``client.get_executor(pure=False)``, Ray: :class:`~mbilqr.memory.RayExecutor`);
                by default a :class:`~mbilqr.memory.WorkerPool`, one worker process a CPU,
                which works from any script, stdin or notebook.
            progress: show a tqdm bar (kept of ``n_solutions``, with the attempts tried).
            max_attempts: the most attempts to run; when they keep too few, raises
                ``AttemptsExhaustedError`` whose ``memory`` holds the solutions kept so far
                (and, with ``path``, the journal stays, so a rerun with a larger cap goes on).
            path: save the memory there, journaling each attempt to ``path + ".partial"`` so
                that a rerun after a crash resumes. An existing memory at ``path`` made by the
                same build is loaded and returned; any other file raises ``BuildMismatchError``.
            batch: attempts kept in flight (default twice the executor's workers when it says,
                else twice the CPU count); it changes the speed, never the result.

        A worker failure (an exception other than an ``MbilqrError`` of the solve, a crashed
        process) is logged on the ``mbilqr.builder`` logger, counted in the build log and
        retried up to :data:`~mbilqr.memory.builder.MAX_RETRIES` times before ``BuildError``.
        """
        options = builder.BuildOptions(executor, progress, max_attempts, path, batch)
        return builder.build(system, n_solutions, memory_class=cls, seed=seed, options=options)

    def extend(
        self: _M,
        system: System,
        n_more: int,
        *,
        seed: int | None = None,
        executor: Executor | None = None,
        progress: bool = True,
        max_attempts: int | None = None,
        path: str | os.PathLike[str] | None = None,
        batch: int | None = None,
    ) -> _M:
        """This built memory grown by ``n_more`` kept solutions, the attempts continuing after
        the last one tried with the build's seed unless ``seed`` is given (so build(n) then
        extend(m) equals build(n + m), up to the runtime log). The other arguments are those of
        :meth:`build`; ``system`` must have the build's settings, else ``BuildMismatchError``.
        """
        options = builder.BuildOptions(executor, progress, max_attempts, path, batch)
        return builder.extend(self, system, n_more, seed=seed, options=options)

    @classmethod
    def grow(
        cls: type[_M],
        system: System,
        *,
        start: MemoryStore | None = None,
        target: float = 0.99,
        confidence: float = 0.95,
        max_solutions: int = 200,
        seed: int = 0,
        weights: npt.ArrayLike | str | None = None,
        executor: Executor | None = None,
        progress: bool = True,
        path: str | os.PathLike[str] | None = None,
        batch: int | None = None,
        **settings: Any,
    ) -> _M:
        """A memory grown on ``system`` where its controller fails, until ``N`` fresh random
        starts in a row succeed, ``N`` the smallest with ``target^N <= 1 - confidence`` (so the
        failing share of the start region is below ``1 - target`` at that confidence), or
        until ``max_solutions`` (:mod:`mbilqr.memory.growth`).

        Args:
            system: the :class:`mbilqr.System`.
            start: the memory to grow (it must be of ``system``); by default a build of
                ``initial`` (10) random solutions with ``seed``.
            target, confidence: the coverage to show, each in (0, 1).
            max_solutions: the budget of solutions, the start's included.
            seed: an integer >= 0; the whole growth is the same bit for bit given it.
            weights: the metric weights: ``"q"`` for ``diag(Q) / max(diag(Q))``, ``"p"`` for
                the goal DARE's ``diag(P) / max(diag(P))``, ``"ones"``, an array (n,), or None
                (the start's own; ones for a new memory).
            executor, progress, batch: as for :meth:`build` (the iLQR solves run there).
            path: save the memory there after every round, so that rerunning the same call
                after a kill continues; a finished growth there is returned as it is.
            settings: the other :class:`~mbilqr.memory.growth.GrowthSettings` (``initial``,
                ``failures_per_round``, ``mid_run``, ``accept``, ``accept_each``,
                ``validation``, ``variant``, ``k``, ``selection``, ``steps``, ``max_rounds``).

        ``meta["growth"]`` records every round: its probes, failures, the solves tried and
        kept by kind (warm or random, from the start or mid-run), whether the acceptance rule
        let them in, and the solutions it added.
        """
        try:
            chosen = growth.GrowthSettings(
                target=target, confidence=confidence, max_solutions=max_solutions, **settings
            )
        except TypeError as err:
            raise InvalidArgumentError(f"Memory.grow: {err}") from err
        options = builder.BuildOptions(executor, progress, None, path, batch)
        return growth.grow(
            system,
            memory_class=cls,
            start=start,
            seed=seed,
            settings=chosen,
            weights=weights,
            options=options,
        )

    def add_solutions(self: _M, system: System, solutions: Sequence[Solution]) -> _M:
        """This memory with the exemplars of ``solutions`` (``mbilqr.Solution`` objects solved
        with ``time_independent=True`` on ``system``, e.g. by ``system.solve``) appended, under
        new solution ids after the largest so far and steps ``0..H-1``. ``system`` must be the
        memory's (SystemMismatchError otherwise); ``meta["added"]`` counts what was added."""
        check_system(self, system)
        trajectories = []
        for i, sol in enumerate(solutions):
            trajectory = Trajectory.of(sol)
            if trajectory is None:
                raise InvalidArgumentError(
                    f"solution {i} has no TI law; solve it with time_independent=True"
                )
            trajectories.append(trajectory)
        meta = {**self.meta, "added": int(self.meta.get("added", 0)) + len(trajectories)}
        return assemble(type(self), system, self, trajectories, meta, self.weights)

    def prune(
        self: _M,
        system: System,
        *,
        tolerance: float = 0.005,
        method: str = "redundancy",
        seed: int = 0,
        executor: Executor | None = None,
        **settings: Any,
    ) -> _M:
        """This memory with the exemplars removed that ``method`` finds redundant, while the
        success and held rates of its controller on held-out starts stay within ``tolerance``
        of this memory's: ``success' >= success - tolerance`` and ``held' >= held - tolerance``
        on the same starts (:mod:`mbilqr.memory.pruning`).

        Args:
            system: the memory's :class:`mbilqr.System` (SystemMismatchError otherwise).
            tolerance: the rate the pruned memory may lose, in [0, 1).
            method: ``"redundancy"`` (the condensed-nearest-neighbour rule on the control law),
                ``"trajectories"`` (whole solutions the rest covers, greedily in batches),
                ``"segments"`` (the same, then pieces of ``segment_steps`` steps) or
                ``"none"`` (only the goal tails).
            seed: an integer >= 0: the validation starts ``default_rng([seed, 6, 0])``, the
                confirmation starts ``default_rng([seed, 6, 3])``, the order of the redundancy
                rule, the basin's samples.
            executor: runs the candidates' evaluations (one task each); None runs them here.
                The result does not depend on it.
            settings: the other :class:`~mbilqr.memory.pruning.PruneSettings` (``variant``,
                ``basin_tails``, ``validation``, ``candidates``, ``radius``, ``deltas``,
                ``batches``, ``steps``, ``basin_samples``, ``clip``, ``segment_steps``,
                ``confirmation``).

        ``meta["pruning"]`` records which exemplars were removed and why, and every candidate's
        validation score.
        """
        try:
            chosen = pruning.PruneSettings(tolerance=tolerance, method=method, **settings)
        except TypeError as err:
            raise InvalidArgumentError(f"Memory.prune: {err}") from err
        result = pruning.prune(system, self, settings=chosen, seed=seed, executor=executor)
        return result.memory  # type: ignore[return-value]

    @property
    def build_log(self) -> BuildLog | None:
        """The typed build log (``meta["build"]``), or None for a memory not made by a build."""
        return BuildLog.from_json(self.meta["build"]) if "build" in self.meta else None
