"""Frame tasks: position (3D), orientation (3D, SO(3) log), pose (6D) and relative pose.

All four share one formula. With a frame a and a reference frame b (the world for
absolute tasks), the relative placement is R = R_bᵀ R_a, p = R_bᵀ (p_a − p_b). The error
is e = [p − p*; log₃(R*ᵀ R)] and its Jacobian

    J_p = R_bᵀ (Jv_a − Jv_b + [p_a − p_b]× Jω_b),
    J_R = Jlog₃(e_R) R_aᵀ (Jω_a − Jω_b),

where Jv, Jω are the ``LOCAL_WORLD_ALIGNED`` frame Jacobians. Position and orientation
are decoupled (not the SE(3) log), so each part is the usual 3D task of the field.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pinocchio as pin

from sotseq.errors import InvalidTarget, SotseqError
from sotseq.robot.configuration import Configuration
from sotseq.tasks.base import (
    BuildContext,
    Encoding,
    Frame,
    ParamCheck,
    Task,
    TaskType,
    as_rotation,
    as_vector,
    rpy_pose,
    skew,
)
from sotseq.tasks.layout import TASK_FRAME


def relative_pose_error(
    conf: Configuration, frame: Frame, reference: Frame | None, target: pin.SE3
) -> tuple[np.ndarray, np.ndarray]:
    """6D error [p − p*; log₃(R*ᵀ R)] of ``frame`` in ``reference``, and its Jacobian.

    Args:
        conf: Configuration with kinematics computed.
        frame: The controlled frame a.
        reference: Frame b the target is expressed in; ``None`` for the world.
        target: Desired placement of a in b.
    """
    oMa = frame.placement(conf)
    Ja = frame.jacobian(conf)
    if reference is None:
        R_b, p_b = np.eye(3), np.zeros(3)
        Jb = None
    else:
        oMb = reference.placement(conf)
        R_b, p_b = oMb.rotation, oMb.translation
        Jb = reference.jacobian(conf)
    d = oMa.translation - p_b
    p_rel = R_b.T @ d
    R_rel = R_b.T @ oMa.rotation
    R_err = target.rotation.T @ R_rel
    e_rot = pin.log3(R_err)
    e = np.concatenate([p_rel - target.translation, e_rot])
    jv, jw = Ja[:3], Ja[3:]
    if Jb is not None:
        jv = jv - Jb[:3] + skew(d) @ Jb[3:]
        jw = jw - Jb[3:]
    J = np.vstack([R_b.T @ jv, pin.Jlog3(R_err) @ oMa.rotation.T @ jw])
    return e, J


class PositionTask(Task):
    """e = p(q) − p*: the origin of a frame at a world point (3D).

    Args:
        frame: The controlled frame.
        target: Desired world position [m].
        name: Task name.
    """

    dim = 3

    def __init__(self, frame: Frame, target: np.ndarray, name: str = "position") -> None:
        self.name = name
        self.frame = frame
        self.target = as_vector(target, 3, f"task '{name}' target position")

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """Position error and the linear rows of the frame Jacobian."""
        oMa = self.frame.placement(conf)
        return oMa.translation - self.target, self.frame.jacobian(conf)[:3].copy()

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Compiled record: rows 0..3 of the 6D error, target position."""
        rec["type"], rec["frame"], rec["pos"] = TASK_FRAME, enc.frame(self.frame), self.target
        rec["row0"], rec["dim"] = 0, 3


class OrientationTask(Task):
    """e = log₃(R*ᵀ R(q)): a frame's orientation (3D, in the frame's local axes).

    Args:
        frame: The controlled frame.
        target: Desired world rotation (3 × 3).
        name: Task name.
    """

    dim = 3

    def __init__(self, frame: Frame, target: np.ndarray, name: str = "orientation") -> None:
        self.name = name
        self.frame = frame
        self.target = as_rotation(target, f"task '{name}' target rotation")

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """Orientation error and Jlog₃ Rᵀ Jω."""
        oMa = self.frame.placement(conf)
        R_err = self.target.T @ oMa.rotation
        e = pin.log3(R_err)
        return e, pin.Jlog3(R_err) @ oMa.rotation.T @ self.frame.jacobian(conf)[3:]

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Compiled record: rows 3..6 of the 6D error, target rotation."""
        rec["type"], rec["frame"], rec["rot"] = TASK_FRAME, enc.frame(self.frame), self.target
        rec["row0"], rec["dim"] = 3, 3


class PoseTask(Task):
    """e = [p − p*; log₃(R*ᵀ R)]: a frame's full placement in the world (6D).

    Args:
        frame: The controlled frame.
        target: Desired world placement.
        name: Task name.
    """

    dim = 6

    def __init__(self, frame: Frame, target: pin.SE3, name: str = "pose") -> None:
        if not isinstance(target, pin.SE3):
            raise InvalidTarget(f"task '{name}' target must be a pinocchio.SE3")
        self.name = name
        self.frame = frame
        self.target = target

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """6D error and Jacobian (see the module docstring)."""
        return relative_pose_error(conf, self.frame, None, self.target)

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Compiled record: the 6D error in the world (``ref`` −1)."""
        _encode_pose(self, rec, enc)


