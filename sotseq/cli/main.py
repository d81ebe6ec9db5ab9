"""The ``sotseq`` command line: argument parsing and dispatch only.

Library errors and bad options become one readable line on stderr and exit status 2,
never a traceback (one line per problem of a mission file). Exit statuses: 0 done, 2 bad
input, 3 no verified feasible schedule, 128 + N stopped by signal N before anything was
written (130 SIGINT, 143 SIGTERM), 141 stdout closed early (``sotseq validate M | head``:
the output stops quietly, as a tool killed by SIGPIPE).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from sotseq.errors import MissionError, SotseqError, library_errors
from sotseq.interrupts import Stopped, current, guarded
from sotseq.mission.model import Mission, load_mission
from sotseq.progress import add_quiet_option, configure, progress

EXIT_OK, EXIT_BAD_INPUT, EXIT_INFEASIBLE, EXIT_BROKEN_PIPE = 0, 2, 3, 141


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (no usage block) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        text = _printable(f"{self.prog}: error: {message} (see {self.prog} --help)")
        self.exit(EXIT_BAD_INPUT, text + "\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _step(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number [s], got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0 [s], got {text}")
    return value


def _margin(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1), got {text!r}") from None
    if not (math.isfinite(value) and 0 <= value < 1):
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1), got {text}")
    return value


def _folder(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder, got an empty string")
    return Path(text)


def get_argument_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand (separate from :func:`main` for testing)."""
    parser = _Parser(
        prog="sotseq",
        description="Time-optimal realization of a robot mission by a Stack of Tasks "
        "(Keith, Mansard, Miossec, Kheddar 2009).",
    )
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=_Parser
    )
    _add_run_parsers(sub)
    _add_optimize_parsers(sub)
    _add_export_parser(sub)
    from sotseq.cli.execute import add_parsers

    add_parsers(sub)  # execute, robustness
    return parser


def _add_run_parsers(sub: Any) -> None:
    """validate, simulate and baseline: a mission file in, a run folder out."""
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
        "trajectory.npz, report.json, gantt.png, errors.png, dynamics.png.",
    )
    p.add_argument("mission", type=Path, help="mission YAML file")
    p.add_argument(
        "--schedule", type=Path, help="schedule.json to run instead of the mission's own"
    )
    p.add_argument("--dt", type=_step, help="Euler step [s] (default: the mission's)")
    p.add_argument("--out", type=_folder, required=True, help="output folder")
    add_quiet_option(p)

    p = sub.add_parser(
        "baseline",
        help="build and simulate the sequential baseline",
        description="Run the tasks one at a time in an order consistent with "
        "the relations, each removed at its regulation time, and "
        "write the same files as simulate.",
    )
    p.add_argument("mission", type=Path, help="mission YAML file")
    p.add_argument("--dt", type=_step, help="Euler step [s] (default: the mission's)")
    p.add_argument("--out", type=_folder, required=True, help="output folder")
    add_quiet_option(p)


def _add_optimize_parsers(sub: Any) -> None:
    """optimize, and demo: the fridge mission optimized from its baseline."""
    p = sub.add_parser(
        "optimize",
        help="compute the time-optimal schedule (problem 7)",
        description="Start from the sequential baseline (or --from), solve problem (7) (by "
        "default with the feasible-path search, or --method slsqp), verify the result with "
        "the reference simulator at dt/5, and write "
        "the files of simulate plus optimization.json. Exit status: 0 optimized "
        "and verified, 3 no verified feasible schedule (the best one is still "
        "written, with its violations named), 2 bad input. Ctrl-C or SIGTERM "
        "stops the search cleanly and writes the best feasible schedule found so far; "
        "after the search, a first signal lets the dt/5 verification finish, a second "
        "skips it (the result is written as not verified, exit 3). The files are moved "
        "into --out together: it holds the old set or the whole new one.",
    )
    _optimization_options(p)
    _time_limit_option(p, starts=True)
    add_quiet_option(p)

    p = sub.add_parser(
        "demo",
        help="the paper's experiment: Talos takes a can out of a fridge",
        description="Validate the packaged fridge mission (11 tasks, sotseq/scenes/fridge), "
        "build its sequential baseline, optimize it, verify at dt/5, and write "
        "everything optimize writes plus baseline/ and replay.html into --out.",
    )
    p.add_argument(
        "--out",
        type=_folder,
        default=Path("sotseq-demo"),
        help="output folder (default: ./sotseq-demo)",
    )
    p.add_argument("--max-iter", type=_positive_int, default=40, help="search iterations at most")
    p.add_argument(
        "--workers", type=_positive_int, help="processes for simulations in parallel (>= 1)"
    )
    _time_limit_option(p)
    add_quiet_option(p)


