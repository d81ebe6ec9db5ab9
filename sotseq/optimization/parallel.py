"""Many evaluations at once: worker processes, and finite differences over them.

The SQP methods do not know how gradients are obtained: a :class:`GradientMethod` returns
the constraint Jacobian. Finite differences (forward or central, in parallel processes)
are the paper's method. The search needs none; its trials run in the same worker
processes (:class:`ParallelEvaluator`).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Protocol, TypeVar

import numpy as np

from sotseq.errors import SotseqError
from sotseq.interrupts import die_with_parent
from sotseq.optimization.evaluation import simulate_and_scale, verdict
from sotseq.optimization.problem import Problem
from sotseq.optimization.workspace import Workspace

T = TypeVar("T")

#: Verdicts of trials run ahead kept by a :class:`ParallelEvaluator` (then forgotten).
AHEAD_SIZE = 4096


class GradientMethod(Protocol):
    """Returns the Jacobian of the scaled constraints g(x), shape (m, n)."""

    def __call__(self, ws: Workspace, x: np.ndarray) -> np.ndarray:
        """∂g/∂x at x (the margins of ``ws`` are constant)."""
        ...


_WORKER_WORKSPACE: Workspace | None = None


def _worker_eval(xs: list[np.ndarray]) -> list[np.ndarray]:
    assert _WORKER_WORKSPACE is not None
    return [simulate_and_scale(_WORKER_WORKSPACE, x).g for x in xs]


def _worker_verdicts(xs: list[np.ndarray]) -> list[bool]:
    assert _WORKER_WORKSPACE is not None
    return [verdict(_WORKER_WORKSPACE, x) for x in xs]


def ignore_sigint() -> None:
    """Worker initializer: the parent alone handles SIGINT/SIGTERM; a worker dies with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent()


def unit(n: int, k: int) -> np.ndarray:
    """The k-th unit vector of R^n."""
    e = np.zeros(n)
    e[k] = 1.0
    return e


def fd_steps(problem: Problem, x: np.ndarray) -> np.ndarray:
    """Finite-difference step per variable, signed.

    Times and delays: minus one Euler step (below a step the constraints are rough).
    The constraints have kinks where an event meets another (a task removed as its
    successor enters: its error stops decreasing), and the objective pushes every time
    earlier, so the one-sided difference looks to that side. Gains: +1e-3 relative.
    Steps that would leave the bounds are flipped.
    """
    steps = np.empty(x.size)
    for k, v in enumerate(problem.variables):
        if v.kind.is_gain:
            steps[k] = 1e-3 * max(abs(x[k]), 1.0)
        else:
            steps[k] = -problem.dt
    out_of_bounds = (x + steps > problem.upper) | (x + steps < problem.lower)
    return np.where(out_of_bounds, -steps, steps)


