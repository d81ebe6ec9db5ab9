"""Multi-start on Dask: each start of ``sotseq optimize --starts N`` is one independent solve.

A start is the whole loop of :func:`sotseq.optimization.refine.refine` (search, dt/5
verification, grown margins, polish) in a workspace of its own, from its starting point:
start 0 from the problem's x0 (the baseline, or ``--from``), start s ≥ 1 from x0
perturbed by :func:`~sotseq.optimization.solvers.perturb` with the generator of
``SeedSequence(seed, spawn_key=(STARTS_STREAM, s))``. A start is therefore a pure
function of (mission file, :class:`StartSetup`, s): it gives the same result, bit for bit,
wherever and in whatever order it runs. Its trials are simulated in its own process (the
parallelism is across starts) and its BLAS calls run on one thread: a Dask nanny sets
``OPENBLAS_NUM_THREADS=1`` in its workers, a ``dask worker --no-nanny`` or this process
does not, and the thread count changes the last bits of the result. A lost worker's
start is run again elsewhere by Dask (:mod:`sotseq.cluster`), counted once.

:func:`run_starts` runs the N starts on a Dask cluster (a local one by default) or, for a
mission without a file, one after another in this process; :func:`best_start` picks the
result: verified before unverified, feasible before infeasible, then the shortest, then
the lowest start index (a deterministic tie rule).

Signals: the first SIGINT/SIGTERM during the batch is passed on to the starts (a Dask
``Event``): a running start stops its search at its next iteration and verifies what
it has, a start not yet begun is recorded as not run; the best result so far is then
written. A second signal stops the command at once.
"""

from __future__ import annotations

import os
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from sotseq.cluster import batch_tag, dask_client, gather, submit_indexed, worker_name
from sotseq.errors import SotseqError
from sotseq.interrupts import SignalGuard
from sotseq.mission.model import Mission, load_mission
from sotseq.optimization.build import build_problem, with_scenes
from sotseq.optimization.gradients import ExactGradient
from sotseq.optimization.parallel import FiniteDifferences
from sotseq.optimization.problem import Problem
from sotseq.optimization.refine import Hooks, Refined, RefineOptions, refine
from sotseq.optimization.robust import draw_scenes, kept_scenes, scene_missions, verify_stacked
from sotseq.optimization.solvers import ENDED, IterationRecord, Result, perturb
from sotseq.optimization.workspace import Workspace
from sotseq.scene.perturb import World
from sotseq.schedule.model import Schedule

__all__ = [
    "STARTS_STREAM",
    "StartSetup",
    "StartsOutcome",
    "best_start",
    "refined_of",
    "run_start",
    "run_starts",
    "solve_start",
    "start_point",
    "start_records",
]

#: The first spawn-key word of the starts' generators (the scenes' keys have one word).
STARTS_STREAM = 1
_MISSIONS: dict[str, Mission] = {}


@dataclass(frozen=True)
class StartSetup:
    """What every start shares: problem (7) and how to solve it (pickled to the workers).

    Attributes:
        start: The schedule x0 is built from (the sequential baseline, or ``--from``).
        timing, simulator, margin: Those of :func:`~sotseq.optimization.build.build_problem`.
        method, max_iter, polish, time_limit: Those of
            :class:`~sotseq.optimization.refine.RefineOptions` (one start each: the
            time limit is each start's own).
        gradient, fd_scheme: The SQP methods' and the polish's Jacobian.
        scenarios, perturb, seed: The scenes of a robust schedule; ``seed`` also seeds
            the starts' perturbations.
        discarded: Indices (0-based) of the drawn scenes left out, those the sequential
            baseline cannot hold (:func:`~sotseq.optimization.robust.unsatisfied_scenes`).
    """

    start: Schedule
    timing: str = "relative"
    simulator: str = "fast"
    margin: float = 0.02
    method: str = "search"
    max_iter: int = 60
    polish: bool = True
    gradient: str = "exact"
    fd_scheme: str = "forward"
    scenarios: int | None = None
    perturb: str | None = None
    seed: int = 0
    discarded: tuple[int, ...] = ()
    time_limit: float | None = None

    def worlds(self, mission: Mission) -> list[World]:
        """The scenes of a robust schedule (none without ``scenarios``), less the discarded."""
        if not (self.perturb and self.scenarios):
            return []
        drawn = draw_scenes(mission, self.perturb, self.scenarios, self.seed)
        return kept_scenes(drawn, self.discarded)

    def problem(self, mission: Mission, worlds: list[World]) -> Problem:
        """Problem (7) from :attr:`start`, stacked over ``worlds`` when there are some."""
        problem = build_problem(
            mission,
            timing=self.timing,
            simulator=self.simulator,
            start=self.start,
            margin=self.margin,
        )
        if worlds:
            problem = with_scenes(problem, scene_missions(mission, worlds))
        return problem

    def gradient_method(self, workers: int | None) -> FiniteDifferences | ExactGradient:
        """The Jacobian of the SQP methods; its worker processes run the search's trials."""
        if self.gradient == "exact":
            return ExactGradient(workers)
        return FiniteDifferences(self.fd_scheme, workers)

    def refine_options(self) -> RefineOptions:
        """One start's :func:`~sotseq.optimization.refine.refine` options."""
        return RefineOptions(self.method, self.max_iter, 1, self.polish, self.time_limit)


