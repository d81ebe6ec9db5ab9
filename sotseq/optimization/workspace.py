"""The state of one optimization of a :class:`~sotseq.optimization.problem.Problem`.

A :class:`Workspace` is what solving changes, kept apart from the problem it solves:
cached evaluations, the best feasible point, the margins (grown by the dt/5 rule of
:mod:`sotseq.optimization.margins`), counters, the stop flag raised by a signal, and the
sampled collision models. :func:`sotseq.optimization.solvers.solve` makes a fresh one
unless it is given one; the refine loop (:mod:`sotseq.optimization.refine`) keeps one
across its re-solves, so that grown margins and known points carry over.
"""

from __future__ import annotations

import time

import numpy as np

from sotseq.constraints.evaluate import Constraint
from sotseq.optimization.evaluation import (
    FEASIBILITY,
    TRIAL_ERRORS,
    Evaluation,
    Interrupted,
    SampledCollisions,
    holds,
    log_failed_trial,
    simulate_and_scale,
    stacked_run,
    trial,
)
from sotseq.optimization.margins import FINER_FACTOR, broken_at_finer
from sotseq.optimization.problem import Problem

#: Evaluations kept in the cache (it is emptied when full).
CACHE_SIZE = 256


def passed(deadline: float | None) -> bool:
    """Whether a ``time.perf_counter()`` deadline has passed (None: there is none)."""
    return deadline is not None and time.perf_counter() >= deadline


class Workspace:
    """What one optimization of ``problem`` changes.

    Args:
        problem: The problem solved.

    Attributes:
        problem: The problem (never changed).
        margins: The current margin of each scaled constraint (from the problem's
            ``base_margins``; the dt/5 rule grows them).
        evaluations: Simulations run in this process.
        simulation_time: Their wall time [s].
        best: The best feasible evaluation under the current margins.
        stop_requested: Set by SIGINT/SIGTERM; the next evaluation raises
            :class:`~sotseq.optimization.evaluation.Interrupted`.
        deadline: The ``time.perf_counter()`` instant at which the solve's time limit
            passes (None: none); set by :func:`~sotseq.optimization.solvers.solve`.
    """

    def __init__(self, problem: Problem) -> None:
        self.problem = problem
        self.margins = np.array(problem.base_margins, dtype=float)
        self.evaluations = 0
        self.simulation_time = 0.0
        self.best: Evaluation | None = None
        self.stop_requested = False
        self.deadline: float | None = None
        self._collisions: list[SampledCollisions] | None = None
        self._cache: dict[bytes, Evaluation] = {}
        self._infeasible: set[bytes] = set()  # trials that failed before the collisions

    @property
    def collisions(self) -> list[SampledCollisions]:
        """The collision samplers of the nominal world, then of each scene (built once)."""
        if self._collisions is None:
            worlds = (self.problem, *self.problem.scenes)
            self._collisions = [SampledCollisions.of(p.mission, p.dt) for p in worlds]
        return self._collisions

    def past_deadline(self) -> bool:
        """Whether the solve's time limit (:attr:`deadline`) has passed."""
        return passed(self.deadline)

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """Simulate x and evaluate every constraint (cached on x)."""
        ev = self._evaluate(x, verdict=False)
        assert ev is not None
        return ev

    def feasible(self, x: np.ndarray) -> bool:
        """Whether x satisfies every constraint under the current margins.

        A point that fails before its collision constraints are reduced
        (:func:`~sotseq.optimization.evaluation.trial`) is not cached as an evaluation.
        """
        return holds(self._evaluate(x, verdict=True))

    def _evaluate(self, x: np.ndarray, *, verdict: bool) -> Evaluation | None:
        # a copy (SLSQP reuses its arrays in place), on the bounds (trust-constr's
        # iterates may cross them slightly)
        p = self.problem
        x = np.clip(np.array(x, dtype=float), p.lower, p.upper)
        key = x.tobytes()
        if key in self._cache:
            return self._cache[key]
        if verdict and key in self._infeasible:
            return None
        if self.stop_requested:
            raise Interrupted
        ev = trial(self, x) if verdict else simulate_and_scale(self, x)
        self.evaluations += 1
        if len(self._cache) > CACHE_SIZE:
            self._cache.clear()
        if ev is None:
            if len(self._infeasible) > 16 * CACHE_SIZE:  # keys only: a larger bound
                self._infeasible.clear()
            self._infeasible.add(key)
            return None
        self._cache[key] = ev
        if ev.max_violation <= FEASIBILITY and (
            self.best is None or ev.objective < self.best.objective
        ):
            self.best = ev
        return ev

    def least_infeasible(self) -> Evaluation:
        """The cached evaluation of smallest violation (x0 evaluated if none is)."""
        if self._cache:
            return min(self._cache.values(), key=lambda e: e.max_violation)
        return simulate_and_scale(self, self.problem.x0)

    def set_margins(self, margins: np.ndarray) -> None:
        """Replace the per-constraint margins; forgets cached evaluations and the best."""
        self.margins = np.asarray(margins, dtype=float)
        self._cache.clear()
        self._infeasible.clear()
        self.best = None

    def scaled(self, constraints: list[Constraint]) -> np.ndarray:
        """The problem's scaled g (margins included) from named constraint values."""
        return self.problem.values(constraints) + self.margins

    def fine_values(self, x: np.ndarray, factor: int = FINER_FACTOR) -> np.ndarray:
        """value/scale of every constraint (no margin) for x simulated at dt / ``factor``.

        The problem's simulator, collisions sampled as inside the optimization: a cheap
        preview of the dt/5 verification, which is run with the reference simulator on
        every point. Counted as one evaluation.
        """
        p = self.problem
        t0 = time.perf_counter()
        _, cons, _ = stacked_run(p, self.collisions, p.schedule(x), p.dt / factor, factor)
        values = p.values(cons)
        self.simulation_time += time.perf_counter() - t0
        self.evaluations += 1
        return values

    def holds_finer(self, x: np.ndarray) -> bool:
        """Whether x holds at dt/5 with the problem's first margins (the preview).

        A preview whose simulation raises does not hold (the cause is logged).
        """
        try:
            fine = self.fine_values(x)
        except TRIAL_ERRORS as exc:
            log_failed_trial("the dt/5 preview of a trial", exc)
            return False
        return not np.any(broken_at_finer(fine, self.problem.base_margins))
