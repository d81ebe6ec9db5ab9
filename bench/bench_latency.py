"""Controller latency: a schedule executed with the loop delayed by T, in both modes.

Run: ``python bench/bench_latency.py SCHEDULE [--mission M] [--latency 0,0.005,...]``.
For each latency T [s] (any value: the delay is exact, not rounded to steps), executes
``SCHEDULE`` (e.g. ``sotseq optimize``'s schedule.json of the fridge demo) in the
mission's own world with ``latency=T``, in ``time`` and ``events`` mode, and prints a
Markdown table: success, duration, its ratio to the nominal optimized duration, the first
failure (time, cause, detail), the plan's dynamics budgets exceeded (not failures) and
the events mode's fixed-point passes, with the wall time of each row. ``--json FILE``
also writes the rows.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sotseq.execution.execute import Plan, execute_both
from sotseq.mission.model import load_mission
from sotseq.scene.perturb import World
from sotseq.schedule.model import load_schedule

FRIDGE = Path(__file__).resolve().parents[1] / "sotseq" / "scenes" / "fridge" / "mission.yaml"


def main() -> None:
    """Parse the arguments, execute each latency in both modes, print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("schedule", type=Path)
    ap.add_argument("--mission", type=Path, default=FRIDGE)
    ap.add_argument("--latency", default="0,0.005,0.01,0.02,0.05", help="seconds, commas")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    args = ap.parse_args()
    mission = load_mission(args.mission)
    schedule = load_schedule(mission, args.schedule)
    plan = Plan(mission, schedule)
    nominal = schedule.duration
    rows = []
    print(f"{mission.name}: nominal optimized duration {nominal:.3f} s, dt = {mission.dt} s\n")
    print(
        "| latency | T/dt | mode | success | duration | / nominal | first failure | "
        "every failure | over budget | passes |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for text in args.latency.split(","):
        latency = float(text)
        t0 = time.perf_counter()
        runs = execute_both(plan, World(latency=latency))
        wall = time.perf_counter() - t0
        for mode in ("time", "events"):
            ex = runs[mode]
            f = ex.failure
            first = f"{f.time:.3f} s {f.cause}: {f.detail}" if f else "–"
            causes: dict[str, int] = {}
            for g in ex.failures:
                causes[g.cause] = causes.get(g.cause, 0) + 1
            every = ", ".join(f"{c} ×{k}" for c, k in causes.items()) or "–"
            over = "; ".join(b.detail for b in ex.over_budget) or "–"
            row = {
                "latency": latency,
                "steps": latency / mission.dt,
                "mode": mode,
                "success": ex.success,
                "duration": ex.duration,
                "ratio": ex.duration / nominal,
                "failure": f.to_dict() if f else None,
                "failures": [g.to_dict() for g in ex.failures],
                "over_budget": [b.to_dict() for b in ex.over_budget],
                "passes": ex.passes,
                "wall_time_both_modes": wall,
            }
            rows.append(row)
            print(
                f"| {latency * 1000:g} ms | {row['steps']:g} | {mode} | "
                f"{'yes' if ex.success else 'no'} | {ex.duration:.3f} s | "
                f"{row['ratio']:.3f} | {first} | {every} | {over} | {ex.passes} |"
            )
        print(f"<!-- {latency * 1000:g} ms: both modes in {wall:.1f} s wall -->")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