def start_point(problem: Problem, index: int, seed: int, method: str = "search") -> np.ndarray:
    """Start ``index``'s first point: x0, or x0 perturbed by its own generator (s ≥ 1)."""
    if index == 0:
        return problem.x0.copy()
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(STARTS_STREAM, index)))
    return perturb(problem, rng, slower=method == "search")


def solve_start(
    mission: Mission,
    setup: StartSetup,
    index: int,
    stopping: Callable[[], bool] = lambda: False,
) -> dict[str, Any]:
    """Start ``index``: refine from :func:`start_point` in a workspace of its own.

    Returns:
        Its record: ``start``, ``ran`` (False when a stop came before it began), ``x``,
        ``margins``, ``duration``, ``verified``, ``feasible``, ``status``, ``message``,
        ``iterations``, ``simulations``, ``wall_time``, ``cpu_time``, ``worker``,
        ``log`` (the refine loop's lines), and for the winner's files ``check``,
        ``polish``, ``last_method``, ``timed``, ``history``, ``solver_starts``.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    rec: dict[str, Any] = {"start": index, "worker": worker_name(), "ran": False}
    if stopping():
        return {**rec, "status": "not run", "message": "stopped before it began"}
    ws = Workspace(setup.problem(mission, setup.worlds(mission)))
    grad = setup.gradient_method(1)  # the trials in this process: the starts are parallel
    lines: list[str] = []

    def report(_rec: IterationRecord) -> None:
        if stopping():
            ws.stop_requested = True  # the next simulation stops the search

    def verify(r: Any) -> dict[str, Any]:
        return verify_stacked(ws.problem, r.schedule, coarse=r.evaluation.result)

    hooks = Hooks(verify, lines.append, report, None, stopping)
    x_start = start_point(ws.problem, index, setup.seed, setup.method)
    try:
        with threadpool_limits(limits=1):  # BLAS's threads change the last bits
            refined = refine(ws, grad, setup.refine_options(), hooks, x_start=x_start)
    finally:
        grad.close()
    simulations = ws.evaluations + int(getattr(grad, "simulations", 0))
    return {
        **rec,
        **_refined_record(refined),
        "ran": True,
        "margins": ws.margins.copy(),
        "simulations": simulations,
        "wall_time": time.perf_counter() - t0,
        "cpu_time": time.process_time() - c0,
        "log": lines,
    }


def _refined_record(refined: Refined) -> dict[str, Any]:
    r = refined.result
    assert r is not None
    return {
        "x": r.x.copy(),
        "duration": float(r.schedule.duration),
        "verified": bool(r.feasible and refined.check.get("passed", False)),
        "feasible": bool(r.feasible),
        "status": r.status,
        "message": r.message,
        "iterations": refined.iterations,
        "check": refined.check,
        "polish": refined.polish,
        "last_method": refined.last_method,
        "timed": dict(refined.timed),
        "history": [vars(h) for h in r.history],
        "solver_starts": r.starts,
    }


def _mission(path: str) -> Mission:
    """The mission of a file, loaded once per worker process."""
    mission = _MISSIONS.get(path)
    if mission is None:
        _MISSIONS.clear()
        mission = _MISSIONS[path] = load_mission(path)
    return mission


def run_start(mission_path: str, setup: StartSetup, index: int, stop: str) -> dict[str, Any]:
    """One Dask task: :func:`solve_start` on the mission file, stopped by the Event ``stop``."""
    from distributed import Event

    event = Event(stop)
    return solve_start(_mission(mission_path), setup, index, event.is_set)


@dataclass
class StartsOutcome:
    """The N starts: one record each, in start order, and where they ran."""

    records: list[dict[str, Any]]
    where: str
    wall_time: float
    stopped: bool = False
    cluster_time: float = 0.0
    best: int = field(init=False, default=-1)

    def __post_init__(self) -> None:
        self.best = best_start(self.records)


def best_start(records: list[dict[str, Any]]) -> int:
    """The winning start's index: verified, feasible, shortest, lowest index (-1: none ran)."""
    ran = [r for r in records if r["ran"]]
    if not ran:
        return -1
    win = min(ran, key=lambda r: (not r["verified"], not r["feasible"], r["duration"], r["start"]))
    return int(win["start"])


