"""Bind a mission's task descriptions to runtime task functions over a scene state."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from sotseq.mission.model import Mission, TaskSpec, rpy_pose
from sotseq.scene.model import ObjectFrame, SceneState
from sotseq.tasks import (
    GazeTask,
    JointTask,
    OrientationTask,
    PoseTask,
    PositionTask,
    PostureTask,
    RelativeTask,
    RobotFrame,
    Task,
)
from sotseq.tasks.base import Frame
from sotseq.tasks.hinge import HingeTask


def resolve_frame(mission: Mission, state: SceneState, name: str) -> Frame:
    """A robot frame, an object (``can``) or an object's sub-frame (``can.grasp``)."""
    obj, _, sub = name.partition(".")
    if obj in state.scene.objects:
        return ObjectFrame(state, obj, sub or None)
    return RobotFrame(mission.robot, name)


def _pose_of(target: dict[str, Any]) -> pin.SE3:
    return rpy_pose(target.get("position", [0, 0, 0]), target.get("rpy", [0, 0, 0]))


def build_task(mission: Mission, spec: TaskSpec, state: SceneState) -> Task:
    """The task function of one mission task.

    A position, orientation or pose task whose target is ``{frame: X}`` tracks frame X
    (which may move): it becomes a relative task, with ``offset`` as target in X.
    """
    p = spec.params
    robot = mission.robot
    target: Any = p.get("target")
    if spec.type == "joints":
        return JointTask(robot, p["joints"], target, spec.name)
    if spec.type == "posture":
        q = mission.q0.copy()
        for j, v in (target or {}).items():
            q[robot.joint_index(j)] = float(v)
        return PostureTask(robot, q, spec.name)
    if spec.type == "hinge":
        return HingeTask(state, p["object"], float(target), spec.name)
    frame = resolve_frame(mission, state, p["frame"])
    if spec.type == "gaze":
        point = target.get("point")
        look: np.ndarray | Frame = (
            np.asarray(point, dtype=float)
            if point is not None
            else resolve_frame(mission, state, target["frame"])
        )
        return GazeTask(frame, look, p.get("axis"), spec.name)
    if spec.type == "relative":
        ref = resolve_frame(mission, state, p["reference"])
        return RelativeTask(frame, ref, _pose_of(target or {}), spec.name)
    if "frame" in target:
        ref = resolve_frame(mission, state, target["frame"])
        task = RelativeTask(frame, ref, _pose_of(target.get("offset") or {}), spec.name)
        if spec.type != "pose":
            return _Rows(task, slice(0, 3) if spec.type == "position" else slice(3, 6))
        return task
    if spec.type == "position":
        return PositionTask(frame, np.asarray(target["position"], dtype=float), spec.name)
    if spec.type == "orientation":
        return OrientationTask(frame, _pose_of(target).rotation, spec.name)
    return PoseTask(frame, _pose_of(target), spec.name)


class _Rows(Task):
    """Some rows of another task (position or orientation part of a relative task)."""

    def __init__(self, task: Task, rows: slice) -> None:
        self.task = task
        self.rows = rows
        self.name = task.name
        self.dim = 3

    def compute(self, conf: Any) -> tuple[np.ndarray, np.ndarray]:
        """The selected rows of the wrapped task's error and Jacobian."""
        e, J = self.task.compute(conf)
        return e[self.rows], J[self.rows]


def build_tasks(mission: Mission, state: SceneState) -> list[Task]:
    """Task functions of every mission task, in priority order."""
    return [build_task(mission, spec, state) for spec in mission.tasks]
