"""Gaze task: a head (camera) frame's axis pointing at a point in space (2D).

The gaze type's one home: its mission fields and their check, the reference e(q) and J(q)
(:class:`GazeTask`), its compiled record (:meth:`GazeTask.encode`), its compiled kernel
(:func:`gaze_error`) and its tangent for the exact gradients (:func:`gaze_tangent_setup`,
:func:`gaze_tangent_dJ`). ``docs/architecture.md`` ("Adding a task type") lists the few
lines elsewhere that a new type adds.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from sotseq._jit import internal
from sotseq.errors import InvalidTarget
from sotseq.robot.configuration import Configuration
from sotseq.tasks.base import (
    BuildContext,
    Encoding,
    Frame,
    ParamCheck,
    Task,
    TaskType,
    as_vector,
    skew,
)
from sotseq.tasks.kernels import (
    STATUS_GAZE_AT_ORIGIN,
    STATUS_OK,
    cross3,
    mtv3,
    slot_jacobian,
    slot_pose,
    vec3,
)
from sotseq.tasks.layout import TASK_GAZE


class GazeTask(Task):
    """A frame's axis pointing at a point: e = Bᵀ u, u = v / ‖v‖, v = Rᵀ (p* − p).

    u is the unit direction to the target seen from the frame; B holds the two axes
    orthogonal to the gaze axis, so e is 2D.

    e = 0 when the gaze axis points at the target. Its Jacobian is
    J = Bᵀ (I − u uᵀ) / ‖v‖ · (Rᵀ (Jv* − Jv) + [v]× Rᵀ Jω).

    Args:
        frame: The head or camera frame.
        target: World point to look at [m], or a :class:`Frame` whose origin is looked at.
        axis: Gaze axis in the frame's local axes (default x, forward on Talos's head).
        name: Task name.

    Note: like every 2D gaze task, e also vanishes when the target is exactly behind.
    """

    dim = 2

    def __init__(
        self,
        frame: Frame,
        target: np.ndarray | Frame,
        axis: np.ndarray | None = None,
        name: str = "gaze",
    ) -> None:
        self.name = name
        self.frame = frame
        self.target: np.ndarray | Frame = (
            target
            if hasattr(target, "placement")
            else as_vector(target, 3, f"task '{name}' target point")
        )
        a = as_vector(axis if axis is not None else [1.0, 0.0, 0.0], 3, f"task '{name}' axis")
        if np.linalg.norm(a) < 1e-9:
            raise InvalidTarget(f"task '{name}' axis must be non-zero")
        a = a / np.linalg.norm(a)
        helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        b1 = np.cross(helper, a)
        b1 /= np.linalg.norm(b1)
        self.axis = a
        self.basis = np.stack([b1, np.cross(a, b1)])  # 2 × 3, rows orthogonal to a

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """2D gaze error and Jacobian."""
        oMf = self.frame.placement(conf)
        Jf = self.frame.jacobian(conf)
        if isinstance(self.target, np.ndarray):
            p_t, Jt = self.target, None
        else:
            p_t = self.target.placement(conf).translation
            Jt = self.target.jacobian(conf)[:3]
        R = oMf.rotation
        v = R.T @ (p_t - oMf.translation)
        dist = float(np.linalg.norm(v))
        if dist < 1e-9:
            raise InvalidTarget(f"task '{self.name}': the target is at the frame's origin")
        u = v / dist
        dv = -R.T @ Jf[:3] + skew(v) @ R.T @ Jf[3:]
        if Jt is not None:
            dv = dv + R.T @ Jt
        J = self.basis @ ((np.eye(3) - np.outer(u, u)) / dist) @ dv
        return self.basis @ u, J

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Compiled record: frame slot, target point or slot ``look``, basis B."""
        rec["type"], rec["dim"] = TASK_GAZE, 2
        rec["frame"] = enc.frame(self.frame)
        if isinstance(self.target, np.ndarray):
            rec["pos"] = self.target
        else:
            rec["look"] = enc.frame(self.target)
        rec["basis"] = self.basis


def check_gaze(c: ParamCheck, where: str, params: Mapping[str, Any]) -> None:
    """``target: {point: [x, y, z]}`` or ``{frame: name}``; ``axis`` non-zero."""
    target = params.get("target")
    if (
        not isinstance(target, Mapping)
        or len(target) != 1
        or not ({"point", "frame"} & set(target))
    ):
        c.add(f"{where}.target", "must be {point: [x, y, z]} or {frame: name}")
    elif "point" in target:
        c.vector(f"{where}.target.point", target["point"], 3)
    else:
        c.frame(f"{where}.target.frame", target["frame"])
    if "axis" in params:
        axis = c.vector(f"{where}.axis", params["axis"], 3)
        if axis is not None and np.linalg.norm(axis) < 1e-9:
            c.add(f"{where}.axis", "must be non-zero")


