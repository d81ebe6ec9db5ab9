"""Full optimization figures: the two-hand example, the 11-task mission, the fridge.

Run: ``python bench/bench_optimize.py`` (or ``make bench``). For each mission and method
(the feasible-path search alone, the search then its SLSQP polish with exact gradients,
which is what ``sotseq optimize`` runs, and SLSQP with exact gradients from the
baseline): the ratio to the sequential baseline, the ratio to the lower bound of
:func:`sotseq.optimization.bound.lower_bound` (its gap), the number of simulations, the wall time
of the optimization (dt/5 verification excluded), and whether the result verified at
dt/5. "search" is the search part of the "search + polish" run. For the joint tasks
(grippers) of its result, the time from entry to regulation and its ratio to the best
eq. (5) time (:func:`sotseq.optimization.shape.shape_ratios`). ``--skip-slsqp`` leaves
SLSQP out; ``--fd`` adds SLSQP with finite differences (the paper's method);
``--only NAME`` runs one mission (``two-hands``, ``11-task``, ``fridge``).
``--time-limits 30,45`` adds the search + polish under each time limit (``sotseq optimize
--time-limit``): what a budget buys.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run(
    path: Path,
    simulator: str,
    max_iter: int,
    method: str = "search",
    gradient: str = "exact",
    polish: bool = True,
    time_limit: float | None = None,
) -> dict:
    from sotseq.jobs.optimize import optimize_mission
    from sotseq.mission.model import load_mission
    from sotseq.optimization.shape import shape_ratios
    from sotseq.simulation import get_simulator

    m = load_mission(path)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        outcome = optimize_mission(
            m,
            out,
            simulator=simulator,
            max_iter=max_iter,
            method=method,
            gradient=gradient,
            polish=polish,
            time_limit=time_limit,
            progress=None,
            log=lambda _m: None,
        )
        wall = time.perf_counter() - t0
    s = dict(outcome.summary)
    s["total_wall_time"] = wall
    if outcome.result.feasible:
        run = get_simulator("fast")(m, outcome.result.schedule, m.dt)
        s["shapes"] = shape_ratios(m, run)
    return s


def line(
    label: str, duration: float, s: dict, simulations: int, wall: float, verified: bool
) -> str:
    bound = s["lower_bound"]
    gap = f"{duration / bound:5.2f}" if bound > 0 else "  n/a"
    return (
        f"{label:34s} {duration:7.2f} s  / baseline {duration / s['baseline_duration']:.3f}  "
        f"/ bound {gap}  simulations {simulations:5d}  wall {wall:6.1f} s  verified {verified}"
    )


MISSIONS = ("two-hands", "11-task", "fridge")


def _polish(record: dict) -> str:
    if not record.get("tried"):
        return "not run"
    return "kept" if record.get("kept") else "not kept"


def main() -> None:
    from sotseq.scenes.fridge import fridge_mission_path

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", choices=MISSIONS, help="run one mission")
    ap.add_argument("--skip-slsqp", action="store_true", help="leave SLSQP from the baseline out")
    ap.add_argument("--fd", action="store_true", help="add SLSQP with finite differences")
    ap.add_argument(
        "--time-limits",
        type=lambda text: [float(v) for v in text.split(",")],
        default=[],
        help="comma-separated time limits [s] for extra search + polish runs",
    )
    args = ap.parse_args()
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}; {os.cpu_count()} worker processes"
    )
    paths = [
        HERE.parent / "examples" / "talos_two_hands.yaml",
        HERE / "talos_11_tasks.yaml",
        fridge_mission_path(),
    ]
    missions = [(m, p) for m, p in zip(MISSIONS, paths, strict=True) if args.only in (None, m)]
    for label, path in missions:
        both = run(path, "fast", 40)
        polish = both["polish"]
        print(
            f"{label}: baseline {both['baseline_duration']:.2f} s, lower bound "
            f"{both['lower_bound']:.2f} s"
        )
        if polish.get("tried"):
            print(
                line(
                    "  search",
                    polish["start"],
                    both,
                    polish["simulations_before"],
                    both["optimization_wall_time"] - polish["solve_wall_time"],
                    True,
                )
            )
        print(
            line(
                "  search + polish",
                both["optimized_duration"],
                both,
                both["simulations"],
                both["optimization_wall_time"],
                both["verified"],
            )
            + f"  (polish {_polish(polish)})"
        )
        if both.get("shapes"):
            ratios = ", ".join(
                f"{name} {taken:.2f} s ({taken / best:.2f}x)"
                for name, (taken, best) in both["shapes"].items()
            )
            print(f"  joint tasks, entry to regulation (x their best eq. (5) time): {ratios}")
        for limit in args.time_limits:
            s = run(path, "fast", 40, time_limit=limit)
            print(
                line(
                    f"  time limit {limit:g} s",
                    s["optimized_duration"],
                    s,
                    s["simulations"],
                    s["optimization_wall_time"],
                    s["verified"],
                )
                + f"  ({s['status']}, polish {_polish(s['polish'])})"
            )
        if not args.skip_slsqp:
            for gradient in ("exact", "fd") if args.fd else ("exact",):
                s = run(path, "fast", 40, method="slsqp", gradient=gradient)
                print(
                    line(
                        f"  SLSQP + {gradient} gradients",
                        s["optimized_duration"],
                        s,
                        s["simulations"],
                        s["optimization_wall_time"],
                        s["verified"],
                    )
                )


if __name__ == "__main__":
    main()
