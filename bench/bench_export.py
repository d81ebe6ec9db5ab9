"""Export speed: the fridge demo's run as a rosbag2 (target: 5 s), and the other formats.

Run: ``python bench/bench_export.py [RUN_DIR]``. Without RUN_DIR, the fridge mission's
sequential baseline is built and simulated first (``sotseq baseline``, a few minutes on
two cores) into a temporary folder. Prints the machine and its load, the run's size,
then for each export (``sotseq export`` in a fresh process, as a user runs it) the wall
time and the CPU time of the process, the median of three, and the size written.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FRIDGE = HERE.parent / "sotseq" / "scenes" / "fridge" / "mission.yaml"
EXPORTS = [
    ("rosbag2", "bag", []),
    ("rosbag2", "bag_50hz", ["--rate", "50"]),
    ("trajectory", "trajectory.yaml", []),
    ("csv", "run.csv", []),
]


def run(args: list[str]) -> tuple[float, float]:
    """Wall and CPU time [s] of ``python -m sotseq.cli ARGS`` in a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "sotseq.cli", *args], check=True, capture_output=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*")) if path.is_dir() else path.stat().st_size


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", nargs="?", type=Path, help="a run folder (default: the baseline's)")
    args = ap.parse_args()
    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}, load average {os.getloadavg()[0]:.1f}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        if args.run_dir is not None:
            run_dir = args.run_dir
        else:
            run_dir = root / "fridge"
            wall, _ = run(["baseline", str(FRIDGE), "--out", str(run_dir), "--quiet"])
            print(f"fridge baseline run written in {wall:.0f} s")
        with np.load(run_dir / "trajectory.npz") as npz:
            n, nq, n_obj = npz["t"].size, npz["q"].shape[1], npz["object_names"].size
            duration = float(npz["t"][-1])
        print(f"run: {run_dir}: {n} points, {duration:.1f} s, {nq} joints, {n_obj} objects")
        for fmt, name, extra in EXPORTS:
            out = root / name
            walls, cpus = [], []
            for _ in range(3):
                w, c = run(["export", str(run_dir), "--format", fmt, "--out", str(out), *extra])
                walls.append(w)
                cpus.append(c)
            label = f"{fmt} {' '.join(extra)}".strip()
            print(
                f"  {label:<20} wall {statistics.median(walls):5.2f} s, CPU "
                f"{statistics.median(cpus):5.2f} s (whole process, imports included), "
                f"{size(out) / 1e6:6.1f} MB"
            )
    print("target: rosbag2 export of the fridge run in <= 5 s")


if __name__ == "__main__":
    main()