def build_gaze(ctx: BuildContext, params: Mapping[str, Any], name: str) -> GazeTask:
    """The gaze task of a mission task's parameters."""
    target = params["target"]
    point = target.get("point")
    look: np.ndarray | Frame = (
        np.asarray(point, dtype=float) if point is not None else ctx.frame(target["frame"])
    )
    return GazeTask(ctx.frame(params["frame"]), look, params.get("axis"), name)


TYPES = (
    TaskType(
        "gaze",
        frozenset({"frame", "target", "axis"}),
        frozenset({"frame", "target"}),
        check_gaze,
        build_gaze,
    ),
)


# -- compiled: the error kernel, then its tangent (forward sensitivities) -----------


@internal
def gaze_error(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw):  # type: ignore[no-untyped-def]
    """Gaze error Bᵀ u and its Jacobian (``GazeTask.compute``)."""
    tk = tasks[k]
    e = E[k]
    look = tk.look
    R, pf = slot_pose(frames, objs, place, tk.frame)
    pt = vec3(tk.pos)
    if look >= 0:
        _, pt = slot_pose(frames, objs, place, look)
    v = mtv3(R, (pt[0] - pf[0], pt[1] - pf[1], pt[2] - pf[2]))
    dist = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if dist < 1e-9:
        return STATUS_GAZE_AT_ORIGIN
    u = (v[0] / dist, v[1] / dist, v[2] / dist)
    B = tk.basis
    e0 = B[0, 0] * u[0] + B[0, 1] * u[1] + B[0, 2] * u[2]
    e1 = B[1, 0] * u[0] + B[1, 1] * u[1] + B[1, 2] * u[2]
    e[0] = e0
    e[1] = e1
    if not want_jac:
        return STATUS_OK
    J = JJ[k]
    Ja = Jw[0]
    Jb = Jw[1]
    dtheta = Jw[2, 0]
    nv = J.shape[1]
    slot_jacobian(frames, objs, place, jac, tk.frame, pf, Ja, dtheta)
    if look >= 0:
        slot_jacobian(frames, objs, place, jac, look, pt, Jb, dtheta)
    # M = B (I − u uᵀ) / ‖v‖; dv = −Rᵀ Jv + [v]× Rᵀ Jω (+ Rᵀ Jt)
    m00 = (B[0, 0] - e0 * u[0]) / dist
    m01 = (B[0, 1] - e0 * u[1]) / dist
    m02 = (B[0, 2] - e0 * u[2]) / dist
    m10 = (B[1, 0] - e1 * u[0]) / dist
    m11 = (B[1, 1] - e1 * u[1]) / dist
    m12 = (B[1, 2] - e1 * u[2]) / dist
    for col in range(nv):
        x = mtv3(R, (Ja[0, col], Ja[1, col], Ja[2, col]))
        y = mtv3(R, (Ja[3, col], Ja[4, col], Ja[5, col]))
        dv0 = -x[0] + (v[1] * y[2] - v[2] * y[1])
        dv1 = -x[1] + (v[2] * y[0] - v[0] * y[2])
        dv2 = -x[2] + (v[0] * y[1] - v[1] * y[0])
        if look >= 0:
            t = mtv3(R, (Jb[0, col], Jb[1, col], Jb[2, col]))
            dv0 += t[0]
            dv1 += t[1]
            dv2 += t[2]
        J[0, col] = m00 * dv0 + m01 * dv1 + m02 * dv2
        J[1, col] = m10 * dv0 + m11 * dv1 + m12 * dv2
    return STATUS_OK


@internal
def gaze_tangent_setup(tk, P, Jf, pt, Jt, has_t, X, Y, DV, TT, geo, LX):  # type: ignore[no-untyped-def]
    """Gaze quantities at q (:func:`gaze_error`), every column of the extended Jacobians.

    X = Rᵀ Jv, Y = Rᵀ Jω of the frame (pose ``P``, Jacobian ``Jf``), TT = Rᵀ Jv of the
    target point p* (``Jt``; ``has_t`` false: a fixed point), DV = ∂v/∂y = −X + [v]× Y +
    TT with v = Rᵀ (p* − p); LX = M DV, M = B (I − u uᵀ) / ‖v‖. ``geo``: [v (3), u (3),
    ‖v‖, M (2 × 3, row-major)].
    """
    nz = DV.shape[1]
    v0, v1, v2 = mtv3(P, (pt[0] - P[9], pt[1] - P[10], pt[2] - P[11]))
    dist = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    u0, u1, u2 = v0 / dist, v1 / dist, v2 / dist
    B = tk.basis
    e0 = B[0, 0] * u0 + B[0, 1] * u1 + B[0, 2] * u2
    e1 = B[1, 0] * u0 + B[1, 1] * u1 + B[1, 2] * u2
    geo[0], geo[1], geo[2] = v0, v1, v2
    geo[3], geo[4], geo[5] = u0, u1, u2
    geo[6] = dist
    geo[7] = (B[0, 0] - e0 * u0) / dist
    geo[8] = (B[0, 1] - e0 * u1) / dist
    geo[9] = (B[0, 2] - e0 * u2) / dist
    geo[10] = (B[1, 0] - e1 * u0) / dist
    geo[11] = (B[1, 1] - e1 * u1) / dist
    geo[12] = (B[1, 2] - e1 * u2) / dist
    for c in range(nz):
        X[0, c], X[1, c], X[2, c] = mtv3(P, (Jf[0, c], Jf[1, c], Jf[2, c]))
        Y[0, c], Y[1, c], Y[2, c] = mtv3(P, (Jf[3, c], Jf[4, c], Jf[5, c]))
        t0 = t1 = t2 = 0.0
        if has_t:
            t0, t1, t2 = mtv3(P, (Jt[0, c], Jt[1, c], Jt[2, c]))
        TT[0, c], TT[1, c], TT[2, c] = t0, t1, t2
        c0, c1, c2 = cross3(v0, v1, v2, Y[0, c], Y[1, c], Y[2, c])
        DV[0, c] = -X[0, c] + c0 + t0
        DV[1, c] = -X[1, c] + c1 + t1
        DV[2, c] = -X[2, c] + c2 + t2
        for r in range(2):
            LX[r, c] = (
                geo[7 + 3 * r] * DV[0, c] + geo[8 + 3 * r] * DV[1, c] + geo[9 + 3 * r] * DV[2, c]
            )