def _time_limit_option(p: argparse.ArgumentParser, starts: bool = False) -> None:
    each = "; with --starts N, each start's" if starts else ""
    p.add_argument(
        "--time-limit",
        type=_step,
        metavar="SECONDS",
        help=f"wall time of the optimization, search and polish (default: none{each}): "
        "at the limit the search stops with its best iterate that held the dt/5 preview "
        "(an SQP --method after its iteration), a polish stops after its iteration, none "
        "starts after it, and the result is verified at dt/5 as usual",
    )


def _add_export_parser(sub: Any) -> None:
    """export: a run folder as a rosbag2, a JointTrajectory or a CSV."""
    p = sub.add_parser(
        "export",
        help="write a run as a ROS 2 bag, a JointTrajectory (YAML) or a CSV",
        description="Export the run folder written by simulate, baseline, optimize or demo. "
        "rosbag2: a bag folder (MCAP storage) with /joint_states (sensor_msgs/JointState, "
        "free and locked joints), /tf (every object's pose in 'world'), /tf_static (the "
        "robot's root link), /sotseq/objects (visualization_msgs/MarkerArray, every object's "
        "shape) and /sotseq/events (std_msgs/String, one JSON line per entry, "
        "regulation, removal, grasp, release). trajectory: one "
        "trajectory_msgs/JointTrajectory as YAML, as 'ros2 topic pub' takes it (default "
        "100 Hz). csv: time, then each joint's position, then each one's velocity. "
        "Without --rate every simulated point is written; with it, the Euler motion is "
        "sampled exactly at k/rate (and at the last instant).",
    )
    p.add_argument("run", type=Path, help="run folder (trajectory.npz, schedule.json, report.json)")
    p.add_argument("--format", required=True, metavar="FORMAT", help="rosbag2, trajectory or csv")
    p.add_argument(
        "--out", type=Path, required=True, help="output: a bag folder, or a .yaml / .csv file"
    )
    p.add_argument("--rate", metavar="HZ", help="sampling rate [Hz] (default: every point)")
    add_quiet_option(p)


def _optimization_options(p: argparse.ArgumentParser, demo: bool = False) -> None:
    if not demo:
        p.add_argument("mission", type=Path, help="mission YAML file")
        p.add_argument("--out", type=_folder, required=True, help="output folder")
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
        type=_positive_int,
        default=60,
        help="solver iterations per start (a search iteration: every time and gain once)",
    )
    p.add_argument(
        "--starts",
        type=_positive_int,
        default=1,
        help="number of starts: the baseline, then perturbed schedules (seeded by --seed and "
        "the start's index), each an independent solve with its own dt/5 verification; "
        "N > 1 runs them as Dask tasks, on a local cluster of min(N, --workers) "
        "single-threaded processes or on --scheduler; the best verified result wins "
        "(ties: the lowest start index)",
    )
    p.add_argument(
        "--margin",
        type=_margin,
        default=0.02,
        help="safety margin on every scaled constraint, in [0, 1) (default 0.02)",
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
        "--workers",
        type=_positive_int,
        help="processes for simulations in parallel, >= 1 (default: every core); with "
        "--starts N > 1, the processes of the local Dask cluster (each start simulates "
        "in its own process)",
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
        "from the search's result, at most 20 iterations, until 8 together shorten its "
        "best feasible point by less than half a step, and is kept only if it verifies "
        "at dt/5, else the "
        "search's result is verified and stands; a kept polish is searched on from and "
        "polished again, at most 2 rounds)",
    )
    if demo:
        return
    p.add_argument(
        "--scenarios",
        type=int,
        metavar="K",
        help="robust schedule: the constraints must also hold in each of K scenes drawn "
        "once from --perturb (the schedule replayed by its instants, as execute --mode "
        "time does; the scenario approach), the dt/5 verification included; check the "
        "result on fresh scenes with 'sotseq robustness' and another --seed; a scene "
        "that the sequential baseline (slowed down 1.5x) breaks is discarded and named; "
        "scenes bound torques by the URDF effort, the mission's acceleration and torque "
        "limits hold in the nominal world",
    )
    p.add_argument(
        "--perturb",
        metavar="SPEC",
        help="perturbation of the --scenarios scenes, e.g. can.position=0.02,initial=0.05 "
        "(syntax in docs/mission-format.md; position, axis, initial, saturation terms)",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="root seed of the --scenarios draws and of the --starts perturbations "
        "(default 0; 'sotseq robustness' with the same seed and count replays the same "
        "scenes)",
    )
    p.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="with --starts N > 1: address of a running Dask scheduler whose workers "
        "import sotseq and read the mission by the same path (default: a local cluster)",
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
    for label, bound in (("acceleration", c.acceleration_limits), ("torque", c.torque_limits)):
        if bound is not None:
            finite = [b for b in bound if math.isfinite(b)]
            span = f"{min(finite):g} to {max(finite):g}" if finite else "none"
            lines.append(f"  {label} limits: {len(finite)} of {len(bound)} joints, {span}")
    for col in c.collisions:
        other = f"robot {', '.join(col.other_links)}" if col.is_self else ", ".join(col.objects)
        lines.append(f"  {', '.join(col.links)} <-> {other} (margin {col.margin} m)")
    massive = [f"{o.name} {o.mass:g} kg" for o in mission.objects if o.mass > 0]
    if massive:
        lines.append(f"  masses: {', '.join(massive)}")
    lines.append(f"objects: {', '.join(o.name for o in mission.objects) or 'none'}")
    lines.append(f"parameters: {mission.parameter_count} (5 per task minus fixed, plus tEnd)")
    return "\n".join(lines)


