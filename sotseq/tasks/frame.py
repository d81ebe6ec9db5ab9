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

from sotseq._jit import internal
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
from sotseq.tasks.kernels import (
    STATUS_OK,
    cross3,
    jlog3_t,
    log3_t,
    mat3,
    mtv3,
    mul3_nt,
    mul3_tn,
    mv3,
    rot_dJ,
    rot_rows,
    slot_jacobian,
    slot_pose,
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


# -- compiled: the error kernel, then its tangent (forward sensitivities) -----------


@internal
def frame_error(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw):  # type: ignore[no-untyped-def]
    """Rows ``row0 .. row0 + dim`` of the relative pose error (``relative_pose_error``)."""
    tk = tasks[k]
    e = E[k]
    row0 = tk.row0
    want_pos = row0 == 0
    want_rot = row0 + tk.dim > 3
    fb = tk.ref
    Ra, pa = slot_pose(frames, objs, place, tk.frame)
    Rb = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    pb = (0.0, 0.0, 0.0)
    if fb >= 0:
        Rb, pb = slot_pose(frames, objs, place, fb)
        d = (pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2])
        p_rel = mtv3(Rb, d)
        R_rel = mul3_tn(Rb, Ra)
    else:
        d = pa
        p_rel = pa
        R_rel = Ra
    i = 0
    if want_pos:
        for a in range(3):
            e[a] = p_rel[a] - tk.pos[a]
        i = 3
    w = (0.0, 0.0, 0.0)
    if want_rot:
        w = log3_t(mul3_tn(mat3(tk.rot), R_rel))
        for a in range(3):
            e[i + a] = w[a]
    if not want_jac:
        return STATUS_OK
    J = JJ[k]
    Ja = Jw[0]
    Jb = Jw[1]
    dtheta = Jw[2, 0]
    nv = J.shape[1]
    slot_jacobian(frames, objs, place, jac, tk.frame, pa, Ja, dtheta)
    if fb >= 0:
        slot_jacobian(frames, objs, place, jac, fb, pb, Jb, dtheta)
        for col in range(nv):
            # jv = Ja_v − Jb_v + [d]× Jb_w, jw = Ja_w − Jb_w (into Ja)
            w0 = Jb[3, col]
            w1 = Jb[4, col]
            w2 = Jb[5, col]
            Ja[0, col] = Ja[0, col] - Jb[0, col] + (d[1] * w2 - d[2] * w1)
            Ja[1, col] = Ja[1, col] - Jb[1, col] + (d[2] * w0 - d[0] * w2)
            Ja[2, col] = Ja[2, col] - Jb[2, col] + (d[0] * w1 - d[1] * w0)
            Ja[3, col] -= w0
            Ja[4, col] -= w1
            Ja[5, col] -= w2
    i = 0
    if want_pos:
        for col in range(nv):
            v = mtv3(Rb, (Ja[0, col], Ja[1, col], Ja[2, col]))
            J[0, col] = v[0]
            J[1, col] = v[1]
            J[2, col] = v[2]
        i = 3
    if want_rot:
        M = mul3_nt(jlog3_t(w), Ra)
        for col in range(nv):
            v = mv3(M, (Ja[3, col], Ja[4, col], Ja[5, col]))
            J[i, col] = v[0]
            J[i + 1, col] = v[1]
            J[i + 2, col] = v[2]
    return STATUS_OK


