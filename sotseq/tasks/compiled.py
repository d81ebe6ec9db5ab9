"""Compiled task errors: the dispatch on a task's kind to its type's kernel.

Each kernel lives with its task type (:func:`sotseq.tasks.frame.frame_error`,
:func:`sotseq.tasks.gaze.gaze_error`, :func:`sotseq.tasks.hinge.hinge_error`; joint
tasks are a row selection, :func:`sotseq.tasks.joint.joint_error`) and is the ``@njit``
twin of its reference task's ``compute`` (same formulas, same order) on the tables of
:mod:`sotseq.tasks.layout`; conventions in :mod:`sotseq.tasks.kernels`. Numba compiles a
static call graph: a new type adds one branch here.
"""

from __future__ import annotations

from sotseq._jit import internal
from sotseq.tasks.frame import frame_error
from sotseq.tasks.gaze import gaze_error
from sotseq.tasks.hinge import hinge_error
from sotseq.tasks.kernels import STATUS_OK
from sotseq.tasks.layout import TASK_FRAME, TASK_GAZE, TASK_HINGE

__all__ = ["task_error"]


@internal
def task_error(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw):  # type: ignore[no-untyped-def]
    """Error of frame, gaze or hinge task ``k`` into ``E[k, :dim]`` (and ``JJ[k, :dim]``).

    Joint tasks are the caller's (a row selection). ``Jw`` (3, 6, nv) is workspace.

    Returns:
        ``STATUS_OK`` or an error status.
    """
    kind = tasks[k].type
    if kind == TASK_FRAME:
        return frame_error(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw)
    if kind == TASK_GAZE:
        return gaze_error(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw)
    if kind == TASK_HINGE:
        return hinge_error(tasks, objs, place, jac, k, want_jac, E, JJ, Jw)
    return STATUS_OK
