"""End-to-end jobs behind the command line: optimize a mission, verify, write its files.

:func:`optimize_mission` is ``sotseq optimize``: the sequential baseline, problem (7)
(:func:`~sotseq.optimization.build.build_problem`, stacked scenes for a robust schedule),
the solve–verify–refine loop of :mod:`sotseq.optimization.refine`, the binding
constraints, and every output file. :func:`run_demo` is ``sotseq demo``;
:func:`print_summary` the table printed after both.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from sotseq._io import staged_folder, write_json
from sotseq.cluster import check_address
from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.dynamics import dynamics_record
from sotseq.constraints.evaluate import Constraint, evaluate_constraints
from sotseq.errors import SotseqError, library_errors
from sotseq.interrupts import SignalGuard, Stopped, current
from sotseq.jobs.starts import StartSetup, StartsOutcome, refined_of, run_starts, start_records
from sotseq.jobs.warm import start_warm_up
from sotseq.mission.model import Mission
from sotseq.optimization.binding import binding_constraints
from sotseq.optimization.bound import LowerBound, lower_bound
from sotseq.optimization.build import with_scenes
from sotseq.optimization.gradients import ExactGradient
from sotseq.optimization.margins import skipped_verification
from sotseq.optimization.moves import restore
from sotseq.optimization.parallel import FiniteDifferences
from sotseq.optimization.problem import Problem
from sotseq.optimization.refine import Hooks, Refined, RefineOptions, refine
from sotseq.optimization.robust import (
    BASELINE_SLOWDOWN,
    check_options,
    draw_scenes,
    kept_scenes,
    scene_missions,
    unsatisfied_scenes,
    verify_stacked,
)
from sotseq.optimization.solvers import IterationRecord, Result
from sotseq.optimization.workspace import Workspace
from sotseq.outputs.run import Camera, run_dynamics, write_run
from sotseq.progress import current_mode
from sotseq.progress import progress as progress_bar
from sotseq.scene.perturb import World
from sotseq.schedule.model import Schedule
from sotseq.simulation import get_simulator
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.result import SimulationResult

GRADIENTS = ("exact", "fd")
#: Camera of the demo's replays: behind Talos's right shoulder, looking into the fridge.
FRIDGE_CAMERA: Camera = ([-0.6, -1.7, 1.9], [0.55, 0.0, 1.0])
#: Announced on the first signal after the search has ended.
_FINISHING = "the search is over; finishing the dt/5 verification, then writing the result"
#: Announced on the first signal while the starts run.
_STOPPING_STARTS = (
    "stopping the starts: each running one stops its search and verifies its best point, "
    "those not begun are skipped; then the best is written"
)


def _start_line(rec: dict[str, Any], baseline: float) -> str:
    """One start's closing line."""
    if not rec["ran"]:
        return f"not run ({rec['message']})"
    verdict = "verified" if rec["verified"] else "NOT verified"
    if not rec["feasible"]:
        verdict = "no feasible point"
    return (
        f"{rec['duration']:.3f} s, ratio {rec['duration'] / baseline:.3f}, {verdict}, "
        f"{rec['simulations']} simulations, {rec['wall_time']:.1f} s on {rec['worker']}"
    )


def _print_progress(rec: IterationRecord) -> None:
    best = f"{rec.best_feasible:8.3f} s" if rec.best_feasible is not None else "    none"
    label = rec.worst if len(rec.worst) <= 48 else rec.worst[:45] + "..."
    worst = f" ({label})" if rec.max_violation > 0 else ""
    print(
        f"  iter {rec.iteration:3d}  duration {rec.objective:8.3f} s  best feasible {best}"
        f"  max violation {max(rec.max_violation, 0.0):8.2e}{worst}  step {rec.step:7.3f}"
        f"  elapsed {rec.elapsed:6.1f} s",
        flush=True,
    )


def _status(rec: IterationRecord) -> str:
    """The bar's status: iteration, duration, best feasible duration."""
    best = f"{rec.best_feasible:.3f} s" if rec.best_feasible is not None else "none"
    return f"iter {rec.iteration}: {rec.objective:.3f} s, best feasible {best}"


