"""End-to-end jobs behind the command line: optimize a mission, verify, write its files."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sotseq._io import staged_folder, write_json
from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.dynamics import dynamics_record
from sotseq.constraints.evaluate import evaluate_constraints
from sotseq.errors import SotseqError, library_errors
from sotseq.interrupts import Stopped, current
from sotseq.mission.model import Mission
from sotseq.optimization.bound import lower_bound
from sotseq.optimization.gradients import ExactGradient
from sotseq.optimization.optimize import (
    FEASIBILITY,
    FiniteDifferences,
    IterationRecord,
    Problem,
    Result,
    _fine_restore,
    binding_constraints,
    build_problem,
    solve,
    with_scenes,
)
from sotseq.optimization.robust import check_options, draw_scenes, scene_missions, verify_stacked
from sotseq.outputs.run import Camera, run_dynamics, write_run
from sotseq.progress import current_mode
from sotseq.progress import progress as progress_bar
from sotseq.schedule.model import Schedule
from sotseq.simulation import get_simulator
from sotseq.simulation.baseline import sequential_baseline

GRADIENTS = ("exact", "fd")
#: Re-optimizations with tightened margins when the dt/5 verification fails.
REFINEMENTS = 2
#: Camera of the demo's replays: behind Talos's right shoulder, looking into the fridge.
FRIDGE_CAMERA: Camera = ([-0.6, -1.7, 1.9], [0.55, 0.0, 1.0])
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
        verification: The dt/5 check (see :func:`sotseq.optimization.verify.verify`).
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


def _status(rec: IterationRecord) -> str:
    """The bar's status: iteration, duration, best feasible duration."""
    best = f"{rec.best_feasible:.3f} s" if rec.best_feasible is not None else "none"
    return f"iter {rec.iteration}: {rec.objective:.3f} s, best feasible {best}"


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
    polish: bool = True,
    baseline: Schedule | None = None,
    baseline_out: Path | None = None,
    progress: Callable[[IterationRecord], None] | None = _print_progress,
    log: Callable[[str], None] = print,
    camera: Camera | None = None,
    extra_files: Callable[[Path, Result], None] | None = None,
    scenarios: int | None = None,
    perturb: str | None = None,
    seed: int = 0,
) -> Outcome:
    """Baseline, optimization, verification at dt/5, and every output file in ``out``.

    ``baseline`` skips building the sequential baseline; ``baseline_out`` also writes the
    baseline's own files there. ``camera``: that of the report.html replays. ``progress``
    is called after each solver iteration; the default prints a line per iteration,
    replaced on a terminal by a bar (iteration and best duration, :mod:`sotseq.progress`)
    and silenced by its quiet mode. ``polish`` (with the search): SLSQP with the
    ``gradient`` method from the search's verified result, kept only if it verifies at
    dt/5 (:func:`_polish`).
    ``extra_files(folder, result)`` writes more files with
    the run's (the demo's replay.html).

    Robust schedules (:mod:`sotseq.optimization.robust`): with ``scenarios`` K and ``perturb`` SPEC,
    K worlds are drawn once (root seed ``seed``) and problem (7) must hold in each of
    them as well, the schedule replayed by its instants; the dt/5 verification checks
    every scene. The files describe the nominal run; optimization.json lists the worlds.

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
    check_options(scenarios, perturb)
    worlds = draw_scenes(mission, perturb, scenarios, seed) if perturb and scenarios else []
    t0 = time.perf_counter()
    out = Path(out)
    guard = current()
    with library_errors("the sequential baseline"):
        if baseline is None:
            baseline = baseline_with_progress(mission, simulator=simulator)
    with library_errors("the baseline's run"), progress_bar(None, "baseline run and constraints"):
        base_run = get_simulator(simulator)(mission, baseline)
        collisions = FastCollisionModel(mission)  # exact values, few coal queries
        base_cons = evaluate_constraints(mission, base_run, collisions)
    base_bad = [c.name for c in base_cons if not c.holds]
    if baseline_out is not None:
        with (
            progress_bar(None, "writing the baseline's files"),
            guard.deferred(),
            staged_folder(baseline_out) as stage,
        ):
            write_run(
                stage,
                mission,
                base_run,
                base_cons,
                title=f"{mission.name} (sequential baseline)",
                camera=camera,
            )
    if base_bad and start is None:
        log(
            f"warning: the sequential baseline is not feasible ({', '.join(base_bad)}); the "
            "optimizer starts from an infeasible point"
        )
    t_baseline = time.perf_counter() - t0
    log(f"baseline: {baseline.duration:.3f} s ({t_baseline:.1f} s, {simulator} simulator)")
    bound = lower_bound(mission)
    log(
        f"lower bound on tEnd: {bound.value:.3f} s (velocity limits through the relations; "
        f"{bound.any_order:.3f} s without the paper's order of regulated relations)"
    )
    t_problem = time.perf_counter()
    with progress_bar(None, "problem (7)"):
        problem = build_problem(
            mission, timing=timing, simulator=simulator, start=start or baseline, margin=margin
        )
    if worlds:
        with (
            library_errors("the scenes of the robust problem"),
            progress_bar(None, f"problem (7) in {len(worlds)} scenes"),
        ):
            with_scenes(problem, scene_missions(mission, worlds))
        log(
            f"robust: problem (7) in the nominal world and {len(worlds)} scenes drawn from "
            f"'{perturb}' (seed {seed}), stacked"
        )
        n0 = problem.nominal_constraints
        g0 = problem.evaluate(problem.x0).g[n0:]
        bad = [n for n, g in zip(problem.constraint_names[n0:], g0, strict=True) if g > 0]
        if bad:
            log(
                "warning: the start schedule breaks constraints in some scenes "
                f"({', '.join(bad)}); the optimizer starts from an "
                "infeasible point, and a scene no schedule can satisfy makes the robust "
                "problem infeasible"
            )
    t_problem = time.perf_counter() - t_problem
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
            with (
                library_errors("the dt/5 verification"),
                progress_bar(None, "verification at dt/5"),
            ):
                out = verify_stacked(problem, r.schedule, coarse=r.evaluation.result)
        except Stopped:
            log("the dt/5 verification was stopped: the result is written as not verified")
            out = _verification_skipped(problem.dt)
        timed["verify"] += time.perf_counter() - t
        return out

    mode = current_mode()
    bars = ExitStack()
    bar = bars.enter_context(progress_bar((max_iter + 1) * starts, "optimize", "iterations"))

    def report(rec: IterationRecord) -> None:
        bar.update(advance=1, status=_status(rec))
        if progress is not None and (progress is not _print_progress or mode == "plain"):
            progress(rec)

    guard.finish_soon(_FINISHING)  # after the search: finish verifying, then write
    polish_record: dict[str, Any] = {"tried": False}
    try:
        result = solve(
            problem,
            gradient=grad,
            max_iter=max_iter,
            starts=starts,
            progress=report,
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
                candidates = [problem.time_scaled(previous.x, f) for f in factors]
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
                    progress=report,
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
        if (
            polish
            and method == "search"
            and check["passed"]
            and result.status != "interrupted"
            and not guard.stop_requested
        ):
            result, check, polish_record = _polish(
                problem, result, check, grad, checked, progress, log, timed
            )
            iterations += int(polish_record.get("iterations", 0))
    except Stopped:  # a second signal between two verifications: keep what was found
        if "result" not in locals():
            raise
        log("stopped: the result of the search is written as not verified")
        check = _verification_skipped(problem.dt)
    finally:
        grad.close()
        bars.close()
    check.pop("constraints")
    t_bind = time.perf_counter()
    binding = (
        binding_constraints(problem, result.x, grad.evaluator)
        if result.feasible and result.status != "interrupted" and not problem.stop_requested
        else {}
    )
    timed["binding"] = time.perf_counter() - t_bind
    grad.close()
    bound_record = bound.record(mission, result.schedule)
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
        "simulations": max(result.nfev, int(polish_record.get("simulations", 0))),
        "optimization_wall_time": timed["solve"],
        "verification_wall_time": timed["verify"],
        "method": (method if last_method == method else f"{method}, then {last_method}")
        + (", then SLSQP polish" if polish_record.get("kept") else ""),
        "polish": polish_record,
        "gradient": gradient,
        "gradient_time": timed["gradient"],
        "status": result.status,
        "feasible": result.feasible,
        "verified": bool(check["passed"]),
        "interrupted": result.status == "interrupted"
        or bool(polish_record.get("interrupted"))
        or guard.stop_requested,
        "verification_interrupted": bool(check.get("interrupted", False)),
        "lower_bound": bound_record["lower_bound"],
        "gap": bound_record["gap"],
        "binding": binding,
        "binding_wall_time": timed["binding"],
        "scenarios": len(worlds),
    }
    dyn = run_dynamics(mission, run)
    dyn_record = dynamics_record(mission, run, *dyn)
    summary.update(
        {k: dyn_record[k] for k in ("max_acceleration", "max_acceleration_joint", "torque_ratio")}
    )
    summary["torque_ratio_joint"] = dyn_record["torque_ratio_joint"]
    guard.defer()  # the result is final: write it whole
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
    if worlds:
        record["robust"] = {
            "scenarios": len(worlds),
            "perturb": perturb,
            "seed": seed,
            "worlds": [w.to_dict() for w in worlds],
            "verification": check.get("scenes", []),
        }
    t_write = time.perf_counter()
    with progress_bar(None, "writing files"), staged_folder(out) as stage:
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
                **bound_record,
                "binding": binding,
            },
            lower_bound=bound_record["lower_bound"],
            schedule_extra={
                "baseline_duration": baseline.duration,
                "ratio": ratio,
                "interrupted": result.status == "interrupted",
            },
            camera=camera,
            dynamics=dyn,
        )
        write_json(stage / "optimization.json", record)
        if extra_files is not None:
            extra_files(stage, result)
    guard.resume()
    polish_time = float(polish_record.get("wall_time", 0.0))
    polish_solve = float(polish_record.get("solve_wall_time", 0.0))
    log(
        f"time: baseline {t_baseline:.1f} s, problem {t_problem:.1f} s, search "
        f"{timed['solve'] - polish_solve:.1f} s, polish {polish_time:.1f} s (its dt/5 check "
        f"included), verification at dt/5 {timed['verify']:.1f} s, binding constraints "
        f"{timed['binding']:.1f} s, "
        f"files {time.perf_counter() - t_write:.1f} s"
    )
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


#: Polish: SLSQP iterations from the search's result.
POLISH_ITERATIONS = 20


def _polish(
    problem: Problem,
    result: Result,
    check: dict[str, Any],
    grad: Any,
    checked: Callable[[Result], dict[str, Any]],
    progress: Callable[[IterationRecord], None] | None,
    log: Callable[[str], None],
    timed: dict[str, float],
) -> tuple[Result, dict[str, Any], dict[str, Any]]:
    """SLSQP from the search's verified result; its schedule only if it verifies at dt/5.

    The search stops where no coordinate move holds; SLSQP, with the constraint Jacobian
    of ``grad`` (exact forward sensitivities by default), moves every variable at once
    along the active constraints. Its best point feasible at dt (under the margins the
    search grew) is previewed at dt/5 (fast simulator); if the preview fails, the
    furthest point towards it from the search's result that holds is taken. That point
    replaces the search's result only if it is shorter and passes the dt/5 verification
    (reference simulator). Ctrl-C during the polish keeps the search's verified result.

    Returns:
        The result and its verification (the search's, unless the polish is kept), and
        a record for report.json.
    """
    t0 = time.perf_counter()
    start = result.schedule.duration
    record: dict[str, Any] = {
        "tried": True,
        "kept": False,
        "start": start,
        "simulations_before": result.nfev,
    }
    log(f"polish: SLSQP from the search's {start:.3f} s")
    # the best point so far is the search's result (a point of the search that failed its
    # dt/5 preview is not one); evaluations are cached, so it is set here
    problem.best = problem.evaluate(result.x)
    polished = solve(
        problem,
        gradient=grad,
        max_iter=POLISH_ITERATIONS,
        progress=progress,
        x_start=result.x,
        method="slsqp",
    )
    timed["solve"] += polished.wall_time
    timed["gradient"] += polished.gradient_time
    record.update(
        iterations=polished.nit,
        status=polished.status,
        end=polished.schedule.duration if polished.feasible else None,
        simulations=polished.nfev,
        solve_wall_time=polished.wall_time,
    )
    kept = result, check
    if polished.status == "interrupted":
        problem.stop_requested = False
        record["interrupted"] = True
        log("polish interrupted: the search's verified result stands")
    elif not polished.feasible or polished.schedule.duration >= start - 0.5 * problem.dt:
        log("polish: no shorter feasible point; the search's result stands")
    else:
        x = polished.x
        if not problem.holds_finer(x):
            x = _fine_restore(problem, result.x, x)
        ev = problem.evaluate(x)
        if ev.objective < start - 0.5 * problem.dt:
            candidate = replace(polished, x=x, schedule=ev.schedule, evaluation=ev)
            verdict = checked(candidate)
            if verdict["passed"]:
                kept = candidate, verdict
                record.update(kept=True, end=ev.objective)
                log(f"polish: {ev.objective:.3f} s, verified at dt/5")
            else:
                log(
                    f"polish: {ev.objective:.3f} s fails at dt/5 "
                    f"({', '.join(verdict['violated'])}); the search's result stands"
                )
        else:
            log("polish: no shorter point holds at dt/5; the search's result stands")
    record["wall_time"] = time.perf_counter() - t0
    return kept[0], kept[1], record


def print_summary(outcome: Outcome, stream: Any = None) -> None:
    """The short table printed after an optimization (default: on stdout)."""
    stream = stream if stream is not None else sys.stdout
    s = outcome.summary
    rows = [
        ("baseline duration", f"{s['baseline_duration']:.2f} s"),
        ("optimized duration", f"{s['optimized_duration']:.2f} s"),
        ("ratio", f"{s['ratio']:.3f}"),
        ("lower bound, gap", f"{s['lower_bound']:.2f} s, {_gap(s['gap'])}"),
        ("parameters / constraints", f"{s['parameters']} / {s['constraints']}"),
        ("optimization wall time", f"{s['optimization_wall_time']:.1f} s"),
        ("verification wall time", f"{s['verification_wall_time']:.1f} s"),
        ("iterations / simulations", f"{s['iterations']} / {s['simulations']}"),
        ("solver status", f"{s['status']} ({s['method']})"),
        ("polish", _polish_line(s.get("polish", {}))),
        ("verification at dt/5", "passed" if s["verified"] else "FAILED"),
    ]
    if "max_acceleration" in s:
        rows.append(
            ("largest |q̈|", f"{s['max_acceleration']:.1f} rad/s² ({s['max_acceleration_joint']})")
        )
        rows.append(("largest |τ|/effort", f"{s['torque_ratio']:.2f} ({s['torque_ratio_joint']})"))
    if s["method"] != "search":  # the search needs no gradient
        rows.insert(6, ("gradients", f"{s['gradient']}, {s['gradient_time']:.1f} s"))
    width = max(len(r[0]) for r in rows)
    for name, value in rows:
        print(f"  {name:<{width}}  {value}", file=stream)
    if s.get("binding"):
        print("  binding constraint of each task (entry / removal / gains):", file=stream)
        tw = max(len(t) for t in s["binding"])
        for task, b in s["binding"].items():
            print(f"    {task:<{tw}}  {b['entry']} / {b['removal']} / {b['gains']}", file=stream)


def _polish_line(record: dict[str, Any]) -> str:
    if not record.get("tried"):
        return "not run"
    end = record.get("end")
    found = f"{end:.2f} s" if end is not None else "no feasible point"
    return (
        f"{'kept' if record['kept'] else 'not kept'} ({record['start']:.2f} s -> {found}, "
        f"{record.get('iterations', 0)} iterations, {record.get('wall_time', 0.0):.1f} s)"
    )


def _gap(gap: float | None) -> str:
    return f"{gap:.2f}x" if gap is not None else "none (the bound is 0)"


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
    from sotseq.mission.model import load_mission
    from sotseq.outputs.run import write_replay_html
    from sotseq.scenes.fridge import fridge_mission_path

    out = Path(out)
    t0 = time.perf_counter()
    mission = load_mission(mission_path or fridge_mission_path())
    print(
        f"mission '{mission.name}': {len(mission.tasks)} tasks, {len(mission.relations)} "
        f"relations, {mission.robot.nv} DOF"
    )

    def replay(folder: Path, result: Result) -> None:
        with progress_bar(None, "writing replay.html"):
            write_replay_html(
                folder / "replay.html",
                mission,
                result.evaluation.result,
                title=f"{mission.name}: optimized, {result.schedule.duration:.1f} s",
                camera=FRIDGE_CAMERA,
            )

    outcome = optimize_mission(
        mission,
        out,
        max_iter=max_iter,
        workers=workers,
        baseline_out=out / "baseline",
        camera=FRIDGE_CAMERA,
        extra_files=replay,
    )
    outcome.summary["demo_wall_time"] = time.perf_counter() - t0
    return outcome