@internal
def frame_tangent_setup(tk, e, SP, SJ, LX, Y, geo):  # type: ignore[no-untyped-def]
    """Extended Jacobian rows ``LX`` of a frame task (``frame_error``, every column).

    Position rows R_bᵀ (Jv_a − Jv_b + d × Jω_b); orientation rows Jlog₃(w) Y,
    Y = R_aᵀ (Jω_a − Jω_b) (kept in ``Y``); ``geo`` = [w, Jlog₃(w)].
    """
    nz = LX.shape[1]
    fa = tk.frame
    fb = tk.ref
    Pa = SP[fa]
    Ja = SJ[fa]
    Rb = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    d0, d1, d2 = Pa[9], Pa[10], Pa[11]
    if fb >= 0:
        Pb = SP[fb]
        Rb = (Pb[0], Pb[1], Pb[2], Pb[3], Pb[4], Pb[5], Pb[6], Pb[7], Pb[8])
        d0, d1, d2 = d0 - Pb[9], d1 - Pb[10], d2 - Pb[11]
    Jb = SJ[max(fb, 0)]
    r = 0
    if tk.row0 == 0:
        for c in range(nz):
            v0, v1, v2 = Ja[0, c], Ja[1, c], Ja[2, c]
            if fb >= 0:
                x0, x1, x2 = cross3(d0, d1, d2, Jb[3, c], Jb[4, c], Jb[5, c])
                v0 += x0 - Jb[0, c]
                v1 += x1 - Jb[1, c]
                v2 += x2 - Jb[2, c]
            LX[0, c], LX[1, c], LX[2, c] = mtv3(Rb, (v0, v1, v2))
        r = 3
    if tk.row0 + tk.dim > 3:
        for c in range(nz):
            w0, w1, w2 = Ja[3, c], Ja[4, c], Ja[5, c]
            if fb >= 0:
                w0 -= Jb[3, c]
                w1 -= Jb[4, c]
                w2 -= Jb[5, c]
            Y[0, c], Y[1, c], Y[2, c] = mtv3(Pa, (w0, w1, w2))
        Jl = rot_rows(e[r], e[r + 1], e[r + 2], Y, LX, r)
        geo[0], geo[1], geo[2] = e[r], e[r + 1], e[r + 2]
        for a in range(9):
            geo[3 + a] = Jl[a]


@internal
def frame_tangent_dJ(tk, SP, SJ, SdJ, LX, Y, geo, j, DW, dJ):  # type: ignore[no-untyped-def]
    """∂/∂y_j of a frame task's Jacobian (q columns) into ``dJ``; ``DW`` is workspace."""
    nv = dJ.shape[1]
    fa = tk.frame
    fb = tk.ref
    Pa = SP[fa]
    Ja = SJ[fa]
    dJa = SdJ[fa]
    moving = fb >= 0
    Jb = SJ[max(fb, 0)]
    dJb = SdJ[max(fb, 0)]
    r = 0
    if tk.row0 == 0:
        if not moving:
            for c in range(nv):
                dJ[0, c], dJ[1, c], dJ[2, c] = dJa[0, c], dJa[1, c], dJa[2, c]
        else:
            Pb = SP[fb]
            d0, d1, d2 = Pa[9] - Pb[9], Pa[10] - Pb[10], Pa[11] - Pb[11]
            dd0, dd1, dd2 = Ja[0, j] - Jb[0, j], Ja[1, j] - Jb[1, j], Ja[2, j] - Jb[2, j]
            yb = mtv3(Pb, (Jb[3, j], Jb[4, j], Jb[5, j]))
            for c in range(nv):
                x0, x1, x2 = cross3(dd0, dd1, dd2, Jb[3, c], Jb[4, c], Jb[5, c])
                z0, z1, z2 = cross3(d0, d1, d2, dJb[3, c], dJb[4, c], dJb[5, c])
                v = mtv3(
                    Pb,
                    (
                        dJa[0, c] - dJb[0, c] + x0 + z0,
                        dJa[1, c] - dJb[1, c] + x1 + z1,
                        dJa[2, c] - dJb[2, c] + x2 + z2,
                    ),
                )
                k0, k1, k2 = cross3(yb[0], yb[1], yb[2], LX[0, c], LX[1, c], LX[2, c])
                dJ[0, c] = v[0] - k0
                dJ[1, c] = v[1] - k1
                dJ[2, c] = v[2] - k2
        r = 3
    if tk.row0 + tk.dim > 3:
        for c in range(nv):
            for a in range(3):
                DW[a, c] = dJa[3 + a, c] - (dJb[3 + a, c] if moving else 0.0)
        yr = mtv3(Pa, (Ja[3, j], Ja[4, j], Ja[5, j]))
        rot_dJ(geo, Y, j, yr, Pa, DW, dJ, r)
