"""Multi-start of ``sotseq optimize --starts N``: a local Dask cluster against one process.

Run: ``python bench/bench_starts.py [--mission M] [--starts 3] [--max-iter 60]
[--workers 2]``. Optimizes the mission (default: examples/talos_two_hands.yaml) twice
with the same N independent starts (:mod:`sotseq.jobs.starts`): on a local Dask cluster
of ``min(N, --workers)`` single-threaded worker processes, and one after another in this
process (the mission passed without its file). Prints, per way, the wall time of the
whole command (baseline, cluster start, starts, files), of the starts alone, each
start's duration, ratio and wall time, and whether both ways wrote the same schedule
(they must: each start is seeded by its index).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

HERE = Path(__file__).resolve().parent
TWO_HANDS = HERE.parent / "examples" / "talos_two_hands.yaml"


def _run(mission, out: Path, args: argparse.Namespace) -> tuple[float, dict]:
    from sotseq.jobs.optimize import optimize_mission

    t0 = time.perf_counter()
    optimize_mission(
        mission,
        out,
        starts=args.starts,
        max_iter=args.max_iter,
        workers=args.workers,
        progress=None,
        log=lambda _m: None,
    )
    return time.perf_counter() - t0, json.loads((out / "optimization.json").read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", type=Path, default=TWO_HANDS)
    ap.add_argument("--starts", type=int, default=3)
    ap.add_argument("--max-iter", type=int, default=60)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    from sotseq.mission.model import load_mission

    mission = load_mission(args.mission)
    tmp = Path(tempfile.mkdtemp(prefix="bench-starts-"))
    print(
        f"{args.mission.name}: --starts {args.starts}, --max-iter {args.max_iter}; "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load "
        f"{os.getloadavg()[0]:.1f}"
    )
    runs = {}
    for way, m in (("local cluster", mission), ("in-process", replace(mission, source=None))):
        wall, rec = _run(m, tmp / way.replace(" ", "-"), args)
        runs[way] = rec
        starts = ", ".join(
            f"{s['start']}: {s['duration']:.3f} s ({s['ratio']:.3f}, "
            f"{'verified' if s['verified'] else 'NOT verified'}, {s['wall_time']:.1f} s)"
            for s in rec["starts"]
        )
        print(
            f"  {way:<14} total {wall:6.1f} s, starts {rec['starts_wall_time']:6.1f} s, "
            f"cluster start {rec['cluster_start_time']:4.1f} s; best start "
            f"{rec['best_start']}, ratio {rec['ratio']:.3f}; {starts}"
        )
    a, b = runs.values()
    print(f"  same schedule both ways: {a['x'] == b['x']}")


if __name__ == "__main__":
    main()
