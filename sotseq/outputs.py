"""The files a run writes: schedule.json, trajectory.npz, report.json and figures.

Every file is written atomically (temporary file, then rename). ``report.json`` holds
enough to rebuild the robot model and check the run with Pinocchio alone.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sotseq import plots
from sotseq._io import atomic_path, write_json
from sotseq.constraints import Constraint
from sotseq.mission import Mission
from sotseq.schedule import schedule_to_dict
from sotseq.simulator import SimulationResult


def robot_record(mission: Mission) -> dict[str, Any]:
    """How to rebuild the model: URDF, locked joints with values, base, joint order."""
    robot = mission.robot
    return {
        "name": robot.name,
        "urdf": str(robot.urdf_path),
        "package_dirs": list(robot.package_dirs),
        "locked_joints": dict(robot.locked_joints),
        "base_placement": robot.base_placement.homogeneous.tolist(),
        "joint_names": robot.joint_names,
        "q0": mission.q0.tolist(),
    }


def constraints_record(constraints: Sequence[Constraint]) -> dict[str, Any]:
    """Constraint values with whether they hold, and the names of those that do not."""
    return {
        "all_hold": all(c.holds for c in constraints),
        "violated": [c.name for c in constraints if not c.holds],
        "values": [
            {
                "name": c.name,
                "value": c.value,
                "holds": c.holds,
                "kind": c.kind,
                "unit": c.unit,
                "task": c.task,
            }
            for c in constraints
        ],
    }


def write_trajectory(
    path: str | os.PathLike[str], mission: Mission, result: SimulationResult
) -> None:
    """``trajectory.npz``: t, q, qd, names, error norms, activity and object states."""
    hinged = [o.name for o in mission.objects if o.hinge is not None]
    with atomic_path(path) as tmp:
        np.savez_compressed(
            tmp,
            t=result.t,
            q=result.q,
            qd=result.qd,
            joint_names=np.array(mission.robot.joint_names),
            task_names=np.array(mission.task_names),
            errors=result.errors,
            active=result.active,
            regulation=result.regulation,
            object_names=np.array([o.name for o in mission.objects], dtype=str),
            object_poses=result.object_poses,
            hinge_names=np.array(hinged, dtype=str),
            hinge_angles=result.hinge_angles,
            grasp_gap=result.grasp_gap,
        )


def task_groups(mission: Mission) -> dict[str, list[str]]:
    """Task names by body-part group, in first-seen order."""
    groups: dict[str, list[str]] = {}
    for t in mission.tasks:
        groups.setdefault(t.group, []).append(t.name)
    return groups


def write_figures(
    out: Path,
    mission: Mission,
    result: SimulationResult,
    title: str = "",
    lower_bound: float | None = None,
) -> None:
    """``gantt.png`` (Fig. 3, with the lower bound on tEnd if given) and ``errors.png``."""
    sched = result.schedule
    rows = [
        plots.GanttRow(
            name=t.name,
            entry=float(sched.entry[k]),
            regulation=float(result.regulation[k])
            if np.isfinite(result.regulation[k]) and result.regulation[k] <= sched.removal[k]
            else None,
            removal=float(sched.removal[k]),
            optional=t.optional,
            group=t.group,
        )
        for k, t in enumerate(mission.tasks)
    ]
    relations = [(r.before, r.after, r.type) for r in mission.relations]
    plots.plot_gantt(
        out / "gantt.png",
        rows,
        relations,
        title=title,
        duration=result.duration,
        lower_bound=lower_bound,
    )
    plots.plot_errors(
        out / "errors.png",
        result.t,
        result.errors,
        result.active,
        mission.task_names,
        [t.tolerance for t in mission.tasks],
        task_groups(mission),
        title=title,
    )


def write_run(
    out: str | os.PathLike[str],
    mission: Mission,
    result: SimulationResult,
    constraints: Sequence[Constraint],
    *,
    title: str = "",
    report_extra: Mapping[str, Any] | None = None,
    schedule_extra: Mapping[str, Any] | None = None,
    lower_bound: float | None = None,
) -> Path:
    """Write every file of a run into ``out`` and return it (``lower_bound``: on the Gantt)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(
        out / "schedule.json",
        schedule_to_dict(
            mission, result.schedule, result.regulation, result.dt, **(schedule_extra or {})
        ),
    )
    write_trajectory(out / "trajectory.npz", mission, result)
    report = {
        "mission": mission.name,
        "source": str(mission.source) if mission.source else None,
        "duration": result.duration,
        "dt": result.dt,
        "steps": int(result.t.size),
        "robot": robot_record(mission),
        "regulation": {
            t.name: (float(result.regulation[k]) if np.isfinite(result.regulation[k]) else None)
            for k, t in enumerate(mission.tasks)
        },
        "constraints": constraints_record(constraints),
    }
    report.update(report_extra or {})
    write_json(out / "report.json", report)
    write_figures(out, mission, result, title or mission.name, lower_bound)
    return out


def write_replay_html(
    path: str | os.PathLike[str],
    mission: Mission,
    result: SimulationResult,
    title: str = "",
    camera: tuple[Sequence[float], Sequence[float]] | None = None,
) -> Path:
    """``replay.html``: the robot and every object, animated (MeshCat, offline).

    ``camera`` is (position, target) in the world [m]; default: framed automatically.
    """
    from sotseq.replay import ReplayObject, write_replay

    objects = [
        ReplayObject(
            o.name,
            {o.shape: list(o.size) if len(o.size) > 1 else o.size[0]},
            result.object_poses[:, k],
            o.color,
        )
        for k, o in enumerate(mission.objects)
    ]
    return write_replay(
        path,
        mission.robot,
        result.t,
        result.q,
        objects,
        title=title or mission.name,
        camera_position=camera[0] if camera else None,
        camera_target=camera[1] if camera else None,
    )
