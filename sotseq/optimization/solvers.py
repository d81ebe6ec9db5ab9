"""Solving problem (7): :func:`solve`, by the search (default), SLSQP or trust-constr.

:func:`solve` runs from x0 and ``starts − 1`` perturbed points, by default with the
feasible-path coordinate search (:func:`sotseq.optimization.search.search`), or with an
SQP method (SciPy's SLSQP, the nearest equivalent of the paper's MATLAB SQP, or
trust-constr) whose slightly infeasible iterates are pulled back by bisection or slowed
down. The problem is never changed; what the solve changes lives in a
:class:`~sotseq.optimization.workspace.Workspace`.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import BFGS, Bounds, NonlinearConstraint, minimize

from sotseq.errors import SotseqError
from sotseq.optimization.evaluation import (
    FEASIBILITY,
    TIME_LIMIT_REACHED,
    Evaluation,
    Interrupted,
)
from sotseq.optimization.moves import restore
from sotseq.optimization.parallel import (
    FiniteDifferences,
    GradientMethod,
    ParallelEvaluator,
    unit,
)
from sotseq.optimization.problem import Problem
from sotseq.optimization.search import search
from sotseq.optimization.workspace import Workspace
from sotseq.schedule.model import Schedule

METHODS = ("search", "slsqp", "trust-constr")
#: The statuses of a solve that ended as it should (its result a success when feasible).
ENDED = ("converged", "max_iter", "time_limit")
#: Iterates less violated than this are pulled back to feasibility by bisection.
RESTORE_BELOW = 1.0
#: Time factors tried on an SQP method's last point (time scaling).
DILATIONS = (1.02, 1.05, 1.1, 1.2)


@dataclass
class IterationRecord:
    """One solver iteration, for ``optimization.json`` and progress lines."""

    iteration: int
    objective: float
    max_violation: float
    step: float
    elapsed: float
    simulations: int
    worst: str = ""
    best_feasible: float | None = None


@dataclass
class Result:
    """Outcome of :func:`solve`, in SciPy's ``OptimizeResult`` vocabulary.

    Attributes:
        x: Best feasible point found (else the least infeasible).
        success: A feasible point better than or equal to x0 was found and the solver
            ended as it should (converged, or at its iteration or time limit).
        status: ``converged``, ``max_iter``, ``time_limit``, ``interrupted``,
            ``infeasible`` or ``failed``.
        message: The solver's message.
        nit: Iterations (over all starts).
        nfev: Simulations run (objective/constraint evaluations and differences).
        feasible: Whether x satisfies every constraint.
        schedule: The schedule of x.
        evaluation: The evaluation of x.
        history: Per-iteration records.
        wall_time: Total time [s].
        simulation_time: Time spent simulating in this process [s].
        gradient_time: Time spent in the gradient method [s].
        starts: Final objective of each start (multi-start spread).
    """

    x: np.ndarray
    success: bool
    status: str
    message: str
    nit: int
    nfev: int
    feasible: bool
    schedule: Schedule
    evaluation: Evaluation
    history: list[IterationRecord]
    wall_time: float
    simulation_time: float
    gradient_time: float
    starts: list[dict[str, Any]]


@contextmanager
def stop_on_signals(ws: Workspace) -> Iterator[None]:
    """SIGINT/SIGTERM set the workspace's flag; the next evaluation raises Interrupted."""

    def handler(_signum: int, _frame: object) -> None:
        ws.stop_requested = True

    old = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, handler)
    except ValueError:  # not in the main thread: no signal handling
        pass
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def solve(
    problem: Problem,
    *,
    gradient: GradientMethod | None = None,
    max_iter: int = 100,
    starts: int = 1,
    seed: int = 0,
    progress: Callable[[IterationRecord], None] | None = None,
    ftol: float = 1e-5,
    x_start: np.ndarray | None = None,
    method: str = "search",
    workspace: Workspace | None = None,
    patience: int | None = None,
    time_limit: float | None = None,
    finish_each_best: bool = True,
) -> Result:
    """Solve problem (7), from x0 and ``starts − 1`` perturbed points.

    Args:
        problem: From :func:`~sotseq.optimization.build.build_problem` (not changed).
        gradient: Constraint Jacobian method of the SQP methods (default: parallel
            forward differences; the search uses its worker processes).
        max_iter: Iterations per start.
        starts: Number of starts (x0, then random perturbations of its delays and gains).
        seed: Seed of the perturbations.
        progress: Called after each iteration.
        ftol: Precision goal on tEnd [s].
        x_start: First start (default x0); x0 is still evaluated first, so that a
            feasible point is known for restoration.
        method: ``search`` (default: the feasible-path coordinate search,
            derivative-free), ``slsqp`` (SciPy's SLSQP, the nearest to the paper's
            MATLAB SQP; it keeps every iterate within the bounds) or ``trust-constr`` (a
            trust-region SQP; its iterates may cross the bounds and are projected back).
        workspace: The state to solve in (default: a fresh one); a workspace of
            ``problem`` carries its margins, cache and best point into this solve.
        patience: SQP methods: stop once the last ``patience`` iterations together have
            not shortened the best feasible point by half a step (status ``converged``).
            The best is the workspace's (``workspace.best``: the polish sets it to the
            search's result; with ``starts`` > 1, the earlier starts' best counts).
            trust-constr calls back after every trust-region step, accepted or not, and
            at each new barrier subproblem: there ``patience`` counts those. Default:
            run to ``max_iter``.
        time_limit: Wall time [s] after which the solve stops (status ``time_limit``):
            the search before its next trial, with its best iterate that held at dt/5
            (the start if none did); an SQP method after its iteration. The starts left
            are not run. Default: none.
        finish_each_best: The search: its finishing moves run from each new best
            iterate (default), or only before it stops (for a search from a polished
            point, :mod:`~sotseq.optimization.refine`).
    """
    if method not in METHODS:
        raise SotseqError(f"unknown method '{method}'; valid: {', '.join(METHODS)}")
    if patience is not None and patience < 1:
        raise SotseqError(f"patience must be at least 1 iteration, not {patience}")
    if time_limit is not None and not time_limit >= 0:
        raise SotseqError(f"the time limit must be >= 0 s, not {time_limit}")
    ws = workspace if workspace is not None else Workspace(problem)
    if ws.problem is not problem:
        raise SotseqError("the workspace belongs to another problem")
    grad: GradientMethod = gradient if gradient is not None else FiniteDifferences()
    # not the SLSQP run before a search from an infeasible start: it seeks feasibility
    sqp_patience = patience if method != "search" else None
    run = _Run(
        ws, grad, method, max_iter, ftol, progress, sqp_patience, finish_each_best=finish_each_best
    )
    rng = np.random.default_rng(seed)
    deadline = ws.deadline
    if time_limit is not None:
        ws.deadline = run.t_start + time_limit
    try:
        with stop_on_signals(ws):
            for s in range(max(1, starts)):
                if s > 0 and run.status == "time_limit":
                    break
                slower = method == "search"
                x0 = run.first(x_start) if s == 0 else perturb(problem, rng, slower)
                run.start(s, x0)
    except Interrupted:
        run.status, run.message = "interrupted", "stopped by a signal"
    finally:
        ws.deadline = deadline
        if gradient is None and isinstance(grad, FiniteDifferences):
            grad.close()
    return run.result()


