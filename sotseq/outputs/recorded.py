"""A run folder read back, and its motion resampled exactly: what every export starts from.

A run folder is what ``simulate``, ``baseline``, ``optimize`` and ``demo`` write:
``trajectory.npz`` (t, q, q̇, object poses), ``schedule.json`` (the task times and the
gains of eq. (5)) and ``report.json`` (the robot model record, the grasps and releases).

The simulated motion is Algorithm 1's explicit Euler: q̇_n is constant on [t_n, t_{n+1}]
and q is linear there. Resampling at ``rate`` is therefore exact for q (interpolation on
the step's line) and q̇ (the step's value); object poses are interpolated on SE(3)
(translation linearly, rotation along the geodesic), which is exact for a pose that does
not move within a step and of second order otherwise.
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sotseq.errors import SotseqError

#: Highest ``--rate`` accepted [Hz].
MAX_RATE = 10_000.0
#: Distance [s] under which a sample instant is taken as the integration point.
SNAP = 1e-9
#: The world frame of ``/tf``.
WORLD_FRAME = "world"
_ARRAYS = ("t", "q", "qd", "joint_names", "object_names", "object_poses")


class ExportError(SotseqError):
    """A run folder that cannot be read, or an export that cannot be written."""


@dataclass(frozen=True)
class RunData:
    """What an export needs from a run folder.

    Attributes:
        folder: The run folder.
        t: Integration points [s], (N,).
        q: Configuration of the free joints, (N, nq).
        qd: Velocity applied on [t_n, t_{n+1}] (last row zero), (N, nq).
        joint_names: The free joints, in q's order.
        locked_joints: Locked joint -> value (constant in the run).
        object_names: The world objects.
        object_poses: World pose of every object at every point, (N, n_objects, 4, 4).
        base_placement: Pose of the robot's root link in the world, (4, 4).
        urdf: The robot's URDF path (may not exist on this machine).
        schedule: ``schedule.json``.
        report: ``report.json``.
    """

    folder: Path
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    joint_names: list[str]
    locked_joints: dict[str, float]
    object_names: list[str]
    object_poses: np.ndarray
    base_placement: np.ndarray
    urdf: str
    schedule: dict[str, Any]
    report: dict[str, Any]


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ExportError(f"{path} is missing: not a run folder of sotseq") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ExportError(f"{path}: cannot read: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise ExportError(f"{path}: malformed JSON at line {exc.lineno}: {exc.msg}") from exc
    if not isinstance(data, dict):
        raise ExportError(f"{path}: expected a JSON object")
    return data


def load_run(folder: str | os.PathLike[str]) -> RunData:
    """Read a run folder.

    Raises:
        ExportError: Missing folder or file, corrupt or inconsistent content.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ExportError(f"run folder {folder} does not exist or is not a folder")
    path = folder / "trajectory.npz"
    try:
        with np.load(path, allow_pickle=False) as npz:
            missing = [k for k in _ARRAYS if k not in npz.files]
            if missing:
                raise ExportError(f"{path}: no {', '.join(missing)}")
            arrays = {k: npz[k] for k in _ARRAYS}
    except FileNotFoundError as exc:
        raise ExportError(f"{path} is missing: not a run folder of sotseq") from exc
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ExportError(f"{path}: corrupt or unreadable ({exc})") from exc
    schedule = _read_json(folder / "schedule.json")
    report = _read_json(folder / "report.json")
    robot = report.get("robot")
    if not isinstance(robot, dict) or "base_placement" not in robot:
        raise ExportError(f"{folder / 'report.json'}: no robot record")
    t, q, qd, poses = arrays["t"], arrays["q"], arrays["qd"], arrays["object_poses"]
    names = [str(n) for n in arrays["joint_names"]]
    objects = [str(n) for n in arrays["object_names"]]
    n = t.size
    if (
        t.ndim != 1
        or n < 2
        or np.any(np.diff(t) < 0)
        or q.shape != (n, len(names))
        or qd.shape != q.shape
        or poses.shape != (n, len(objects), 4, 4)
    ):
        raise ExportError(
            f"{path}: inconsistent arrays (t {t.shape}, q {q.shape}, q̇ {qd.shape}, "
            f"{len(names)} joints, object poses {poses.shape}): one value per free joint "
            "(1-DOF joints) is needed"
        )
    try:
        locked = {str(k): float(v) for k, v in robot.get("locked_joints", {}).items()}
        base = np.asarray(robot["base_placement"], dtype=float).reshape(4, 4)
    except (AttributeError, TypeError, ValueError) as exc:
        raise ExportError(f"{folder / 'report.json'}: malformed robot record ({exc})") from exc
    run = RunData(
        folder=folder,
        t=t,
        q=q,
        qd=qd,
        joint_names=names,
        locked_joints=locked,
        object_names=objects,
        object_poses=poses,
        base_placement=base,
        urdf=str(robot.get("urdf", "")),
        schedule=schedule,
        report=report,
    )
    try:
        events(run)
    except (KeyError, TypeError, ValueError) as exc:
        raise ExportError(
            f"{folder}: malformed task or object events in schedule.json / report.json ({exc})"
        ) from exc
    return run


