"""The files a run writes: schedule.json, trajectory.npz, report.json, figures, report.html.

Figures: gantt.png, errors.png, dynamics.png.

Every file is written atomically (temporary file, then rename). ``report.json`` holds
enough to rebuild the robot model and check the run with Pinocchio alone.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sotseq._io import atomic_path, write_json, write_text
from sotseq.constraints.dynamics import RobotDynamics, accelerations, dynamics_record, effort_limits
from sotseq.constraints.evaluate import Constraint
from sotseq.mission.model import Mission
from sotseq.outputs import plots
from sotseq.schedule.model import schedule_to_dict
from sotseq.simulation.result import SimulationResult

if TYPE_CHECKING:
    from sotseq.outputs.replay import ReplayObject

#: Camera of a 3D replay: position and look-at point in the world [m].
Camera = tuple[Sequence[float], Sequence[float]]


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


def objects_record(mission: Mission) -> list[dict[str, Any]]:
    """Every object's shape and RGBA color, for viewers of an exported run.

    Sizes [m]: box sides, sphere radius, capsule or cylinder radius and length along z.
    """
    return [
        {"name": o.name, "shape": o.shape, "size": list(o.size), "color": list(o.color)}
        for o in mission.objects
    ]


def object_events(mission: Mission, result: SimulationResult) -> list[dict[str, Any]]:
    """Every grasp and release of the run, in time order (``report.json``'s ``object_events``).

    An object is grasped or released at a task's entry, regulation or removal (the
    mission's ``attach``); one tied to a regulation that never came is not listed.
    """
    events = []
    for obj in mission.objects:
        if obj.attach is None:
            continue
        ends = [("grasp", obj.attach.start), ("release", obj.attach.end)]
        for what, ev in ends:
            if ev is None:
                continue
            t = result.event_time(mission.task_index(ev[0]), ev[1])
            if np.isfinite(t):
                events.append(
                    {
                        "time": t,
                        "event": what,
                        "object": obj.name,
                        "frame": obj.attach.frame,
                        "task": ev[0],
                        "at": ev[1],
                    }
                )
    return sorted(events, key=lambda e: e["time"])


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
    path: str | os.PathLike[str],
    mission: Mission,
    result: SimulationResult,
    dynamics: tuple[np.ndarray, np.ndarray] | None = None,
) -> None:
    """``trajectory.npz``: t, q, qd, qdd, tau, names, errors, activity, object states.

    qdd and tau as :mod:`~sotseq.constraints.dynamics` computes them (``dynamics``, or computed
    here).
    """
    hinged = [o.name for o in mission.objects if o.hinge is not None]
    qdd, tau = dynamics if dynamics is not None else run_dynamics(mission, result)
    with atomic_path(path) as tmp:
        np.savez_compressed(
            tmp,
            t=result.t,
            q=result.q,
            qd=result.qd,
            qdd=qdd,
            tau=tau,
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
    dyn: tuple[np.ndarray, np.ndarray] | None = None,
    lower_bound: float | None = None,
) -> None:
    """``gantt.png`` (Fig. 3), ``errors.png`` (Fig. 4) and ``dynamics.png``.

    The Gantt chart draws the lower bound on tEnd if given; ``dynamics.png`` shows the
    velocities, accelerations and torques against their limits.
    """
    write_dynamics_figure(
        out / "dynamics.png", mission, result, dyn or run_dynamics(mission, result), title
    )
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
    camera: Camera | None = None,
    dynamics: tuple[np.ndarray, np.ndarray] | None = None,
    lower_bound: float | None = None,
    replay: bool = False,
) -> Path:
    """Write every file of a run into ``out`` and return it.

    ``camera`` is the (position, target) [m] of report.html's 3D replay; default: the
    scene framed automatically. ``dynamics``: q̈ and τ of the run (:func:`run_dynamics`),
    if already computed. ``lower_bound``: the bound on tEnd drawn on the Gantt chart.
    ``replay``: also write ``replay.html``, the page that report.html embeds (built once).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_json(
        out / "schedule.json",
        schedule_to_dict(
            mission, result.schedule, result.regulation, result.dt, **(schedule_extra or {})
        ),
    )
    dyn = dynamics if dynamics is not None else run_dynamics(mission, result)
    write_trajectory(out / "trajectory.npz", mission, result, dyn)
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
        "object_events": object_events(mission, result),
        "objects": objects_record(mission),
        "dynamics": dynamics_record(mission, result, *dyn),
    }
    report.update(report_extra or {})
    write_json(out / "report.json", report)
    write_figures(out, mission, result, title or mission.name, dyn, lower_bound)
    write_report(
        out,
        mission,
        result,
        constraints,
        report,
        title or mission.name,
        camera,
        replay_path=out / "replay.html" if replay else None,
    )
    return out


def run_dynamics(mission: Mission, result: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """q̈ and τ at every point of a run (:mod:`sotseq.constraints.dynamics`)."""
    qdd = accelerations(result)
    return qdd, RobotDynamics(mission).torques(result, qdd)


def write_dynamics_figure(
    path: Path,
    mission: Mission,
    result: SimulationResult,
    dyn: tuple[np.ndarray, np.ndarray],
    title: str = "",
    joints: int = 4,
) -> None:
    """``dynamics.png``: q̇, q̈, τ of the ``joints`` most loaded joints (largest |τ|/limit)."""
    qdd, tau = dyn
    cons = mission.constraints
    tmax = effort_limits(mission)
    load = np.max(np.abs(tau), axis=0) / tmax
    order = [int(j) for j in np.argsort(-load)[:joints]]
    vmax = (
        None if cons.velocity_scale is None else cons.velocity_scale * mission.robot.velocity_limits
    )
    amax = None if cons.acceleration_limits is None else np.asarray(cons.acceleration_limits)
    plots.plot_dynamics(
        path,
        result.t,
        [("q̇", "rad/s", result.qd, vmax), ("q̈", "rad/s²", qdd, amax), ("τ", "N m", tau, tmax)],
        mission.robot.joint_names,
        order,
        title=title,
    )


def write_report(
    out: Path,
    mission: Mission,
    result: SimulationResult,
    constraints: Sequence[Constraint],
    report: Mapping[str, Any],
    title: str,
    camera: Camera | None = None,
    replay_path: Path | None = None,
) -> Path:
    """``report.html``: charts, tables and the embedded 3D replay (:mod:`sotseq.outputs.report`).

    With ``replay_path``, the same replay page is also written there (``replay.html``).
    """
    from sotseq.outputs.replay import replay_page
    from sotseq.outputs.report import write_report_html

    replay = replay_page(
        mission.robot,
        result.t,
        result.q,
        replay_objects(mission, result),
        title=title,
        camera_position=camera[0] if camera else None,
        camera_target=camera[1] if camera else None,
    )
    if replay_path is not None:
        write_text(replay_path, replay)
    return write_report_html(out, mission, result, constraints, report, title=title, replay=replay)


def replay_objects(mission: Mission, result: SimulationResult) -> list[ReplayObject]:
    """The mission's objects as drawn in a replay, with their poses along the run."""
    from sotseq.outputs.replay import ReplayObject

    return [
        ReplayObject(
            o.name,
            {o.shape: list(o.size) if len(o.size) > 1 else o.size[0]},
            result.object_poses[:, k],
            o.color,
        )
        for k, o in enumerate(mission.objects)
    ]