class RelativeTask(Task):
    """A frame's placement relative to another frame (6D), e.g. a hand at an object.

    Args:
        frame: The controlled frame a.
        reference: The frame b the target is expressed in; it may move.
        target: Desired placement of a in b (identity: a coincides with b).
        name: Task name.
    """

    dim = 6

    def __init__(
        self, frame: Frame, reference: Frame, target: pin.SE3 | None = None, name: str = "relative"
    ) -> None:
        self.name = name
        self.frame = frame
        self.reference = reference
        self.target = target if target is not None else pin.SE3.Identity()

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """6D relative error and Jacobian (see the module docstring)."""
        return relative_pose_error(conf, self.frame, self.reference, self.target)

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Compiled record: the 6D error in the reference frame's slot."""
        _encode_pose(self, rec, enc)


def _encode_pose(task: PoseTask | RelativeTask, rec: Any, enc: Encoding) -> None:
    rec["type"], rec["frame"] = TASK_FRAME, enc.frame(task.frame)
    if isinstance(task, RelativeTask):
        rec["ref"] = enc.frame(task.reference)
    rec["rot"] = task.target.rotation
    rec["pos"] = task.target.translation
    rec["row0"], rec["dim"] = 0, 6


class TaskRows(Task):
    """Rows 0..3 or 3..6 of a relative task: a position or orientation target ``{frame: X}``."""

    def __init__(self, task: RelativeTask, rows: slice) -> None:
        self.task = task
        self.rows = rows
        self.name = task.name
        self.dim = 3

    def compute(self, conf: Any) -> tuple[np.ndarray, np.ndarray]:
        """The selected rows of the wrapped task's error and Jacobian."""
        e, J = self.task.compute(conf)
        return e[self.rows], J[self.rows]

    def encode(self, rec: Any, enc: Encoding) -> None:
        """The wrapped task's record, restricted to the rows."""
        self.task.encode(rec, enc)
        start, stop, step = self.rows.indices(6)
        if step != 1 or stop - start != 3 or start not in (0, 3):
            raise SotseqError(f"task '{self.name}': unsupported row selection {self.rows}")
        rec["row0"], rec["dim"] = start, 3


_TARGET_FIELDS = {"position": {"position"}, "orientation": {"rpy"}, "pose": {"position", "rpy"}}


def check_world_target(kind: str) -> Any:
    """The check of a position, orientation or pose task.

    ``target`` is in the world, or ``{frame: X, offset}`` (the target follows frame X).
    """

    def check(c: ParamCheck, where: str, params: Mapping[str, Any]) -> None:
        target = params.get("target")
        if not isinstance(target, Mapping):
            c.add(f"{where}.target", "must be a mapping: {position, rpy} or {frame}")
            return
        if "frame" in target:
            c.keys(f"{where}.target", target, {"frame", "offset"}, set())
            c.frame(f"{where}.target.frame", target["frame"])
            c.pose(f"{where}.target.offset", target.get("offset"))
        else:
            need = _TARGET_FIELDS[kind]
            c.keys(f"{where}.target", target, need, need)
            c.pose(f"{where}.target", target)

    return check


def check_relative(c: ParamCheck, where: str, params: Mapping[str, Any]) -> None:
    """``target``: the frame's placement in ``reference`` (identity if absent)."""
    c.pose(f"{where}.target", params.get("target"))


def _pose_of(target: Mapping[str, Any]) -> pin.SE3:
    return rpy_pose(target.get("position", [0, 0, 0]), target.get("rpy", [0, 0, 0]))


def build_world_target(kind: str) -> Any:
    """The builder of a position, orientation or pose task.

    A target ``{frame: X}`` tracks frame X (which may move): the task becomes a relative
    task, with ``offset`` as target in X (its position or orientation rows).
    """

    def build(ctx: BuildContext, params: Mapping[str, Any], name: str) -> Task:
        frame = ctx.frame(params["frame"])
        target = params["target"]
        if "frame" in target:
            ref = ctx.frame(target["frame"])
            task = RelativeTask(frame, ref, _pose_of(target.get("offset") or {}), name)
            if kind == "pose":
                return task
            return TaskRows(task, slice(0, 3) if kind == "position" else slice(3, 6))
        if kind == "position":
            return PositionTask(frame, np.asarray(target["position"], dtype=float), name)
        if kind == "orientation":
            return OrientationTask(frame, _pose_of(target).rotation, name)
        return PoseTask(frame, _pose_of(target), name)

    return build


def build_relative(ctx: BuildContext, params: Mapping[str, Any], name: str) -> RelativeTask:
    """The relative task of a mission task's parameters."""
    ref = ctx.frame(params["reference"])
    return RelativeTask(ctx.frame(params["frame"]), ref, _pose_of(params.get("target") or {}), name)


TYPES = (
    *(
        TaskType(
            kind,
            frozenset({"frame", "target"}),
            frozenset({"frame", "target"}),
            check_world_target(kind),
            build_world_target(kind),
        )
        for kind in ("position", "orientation", "pose")
    ),
    TaskType(
        "relative",
        frozenset({"frame", "reference", "target"}),
        frozenset({"frame", "reference"}),
        check_relative,
        build_relative,
    ),
)