def check_rate(rate: float | None) -> None:
    """Raise :class:`ExportError` unless ``rate`` is None or in (0, MAX_RATE] Hz."""
    if rate is not None and not (math.isfinite(rate) and 0 < rate <= MAX_RATE):
        raise ExportError(f"--rate must be in (0, {MAX_RATE:g}] Hz, got {rate}")


def sample_times(duration: float, rate: float) -> np.ndarray:
    """Instants k / rate up to ``duration``, and ``duration`` itself (the last point)."""
    ts = np.arange(math.floor(duration * rate + 1e-9) + 1) / rate
    ts = ts[ts < duration - 1e-12]
    return np.append(ts, duration)


def step_index(t: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """The step [t_n, t_{n+1}) that holds each sample (the last point for t ≥ t_{N−1}).

    A sample within :data:`SNAP` of a point is at that point: k / rate and the grid k·dt
    differ by round-off where they meet, and q̇ jumps there.
    """
    return np.searchsorted(t, ts + SNAP, side="right") - 1


def resample(run: RunData, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Configuration and velocity at the instants ``ts``, exact for the Euler motion.

    q(ts) = q_n + (ts − t_n) q̇_n on the step that holds ts (linear interpolation between
    q_n and q_{n+1}, which lie on that line); q̇(ts) = q̇_n, zero at the last point.
    """
    n = step_index(run.t, ts)
    i = np.clip(n, 0, run.t.size - 2)
    h = run.t[i + 1] - run.t[i]
    a = np.divide(ts - run.t[i], h, out=np.zeros_like(ts), where=h > 0)[:, None]
    return (1.0 - a) * run.q[i] + a * run.q[i + 1], run.qd[n]


def resample_poses(run: RunData, ts: np.ndarray) -> np.ndarray:
    """Object poses at ``ts`` on SE(3): translation linearly, rotation on the geodesic.

    R(ts) = R_n exp3(a log3(R_nᵀ R_{n+1})), with a the fraction of the step.
    """
    import pinocchio as pin

    i = np.clip(step_index(run.t, ts), 0, run.t.size - 2)
    h = run.t[i + 1] - run.t[i]
    a = np.divide(ts - run.t[i], h, out=np.zeros_like(ts), where=h > 0)
    p0, p1 = run.object_poses[i], run.object_poses[i + 1]  # (S, n_obj, 4, 4)
    out = p0.copy()
    out[..., :3, 3] += a[:, None, None] * (p1[..., :3, 3] - p0[..., :3, 3])
    rel = np.swapaxes(p0[..., :3, :3], -1, -2) @ p1[..., :3, :3]
    for s_, j in np.argwhere(np.abs(rel - np.eye(3)).max(axis=(-1, -2)) > 0):
        turn = pin.exp3(a[s_] * pin.log3(rel[s_, j]))
        out[s_, j, :3, :3] = p0[s_, j, :3, :3] @ turn
    return out


def events(run: RunData) -> list[dict[str, Any]]:
    """Every event of the run, in time order: a JSON-able dict with ``time``, ``event``.

    Task entries (with their gains of eq. (5) and priority), regulations, removals, and
    the grasps and releases that ``report.json`` lists.
    """
    out: list[dict[str, Any]] = []
    for task in run.schedule.get("tasks", []):
        name = task["name"]
        gains = {k: task[k] for k in ("lambda_i", "lambda_f", "beta", "priority") if k in task}
        out.append({"time": task["entry"], "event": "entry", "task": name, **gains})
        if task.get("regulation") is not None:
            out.append({"time": task["regulation"], "event": "regulation", "task": name})
        out.append({"time": task["removal"], "event": "removal", "task": name})
    out += run.report.get("object_events", [])
    order = {"entry": 0, "grasp": 1, "regulation": 2, "release": 3, "removal": 4}
    return sorted(out, key=lambda e: (float(e["time"]), order.get(e["event"], 5)))


# -- the three formats ------------------------------------------------------------------


def samples(run: RunData, rate: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Instants, q and q̇: every point (``rate`` None) or :func:`sample_times` at ``rate``."""
    if rate is None:
        return run.t, run.q, run.qd
    ts = sample_times(float(run.t[-1]), rate)
    q, qd = resample(run, ts)
    return ts, q, qd
