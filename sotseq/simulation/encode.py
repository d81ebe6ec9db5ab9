"""A mission as plain arrays for the compiled simulator (:mod:`sotseq.simulation.compiled`).

Nothing is typed by hand: the kinematic tree comes from
:func:`~sotseq.robot.kinematics.build_tree` on
the mission's Pinocchio model, and every task, frame, object and event is read from the
reference runtime objects (:func:`sotseq.simulation.instantiate.build_tasks` over a fresh
:class:`~sotseq.scene.model.SceneState`), so the compiled path sees exactly what the reference
simulator sees: the same joint indices, targets, gaze bases, object offsets and event order.

The tables are NumPy record arrays (one compact argument each for Numba):

- *frame cache* (``used_fids``): every robot frame that a task or an attachment reads; the
  kernel computes their placements (and Jacobians) once per configuration;
- *frame slots* (:data:`FRAME_DTYPE`): every frame a task reads, robot (``FRAME_ROBOT``:
  frame-cache entry ``u``), object (``FRAME_OBJECT``: object ``obj`` times the offset
  ``rot, pos``) or fixed in the world (``FRAME_FIXED``: placement ``rot, pos``);
- *objects* (:data:`OBJECT_DTYPE`) in mission order: root, placement in the root, initial
  pose, hinge, and the mutable scene state of a run;
- *events* (:data:`EVENT_DTYPE`): the attach/release actions fired at a task's entry,
  regulation or removal, in the order the reference fires them;
- *tasks* (:data:`TASK_DTYPE`) in priority order. Every frame task (position, orientation,
  pose, relative, and their ``{frame: X}`` targets) is the 6D relative error
  ``[p − p*; log₃(R*ᵀ R)]`` of slot ``frame`` in slot ``ref`` (``-1``: the world),
  restricted to rows ``row0 .. row0 + dim``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from sotseq.errors import SotseqError
from sotseq.mission.model import Mission
from sotseq.scene.model import ObjectFrame, Scene
from sotseq.simulation.instantiate import build_tasks
from sotseq.tasks.base import FixedFrame, Frame, RobotFrame
from sotseq.tasks.layout import (
    EVENT_DTYPE,
    EVENT_ENTRY,
    EVENT_REGULATED,
    EVENT_REMOVAL,
    FRAME_DTYPE,
    FRAME_FIXED,
    FRAME_OBJECT,
    FRAME_ROBOT,
    OBJECT_DTYPE,
    TASK_DTYPE,
    TASK_FRAME,
    TASK_GAZE,
    TASK_HINGE,
    TASK_JOINTS,
)

__all__ = [
    "EVENT_DTYPE",
    "EVENT_ENTRY",
    "EVENT_REGULATED",
    "EVENT_REMOVAL",
    "FRAME_DTYPE",
    "FRAME_FIXED",
    "FRAME_OBJECT",
    "FRAME_ROBOT",
    "OBJECT_DTYPE",
    "TASK_DTYPE",
    "TASK_FRAME",
    "TASK_GAZE",
    "TASK_HINGE",
    "TASK_JOINTS",
    "EncodedMission",
    "Tables",
    "Tree",
    "encode_mission",
]

_EVENTS = {"entry": EVENT_ENTRY, "regulated": EVENT_REGULATED, "removal": EVENT_REMOVAL}


class Tree(NamedTuple):
    """The arrays of :class:`~sotseq.robot.kinematics.KinematicTree` (C-contiguous copies)."""

    parents: np.ndarray
    placement_rotation: np.ndarray
    placement_translation: np.ndarray
    axis: np.ndarray
    is_prismatic: np.ndarray
    idx_q: np.ndarray
    idx_v: np.ndarray
    frame_parent: np.ndarray
    frame_rotation: np.ndarray
    frame_translation: np.ndarray


class Tables(NamedTuple):
    """The constant tables of a mission, read by the compiled task and scene functions."""

    frames: np.ndarray
    events: np.ndarray
    tasks: np.ndarray
    jidx: np.ndarray
    jtarget: np.ndarray
    hinged: np.ndarray


class EncodedMission(NamedTuple):
    """A mission as arrays.

    Attributes:
        tree: The robot's kinematic tree.
        used_fids: Pinocchio frame of each frame-cache entry (every robot frame a task or
            an attachment reads), (nu,).
        tables: Frames, events, tasks (record arrays), joint-task indices and targets, and
            the hinged objects in the order of ``Scene.hinged``.
        objects: Initial object records (copied for every run), (n_objects,).
    """

    tree: Tree
    used_fids: np.ndarray
    tables: Tables
    objects: np.ndarray


def _f64(a: object) -> np.ndarray:
    return np.array(a, dtype=np.float64, copy=True, order="C")


def _i64(a: object) -> np.ndarray:
    return np.array(a, dtype=np.int64, copy=True, order="C").reshape(-1)


class _Frames:
    """Collects the frame slots of the tasks and the robot frames of the frame cache."""

    def __init__(self, objects: list[str]) -> None:
        self.objects = objects
        self.rows: list[tuple[int, int, int, np.ndarray, np.ndarray]] = []
        self.fids: list[int] = []

    def cache_index(self, fid: int) -> int:
        """Index of Pinocchio frame ``fid`` in the frame cache (added on first use)."""
        if fid not in self.fids:
            self.fids.append(int(fid))
        return self.fids.index(fid)

    def add(self, frame: object) -> int:
        """A new slot for a task's frame."""
        if isinstance(frame, RobotFrame):
            kind, u, obj, M = FRAME_ROBOT, self.cache_index(frame.frame_id), -1, pin.SE3.Identity()
        elif isinstance(frame, ObjectFrame):
            kind, u, obj, M = FRAME_OBJECT, -1, self.objects.index(frame.obj), frame.offset
        elif isinstance(frame, FixedFrame):
            kind, u, obj, M = FRAME_FIXED, -1, -1, frame._placement
        else:
            raise SotseqError(
                f"frame {getattr(frame, 'name', frame)!r} of type {type(frame).__name__} is not "
                "supported by the compiled simulator"
            )
        self.rows.append((kind, u, obj, np.asarray(M.rotation), np.asarray(M.translation)))
        return len(self.rows) - 1

    def table(self) -> np.ndarray:
        out = np.zeros(len(self.rows), dtype=FRAME_DTYPE)
        for i, (kind, u, obj, rot, pos) in enumerate(self.rows):
            out[i]["kind"], out[i]["u"], out[i]["obj"] = kind, u, obj
            out[i]["rot"], out[i]["pos"] = rot, pos
        return out


