"""Full optimization timings: the two-hand example and the 11-task mission.

Run: ``python bench/bench_optimize.py`` (or ``make bench``). For each mission: baseline
duration, optimized duration and their ratio, wall time, iterations and simulations,
with finite-difference gradients on the compiled simulator; on the two-hand example the
same optimization on the reference simulator too, side by side. Verification at dt/5 is
part of each run, as in ``sotseq optimize``.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run(path: Path, simulator: str, max_iter: int) -> dict:
    from sotseq.mission import load_mission
    from sotseq.workflow import optimize_mission

    m = load_mission(path)
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        outcome = optimize_mission(
            m, out, simulator=simulator, max_iter=max_iter, progress=None, log=lambda _m: None
        )
        wall = time.perf_counter() - t0
    s = dict(outcome.summary)
    s["total_wall_time"] = wall
    return s


def show(label: str, s: dict) -> None:
    print(
        f"{label:42s} baseline {s['baseline_duration']:7.2f} s  optimized "
        f"{s['optimized_duration']:7.2f} s  ratio {s['ratio']:.3f}  solve "
        f"{s['optimization_wall_time']:7.1f} s  total {s['total_wall_time']:7.1f} s  "
        f"iterations {s['iterations']:3d}  simulations {s['simulations']:5d}  "
        f"verified {s['verified']}"
    )


def main() -> None:
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}; gradients: forward differences in "
        f"{os.cpu_count()} processes"
    )
    example = HERE.parent / "examples" / "talos_two_hands.yaml"
    fast = run(example, "fast", 40)
    show("two-hands example, fast simulator", fast)
    if "--skip-reference" not in sys.argv:
        ref = run(example, "reference", 40)
        show("two-hands example, reference simulator", ref)
        print(
            f"{'':42s} solve-time ratio reference / fast: "
            f"{ref['optimization_wall_time'] / fast['optimization_wall_time']:.1f}x"
        )
    big = run(HERE / "talos_11_tasks.yaml", "fast", 40)
    show("11-task mission, fast simulator", big)
    print(
        "exact gradients: not available yet; the ratio exact / finite differences "
        "cannot be measured"
    )


if __name__ == "__main__":
    main()
