"""Robustness of the fridge demo's optimized schedule, in both execution modes.

Run: ``python bench/bench_robustness.py [--schedule S] [--scenarios 100] [--workers 2]``.
Without ``--schedule`` the fridge mission is optimized first (``sotseq optimize``, about
1-3 minutes) and its schedule.json is used. The scenes are the issue's: the can moved
uniformly by ±2 cm in x and y, the whole fridge (body, door, handle) by ±1 cm in x and y
(``can.position=0.02,fridge_back+door.position=0.01``), 100 scenes, seed 0. Prints the
table of ``sotseq robustness`` and the targets, and the wall time of the batch on a local
Dask cluster (its start and each worker's first plan included in ``total``).

``--robust K [--robust-seed N] [--robust-iter I]`` then optimizes a robust schedule from
the nominal one (``sotseq optimize --from S --scenarios K --perturb SPEC --seed N
--max-iter I``: problem (7) on K scenes drawn with seed N, 1 by default so that they
differ from the batch's scenes of ``--seed``; scenes the slowed baseline breaks are
discarded, and printed), runs the same batch (fresh scenes) on it and prints the issue's
target: time-mode success >= 90 % at <= 1.3 x the nominal optimized duration. On the
fridge each trial then costs K + 1 simulations (about 15-20 minutes for K = 5 and 10
iterations on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sotseq.execution.robustness import RobustnessReport
    from sotseq.mission.model import Mission
    from sotseq.schedule.model import Schedule

HERE = Path(__file__).resolve().parent
FRIDGE = HERE.parent / "sotseq" / "scenes" / "fridge" / "mission.yaml"
SPEC = "can.position=0.02,fridge_back+door.position=0.01"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--schedule", type=Path, help="schedule.json of the fridge (default: optimize)")
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--perturb", default=SPEC)
    ap.add_argument("--out", type=Path, help="also write robustness.json and .png here")
    ap.add_argument("--robust", type=int, metavar="K", help="also a robust schedule on K scenes")
    ap.add_argument("--robust-seed", type=int, default=1, help="seed of its K scenes (default 1)")
    ap.add_argument(
        "--robust-iter", type=int, default=10, help="search iterations of the robust schedule"
    )
    args = ap.parse_args()

    from sotseq.execution.robustness import format_table, plot_robustness, run_robustness
    from sotseq.mission.model import load_mission
    from sotseq.schedule.model import load_schedule

    mission = load_mission(FRIDGE)
    sched_path = args.schedule
    if sched_path is None:
        from sotseq.jobs.optimize import optimize_mission

        tmp = Path(tempfile.mkdtemp(prefix="bench-robustness-"))
        t0 = time.perf_counter()
        optimize_mission(mission, tmp, progress=None, log=lambda _m: None)
        print(f"optimized the fridge in {time.perf_counter() - t0:.1f} s -> {tmp}")
        sched_path = tmp / "schedule.json"
    schedule = load_schedule(mission, sched_path)
    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"{args.workers} Dask workers"
    )
    t0 = time.perf_counter()
    report = run_robustness(
        mission, schedule, args.perturb, args.scenarios, seed=args.seed, workers=args.workers
    )
    total = time.perf_counter() - t0
    print(format_table(report))
    s = report.summary
    nom = report.nominal
    print(f"total {total:.1f} s (cluster start and workers' first plans included)")
    print("targets:")
    print(f"  events success      {100 * s['events']['success_rate']:5.1f} %  (>= 95 %)")
    print(
        f"  events median       {s['events']['median_over_nominal']:.3f} x nominal {nom:.3f} s"
        "  (<= 1.15)"
    )
    print(f"  time success        {100 * s['time']['success_rate']:5.1f} %  (measured)")
    print(
        f"  {args.scenarios} scenes x 2 modes  {report.wall_time:.1f} s batch, {total:.1f} s "
        "total  (<= 60 s)"
    )
    print(f"  events passes (max) {s['events']['passes_max']}")
    # the same scenes in time mode without the controller's velocity saturation (what
    # the plain simulation of the plan gives), in this process
    from sotseq.execution.execute import Plan, execute
    from sotseq.scene.perturb import draw_world, parse_perturbation, scene_seeds

    plain = Plan(mission, schedule, saturate=False)
    spec = parse_perturbation(args.perturb, mission)
    causes: dict[str, int] = {}
    ok = 0
    for seq in scene_seeds(args.seed, args.scenarios):
        ex = execute(plain, draw_world(spec, mission, seq), "time")
        ok += ex.success
        if ex.failure is not None:
            causes[ex.failure.cause] = causes.get(ex.failure.cause, 0) + 1
    print(
        f"  time success without velocity saturation {ok}/{args.scenarios}; first failures {causes}"
    )
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "robustness.json").write_text(json.dumps(report.to_dict(), indent=1))
        plot_robustness(args.out / "robustness.png", report)
    if args.robust:
        _robust(args, mission, schedule, report)


def _robust(
    args: argparse.Namespace,
    mission: Mission,
    nominal_schedule: Schedule,
    nominal: RobustnessReport,
) -> None:
    """Optimize on --robust scenes from the nominal schedule, then the same fresh batch."""
    from sotseq.execution.robustness import format_table, run_robustness
    from sotseq.jobs.optimize import optimize_mission

    tmp = Path(tempfile.mkdtemp(prefix="bench-robust-"))
    t0 = time.perf_counter()

    def log(line: str) -> None:
        if line.startswith("robust:"):  # the scenes kept, discarded, and the start
            print(f"  {line}")

    outcome = optimize_mission(
        mission,
        tmp,
        start=nominal_schedule,  # robustify the nominal plan, as a user would
        scenarios=args.robust,
        perturb=args.perturb,
        seed=args.robust_seed,
        max_iter=args.robust_iter,
        progress=None,
        log=log,
    )
    print(
        f"robust schedule on {args.robust} scenes (seed {args.robust_seed}): "
        f"{outcome.result.schedule.duration:.3f} s, verified {outcome.verification['passed']}, "
        f"in {time.perf_counter() - t0:.1f} s -> {tmp}"
    )
    report = run_robustness(
        mission,
        outcome.result.schedule,
        args.perturb,
        args.scenarios,
        seed=args.seed,
        workers=args.workers,
    )
    print(format_table(report))
    rate = report.summary["time"]["success_rate"]
    ratio = report.nominal / nominal.nominal
    print(
        f"  robust, time mode   {100 * rate:5.1f} % success at {ratio:.3f} x the nominal "
        f"optimized duration  (>= 90 % at <= 1.3)"
    )
    if args.out is not None:
        (args.out / "robustness_robust.json").write_text(json.dumps(report.to_dict(), indent=1))


if __name__ == "__main__":
    main()
