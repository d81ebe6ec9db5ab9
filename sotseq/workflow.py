"""End-to-end jobs behind the command line: optimize a mission, verify, write its files."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sotseq._io import staged_folder, write_json
from sotseq.baseline import sequential_baseline
from sotseq.constraints import evaluate_constraints
from sotseq.errors import SotseqError, library_errors
from sotseq.fast.collisions import FastCollisionModel
from sotseq.interrupts import Stopped, current
from sotseq.mission import Mission
from sotseq.optimize import (
    FEASIBILITY,
    FiniteDifferences,
    IterationRecord,
    Result,
    build_problem,
    solve,
)
from sotseq.outputs import write_run
from sotseq.schedule import Schedule
from sotseq.sensitivity import ExactGradient
from sotseq.simulator import get_simulator
from sotseq.verify import verify

GRADIENTS = ("exact", "fd")
#: Re-optimizations with tightened margins when the dt/5 verification fails.
REFINEMENTS = 2
#: Announced on the first signal after the search has ended.
_FINISHING = "the search is over; finishing the dt/5 verification, then writing the result"


def _verification_skipped(dt: float, factor: int = 5) -> dict[str, Any]:
    """The verification record of a result whose dt/5 check a signal stopped."""
    return {
        "dt": dt / factor,
        "factor": factor,
        "passed": False,
        "interrupted": True,
        "violated": [],
        "constraints": [],
    }


@dataclass
class Outcome:
    """What :func:`optimize_mission` did.

    Attributes:
        exit_code: 0 optimized and verified, 3 no (verified) feasible schedule.
        result: The solver's result.
        baseline_duration: Duration of the sequential baseline [s].
        verification: The dt/5 check (see :func:`sotseq.verify.verify`).
        summary: The figures printed at the end.
    """

    exit_code: int
    result: Result
    baseline_duration: float
    verification: dict[str, Any]
    summary: dict[str, Any]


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


def optimize_mission(
    mission: Mission,
    out: str | os.PathLike[str],
    *,
    gradient: str = "exact",
    fd_scheme: str = "forward",
    max_iter: int = 60,
    start: Schedule | None = None,
    starts: int = 1,
    margin: float = 0.02,
    timing: str = "relative",
    simulator: str = "fast",
    workers: int | None = None,
    method: str = "search",
    baseline: Schedule | None = None,
    baseline_out: Path | None = None,
    progress: Callable[[IterationRecord], None] | None = _print_progress,
    log: Callable[[str], None] = print,
    extra_files: Callable[[Path, Result], None] | None = None,
) -> Outcome:
    """Baseline, optimization, verification at dt/5, and every output file in ``out``.

    ``baseline`` skips building the sequential baseline; ``baseline_out`` also writes the
    baseline's own files there. ``extra_files(folder, result)`` writes more files with
    the run's (the demo's replay.html).

    Signals (SIGINT, SIGTERM; see :mod:`sotseq.interrupts`): during the search, the
    search stops at its next simulation and keeps its best feasible point; after it, the
    first signal lets the dt/5 verification finish, a second one skips it (the result is
    then written as not verified, exit status 3). The files of ``out`` are written in a
    temporary folder and moved in together, signals deferred: ``out`` holds the old set
    or the whole new one, never a part.

    Raises:
        SotseqError: Bad options (unknown gradient, timing, simulator...).
    """
    if gradient not in GRADIENTS:
        raise SotseqError(f"unknown gradient '{gradient}'; valid: {', '.join(GRADIENTS)}")
    if max_iter < 1 or starts < 1:
        raise SotseqError("--max-iter and --starts must be >= 1")
    t0 = time.perf_counter()
    out = Path(out)
    guard = current()
    with library_errors("the sequential baseline"):
        if baseline is None:
            baseline = sequential_baseline(mission, simulator=simulator)
        base_run = get_simulator(simulator)(mission, baseline)
        collisions = FastCollisionModel(mission)  # exact values, few coal queries
        base_cons = evaluate_constraints(mission, base_run, collisions)
    base_bad = [c.name for c in base_cons if not c.holds]
    if baseline_out is not None:
        with guard.deferred(), staged_folder(baseline_out) as stage:
            write_run(
                stage,
                mission,
                base_run,
                base_cons,
                title=f"{mission.name} (sequential baseline)",
            )
    if base_bad and start is None:
        log(
            f"warning: the sequential baseline is not feasible ({', '.join(base_bad)}); the "
            "optimizer starts from an infeasible point"
        )
    log(f"baseline: {baseline.duration:.3f} s")
    problem = build_problem(
        mission, timing=timing, simulator=simulator, start=start or baseline, margin=margin
    )
    log(
        f"problem: {problem.n_variables} parameters, {problem.n_constraints} constraints "
        f"({timing} timing, {simulator} simulator, "
        f"{'no gradients' if method == 'search' else gradient + ' gradients'}, margin {margin})"
    )
    grad: FiniteDifferences | ExactGradient = (
        ExactGradient(workers) if gradient == "exact" else FiniteDifferences(fd_scheme, workers)
    )
    timed = {"solve": 0.0, "verify": 0.0, "gradient": 0.0}

    def checked(r: Result) -> dict[str, Any]:
        t = time.perf_counter()
        try:
            with library_errors("the dt/5 verification"):
                out = verify(mission, r.schedule, problem.dt, coarse=r.evaluation.result)
        except Stopped:
            log("the dt/5 verification was stopped: the result is written as not verified")
            out = _verification_skipped(problem.dt)
        timed["verify"] += time.perf_counter() - t
        return out

    guard.finish_soon(_FINISHING)  # after the search: finish verifying, then write
    try:
        result = solve(
            problem,
            gradient=grad,
            max_iter=max_iter,
            starts=starts,
            progress=progress,
            method=method,
        )
        timed["solve"] += result.wall_time
        timed["gradient"] += result.gradient_time
        last_method = method
        check = checked(result)
        iterations = result.nit
        for round_ in range(REFINEMENTS):
            if (
                check["passed"]
                or not result.feasible
                or result.status == "interrupted"
                or guard.stop_requested
            ):
                break
            # tighten the constraints that the finer step broke by how much it moved them,
            # and the active ones it moved towards their bound by that much (an SQP
            # result sits on many at once: growing only the broken ones moves the failure
            # to the next)
            fine = problem.values(check["constraints"])
            coarse = problem.evaluate(result.x).g - problem.margins
            active = coarse + problem.margins >= -max(problem.margin, 1e-3)
            failed = np.isin(problem.constraint_names, check["violated"])
            problem.set_margins(problem.tighten(fine, coarse, failed, active & (fine > coarse)))
            log(
                f"verification at dt/5 failed ({', '.join(check['violated'])}): "
                f"re-optimizing with larger margins on them ({round_ + 1}/{REFINEMENTS})"
            )
            previous, previous_method = result, last_method
            # an SQP method, which cannot climb back from a much slower point, restarts
            # from its result (slowed down a little if that meets the new margins); if it
            # finds no feasible point, the search goes on from the result slowed down just
            # enough, else from the start (it needs a feasible point)
            tries: list[tuple[str, tuple[float, ...], np.ndarray]] = []
            if method != "search":
                tries.append((method, (1.02, 1.05), result.x))
            tries.append(("search", (1.05, 1.1, 1.2, 1.4, 1.8), problem.x0))
            for solver, factors, fallback in tries:
                candidates = [problem.stretched(previous.x, f) for f in factors]
                x_start = next(
                    (x for x in candidates if problem.evaluate(x).max_violation <= FEASIBILITY),
                    fallback,
                )
                if solver != method:
                    log(f"{method} found no feasible point: the search goes on from its result")
                result = solve(
                    problem,
                    gradient=grad,
                    max_iter=max(10, max_iter // 3),
                    progress=progress,
                    x_start=x_start,
                    method=solver,
                )
                last_method = solver
                iterations += result.nit
                timed["solve"] += result.wall_time
                timed["gradient"] += result.gradient_time
                if result.feasible:
                    break
            if not result.feasible:  # keep the unverified one rather than nothing
                result, last_method = previous, previous_method
                break
            check = checked(result)
    except Stopped:  # a second signal between two verifications: keep what was found
        if "result" not in locals():
            raise
        log("stopped: the result of the search is written as not verified")
        check = _verification_skipped(problem.dt)
    finally:
        grad.close()
    guard.defer()  # the result is final: write it whole
    check.pop("constraints")
    run = result.evaluation.result
    all_cons = evaluate_constraints(mission, run, collisions)
    ratio = result.schedule.duration / baseline.duration
    verified = result.feasible and check["passed"]
    exit_code = 0 if verified and result.status != "interrupted" else 3
    if result.status == "interrupted" and result.feasible:
        exit_code = 0 if check["passed"] else 3
    summary = {
        "baseline_duration": baseline.duration,
        "optimized_duration": result.schedule.duration,
        "ratio": ratio,
        "parameters": problem.n_variables,
        "constraints": problem.n_constraints,
        "iterations": iterations,
        "simulations": result.nfev,
        "optimization_wall_time": timed["solve"],
        "verification_wall_time": timed["verify"],
        "method": method if last_method == method else f"{method}, then {last_method}",
        "gradient": gradient,
        "gradient_time": timed["gradient"],
        "status": result.status,
        "feasible": result.feasible,
        "verified": bool(check["passed"]),
        "interrupted": result.status == "interrupted" or guard.stop_requested,
        "verification_interrupted": bool(check.get("interrupted", False)),
    }
    record = {
        "mission": mission.name,
        "status": result.status,
        "message": result.message,
        "success": result.success,
        "feasible": result.feasible,
        "method": method,
        "gradient": gradient,
        "fd_scheme": fd_scheme,
        "timing": timing,
        "simulator": simulator,
        "margin": margin,
        "wall_time": timed["solve"],
        "verification_wall_time": timed["verify"],
        "simulation_time_main_process": result.simulation_time,
        "gradient_time": timed["gradient"],
        "iterations": iterations,
        "simulations": result.nfev,
        "baseline_duration": baseline.duration,
        "optimized_duration": result.schedule.duration,
        "ratio": ratio,
        "variables": problem.variable_names,
        "x": result.x.tolist(),
        "constraints": problem.constraint_names,
        "starts": result.starts,
        "history": [vars(h) for h in result.history],
        "total_wall_time": time.perf_counter() - t0,
    }
    with staged_folder(out) as stage:
        write_run(
            stage,
            mission,
            run,
            all_cons,
            title=f"{mission.name} (optimized)",
            report_extra={
                "simulator": simulator,
                "optimization": summary,
                "verification": check,
            },
            schedule_extra={
                "baseline_duration": baseline.duration,
                "ratio": ratio,
                "interrupted": result.status == "interrupted",
            },
        )
        write_json(stage / "optimization.json", record)
        if extra_files is not None:
            extra_files(stage, result)
    guard.resume()
    if not result.feasible:
        ev = result.evaluation
        bad = [n for n, g in zip(problem.constraint_names, ev.g, strict=True) if g > 0]
        log(f"no feasible schedule found; violated (with margin {margin}): {', '.join(bad)}")
    elif not check["passed"]:
        log(
            f"verification at dt/5 FAILED: {', '.join(check['violated'])}; the schedule is an "
            "artefact of the step: rerun with a larger --margin"
        )
    return Outcome(exit_code, result, baseline.duration, check, summary)


def print_summary(outcome: Outcome, stream: Any = None) -> None:
    """The short table printed after an optimization (default: on stdout)."""
    stream = stream if stream is not None else sys.stdout
    s = outcome.summary
    rows = [
        ("baseline duration", f"{s['baseline_duration']:.2f} s"),
        ("optimized duration", f"{s['optimized_duration']:.2f} s"),
        ("ratio", f"{s['ratio']:.3f}"),
        ("parameters / constraints", f"{s['parameters']} / {s['constraints']}"),
        ("optimization wall time", f"{s['optimization_wall_time']:.1f} s"),
        ("verification wall time", f"{s['verification_wall_time']:.1f} s"),
        ("iterations / simulations", f"{s['iterations']} / {s['simulations']}"),
        ("solver status", f"{s['status']} ({s['method']})"),
        ("verification at dt/5", "passed" if s["verified"] else "FAILED"),
    ]
    if s["method"] != "search":  # the search needs no gradient
        rows.insert(6, ("gradients", f"{s['gradient']}, {s['gradient_time']:.1f} s"))
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}", file=stream)


def run_demo(
    out: str | os.PathLike[str],
    *,
    max_iter: int = 40,
    workers: int | None = None,
    mission_path: Path | None = None,
) -> Outcome:
    """The paper's experiment end to end: the fridge mission on Talos.

    Validates the packaged mission, builds and simulates the sequential baseline (into
    ``out/baseline``), optimizes, verifies at dt/5, writes the figures and ``replay.html``.
    """
    from sotseq.mission import load_mission
    from sotseq.outputs import write_replay_html
    from sotseq.scenes.fridge import fridge_mission_path

    out = Path(out)
    t0 = time.perf_counter()
    mission = load_mission(mission_path or fridge_mission_path())
    print(
        f"mission '{mission.name}': {len(mission.tasks)} tasks, {len(mission.relations)} "
        f"relations, {mission.robot.nv} DOF"
    )

    def replay(folder: Path, result: Result) -> None:
        write_replay_html(
            folder / "replay.html",
            mission,
            result.evaluation.result,
            title=f"{mission.name}: optimized, {result.schedule.duration:.1f} s",
            camera=([-0.6, -1.7, 1.9], [0.55, 0.0, 1.0]),  # behind the right shoulder
        )

    outcome = optimize_mission(
        mission,
        out,
        max_iter=max_iter,
        workers=workers,
        baseline_out=out / "baseline",
        extra_files=replay,
    )
    outcome.summary["demo_wall_time"] = time.perf_counter() - t0
    return outcome
