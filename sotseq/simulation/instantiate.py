"""Bind a mission's task descriptions to runtime task functions over a scene state."""

from __future__ import annotations

from sotseq.mission.model import Mission, TaskSpec
from sotseq.scene.model import ObjectFrame, SceneState
from sotseq.tasks.base import Frame, RobotFrame, Task
from sotseq.tasks.registry import TASK_TYPES


def resolve_frame(mission: Mission, state: SceneState, name: str) -> Frame:
    """A robot frame, an object (``can``) or an object's sub-frame (``can.grasp``)."""
    obj, _, sub = name.partition(".")
    if obj in state.scene.objects:
        return ObjectFrame(state, obj, sub or None)
    return RobotFrame(mission.robot, name)


class _Context:
    """The :class:`~sotseq.tasks.base.BuildContext` of one run."""

    def __init__(self, mission: Mission, state: SceneState) -> None:
        self.mission, self.robot, self.q0, self.state = mission, mission.robot, mission.q0, state

    def frame(self, name: str) -> Frame:
        return resolve_frame(self.mission, self.state, name)


def build_task(mission: Mission, spec: TaskSpec, state: SceneState) -> Task:
    """The task function of one mission task (its type's ``build``)."""
    return TASK_TYPES[spec.type].build(_Context(mission, state), spec.params, spec.name)


def build_tasks(mission: Mission, state: SceneState) -> list[Task]:
    """Task functions of every mission task, in priority order."""
    return [build_task(mission, spec, state) for spec in mission.tasks]
