"""The command jobs around :func:`~sotseq.jobs.optimize.optimize_mission`.

``sotseq demo`` (:func:`run_demo`, the paper's experiment end to end) and the summary
table printed after an optimization (:func:`print_summary`).
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

from sotseq.jobs.optimize import FRIDGE_CAMERA, Outcome, optimize_mission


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
        ("optimization wall time", f"{s['optimization_wall_time']:.1f} s" + _limit(s)),
        ("verification wall time", f"{s['verification_wall_time']:.1f} s"),
        (
            "iterations / simulations",
            f"{s['iterations']} / {s['simulations']} ({s['workers']} worker processes)",
        ),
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


def _limit(s: dict[str, Any]) -> str:
    limit = s.get("time_limit")
    each = " per start" if s.get("starts", 1) > 1 else ""
    return f" (time limit {limit:g} s{each})" if limit is not None else ""


def _polish_line(record: dict[str, Any]) -> str:
    if not record.get("tried"):
        return f"not run ({record['skipped']})" if record.get("skipped") else "not run"
    end = record.get("end")
    found = f"{end:.2f} s" if end is not None else "no feasible point"
    rounds = record.get("rounds") or []
    n = len(rounds)
    more = f", then {n} round{'s' if n > 1 else ''} of search and polish" if n else ""
    return (
        f"{'kept' if record['kept'] else 'not kept'} ({record['start']:.2f} s -> {found}, "
        f"{record.get('iterations', 0)} iterations, {record.get('wall_time', 0.0):.1f} s"
        f"{more})"
    )


def _gap(gap: float | None) -> str:
    return f"{gap:.2f}x" if gap is not None else "none (the bound is 0)"


def run_demo(
    out: str | os.PathLike[str],
    *,
    max_iter: int = 40,
    workers: int | None = None,
    mission_path: Path | None = None,
    time_limit: float | None = None,
) -> Outcome:
    """The paper's experiment end to end: the fridge mission on Talos.

    Validates the packaged mission, builds and simulates the sequential baseline (into
    ``out/baseline``), optimizes, verifies at dt/5, writes the figures and ``replay.html``.
    On a cold Numba cache, the exact gradients' kernel compiles while the search runs
    (:mod:`sotseq.jobs.warm`). ``time_limit``: that of
    :class:`~sotseq.jobs.optimize.OptimizeOptions`.
    """
    from sotseq.mission.model import load_mission
    from sotseq.scenes.fridge import fridge_mission_path

    out = Path(out)
    t0 = time.perf_counter()
    mission = load_mission(mission_path or fridge_mission_path())
    print(
        f"mission '{mission.name}': {len(mission.tasks)} tasks, {len(mission.relations)} "
        f"relations, {mission.robot.nv} DOF"
    )

    outcome = optimize_mission(
        mission,
        out,
        max_iter=max_iter,
        workers=workers,
        baseline_out=out / "baseline",
        camera=FRIDGE_CAMERA,
        replay=True,
        warm_up=True,
        time_limit=time_limit,
    )
    outcome.summary["demo_wall_time"] = time.perf_counter() - t0
    return outcome