@dataclass
class _Run:
    """One call of :func:`solve`: its starts, iterations and records."""

    ws: Workspace
    grad: GradientMethod
    method: str
    max_iter: int
    ftol: float
    progress: Callable[[IterationRecord], None] | None
    patience: int | None = None
    t_start: float = field(default_factory=time.perf_counter)
    history: list[IterationRecord] = field(default_factory=list)
    grad_time: float = 0.0
    status: str = "failed"
    message: str = ""
    nit: int = 0
    ends: list[np.ndarray] = field(default_factory=list)  # the search's result per start
    records: list[dict[str, Any]] = field(default_factory=list)
    # the shortest feasible tEnd known at the start of an SQP run and after each iteration
    bests: list[float | None] = field(default_factory=list)
    # what stopped the last SQP run from its callback: ``patience`` or ``time_limit``
    stopped_by: str | None = None
    finish_each_best: bool = True  # the search's, see :func:`solve`

    def __post_init__(self) -> None:
        p = self.ws.problem
        # the search's worker processes: those of the gradient method when it has some
        self.evaluator: ParallelEvaluator = getattr(self.grad, "evaluator", None) or (
            ParallelEvaluator(1)
        )
        self.e_end = unit(p.n_variables, p.end_index)
        self.last = p.x0.copy()  # the previous iterate, for the step length
        self.bounds = [
            (float(lo), float(hi) if np.isfinite(hi) else None)
            for lo, hi in zip(p.lower, p.upper, strict=True)
        ]

    @property
    def simulations(self) -> int:
        """Simulations so far: this process's and the gradient method's workers'."""
        return self.ws.evaluations + int(getattr(self.grad, "simulations", 0))

    def fun(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The objective tEnd and its gradient."""
        return float(x[self.ws.problem.end_index]), self.e_end

    def cons(self, x: np.ndarray) -> np.ndarray:
        """−g(x) ≥ 0, SciPy's sign."""
        return -self.ws.evaluate(x).g

    def cons_jac(self, x: np.ndarray) -> np.ndarray:
        """−∂g/∂x by the gradient method."""
        t0 = time.perf_counter()
        J = self.grad(self.ws, x)
        self.grad_time += time.perf_counter() - t0
        return -J

    def first(self, x_start: np.ndarray | None) -> np.ndarray:
        """The first start; x0 is evaluated before it (a feasible point for restoration)."""
        p = self.ws.problem
        self.ws.evaluate(p.x0)
        x0 = (p.x0 if x_start is None else np.asarray(x_start)).copy()
        self.ws.evaluate(x0)
        return x0

    def callback(self, intermediate_result: Any) -> None:
        """After each iteration: pull a slightly infeasible iterate back, record it."""
        ws = self.ws
        xk = np.array(intermediate_result.x)
        ev = ws.evaluate(xk)
        best = ws.best
        if (
            best is not None
            and ev.max_violation > FEASIBILITY
            and ev.objective < best.objective
            and ev.max_violation < RESTORE_BELOW
        ):
            restore(ws, best.x, xk)
        rec = IterationRecord(
            len(self.history) + 1,
            ev.objective,
            ev.max_violation,
            float(np.linalg.norm(xk - self.last)),
            time.perf_counter() - self.t_start,
            self.simulations,
            ws.problem.constraint_names[int(np.argmax(ev.g))] if ev.g.size else "",
            ws.best.objective if ws.best is not None else None,
        )
        self.last = xk.copy()
        self.history.append(rec)
        if self.progress is not None:
            self.progress(rec)

    def sqp_callback(self, intermediate_result: Any) -> None:
        """:meth:`callback`, then the ``patience`` rule (StopIteration ends SciPy's run)."""
        self.callback(intermediate_result)
        self.bests.append(self.ws.best.objective if self.ws.best is not None else None)
        if self.ws.past_deadline():
            self.stopped_by = "time_limit"
            raise StopIteration
        if self.patience is None or len(self.bests) <= self.patience:
            return
        before, now = self.bests[-1 - self.patience], self.bests[-1]
        step = 0.5 * self.ws.problem.dt  # what the polish counts as shorter
        if before is not None and now is not None and now > before - step:
            self.stopped_by = "patience"
            raise StopIteration

    def start(self, s: int, x0: np.ndarray) -> None:
        """One start from x0: SQP, or the search (after SLSQP from an infeasible x0)."""
        ws = self.ws
        self.last = x0.copy()
        sqp = self.method if self.method != "search" else None
        if sqp is None and not ws.feasible(x0):  # the search needs a feasible start
            sqp = "slsqp"
        known = ws.best
        if sqp is not None:
            res = self._minimize(sqp, x0)
        if self.method == "search":
            pre = 0
            if sqp is not None:
                pre = int(res.nit)
                found = ws.best if ws.best is not known else None
                x0 = found.x if found is not None else res.x
            res = search(
                ws,
                self.evaluator,
                x0,
                self.max_iter,
                self.ftol,
                self.callback,
                finish_each_best=self.finish_each_best,
            )
            res.nit += pre
            self.ends.append(res.x)
        else:
            try_time_scaled(ws, res.x)
            if ws.best is not None:
                restore(ws, ws.best.x, res.x)
        self._record(s, res)

    def _record(self, s: int, res: Any) -> None:
        self.nit += int(res.nit)
        self.message = str(res.message)
        done = max(res.nit, res.get("njev", 0)) >= self.max_iter
        self.status = "converged" if res.success else ("max_iter" if done else "failed")
        # an SQP run stopped from its callback (SciPy's status says only that it was)
        if self.stopped_by == "patience":  # patience is None for the search (see solve)
            self.status = "converged"
            self.message = (
                f"the last {self.patience} iterations shortened the best feasible point by "
                "less than half a step"
            )
        elif self.stopped_by == "time_limit":
            self.status, self.message = "time_limit", TIME_LIMIT_REACHED
        elif res.get("timed_out"):  # the search: its message says what its result is
            self.status = "time_limit" if res.success else "failed"
        ev = self.ws.evaluate(res.x)
        self.records.append(
            {
                "start": s,
                "objective": ev.objective,
                "max_violation": ev.max_violation,
                "status": self.status,
                "message": self.message,
                "iterations": int(res.nit),
            }
        )

    def _minimize(self, method: str, x0: np.ndarray) -> Any:
        """One SciPy run: SLSQP, or trust-constr with BFGS Hessians of the constraints."""
        self.stopped_by = None
        self.bests = [self.ws.best.objective if self.ws.best is not None else None]
        if method == "slsqp":
            return minimize(
                self.fun,
                x0,
                jac=True,
                method="SLSQP",
                bounds=self.bounds,
                constraints=[{"type": "ineq", "fun": self.cons, "jac": self.cons_jac}],
                options={"maxiter": self.max_iter, "ftol": self.ftol},
                callback=self.sqp_callback,
            )
        p = self.ws.problem
        n = p.n_variables
        nlc = NonlinearConstraint(
            lambda x: -self.cons(x), -np.inf, 0.0, jac=lambda x: -self.cons_jac(x), hess=BFGS()
        )
        return minimize(
            self.fun,
            x0,
            jac=True,
            hess=lambda _x: np.zeros((n, n)),
            method="trust-constr",
            constraints=[nlc],
            bounds=Bounds(p.lower, p.upper),
            options={"maxiter": self.max_iter, "xtol": 1e-6, "gtol": 1e-6},
            callback=self.sqp_callback,
        )

    def result(self) -> Result:
        """The best of the starts (see :func:`solve`)."""
        ws = self.ws
        # the search's result is the last iterate of a start (previewed at dt/5, unlike
        # ws.best), the best of them that holds the margins as they are now
        stop, ws.stop_requested = ws.stop_requested, False  # a few evaluations more
        held = [e for e in map(ws.evaluate, self.ends) if e.max_violation <= FEASIBILITY]
        ws.stop_requested = stop
        best = min(held, key=lambda e: e.objective) if held else ws.best
        feasible = best is not None
        if best is None:
            best = ws.least_infeasible()
            if self.status != "interrupted":
                self.status = "infeasible"
        x0_obj = float(ws.problem.x0[ws.problem.end_index])
        converged = self.status in ENDED
        return Result(
            x=best.x,
            success=feasible and converged and best.objective <= x0_obj + 1e-9,
            status=self.status,
            message=self.message,
            nit=self.nit,
            nfev=self.simulations,
            feasible=feasible,
            schedule=best.schedule,
            evaluation=best,
            history=self.history,
            wall_time=time.perf_counter() - self.t_start,
            simulation_time=ws.simulation_time,
            gradient_time=self.grad_time,
            starts=self.records,
        )


def try_time_scaled(ws: Workspace, x: np.ndarray) -> None:
    """Try the solver's last point slowed down by a few percent (time scaling).

    Slowing every time down leaves each task more time to converge before the events
    that depend on its regulation, (8b), (9), (10): a final iterate that violates them
    becomes feasible at a small cost in duration. Points tried are recorded as usual.
    """
    if ws.feasible(x):
        return
    best = ws.best.objective if ws.best is not None else np.inf
    for factor in DILATIONS:
        trial = ws.problem.time_scaled(x, factor)
        if trial[ws.problem.end_index] >= best:
            return
        if ws.feasible(trial):
            return


def perturb(problem: Problem, rng: np.random.Generator, slower: bool = False) -> np.ndarray:
    """x0 with delays and gains scaled by random factors in [0.7, 1.3].

    ``slower`` (for the search, which needs a feasible start): each task's gains times a
    factor c in [0.6, 1] and its delays times 1/c, tEnd times 1.7: a slower start that
    keeps the baseline's feasibility more often.
    """
    if not slower:
        x = problem.x0 * rng.uniform(0.7, 1.3, size=problem.n_variables)
        x[problem.end_index] = problem.x0[problem.end_index] * 1.3
        return np.clip(x, problem.lower, problem.upper)
    x = problem.x0.copy()
    factors = {task: rng.uniform(0.6, 1.0) for task in problem.mission.task_names}
    for i, v in enumerate(problem.variables):
        if v.task is not None:
            x[i] *= factors[v.task] if v.kind.is_gain else 1.0 / factors[v.task]
    x[problem.end_index] = problem.x0[problem.end_index] * 1.7
    return np.clip(x, problem.lower, problem.upper)