@dataclass(frozen=True)
class OptimizeOptions:
    """The options of :func:`optimize_mission` (those of ``sotseq optimize``).

    Attributes:
        gradient: ``exact`` (forward sensitivities) or ``fd`` (finite differences), for
            the SQP methods and the polish.
        fd_scheme: ``forward`` or ``central`` differences.
        max_iter: Iterations of the first solve (a third, at least 10, for a re-solve).
        start: Starting schedule (default: the sequential baseline).
        starts: Starts of the first solve (multi-start).
        margin: Safety margin of the step-sensitive constraints.
        timing: ``relative`` or ``absolute``.
        simulator: ``fast`` or ``reference``.
        workers: Worker processes (default: every core).
        method: ``search``, ``slsqp`` or ``trust-constr``.
        polish: With the search: SLSQP with the ``gradient`` method from the search's
            verified result, kept only if it verifies at dt/5.
        baseline: Skips building the sequential baseline.
        baseline_out: Also write the baseline's own files there.
        progress: Called after each solver iteration; the default prints a line per
            iteration, replaced on a terminal by a bar and silenced by its quiet mode.
            With ``starts`` > 1 the iterations run in the starts' workers: a line per
            start is logged instead.
        log: Prints one line.
        camera: That of the report.html replays.
        replay: Also write replay.html beside the optimized run's report.html (the same
            MeshCat page, built once).
        scenarios: Robust schedules: K scenes drawn from ``perturb`` (root seed ``seed``).
        perturb: The perturbation spec of the scenes.
        seed: Root seed of the scenes and of the starts' perturbations.
        scheduler: With ``starts`` > 1: ``tcp://HOST:PORT`` of the Dask scheduler that
            runs the starts (default: a local cluster; see :mod:`sotseq.jobs.starts`).
        warm_up: On a cold Numba cache, compile the exact gradients' kernel in a process
            of its own while the search runs (:mod:`sotseq.jobs.warm`); not with
            ``workers`` 1.
        time_limit: Wall time [s] of the optimization (search, polish, their rounds;
            with ``starts`` > 1, of each start): at the limit the search stops with its
            best iterate that held the dt/5 preview, a polish under way stops after its
            iteration, none starts, and the result is verified at dt/5 as usual
            (:class:`~sotseq.optimization.refine.RefineOptions`). Default: none.
    """

    gradient: str = "exact"
    fd_scheme: str = "forward"
    max_iter: int = 60
    start: Schedule | None = None
    starts: int = 1
    margin: float = 0.02
    timing: str = "relative"
    simulator: str = "fast"
    workers: int | None = None
    method: str = "search"
    polish: bool = True
    baseline: Schedule | None = None
    baseline_out: Path | None = None
    progress: Callable[[IterationRecord], None] | None = _print_progress
    log: Callable[[str], None] = print
    camera: Camera | None = None
    replay: bool = False
    scenarios: int | None = None
    perturb: str | None = None
    seed: int = 0
    scheduler: str | None = None
    warm_up: bool = False
    time_limit: float | None = None


@dataclass
class Outcome:
    """What :func:`optimize_mission` did.

    Attributes:
        exit_code: 0 optimized and verified, 3 no (verified) feasible schedule.
        result: The solver's result.
        baseline_duration: Duration of the sequential baseline [s].
        verification: The dt/5 check (see :func:`sotseq.optimization.verify.verify`).
        summary: The figures printed at the end.
    """

    exit_code: int
    result: Result
    baseline_duration: float
    verification: dict[str, Any]
    summary: dict[str, Any]


def baseline_with_progress(
    mission: Mission, dt: float | None = None, simulator: str = "reference"
) -> Schedule:
    """:func:`~sotseq.simulation.baseline.sequential_baseline` with a bar: task k of n."""
    with progress_bar(len(mission.tasks), "baseline", "tasks") as bar:

        def report(k: int, n: int, name: str) -> None:
            bar.update(k, status=f"task {min(k + 1, n)} of {n}: {name}" if name else "")

        return sequential_baseline(mission, dt, simulator=simulator, progress=report)


