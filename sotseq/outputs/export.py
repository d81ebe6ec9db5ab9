"""A run folder out to ROS 2: a rosbag2 (MCAP), a JointTrajectory (YAML), or a CSV.

The run folder is read, and its motion resampled exactly, by
:mod:`sotseq.outputs.recorded`.

The bag is written by :mod:`sotseq.outputs.rosbag` with ``rosbags`` (pure Python, no ROS
installation), MCAP storage.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from sotseq._io import atomic_path, write_text
from sotseq.outputs.recorded import (
    ExportError,
    RunData,
    check_rate,
    load_run,
    samples,
)
from sotseq.outputs.rosbag import write_rosbag2

#: ``sotseq export --format`` choices.
FORMATS = ("rosbag2", "trajectory", "csv")
#: Sampling rate of ``--format trajectory`` when no ``--rate`` is given [Hz].
TRAJECTORY_RATE = 100.0


def write_csv(run: RunData, out: Path, rate: float | None = None) -> int:
    """time, then each free joint's position, then each one's velocity; one row a sample.

    Returns:
        The number of rows.
    """
    ts, q, qd = samples(run, rate)
    header = (
        ["time"]
        + [f"{n}.position" for n in run.joint_names]
        + [f"{n}.velocity" for n in run.joint_names]
    )
    with atomic_path(out) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(np.column_stack([ts, q, qd]).tolist())  # repr: every digit
    return int(ts.size)


def _duration(seconds: float) -> dict[str, int]:
    ns = round(seconds * 1e9)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def joint_trajectory(run: RunData, rate: float = TRAJECTORY_RATE) -> dict[str, Any]:
    """One ``trajectory_msgs/msg/JointTrajectory`` (as a dict) sampled at ``rate``.

    The free joints only (a locked joint is not commanded), positions and velocities at
    each sample, ``time_from_start`` from the start of the run; a zero header stamp, which
    a joint trajectory controller reads as "start now".
    """
    ts, q, qd = samples(run, rate)
    return {
        "header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""},
        "joint_names": list(run.joint_names),
        "points": [
            {
                "positions": q[k].tolist(),
                "velocities": qd[k].tolist(),
                "accelerations": [],
                "effort": [],
                "time_from_start": _duration(float(ts[k])),
            }
            for k in range(ts.size)
        ],
    }


def _yaml_floats(values: np.ndarray) -> str:
    """A flow sequence of floats that YAML 1.1 (PyYAML) reads back as floats, exactly."""
    text = []
    for x in values.tolist():
        r = repr(float(x))
        text.append(r.replace("e", ".0e") if "e" in r and "." not in r else r)
    return "[" + ", ".join(text) + "]"


def write_trajectory(run: RunData, out: Path, rate: float | None = None) -> int:
    """The JointTrajectory as YAML, the form ``ros2 topic pub`` accepts.

    The header and names go through PyYAML; the points, tens of thousands of floats, are
    written as flow sequences of each float's shortest exact repr.

    Returns:
        The number of points.
    """
    msg = joint_trajectory(run, rate or TRAJECTORY_RATE)
    points = msg.pop("points")
    head = yaml.safe_dump(msg, sort_keys=False, default_flow_style=None, width=10**6)
    lines = [head.rstrip("\n"), "points:"]
    for p in points:
        tfs = p["time_from_start"]
        lines += [
            f"- positions: {_yaml_floats(np.asarray(p['positions']))}",
            f"  velocities: {_yaml_floats(np.asarray(p['velocities']))}",
            "  accelerations: []",
            "  effort: []",
            f"  time_from_start: {{sec: {tfs['sec']}, nanosec: {tfs['nanosec']}}}",
        ]
    write_text(out, "\n".join(lines) + "\n")
    return len(points)


WRITERS: dict[str, Callable[[RunData, Path, float | None], Any]] = {
    "rosbag2": write_rosbag2,
    "trajectory": write_trajectory,
    "csv": write_csv,
}


def export_run(
    folder: str | os.PathLike[str], fmt: str, out: str | os.PathLike[str], rate: float | None = None
) -> Any:
    """Export the run in ``folder`` as ``fmt`` (one of :data:`FORMATS`) into ``out``.

    Returns:
        What the writer returns (message counts, or the number of points).

    Raises:
        ExportError: Unknown format, bad rate, bad run folder, or ``out`` not writable.
    """
    if fmt not in WRITERS:
        raise ExportError(f"unknown export format '{fmt}'; valid: {', '.join(FORMATS)}")
    check_rate(rate)
    run = load_run(folder)
    out = Path(out)
    if fmt != "rosbag2" and out.is_dir():
        raise ExportError(f"--out {out} is a folder; give a file name")
    try:
        return WRITERS[fmt](run, out, rate)
    except OSError as exc:
        raise ExportError(f"cannot write --out {out}: {exc.strerror or exc}") from exc
