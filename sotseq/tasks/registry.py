"""The task types of the mission format: the one registration of each type.

Each type's module (:mod:`~sotseq.tasks.joint`, :mod:`~sotseq.tasks.frame`,
:mod:`~sotseq.tasks.gaze`, :mod:`~sotseq.tasks.hinge`) declares its :class:`TaskType` s in
``TYPES``; the mission reader, the runtime and the plots read them from :data:`TASK_TYPES`.
"""

from __future__ import annotations

from sotseq.tasks import frame, gaze, hinge, joint
from sotseq.tasks.base import TaskType

#: Every task type by its mission name, in the order of the documentation.
TASK_TYPES: dict[str, TaskType] = {
    t.name: t for module in (joint, frame, gaze, hinge) for t in module.TYPES
}

__all__ = ["TASK_TYPES", "TaskType"]