def _run_and_write(
    mission: Mission, schedule: object, dt: float | None, out: Path, label: str
) -> int:
    from sotseq._io import staged_folder
    from sotseq.constraints.collisions import FastCollisionModel
    from sotseq.constraints.dynamics import dynamics_record
    from sotseq.constraints.evaluate import evaluate_constraints
    from sotseq.outputs.run import run_dynamics, write_run
    from sotseq.schedule.model import Schedule
    from sotseq.simulation.reference import simulate

    assert isinstance(schedule, Schedule)
    t0 = time.perf_counter()
    with library_errors("the simulation"):
        with progress(schedule.duration, "simulate", "s") as bar:
            result = simulate(mission, schedule, dt, progress=lambda t: bar.update(t))
        wall = time.perf_counter() - t0
        with progress(None, "constraints and dynamics"):
            constraints = evaluate_constraints(mission, result, FastCollisionModel(mission))
            dyn = run_dynamics(mission, result)
    with (
        progress(None, "writing files"),
        current().deferred(),
        staged_folder(out) as stage,  # the old set or the whole new
    ):
        write_run(
            stage,
            mission,
            result,
            constraints,
            title=f"{mission.name} ({label})",
            report_extra={
                "simulator": "reference",
                "simulation_wall_time": wall,
                "schedule_kind": label,
            },
            dynamics=dyn,
        )
    violated = [c.name for c in constraints if not c.holds]
    print(
        f"{label}: duration {result.duration:.3f} s, {result.t.size} points, simulated in "
        f"{wall:.2f} s; constraints: {len(constraints) - len(violated)}/{len(constraints)} "
        f"hold"
    )
    if violated:
        print(f"violated: {', '.join(violated)}")
    rec = dynamics_record(mission, result, *dyn)
    print(
        f"dynamics: largest |q̈| {rec['max_acceleration']:.1f} rad/s² "
        f"({rec['max_acceleration_joint']}), largest |τ|/effort {rec['torque_ratio']:.2f} "
        f"({rec['torque_ratio_joint']})"
    )
    print(
        f"wrote {out}/schedule.json, trajectory.npz, report.json, gantt.png, errors.png, "
        "dynamics.png, report.html"
    )
    return EXIT_OK