def optimize_mission(
    mission: Mission,
    out: str | os.PathLike[str],
    options: OptimizeOptions | None = None,
    **overrides: Any,
) -> Outcome:
    """Baseline, optimization, verification at dt/5, and every output file in ``out``.

    ``options`` (default :class:`OptimizeOptions`), with any of its fields given as
    keywords instead (``optimize_mission(m, out, max_iter=20, workers=1)``).

    Robust schedules (:mod:`sotseq.optimization.robust`): with ``scenarios`` K and
    ``perturb`` SPEC, K worlds are drawn once (root seed ``seed``) and problem (7) must
    hold in each of them as well, the schedule replayed by its instants; the dt/5
    verification checks every scene. The files describe the nominal run;
    optimization.json lists the worlds.

    Signals (SIGINT, SIGTERM; see :mod:`sotseq.interrupts`): during the search, the
    search stops at its next simulation and keeps its best feasible point; after it, the
    first signal lets the dt/5 verification finish, a second one skips it (the result is
    then written as not verified, exit status 3). The files of ``out`` are written in a
    temporary folder and moved in together, signals deferred: ``out`` holds the old set
    or the whole new one, never a part.

    Raises:
        SotseqError: Bad options (unknown gradient, timing, simulator...).
    """
    opts = replace(options or OptimizeOptions(), **overrides)
    if opts.gradient not in GRADIENTS:
        raise SotseqError(f"unknown gradient '{opts.gradient}'; valid: {', '.join(GRADIENTS)}")
    if opts.max_iter < 1 or opts.starts < 1:
        raise SotseqError("--max-iter and --starts must be >= 1")
    if opts.time_limit is not None and not opts.time_limit > 0:
        raise SotseqError(f"--time-limit must be > 0 s, got {opts.time_limit}")
    check_options(opts.scenarios, opts.perturb)
    if opts.scheduler is not None and mission.source is None:
        raise SotseqError("--scheduler needs a mission loaded from a file (workers read it)")
    if opts.scheduler is not None:
        check_address(opts.scheduler)  # before the baseline, not after it
    if opts.scheduler is not None and opts.starts == 1:
        opts.log("note: --scheduler serves --starts N > 1; the one start runs in this process")
    job = _Job(mission, Path(out), opts)
    job.start_baseline()
    if opts.warm_up and opts.workers != 1:  # the polish's kernels, while the search runs
        start_warm_up(mission)
    ws = job.build()
    grad = job.setup().gradient_method(opts.workers)
    refined = job.solve(ws, grad) if opts.starts == 1 else job.solve_starts(ws)
    return job.finish(ws, grad, refined)