@internal
def gaze_tangent_dJ(tk, P, j, X, Y, DV, TT, geo, dJf, dJt, has_t, dJ):  # type: ignore[no-untyped-def]
    """∂J/∂y_j of a gaze task (2 × nv) into ``dJ``.

    ``dJf``, ``dJt``: ∂J/∂y_j of the frame and of the target point.
    """
    nv = dJ.shape[1]
    B = tk.basis
    v0, v1, v2 = geo[0], geo[1], geo[2]
    u0, u1, u2 = geo[3], geo[4], geo[5]
    dist = geo[6]
    dv0, dv1, dv2 = DV[0, j], DV[1, j], DV[2, j]
    yj0, yj1, yj2 = Y[0, j], Y[1, j], Y[2, j]  # the frame's rotation along y_j
    ud = u0 * dv0 + u1 * dv1 + u2 * dv2  # δ‖v‖
    du0 = (dv0 - u0 * ud) / dist
    du1 = (dv1 - u1 * ud) / dist
    du2 = (dv2 - u2 * ud) / dist
    # δM = −B (δu uᵀ + u δuᵀ) / ‖v‖ − M δ‖v‖ / ‖v‖, row r
    u = (u0, u1, u2)
    du = (du0, du1, du2)
    dM = np.empty((2, 3))
    for r in range(2):
        bdu = B[r, 0] * du0 + B[r, 1] * du1 + B[r, 2] * du2
        bu = B[r, 0] * u0 + B[r, 1] * u1 + B[r, 2] * u2
        for b in range(3):
            dM[r, b] = -(bdu * u[b] + bu * du[b]) / dist - geo[7 + 3 * r + b] * ud / dist
    for c in range(nv):
        # δx_c = −y_j × x_c + Rᵀ δJv_c ; δy_c = −y_j × y_c + Rᵀ δJω_c
        a0, a1, a2 = cross3(yj0, yj1, yj2, X[0, c], X[1, c], X[2, c])
        b0, b1, b2 = cross3(yj0, yj1, yj2, Y[0, c], Y[1, c], Y[2, c])
        rx = mtv3(P, (dJf[0, c], dJf[1, c], dJf[2, c]))
        ry = mtv3(P, (dJf[3, c], dJf[4, c], dJf[5, c]))
        dx0, dx1, dx2 = -a0 + rx[0], -a1 + rx[1], -a2 + rx[2]
        dy0, dy1, dy2 = -b0 + ry[0], -b1 + ry[1], -b2 + ry[2]
        # δ(dv_c) = −δx_c + δv × y_c + v × δy_c (+ δ(Rᵀ Jt_c) = −y_j × t_c + Rᵀ δJt_c)
        p0, p1, p2 = cross3(dv0, dv1, dv2, Y[0, c], Y[1, c], Y[2, c])
        s0, s1, s2 = cross3(v0, v1, v2, dy0, dy1, dy2)
        g0 = -dx0 + p0 + s0
        g1 = -dx1 + p1 + s1
        g2 = -dx2 + p2 + s2
        if has_t:
            k0, k1, k2 = cross3(yj0, yj1, yj2, TT[0, c], TT[1, c], TT[2, c])
            rt = mtv3(P, (dJt[0, c], dJt[1, c], dJt[2, c]))
            g0 += rt[0] - k0
            g1 += rt[1] - k1
            g2 += rt[2] - k2
        for r in range(2):
            dJ[r, c] = (
                dM[r, 0] * DV[0, c]
                + dM[r, 1] * DV[1, c]
                + dM[r, 2] * DV[2, c]
                + geo[7 + 3 * r] * g0
                + geo[8 + 3 * r] * g1
                + geo[9 + 3 * r] * g2
            )