def _export(args: argparse.Namespace) -> int:
    from sotseq.outputs.export import ExportError, export_run

    rate = None
    if args.rate is not None:
        try:
            rate = float(args.rate)
        except ValueError:
            raise ExportError(f"--rate must be a number of Hz, got '{args.rate}'") from None
    t0 = time.perf_counter()
    written = export_run(args.run, args.format, args.out, rate)
    what = (
        ", ".join(f"{topic} {n}" for topic, n in written.items())
        if isinstance(written, dict)
        else f"{written} points"
    )
    print(f"wrote {args.out} ({args.format}: {what}) in {time.perf_counter() - t0:.2f} s")
    return EXIT_OK


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "export":  # --out is a file or a bag folder
        return _export(args)
    out = getattr(args, "out", None)
    if out is not None and out.exists() and not out.is_dir():
        raise SotseqError(f"--out {out} exists and is not a folder")
    if args.command == "demo":
        from sotseq.jobs.demo import print_summary, run_demo

        outcome = run_demo(
            args.out, max_iter=args.max_iter, workers=args.workers, time_limit=args.time_limit
        )
        print_summary(outcome)
        print(f"  {'whole demo':<24}  {outcome.summary['demo_wall_time']:.1f} s")
        print(
            f"wrote {args.out}/: schedule.json, trajectory.npz, report.json, gantt.png, "
            "errors.png, dynamics.png, report.html, optimization.json, replay.html, baseline/"
        )
        return outcome.exit_code
    if args.command == "validate":
        mission = load_mission(args.mission)
        print(_summary(mission))
        return EXIT_OK
    with progress(None, "loading the mission"):
        mission = load_mission(args.mission)
    if args.command == "simulate":
        from sotseq.limits import check_points
        from sotseq.schedule.model import load_schedule, mission_schedule

        schedule = (
            load_schedule(mission, args.schedule) if args.schedule else mission_schedule(mission)
        )
        if args.dt is not None:
            check_points(schedule.duration, args.dt, "--dt")
        return _run_and_write(mission, schedule, args.dt, args.out, "simulate")
    if args.command == "baseline":
        from sotseq.jobs.optimize import baseline_with_progress
        from sotseq.limits import check_points
        from sotseq.simulation.baseline import MAX_TASK_TIME

        longest = (MAX_TASK_TIME + 1.0) * len(mission.tasks)  # the trials' length at most
        check_points(longest, args.dt or mission.dt, "--dt" if args.dt else "mission.dt")
        with library_errors("the sequential baseline"):
            baseline = baseline_with_progress(mission, args.dt)
        return _run_and_write(mission, baseline, args.dt, args.out, "baseline")
    if args.command == "optimize":
        from sotseq.jobs.demo import print_summary
        from sotseq.jobs.optimize import optimize_mission
        from sotseq.schedule.model import load_schedule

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
            scenarios=args.scenarios,
            perturb=args.perturb,
            seed=args.seed,
            scheduler=args.scheduler,
            warm_up=True,
            time_limit=args.time_limit,
        )
        print_summary(outcome)
        print(
            f"wrote {args.out}/schedule.json, trajectory.npz, report.json, gantt.png, "
            "errors.png, dynamics.png, report.html, optimization.json"
        )
        return outcome.exit_code
    from sotseq.cli.execute import COMMANDS, dispatch

    if args.command in COMMANDS:
        return dispatch(args, mission)
    raise SotseqError(f"unknown command {args.command}")  # argparse prevents this


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``sotseq`` command; returns the exit status.

    SIGINT and SIGTERM are handled for the whole command (:mod:`sotseq.interrupts`): an
    optimization writes its best verified schedule; a run folder is always the old set
    of files or the whole new one; no temporary file or worker process is left.
    """
    try:
        args = get_argument_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0) or a bad option (2, one line printed)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    configure("quiet" if getattr(args, "quiet", False) else "auto")
    try:
        with guarded():
            if args.command == "validate":
                code = _dispatch(args)
            else:
                with progress(None, f"sotseq {args.command}"):  # never silent on a terminal
                    code = _dispatch(args)
            sys.stdout.flush()  # a closed pipe shows here, not at exit
            return code
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    except Stopped as exc:
        print(f"sotseq: stopped by {exc}; nothing was written", file=sys.stderr)
        return exc.exit_code
    except MissionError as exc:
        for line in exc.problems:
            print(f"sotseq: error: {_printable(line)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SotseqError as exc:
        print(f"sotseq: error: {_printable(str(exc))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # e.g. --out not writable
        print(f"sotseq: error: {_printable(str(exc))}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("sotseq: interrupted", file=sys.stderr)
        return 130


def _printable(text: str) -> str:
    """``text`` on one line: line breaks and control characters of names escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def _silence_stdout() -> None:
    """After EPIPE: point stdout at /dev/null, so that the flush at exit stays quiet."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # stdout without a file descriptor (tests)
        pass


if __name__ == "__main__":
    sys.exit(main())
