"""The ``sotseq`` command line: argument parsing and dispatch only.

Library errors become one readable line on stderr and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from sotseq.errors import MissionError, SotseqError
from sotseq.mission import Mission, load_mission

EXIT_OK, EXIT_BAD_INPUT, EXIT_INFEASIBLE = 0, 2, 3


def get_argument_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand (separate from :func:`main` for testing)."""
    parser = argparse.ArgumentParser(
        prog="sotseq",
        description="Time-optimal realization of a robot mission by a Stack of Tasks "
        "(Keith, Mansard, Miossec, Kheddar 2009).",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser(
        "validate",
        help="check a mission file and summarize it",
        description="Report every problem of a mission file, one line each "
        "(exit 2), or print a summary of a valid one.",
    )
    p.add_argument("mission", type=Path, help="mission YAML file")

    p = sub.add_parser(
        "simulate",
        help="simulate a schedule and write its files",
        description="Simulate the mission's own schedule (or --schedule) with "
        "the reference simulator and write schedule.json, "
        "trajectory.npz, report.json, gantt.png, errors.png.",
    )
    p.add_argument("mission", type=Path, help="mission YAML file")
    p.add_argument(
        "--schedule", type=Path, help="schedule.json to run instead of the mission's own"
    )
    p.add_argument("--dt", type=float, help="Euler step [s] (default: the mission's)")
    p.add_argument("--out", type=Path, required=True, help="output folder")

    p = sub.add_parser(
        "baseline",
        help="build and simulate the sequential baseline",
        description="Run the tasks one at a time in an order consistent with "
        "the relations, each removed at its regulation time, and "
        "write the same files as simulate.",
    )
    p.add_argument("mission", type=Path, help="mission YAML file")
    p.add_argument("--dt", type=float, help="Euler step [s] (default: the mission's)")
    p.add_argument("--out", type=Path, required=True, help="output folder")

    p = sub.add_parser(
        "optimize",
        help="compute the time-optimal schedule (problem 7)",
        description="Start from the sequential baseline (or --from), solve problem (7) (by "
        "default with the feasible-path search, or --method slsqp), verify the result with "
        "the reference simulator at dt/5, and write "
        "the files of simulate plus optimization.json. Exit status: 0 optimized "
        "and verified, 3 no verified feasible schedule (the best one is still "
        "written, with its violations named), 2 bad input. Ctrl-C or SIGTERM "
        "stops cleanly and writes the best feasible schedule found so far.",
    )
    _optimization_options(p)

    p = sub.add_parser(
        "demo",
        help="the paper's experiment: Talos takes a can out of a fridge",
        description="Validate the packaged fridge mission (11 tasks, sotseq/scenes/fridge), "
        "build its sequential baseline, optimize it, verify at dt/5, and write "
        "everything optimize writes plus baseline/ and replay.html into --out.",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=Path("sotseq-demo"),
        help="output folder (default: ./sotseq-demo)",
    )
    p.add_argument("--max-iter", type=int, default=40, help="search iterations at most")
    p.add_argument("--workers", type=int, help="processes for simulations in parallel")
    return parser


def _optimization_options(p: argparse.ArgumentParser, demo: bool = False) -> None:
    if not demo:
        p.add_argument("mission", type=Path, help="mission YAML file")
        p.add_argument("--out", type=Path, required=True, help="output folder")
        p.add_argument(
            "--from",
            dest="start",
            type=Path,
            help="schedule.json to start from (resumes an earlier run)",
        )
    p.add_argument(
        "--gradient",
        choices=("exact", "fd"),
        default="exact",
        help="constraint Jacobian of the SQP methods: exact forward sensitivities of the "
        "compiled simulation (every task type, held, hinged and released objects), or "
        "finite differences in parallel processes (the paper's method; default: exact)",
    )
    p.add_argument(
        "--fd-scheme",
        choices=("forward", "central"),
        default="forward",
        help="finite-difference scheme (default: forward)",
    )
    p.add_argument(
        "--max-iter",
        type=int,
        default=60,
        help="solver iterations per start (a search iteration: every time and gain once)",
    )
    p.add_argument(
        "--starts",
        type=int,
        default=1,
        help="number of starts: the baseline, then perturbed schedules",
    )
    p.add_argument(
        "--margin",
        type=float,
        default=0.02,
        help="safety margin on every scaled constraint (default 0.02)",
    )
    p.add_argument(
        "--timing",
        choices=("relative", "absolute"),
        default="relative",
        help="delays of eqs. (12)-(13) (default) or absolute times",
    )
    p.add_argument(
        "--simulator",
        choices=("fast", "reference"),
        default="fast",
        help="simulator used inside the optimization (default: fast)",
    )
    p.add_argument(
        "--workers", type=int, help="processes for simulations in parallel (default: every core)"
    )
    p.add_argument(
        "--method",
        choices=("search", "slsqp", "trust-constr"),
        default="search",
        help="solver: the feasible-path coordinate search (default; derivative-free, "
        "uses --workers), or SciPy's SQP methods with --gradient (slsqp, trust-constr)",
    )
    p.add_argument(
        "--no-polish",
        action="store_true",
        help="skip the SLSQP polish after the search (by default it runs with --gradient "
        "from the search's verified result and is kept only if it verifies at dt/5)",
    )


def _summary(mission: Mission) -> str:
    robot = mission.robot
    lines = [
        f"mission '{mission.name}': valid",
        f"robot: {robot.name} ({robot.urdf_path.name}), {robot.nv} DOF, "
        f"{len(robot.locked_joints)} locked joints",
        f"dt: {mission.dt} s",
        "tasks (priority, highest first):",
    ]
    for t in mission.tasks:
        kind = "optional" if t.optional else "main"
        lines.append(f"  {t.priority:2d}  {t.name:24s} {t.type:12s} {kind:8s} eps={t.tolerance:g}")
    lines.append(f"relations: {len(mission.relations)}")
    for r in mission.relations:
        lines.append(f"  {r.before} {r.type} {r.after}")
    c = mission.constraints
    vel = "off" if c.velocity_scale is None else f"{c.velocity_scale:g} x URDF"
    lines.append(
        f"constraints: joint limits {'on' if c.joint_limits else 'off'}, velocity "
        f"limits {vel}, {len(c.collisions)} collision sets"
    )
    for col in c.collisions:
        lines.append(
            f"  {', '.join(col.links)} <-> {', '.join(col.objects)} (margin {col.margin} m)"
        )
    lines.append(f"objects: {', '.join(o.name for o in mission.objects) or 'none'}")
    lines.append(f"parameters: {mission.parameter_count} (5 per task minus fixed, plus tEnd)")
    return "\n".join(lines)


def _run_and_write(
    mission: Mission, schedule: object, dt: float | None, out: Path, label: str
) -> int:
    from sotseq.constraints import evaluate_constraints
    from sotseq.fast.collisions import FastCollisionModel
    from sotseq.outputs import write_run
    from sotseq.schedule import Schedule
    from sotseq.simulator import simulate

    assert isinstance(schedule, Schedule)
    t0 = time.perf_counter()
    result = simulate(mission, schedule, dt)
    wall = time.perf_counter() - t0
    constraints = evaluate_constraints(mission, result, FastCollisionModel(mission))
    write_run(
        out,
        mission,
        result,
        constraints,
        title=f"{mission.name} ({label})",
        report_extra={
            "simulator": "reference",
            "simulation_wall_time": wall,
            "schedule_kind": label,
        },
    )
    violated = [c.name for c in constraints if not c.holds]
    print(
        f"{label}: duration {result.duration:.3f} s, {result.t.size} points, simulated in "
        f"{wall:.2f} s; constraints: {len(constraints) - len(violated)}/{len(constraints)} "
        f"hold"
    )
    if violated:
        print(f"violated: {', '.join(violated)}")
    print(f"wrote {out}/schedule.json, trajectory.npz, report.json, gantt.png, errors.png")
    return EXIT_OK


def _dispatch(args: argparse.Namespace) -> int:
    out = getattr(args, "out", None)
    if out is not None and out.exists() and not out.is_dir():
        raise SotseqError(f"--out {out} exists and is not a folder")
    if args.command == "demo":
        from sotseq.workflow import print_summary, run_demo

        outcome = run_demo(args.out, max_iter=args.max_iter, workers=args.workers)
        print_summary(outcome)
        print(f"  {'whole demo':<24}  {outcome.summary['demo_wall_time']:.1f} s")
        print(
            f"wrote {args.out}/: schedule.json, trajectory.npz, report.json, gantt.png, "
            "errors.png, optimization.json, replay.html, baseline/"
        )
        return outcome.exit_code
    if args.command == "validate":
        mission = load_mission(args.mission)
        print(_summary(mission))
        return EXIT_OK
    mission = load_mission(args.mission)
    if getattr(args, "dt", None) is not None and args.dt <= 0:
        raise SotseqError(f"--dt must be > 0, got {args.dt}")
    if args.command == "simulate":
        from sotseq.schedule import load_schedule, mission_schedule

        schedule = (
            load_schedule(mission, args.schedule) if args.schedule else mission_schedule(mission)
        )
        return _run_and_write(mission, schedule, args.dt, args.out, "simulate")
    if args.command == "baseline":
        from sotseq.baseline import sequential_baseline

        return _run_and_write(
            mission, sequential_baseline(mission, args.dt), args.dt, args.out, "baseline"
        )
    if args.command == "optimize":
        from sotseq.schedule import load_schedule
        from sotseq.workflow import optimize_mission, print_summary

        start = load_schedule(mission, args.start) if args.start else None
        outcome = optimize_mission(
            mission,
            args.out,
            gradient=args.gradient,
            fd_scheme=args.fd_scheme,
            max_iter=args.max_iter,
            start=start,
            starts=args.starts,
            margin=args.margin,
            timing=args.timing,
            simulator=args.simulator,
            workers=args.workers,
            method=args.method,
            polish=not args.no_polish,
        )
        print_summary(outcome)
        print(
            f"wrote {args.out}/schedule.json, trajectory.npz, report.json, gantt.png, "
            "errors.png, optimization.json"
        )
        return outcome.exit_code
    raise SotseqError(f"unknown command {args.command}")  # argparse prevents this


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sotseq`` command; returns the exit status."""
    args = get_argument_parser().parse_args(argv)
    try:
        return _dispatch(args)
    except MissionError as exc:
        for line in exc.problems:
            print(f"sotseq: error: {line}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SotseqError as exc:
        print(f"sotseq: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # e.g. --out not writable
        print(f"sotseq: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("sotseq: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