class ParallelEvaluator:
    """Simulates many candidate x at once, spread over forked worker processes.

    The workers inherit the workspace when they are forked; they are forked again when
    the workspace or its margins change.

    Args:
        workers: Processes (default: every core). 1 runs in this process.
    """

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self._pool: ProcessPoolExecutor | None = None
        self._pool_key: tuple[int, bytes] | None = None
        self._known: dict[bytes, bool] = {}
        self._known_key: tuple[int, bytes] | None = None
        self.simulations = 0

    def g(self, ws: Workspace, xs: list[np.ndarray]) -> list[np.ndarray]:
        """The scaled constraint vector g of each x."""
        self.simulations += len(xs)
        if self.workers <= 1 or len(xs) < 2:
            return [simulate_and_scale(ws, x).g for x in xs]
        return self._map(ws, _worker_eval, xs)

    def holds(self, ws: Workspace, xs: list[np.ndarray], keep: int | None = None) -> list[bool]:
        """Whether each of the first ``keep`` x (default: all) satisfies every constraint.

        The verdicts of :func:`verdict`, nothing cached in ``ws``. Those of the x after the
        first ``keep`` (trials run ahead, on workers that would otherwise wait) are kept
        for :meth:`known` instead of returned.
        """
        self.simulations += len(xs)
        if self.workers <= 1 or len(xs) < 2:
            out = [verdict(ws, x) for x in xs]
        else:
            out = self._map(ws, _worker_verdicts, xs)
        keep = len(xs) if keep is None else keep
        ahead = self._ahead(ws)
        for x, ok in zip(xs[keep:], out[keep:], strict=True):
            ahead[np.asarray(x, dtype=float).tobytes()] = ok
        return out[:keep]

    def known(self, ws: Workspace, x: np.ndarray) -> bool | None:
        """The verdict on x of a trial run ahead (:meth:`holds`), if there was one."""
        return self._ahead(ws).get(np.asarray(x, dtype=float).tobytes())

    def _ahead(self, ws: Workspace) -> dict[bytes, bool]:
        """The verdicts of trials run ahead, forgotten when the workspace or margins change."""
        key = self._key(ws)
        if self._known_key != key or len(self._known) > AHEAD_SIZE:
            self._known.clear()
            self._known_key = key
        return self._known

    def _map(
        self, ws: Workspace, work: Callable[[list[np.ndarray]], list[T]], xs: list[np.ndarray]
    ) -> list[T]:
        """``work`` on xs, spread over the workers, in the order of xs."""
        global _WORKER_WORKSPACE
        key = self._key(ws)
        if self._pool is None or self._pool_key != key:
            self.close()
            _WORKER_WORKSPACE = ws  # inherited by the forked workers
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=multiprocessing.get_context("fork"),
                initializer=ignore_sigint,
            )
            self._pool_key = key
        chunks = [xs[i :: self.workers] for i in range(self.workers)]
        parts = list(self._pool.map(work, chunks))
        out: list[T] = [None] * len(xs)  # type: ignore[list-item]
        for i, part in enumerate(parts):
            for j, value in enumerate(part):
                out[i + j * self.workers] = value
        return out

    @staticmethod
    def _key(ws: Workspace) -> tuple[int, bytes]:
        return id(ws), ws.margins.tobytes()

    def close(self) -> None:
        """Shut the worker processes down."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


class FiniteDifferences:
    """Forward or central differences, the columns spread over worker processes.

    Args:
        scheme: ``forward`` (n simulations) or ``central`` (2n).
        workers: Processes (default: every core). 1 runs in this process.
    """

    def __init__(self, scheme: str = "forward", workers: int | None = None) -> None:
        if scheme not in ("forward", "central"):
            raise SotseqError(f"unknown difference scheme '{scheme}'; valid: forward, central")
        self.scheme = scheme
        self.evaluator = ParallelEvaluator(workers)

    @property
    def workers(self) -> int:
        """Worker processes."""
        return self.evaluator.workers

    @property
    def simulations(self) -> int:
        """Simulations run by the differences (and by a search sharing the workers)."""
        return self.evaluator.simulations

    def close(self) -> None:
        """Shut the worker processes down."""
        self.evaluator.close()

    def __call__(self, ws: Workspace, x: np.ndarray) -> np.ndarray:
        """∂g/∂x by differences (steps from :func:`fd_steps`)."""
        x = np.asarray(x, dtype=float)
        h = fd_steps(ws.problem, x)
        if self.scheme == "forward":
            g0 = ws.evaluate(x).g
            xs = [x + h[k] * unit(x.size, k) for k in range(x.size)]
            gs = self.evaluator.g(ws, xs)
            return np.stack([(g - g0) / h[k] for k, g in enumerate(gs)], axis=1)
        xs = [x + s * h[k] * unit(x.size, k) for k in range(x.size) for s in (1, -1)]
        gs = self.evaluator.g(ws, xs)
        return np.stack([(gs[2 * k] - gs[2 * k + 1]) / (2 * h[k]) for k in range(x.size)], axis=1)