class _Encoding:
    """The :class:`~sotseq.tasks.base.Encoding` a task fills its record through."""

    def __init__(
        self, frames: _Frames, objects: list[str], jidx: list[int], jtarget: list[float]
    ) -> None:
        self.frames, self.objects, self.jidx, self.jtarget = frames, objects, jidx, jtarget

    def frame(self, frame: Frame) -> int:
        return self.frames.add(frame)

    def object(self, name: str) -> int:
        return self.objects.index(name)

    def joints(self, indices: Sequence[int], targets: Sequence[float]) -> None:
        self.jidx.extend(indices)
        self.jtarget.extend(targets)


def encode_mission(mission: Mission) -> EncodedMission:
    """Turn a mission into the arrays of the compiled simulator.

    Raises:
        SotseqError: A joint type, frame or task that the compiled path does not support.
    """
    robot = mission.robot
    if robot.nq != robot.nv:
        raise SotseqError("the compiled simulator needs nq == nv (1-DOF joints only)")
    kt = robot.kinematic_tree
    tree = Tree(
        parents=_i64(kt.parents),
        placement_rotation=_f64(kt.placement_rotation),
        placement_translation=_f64(kt.placement_translation),
        axis=_f64(kt.axis),
        is_prismatic=np.array(kt.is_prismatic, dtype=np.bool_, copy=True),
        idx_q=_i64(kt.idx_q),
        idx_v=_i64(kt.idx_v),
        frame_parent=_i64(kt.frame_parent),
        frame_rotation=_f64(kt.frame_rotation),
        frame_translation=_f64(kt.frame_translation),
    )
    scene = Scene(mission)
    tasks = build_tasks(mission, scene.new_state())
    names = list(scene.names)
    frames = _Frames(names)

    # -- objects (state as in a fresh SceneState: nothing held, initial poses) -------------
    objects = np.zeros(len(names), dtype=OBJECT_DTYPE)
    for i, name in enumerate(names):
        spec = scene.objects[name]
        rec = objects[i]
        rec["root"] = names.index(scene.root[name])
        rec["in_root_rot"] = scene.in_root[name].rotation
        rec["in_root_pos"] = scene.in_root[name].translation
        rec["rot0"] = spec.pose.rotation
        rec["pos0"] = spec.pose.translation
        if spec.hinge is not None:
            rec["hinged"] = True
            rec["axis"] = spec.hinge.axis
            rec["point"] = spec.hinge.point
        rec["g_u"] = -1
        rec["g_rot"] = np.eye(3)
        rec["g_rel"] = np.eye(3)
        rec["pose_rot"] = spec.pose.rotation
        rec["pose_pos"] = spec.pose.translation
    hinged = _i64([names.index(n) for n in scene.hinged])

    # -- events, in the order of simulation.reference.SimulationWorkspace.object_events --
    ev: list[tuple[int, int, int, bool, int]] = []
    for obj in mission.objects:
        if obj.attach is None:
            continue
        u = frames.cache_index(robot.frame_id(obj.attach.frame))
        o = names.index(obj.name)
        k = mission.task_index(obj.attach.start[0])
        ev.append((k, _EVENTS[obj.attach.start[1]], o, True, u))
        if obj.attach.end is not None:
            k = mission.task_index(obj.attach.end[0])
            ev.append((k, _EVENTS[obj.attach.end[1]], o, False, u))
    events = np.zeros(len(ev), dtype=EVENT_DTYPE)
    for i, (k, e, o, att, u) in enumerate(ev):
        events[i]["task"], events[i]["event"], events[i]["obj"] = k, e, o
        events[i]["attach"], events[i]["u"] = att, u

    # -- tasks ----------------------------------------------------------------------------
    table = np.zeros(len(tasks), dtype=TASK_DTYPE)
    jidx: list[int] = []
    jtarget: list[float] = []
    for k, task in enumerate(tasks):
        rec = table[k]
        rec["tol"] = mission.tasks[k].tolerance
        rec["frame"] = rec["ref"] = rec["look"] = rec["obj"] = -1
        rec["rot"] = np.eye(3)
        rec["jptr"] = len(jidx)
        task.encode(rec, _Encoding(frames, names, jidx, jtarget))
        if rec["dim"] != task.dim:  # pragma: no cover - guarded by each type's encode
            raise SotseqError(f"task '{task.name}': dimension mismatch in the encoding")

    return EncodedMission(
        tree=tree,
        used_fids=_i64(frames.fids),
        tables=Tables(
            frames=frames.table(),
            events=events,
            tasks=table,
            jidx=_i64(jidx),
            jtarget=_f64(jtarget).reshape(-1),
            hinged=hinged,
        ),
        objects=objects,
    )
