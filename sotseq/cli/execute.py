"""The ``execute`` and ``robustness`` subcommands: their arguments and what they run.

Kept apart from :mod:`sotseq.cli.main`, which adds them to its parser and dispatches to
:func:`dispatch`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from sotseq.errors import SotseqError
from sotseq.mission.model import Mission
from sotseq.progress import add_quiet_option, progress

EXIT_OK, EXIT_FAILED = 0, 3
COMMANDS = ("execute", "robustness")


def add_parsers(sub: Any) -> None:
    """Add ``execute`` and ``robustness`` to the subcommands of ``sotseq``."""
    p = sub.add_parser(
        "execute",
        help="run a schedule in a world that differs from the mission's",
        description="Execute a schedule (e.g. optimize's schedule.json) in a perturbed "
        "world (--world file, or --perturb drawn with --seed), supervised by time (the "
        "optimized instants) or by events (entries when the relations' events happened, "
        "removals when the error reaches its optimized value; the default). The "
        "controller keeps joint velocities within their limits by scaling q̇ uniformly; "
        "a world's latency (latency=T, in seconds) applies each q̇ T after it was commanded. "
        "Writes schedule.json (as executed), trajectory.npz, report.json (with the "
        "outcome), gantt.png, errors.png, and replay.html with --replay. Exit status: 0 "
        "success, 3 the run failed (the first failure is printed), 2 bad input.",
    )
    p.add_argument("mission", type=Path, help="mission YAML file")
    p.add_argument("--schedule", type=Path, required=True, help="schedule.json to execute")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--mode", choices=("events", "time"), default="events", help="supervision (default: events)"
    )
    world = p.add_mutually_exclusive_group()
    world.add_argument("--world", type=Path, help="world file (docs/mission-format.md)")
    world.add_argument(
        "--perturb",
        help="perturbation spec drawn with --seed, e.g. can.position=0.02,initial=0.05 "
        "or latency=0.02 (docs/mission-format.md)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the --perturb draw (default 0)")
    p.add_argument("--replay", action="store_true", help="also write replay.html")
    add_quiet_option(p)

    p = sub.add_parser(
        "robustness",
        help="execute a schedule in many perturbed worlds (Dask)",
        description="Draw --scenarios worlds from --perturb once (seeded: the same scenes "
        "wherever they run), execute each in both modes on a Dask cluster (a local one "
        "by default, or --scheduler tcp://HOST:PORT), print success rates, duration "
        "median and 95th percentile and failure causes, and write robustness.json and "
        "robustness.png into --out.",
    )
    p.add_argument("mission", type=Path, help="mission YAML file")
    p.add_argument("--schedule", type=Path, required=True, help="schedule.json to test")
    p.add_argument("--scenarios", type=int, default=100, help="scenes to draw (default 100)")
    p.add_argument("--perturb", required=True, help="perturbation spec (docs/mission-format.md)")
    p.add_argument("--seed", type=int, default=0, help="root seed of the draws (default 0)")
    p.add_argument("--out", type=Path, default=Path("."), help="output folder (default: .)")
    p.add_argument(
        "--scheduler", help="address of a running Dask scheduler (default: a local cluster)"
    )
    p.add_argument("--workers", type=int, help="processes of the local cluster (default: cores)")
    add_quiet_option(p)


def _world(args: argparse.Namespace, mission: Mission) -> Any:
    from sotseq.scene.perturb import World, draw_world, load_world, parse_perturbation

    if args.world is not None:
        return load_world(args.world, mission)
    if args.perturb is not None:
        return draw_world(parse_perturbation(args.perturb, mission), mission, args.seed)
    return World()


def _execute(args: argparse.Namespace, mission: Mission) -> int:
    from sotseq.constraints.evaluate import evaluate_constraints
    from sotseq.execution.execute import Plan, execute
    from sotseq.outputs.run import write_run
    from sotseq.scene.perturb import apply_world
    from sotseq.schedule.model import load_schedule

    world = _world(args, mission)
    schedule = load_schedule(mission, args.schedule)
    t0 = time.perf_counter()
    plan = Plan(mission, schedule)
    with progress(None, f"execute ({args.mode} mode)"):
        ex = execute(plan, world, args.mode)
    wall = time.perf_counter() - t0
    if ex.result is None:
        assert ex.failure is not None
        raise SotseqError(f"the execution could not be simulated: {ex.failure.detail}")
    true = apply_world(mission, world)
    constraints = evaluate_constraints(true, ex.result, plan.collisions)
    write_run(
        args.out,
        true,
        ex.result,
        constraints,
        title=f"{mission.name} (executed, {args.mode} mode)",
        report_extra={
            "execution": ex.to_dict(),
            "nominal_duration": schedule.duration,
            "execution_wall_time": wall,
        },
        schedule_extra={"executed": args.mode, "nominal_duration": schedule.duration},
        replay=args.replay,
    )
    files = "schedule.json, trajectory.npz, report.json, gantt.png, errors.png, dynamics.png, "
    files += "report.html"
    if args.replay:
        files += ", replay.html"
    status = "success" if ex.success else "FAILED"
    print(
        f"{args.mode} mode: {status}; duration {ex.duration:.3f} s (nominal "
        f"{schedule.duration:.3f} s), {ex.passes} simulation(s), {wall:.2f} s"
    )
    if ex.failure is not None:
        f = ex.failure
        print(f"first failure at t = {f.time:.3f} s: {f.cause}: {f.detail}")
    for b in ex.over_budget:
        print(f"over the plan's dynamics budget (not a failure): {b.detail}")
    print(f"wrote {args.out}/{files}")
    return EXIT_OK if ex.success else EXIT_FAILED


def _robustness(args: argparse.Namespace, mission: Mission) -> int:
    from sotseq._io import write_json
    from sotseq.execution.robustness import format_table, plot_robustness, run_robustness
    from sotseq.scene.perturb import parse_perturbation
    from sotseq.schedule.model import load_schedule

    spec = parse_perturbation(args.perturb, mission)
    schedule = load_schedule(mission, args.schedule)
    if args.scenarios < 1:
        raise SotseqError(f"--scenarios must be >= 1, got {args.scenarios}")
    if args.workers is not None and args.workers < 1:
        raise SotseqError(f"--workers must be >= 1, got {args.workers}")
    with progress(args.scenarios, "robustness", unit="scenes") as bar:
        report = run_robustness(
            mission,
            schedule,
            spec,
            args.scenarios,
            seed=args.seed,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=lambda done, total: bar.update(completed=done, status=f"{done}/{total}"),
        )
    args.out.mkdir(parents=True, exist_ok=True)
    write_json(args.out / "robustness.json", report.to_dict())
    plot_robustness(args.out / "robustness.png", report)
    print(format_table(report))
    print(f"wrote {args.out}/robustness.json, robustness.png")
    return EXIT_OK


def dispatch(args: argparse.Namespace, mission: Mission) -> int:
    """Run ``execute`` or ``robustness``."""
    if args.command == "execute":
        return _execute(args, mission)
    return _robustness(args, mission)