def run_starts(
    mission: Mission,
    setup: StartSetup,
    n: int,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    guard: SignalGuard | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
) -> StartsOutcome:
    """Run the ``n`` starts: on Dask (see the module), or here for a mission without a file.

    Args:
        mission: The mission (its file is read by the workers).
        setup: What the starts share.
        n: Number of starts.
        scheduler: ``tcp://HOST:PORT`` of a running Dask scheduler; None starts a local
            cluster of ``min(n, workers)`` processes.
        workers: Processes of the local cluster (default: the machine's cores).
        guard: The command's signal guard (its first signal stops the starts).
        progress: Called with (starts done, n, the start's record) as each one ends.
    """
    guard = guard or SignalGuard()
    if mission.source is None:
        return _run_here(mission, setup, n, guard, progress)
    path = str(Path(mission.source).resolve())
    t0 = time.perf_counter()
    size = min(n, workers or os.cpu_count() or 1)
    with dask_client(scheduler, size) as (client, where):
        from distributed import Event

        t1 = time.perf_counter()
        tag = batch_tag(path, pickle.dumps(setup).hex(), n, time.time_ns())
        stop = Event(f"sotseq-stop-{tag}", client=client)
        args = [(path, setup, i, stop.name) for i in range(n)]
        futures = submit_indexed(client, run_start, args, f"sotseq-start-{tag}")

        def poll() -> None:
            if guard.stop_requested and not stop.is_set():
                stop.set()

        records = gather(futures, progress, poll)
        wall = time.perf_counter() - t1
    return StartsOutcome(records, where, wall, guard.stop_requested, t1 - t0)


def _run_here(
    mission: Mission,
    setup: StartSetup,
    n: int,
    guard: SignalGuard,
    progress: Callable[[int, int, dict[str, Any]], None] | None,
) -> StartsOutcome:
    """The starts one after another in this process (a mission without a file)."""
    t0 = time.perf_counter()
    records: list[dict[str, Any]] = []

    def stopping() -> bool:  # a signal, or one that stopped an earlier start's search
        return guard.stop_requested or any(r["status"] == "interrupted" for r in records)

    for i in range(n):
        records.append(solve_start(mission, setup, i, stopping))
        if progress is not None:
            progress(i + 1, n, records[-1])
    return StartsOutcome(records, "in-process", time.perf_counter() - t0, stopping())


def refined_of(outcome: StartsOutcome, ws: Workspace) -> Refined:
    """The winning start as the refine loop's output, evaluated again in ``ws``.

    ``ws`` takes the winner's margins; its evaluation of the winner's x is the worker's
    (the same problem, margins and simulator). Iterations and simulations add up every
    start; ``timed["solve"]`` is the batch's wall time.

    Raises:
        SotseqError: No start ran (a stop before any began).
    """
    if outcome.best < 0:
        raise SotseqError("no start ran: stopped before the first one began")
    win = outcome.records[outcome.best]
    ran = [r for r in outcome.records if r["ran"]]
    ws.set_margins(np.asarray(win["margins"]))
    ev = ws.evaluate(np.asarray(win["x"]))
    x0_end = float(ws.problem.x0[ws.problem.end_index])
    converged = win["status"] in ENDED
    result = Result(
        x=ev.x,
        success=bool(win["feasible"] and converged and ev.objective <= x0_end + 1e-9),
        status=win["status"],
        message=win["message"],
        nit=sum(int(r["iterations"]) for r in ran),
        nfev=sum(int(r["simulations"]) for r in ran),
        feasible=bool(win["feasible"]),
        schedule=ev.schedule,
        evaluation=ev,
        history=[IterationRecord(**h) for h in win["history"]],
        wall_time=outcome.wall_time,
        simulation_time=ws.simulation_time,
        gradient_time=sum(float(r["timed"]["gradient"]) for r in ran),
        starts=win["solver_starts"],
    )
    timed = {
        "solve": outcome.wall_time,
        "verify": float(win["timed"]["verify"]),
        "gradient": result.gradient_time,
    }
    return Refined(result, win["check"], result.nit, win["last_method"], win["polish"], timed)


def start_records(outcome: StartsOutcome, baseline_duration: float) -> list[dict[str, Any]]:
    """optimization.json's ``starts``: one line per start, in start order."""
    keys = (
        *("start", "ran", "status", "duration", "verified", "feasible", "iterations"),
        *("simulations", "wall_time", "cpu_time", "worker", "message"),
    )
    out = []
    for r in outcome.records:
        rec = {k: r.get(k) for k in keys}
        d = r.get("duration")
        rec["ratio"] = d / baseline_duration if d is not None else None
        rec["best"] = r["start"] == outcome.best
        out.append(rec)
    return out
