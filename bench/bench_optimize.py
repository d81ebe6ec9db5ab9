"""Full optimization timings: the two-hand example, the 11-task mission, the fridge.

Run: ``python bench/bench_optimize.py`` (or ``make bench``). For each mission: baseline
duration, optimized duration and their ratio, wall time, iterations and simulations, for
the solvers side by side on the compiled simulator: the feasible-path search (the
default), SLSQP with exact gradients (forward sensitivities, where the mission is
covered) and SLSQP with finite-difference gradients (the paper's method), with the
exact / differences ratios; on the two-hand example the search on the reference
simulator too. Verification at dt/5 is part of each run, as in ``sotseq optimize``.
``--skip-slsqp`` and ``--skip-reference`` shorten it.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def run(
    path: Path, simulator: str, max_iter: int, method: str = "search", gradient: str = "fd"
) -> dict:
    from sotseq.mission import load_mission
    from sotseq.workflow import optimize_mission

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
            progress=None,
            log=lambda _m: None,
        )
        wall = time.perf_counter() - t0
    s = dict(outcome.summary)
    s["total_wall_time"] = wall
    return s


def show(label: str, s: dict) -> None:
    print(
        f"{label:42s} baseline {s['baseline_duration']:7.2f} s  optimized "
        f"{s['optimized_duration']:7.2f} s  ratio {s['ratio']:.3f}  solve "
        f"{s['optimization_wall_time']:7.1f} s  verify {s['verification_wall_time']:5.1f} s  "
        f"total {s['total_wall_time']:7.1f} s  "
        f"iterations {s['iterations']:3d}  simulations {s['simulations']:5d}  "
        f"verified {s['verified']}"
    )


def main() -> None:
    from sotseq.scenes.fridge import fridge_mission_path

    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}; {os.cpu_count()} worker processes (search "
        "trials, forward differences)"
    )
    missions = [
        ("two-hands example", HERE.parent / "examples" / "talos_two_hands.yaml"),
        ("11-task mission", HERE / "talos_11_tasks.yaml"),
        ("fridge (demo)", fridge_mission_path()),
    ]
    for label, path in missions:
        search = run(path, "fast", 40)
        show(f"{label}, search", search)
        if "--skip-slsqp" not in sys.argv:
            exact = run(path, "fast", 40, method="slsqp", gradient="exact")
            show(f"{label}, SLSQP + exact gradients", exact)
            sqp = run(path, "fast", 40, method="slsqp", gradient="fd")
            show(f"{label}, SLSQP + differences", sqp)
            print(
                f"{'':42s} search / SLSQP + differences: duration "
                f"{search['optimized_duration'] / sqp['optimized_duration']:.3f}, wall time "
                f"{search['optimization_wall_time'] / sqp['optimization_wall_time']:.3f}"
            )
            print(
                f"{'':42s} SLSQP exact / differences: duration "
                f"{exact['optimized_duration'] / sqp['optimized_duration']:.3f}, wall time "
                f"{exact['optimization_wall_time'] / sqp['optimization_wall_time']:.3f}, "
                f"gradient time {exact['gradient_time']:.1f} s vs {sqp['gradient_time']:.1f} s"
            )
        if path == missions[0][1] and "--skip-reference" not in sys.argv:
            ref = run(path, "reference", 40)
            show(f"{label}, search, reference simulator", ref)
            print(
                f"{'':42s} wall-time ratio reference / fast: "
                f"{ref['optimization_wall_time'] / search['optimization_wall_time']:.1f}x"
            )


if __name__ == "__main__":
    main()