@dataclass
class _Job:
    """One :func:`optimize_mission`: its stages share the mission, options and times."""

    mission: Mission
    out: Path
    opts: OptimizeOptions
    guard: SignalGuard = field(default_factory=current)
    t0: float = field(default_factory=time.perf_counter)
    worlds: list[World] = field(default_factory=list)
    times: dict[str, float] = field(default_factory=dict)
    baseline: Schedule | None = None
    collisions: FastCollisionModel | None = None
    bound: LowerBound | None = None
    bound_record: dict[str, Any] = field(default_factory=dict)
    all_cons: list[Constraint] = field(default_factory=list)
    starts: StartsOutcome | None = None
    discarded: dict[int, list[str]] = field(default_factory=dict)  # drawn scene k: rows
    x_start: np.ndarray | None = None

    def __post_init__(self) -> None:
        o = self.opts
        if o.perturb and o.scenarios:
            self.worlds = draw_scenes(self.mission, o.perturb, o.scenarios, o.seed)

    def start_baseline(self) -> None:
        """The sequential baseline, its run and files, and the lower bound on tEnd."""
        mission, o, log = self.mission, self.opts, self.opts.log
        with library_errors("the sequential baseline"):
            baseline = o.baseline or baseline_with_progress(mission, simulator=o.simulator)
        with (
            library_errors("the baseline's run"),
            progress_bar(None, "baseline run and constraints"),
        ):
            base_run = get_simulator(o.simulator)(mission, baseline)
            self.collisions = FastCollisionModel(mission)  # exact values, few coal queries
            base_cons = evaluate_constraints(mission, base_run, self.collisions)
        if o.baseline_out is not None:
            self._write_baseline(base_run, base_cons)
        base_bad = [c.name for c in base_cons if not c.holds]
        if base_bad and o.start is None:
            log(
                f"warning: the sequential baseline is not feasible ({', '.join(base_bad)}); "
                "the optimizer starts from an infeasible point"
            )
        self.times["baseline"] = time.perf_counter() - self.t0
        log(
            f"baseline: {baseline.duration:.3f} s ({self.times['baseline']:.1f} s, "
            f"{o.simulator} simulator)"
        )
        self.baseline = baseline
        self.bound = bound = lower_bound(mission)
        log(
            f"lower bound on tEnd: {bound.value:.3f} s (velocity, acceleration and gain "
            "limits through the "
            f"relations; {bound.any_order:.3f} s without the paper's order of regulated "
            "relations)"
        )

    def _write_baseline(self, run: SimulationResult, cons: list[Constraint]) -> None:
        assert self.opts.baseline_out is not None
        with (
            progress_bar(None, "writing the baseline's files"),
            self.guard.deferred(),
            staged_folder(self.opts.baseline_out) as stage,
        ):
            write_run(
                stage,
                self.mission,
                run,
                cons,
                title=f"{self.mission.name} (sequential baseline)",
                camera=self.opts.camera,
            )

    def setup(self) -> StartSetup:
        """Problem (7) and how to solve it, as every start shares them."""
        o = self.opts
        start = o.start or self.baseline
        assert start is not None
        return StartSetup(
            start,
            o.timing,
            o.simulator,
            o.margin,
            o.method,
            o.max_iter,
            o.polish,
            o.gradient,
            o.fd_scheme,
            o.scenarios,
            o.perturb,
            o.seed,
            tuple(self.discarded),
            o.time_limit,
        )

    def build(self) -> Workspace:
        """Problem (7), stacked over the scenes of a robust optimization, to solve."""
        o, log = self.opts, self.opts.log
        t = time.perf_counter()
        with progress_bar(None, "problem (7)"):
            problem = self.setup().problem(self.mission, [])
        if self.worlds:
            # the robust problem is scaled at the baseline, whatever the start (--from)
            base = problem if o.start is None else self._baseline_problem()
            ws = self._stack(base, problem.x0)
        else:
            ws = Workspace(problem)
        problem = ws.problem
        self.times["problem"] = time.perf_counter() - t
        gradients = "no gradients" if o.method == "search" else o.gradient + " gradients"
        log(
            f"problem: {problem.n_variables} parameters, {problem.n_constraints} constraints "
            f"({o.timing} timing, {o.simulator} simulator, {gradients}, margin {o.margin})"
        )
        return ws

    def _stack(self, problem: Problem, start: np.ndarray) -> Workspace:
        """The robust problem: the scenes the baseline holds, and a start feasible in each.

        ``problem`` starts from the sequential baseline; ``start`` is where the search
        starts (the baseline, or ``--from``). A drawn scene that the baseline, slowed down
        by :data:`~sotseq.optimization.robust.BASELINE_SLOWDOWN`, breaks is discarded
        (:func:`~sotseq.optimization.robust.unsatisfied_scenes`). A start that breaks a
        kept scene is pulled back towards that slowed baseline, to the furthest point of
        the segment that holds in every scene: the search needs a feasible start.
        """
        o, log = self.opts, self.opts.log
        ws = self._stacked(problem)
        base = problem.time_scaled(problem.x0, BASELINE_SLOWDOWN)
        bad = unsatisfied_scenes(ws.problem, ws.evaluate(base).g)
        if bad:
            for k, rows in sorted(bad.items()):
                more = f" and {len(rows) - 2} more" if len(rows) > 2 else ""
                log(
                    f"robust: scene {k + 1} discarded: the sequential baseline breaks "
                    f"{', '.join(rows[:2])}{more} there"
                )
            if len(bad) == len(self.worlds):
                raise SotseqError(
                    "the sequential baseline breaks constraints in every scene drawn from "
                    f"'{o.perturb}': no robust schedule to search for; try a smaller "
                    "perturbation"
                )
            self.discarded = dict(sorted(bad.items()))
            ws = self._stacked(problem)
        self.x_start = None if start is problem.x0 else start
        if ws.feasible(start):
            return ws
        if ws.feasible(base):
            self.x_start = restore(ws, base, start)
            log(
                "robust: the start breaks constraints in some scenes; the search starts "
                "from the furthest point towards it from the slowed baseline that holds "
                f"in every scene (tEnd {self.x_start[problem.end_index]:.3f} s)"
            )
        else:
            log(
                "warning: the start and the slowed baseline break constraints of the robust "
                "problem; the optimizer starts from an infeasible point"
            )
        return ws

    def _stacked(self, problem: Problem) -> Workspace:
        o, log = self.opts, self.opts.log
        worlds = self.kept_worlds
        with (
            library_errors("the scenes of the robust problem"),
            progress_bar(None, f"problem (7) in {len(worlds)} scenes"),
        ):
            problem = with_scenes(problem, scene_missions(self.mission, worlds))
        log(
            f"robust: problem (7) in the nominal world and {len(worlds)} scenes drawn from "
            f"'{o.perturb}' (seed {o.seed}), stacked"
        )
        return Workspace(problem)

    @property
    def kept_worlds(self) -> list[World]:
        """The drawn scenes less the discarded ones."""
        return kept_scenes(self.worlds, tuple(self.discarded))

    def _baseline_problem(self) -> Problem:
        """Problem (7) from the sequential baseline (whatever ``--from`` says)."""
        assert self.baseline is not None
        return replace(self.setup(), start=self.baseline).problem(self.mission, [])

    def solve(self, ws: Workspace, grad: FiniteDifferences | ExactGradient) -> Refined:
        """The solve–verify–refine loop (and the polish), under a progress bar."""
        o = self.opts
        mode = current_mode()
        bars = ExitStack()
        bar = bars.enter_context(
            progress_bar((o.max_iter + 1) * o.starts, "optimize", "iterations")
        )

        def report(rec: IterationRecord) -> None:
            bar.update(advance=1, status=_status(rec))
            if o.progress is not None and (o.progress is not _print_progress or mode == "plain"):
                o.progress(rec)

        def verify(r: Result) -> dict[str, Any]:
            try:
                with (
                    library_errors("the dt/5 verification"),
                    progress_bar(None, "verification at dt/5"),
                ):
                    return verify_stacked(ws.problem, r.schedule, coarse=r.evaluation.result)
            except Stopped:
                o.log("the dt/5 verification was stopped: the result is written as not verified")
                return skipped_verification(ws.problem.dt)

        self.guard.finish_soon(_FINISHING)  # after the search: finish verifying, then write
        hooks = Hooks(verify, o.log, report, o.progress, lambda: self.guard.stop_requested)
        options = RefineOptions(o.method, o.max_iter, o.starts, o.polish, o.time_limit)
        try:
            return refine(ws, grad, options, hooks, x_start=self.x_start)
        finally:
            grad.close()
            bars.close()

    def solve_starts(self, ws: Workspace) -> Refined:
        """``--starts N``: N independent solves on Dask (:mod:`sotseq.jobs.starts`); the best."""
        o, log = self.opts, self.opts.log
        assert self.baseline is not None
        base = self.baseline.duration
        if self.mission.source is None:
            log(f"starts: the mission has no file; its {o.starts} starts run here, in turn")
        else:
            where = "a local Dask cluster" if o.scheduler is None else o.scheduler
            log(f"starts: {o.starts} independent solves on {where}")
        with progress_bar(o.starts, "starts", "starts") as bar:

            def report(done: int, n: int, rec: dict[str, Any]) -> None:
                bar.update(advance=1, status=f"{done} of {n} done")
                for line in rec.get("log", []):
                    log(f"  start {rec['start']}: {line}")
                log(f"start {rec['start']}: {_start_line(rec, base)}")

            self.guard.finish_soon(_STOPPING_STARTS)
            with library_errors("the starts"):
                outcome = run_starts(
                    self.mission,
                    self.setup(),
                    o.starts,
                    scheduler=o.scheduler,
                    workers=o.workers,
                    guard=self.guard,
                    progress=report,
                )
        self.guard.finish_soon(_FINISHING)
        self.starts = outcome
        log(
            f"best: start {outcome.best} of {o.starts} ({outcome.where}; the starts took "
            f"{outcome.wall_time:.1f} s, the cluster's start {outcome.cluster_time:.1f} s)"
        )
        return refined_of(outcome, ws)

    def finish(
        self, ws: Workspace, grad: FiniteDifferences | ExactGradient, refined: Refined
    ) -> Outcome:
        """Binding constraints, the summary, every file, the closing lines."""
        result, check = refined.result, refined.check
        assert result is not None and self.baseline is not None
        check.pop("constraints")
        t_bind = time.perf_counter()
        binding = (
            binding_constraints(ws, result.x, grad.evaluator)
            if result.feasible and result.status != "interrupted" and not ws.stop_requested
            else {}
        )
        refined.timed["binding"] = time.perf_counter() - t_bind
        grad.close()
        verified = result.feasible and check["passed"]
        exit_code = 0 if verified and result.status != "interrupted" else 3
        if result.status == "interrupted" and result.feasible:
            exit_code = 0 if check["passed"] else 3
        assert self.bound is not None
        self.bound_record = self.bound.record(self.mission, result.schedule)
        run = result.evaluation.result
        self.all_cons = evaluate_constraints(self.mission, run, self.collisions)
        # the search's trial processes (its path depends on how many): --starts N runs
        # each start's in one (jobs.starts)
        workers = grad.evaluator.workers if self.opts.starts == 1 else 1
        summary, dyn = self._summary(ws.problem, refined, binding, workers)
        self.guard.defer()  # the result is final: write it whole
        t_write = time.perf_counter()
        self._write(ws.problem, refined, summary, binding, dyn)
        self.guard.resume()
        self.times["files"] = time.perf_counter() - t_write
        self._closing_lines(ws.problem, refined)
        return Outcome(exit_code, result, self.baseline.duration, check, summary)

    def _summary(
        self,
        problem: Problem,
        refined: Refined,
        binding: dict[str, dict[str, str]],
        workers: int,
    ) -> tuple[dict[str, Any], Any]:
        """The figures printed at the end (report.json's ``optimization``), and the dynamics."""
        o, result, check, polish = self.opts, refined.result, refined.check, refined.polish
        assert result is not None and self.baseline is not None
        timed, bound_record = refined.timed, self.bound_record
        last = refined.last_method
        summary = {
            "baseline_duration": self.baseline.duration,
            "optimized_duration": result.schedule.duration,
            "ratio": result.schedule.duration / self.baseline.duration,
            "parameters": problem.n_variables,
            "constraints": problem.n_constraints,
            "iterations": refined.iterations,
            "simulations": max(result.nfev, int(polish.get("simulations", 0))),
            "optimization_wall_time": timed["solve"],
            "verification_wall_time": timed["verify"],
            "method": (o.method if last == o.method else f"{o.method}, then {last}")
            + (", then SLSQP polish" if polish.get("kept") else ""),
            "polish": polish,
            "gradient": o.gradient,
            "gradient_time": timed["gradient"],
            "status": result.status,
            "feasible": result.feasible,
            "verified": bool(check["passed"]),
            "interrupted": result.status == "interrupted"
            or bool(polish.get("interrupted"))
            or self.guard.stop_requested,
            "verification_interrupted": bool(check.get("interrupted", False)),
            "lower_bound": bound_record["lower_bound"],
            "gap": bound_record["gap"],
            "binding": binding,
            "binding_wall_time": timed["binding"],
            "scenarios": len(self.kept_worlds),
            "discarded_scenes": len(self.discarded),
            "starts": o.starts,
            "workers": workers,
            "time_limit": o.time_limit,
        }
        if self.starts is not None:
            summary["best_start"] = self.starts.best
            summary["cluster"] = self.starts.where
        run = result.evaluation.result
        dyn = run_dynamics(self.mission, run)
        dyn_record = dynamics_record(self.mission, run, *dyn)
        keys = ("max_acceleration", "max_acceleration_joint", "torque_ratio")
        summary.update({k: dyn_record[k] for k in keys})
        summary["torque_ratio_joint"] = dyn_record["torque_ratio_joint"]
        return summary, dyn

    def _record(self, problem: Problem, refined: Refined) -> dict[str, Any]:
        """optimization.json."""
        o, result, timed = self.opts, refined.result, refined.timed
        assert result is not None and self.baseline is not None
        record = {
            "mission": self.mission.name,
            "status": result.status,
            "message": result.message,
            "success": result.success,
            "feasible": result.feasible,
            "method": o.method,
            "gradient": o.gradient,
            "fd_scheme": o.fd_scheme,
            "timing": o.timing,
            "simulator": o.simulator,
            "margin": o.margin,
            "wall_time": timed["solve"],
            "verification_wall_time": timed["verify"],
            "simulation_time_main_process": result.simulation_time,
            "gradient_time": timed["gradient"],
            "iterations": refined.iterations,
            "simulations": result.nfev,
            "baseline_duration": self.baseline.duration,
            "optimized_duration": result.schedule.duration,
            "ratio": result.schedule.duration / self.baseline.duration,
            "variables": problem.variable_names,
            "x": result.x.tolist(),
            "constraints": list(problem.constraint_names),
            "starts": result.starts
            if self.starts is None
            else start_records(self.starts, self.baseline.duration),
            "history": [vars(h) for h in result.history],
            "total_wall_time": time.perf_counter() - self.t0,
        }
        if self.starts is not None:
            record["cluster"] = self.starts.where
            record["best_start"] = self.starts.best
            record["starts_wall_time"] = self.starts.wall_time
            record["cluster_start_time"] = self.starts.cluster_time
        if self.worlds:
            record["robust"] = {
                "scenarios": len(self.worlds),
                "perturb": o.perturb,
                "seed": o.seed,
                "worlds": [w.to_dict() for w in self.worlds],
                "discarded": [
                    {"scene": k + 1, "broken_by_the_baseline": rows}
                    for k, rows in self.discarded.items()
                ],
                # the verification's scene k (and the problem's sceneK/ rows) is kept[k - 1]
                "kept": [k + 1 for k in range(len(self.worlds)) if k not in self.discarded],
                "verification": refined.check.get("scenes", []),
            }
        return record

    def _write(
        self,
        problem: Problem,
        refined: Refined,
        summary: dict[str, Any],
        binding: dict[str, dict[str, str]],
        dyn: Any,
    ) -> None:
        """Every file of the run, written together."""
        o, result = self.opts, refined.result
        assert result is not None and self.baseline is not None
        run, bound_record = result.evaluation.result, self.bound_record
        record = self._record(problem, refined)
        with progress_bar(None, "writing files"), staged_folder(self.out) as stage:
            write_run(
                stage,
                self.mission,
                run,
                self.all_cons,
                title=f"{self.mission.name} (optimized)",
                report_extra={
                    "simulator": o.simulator,
                    "optimization": summary,
                    "verification": refined.check,
                    **bound_record,
                    "binding": binding,
                },
                lower_bound=bound_record["lower_bound"],
                schedule_extra={
                    "baseline_duration": self.baseline.duration,
                    "ratio": summary["ratio"],
                    "interrupted": result.status == "interrupted",
                },
                camera=o.camera,
                dynamics=dyn,
                replay=o.replay,
            )
            write_json(stage / "optimization.json", record)

    def _closing_lines(self, problem: Problem, refined: Refined) -> None:
        """Where the time went; what failed, if anything."""
        o, log, result, check = self.opts, self.opts.log, refined.result, refined.check
        timed, polish = refined.timed, refined.polish
        assert result is not None
        polish_time = float(polish.get("wall_time", 0.0))
        polish_solve = float(polish.get("solve_wall_time", 0.0))
        solved = (
            f"search {timed['solve'] - polish_solve:.1f} s, polish {polish_time:.1f} s (its "
            f"dt/5 check included), verification at dt/5 {timed['verify']:.1f} s"
            if self.starts is None
            else f"{o.starts} starts {timed['solve']:.1f} s (each: search, polish, dt/5 "
            "verification)"
        )
        log(
            f"time: baseline {self.times['baseline']:.1f} s, problem "
            f"{self.times['problem']:.1f} s, {solved}, binding constraints "
            f"{timed['binding']:.1f} s, files {self.times['files']:.1f} s"
        )
        if not result.feasible:
            ev = result.evaluation
            bad = [n for n, g in zip(problem.constraint_names, ev.g, strict=True) if g > 0]
            log(f"no feasible schedule found; violated (with margin {o.margin}): {', '.join(bad)}")
        elif not check["passed"]:
            log(
                f"verification at dt/5 FAILED: {', '.join(check['violated'])}; the schedule is "
                "an artefact of the step: rerun with a larger --margin"
            )
