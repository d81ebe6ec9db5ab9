"""Hinge task: the holding hand turns a hinged object (a door) to a target angle."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from sotseq._jit import internal
from sotseq.errors import NotFoundError
from sotseq.robot.configuration import Configuration
from sotseq.tasks.base import BuildContext, Encoding, ParamCheck, Task, TaskType
from sotseq.tasks.kernels import (
    STATUS_OK,
    exp3_axis,
    hinge_angle,
    hinge_dtheta,
    jlog3_t,
    log3_t,
    mat3,
    mtv3,
    mul3,
    mul3_nt,
    mv3,
    robot_placement,
    rot_dJ,
    rot_rows,
    transpose3,
)
from sotseq.tasks.layout import RELEASED, TASK_HINGE


class HingedScene(Protocol):
    """What a hinge task reads of the run's scene (:class:`sotseq.scene.model.SceneState`)."""

    #: The grasp record of each held object (frame_id, rel_rotation, rho0, z0).
    grasp: Mapping[str, Any]
    #: The scene's constants: ``scene.objects[name]`` has ``hinge`` and ``pose``.
    scene: Any

    def hinge_geometry(
        self, obj: str, conf: Configuration
    ) -> tuple[float, np.ndarray, float, float]:
        """Angle θ, ∂θ/∂q, radius ρ and height z of the hand about the hinge."""


class HingeTask(Task):
    """e = [θ − θ*, ρ − ρ₀, z − z₀, log₃(R_rel₀ᵀ R_objᵀ R_hand)] (6D).

    θ is the hinge angle set by the hand (see :mod:`sotseq.scene.model`), ρ and z the hand's
    radius and height about the hinge, R_rel₀ the hand's orientation in the object at the
    grasp. The last five rows keep the hand on the handle while the first turns the door.
    Jacobian rows: ∂θ/∂q; (r⊥/ρ)ᵀ Jv; aᵀ Jv; Jlog₃ R_handᵀ (Jω − a ∂θ/∂q).
    While the object is not held, only θ − θ* is non-zero and the Jacobian is zero.

    Args:
        state: Scene state of the run.
        obj: Name of the hinged, attachable object.
        target: Desired hinge angle θ* [rad].
        name: Task name.
    """

    dim = 6

    def __init__(self, state: HingedScene, obj: str, target: float, name: str = "hinge") -> None:
        self.name = name
        self.state = state
        self.obj = obj
        self.target = float(target)

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """Hinge error and Jacobian."""
        nv = conf.robot.nv
        e = np.zeros(6)
        J = np.zeros((6, nv))
        grasp = self.state.grasp.get(self.obj)
        theta, dtheta, rho, z = self.state.hinge_geometry(self.obj, conf)
        e[0] = theta - self.target
        if grasp is None:
            return e, J
        hinge = self.state.scene.objects[self.obj].hinge
        assert hinge is not None
        a = hinge.axis
        oMh = conf.frame_placement(grasp.frame_id)
        Jh = conf.frame_jacobian(grasp.frame_id)
        r = oMh.translation - hinge.point
        perp = r - (a @ r) * a
        R_obj = pin.exp3(a * theta) @ self.state.scene.objects[self.obj].pose.rotation
        R_err = grasp.rel_rotation.T @ R_obj.T @ oMh.rotation
        e[1] = rho - grasp.rho0
        e[2] = z - grasp.z0
        e[3:] = pin.log3(R_err)
        J[0] = dtheta
        J[1] = (perp / max(rho, 1e-12)) @ Jh[:3]
        J[2] = a @ Jh[:3]
        J[3:] = pin.Jlog3(R_err) @ oMh.rotation.T @ (Jh[3:] - np.outer(a, dtheta))
        return e, J

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Compiled record: the object and the target angle."""
        rec["type"], rec["dim"] = TASK_HINGE, 6
        rec["obj"] = enc.object(self.obj)
        rec["angle"] = self.target


def check_hinge(c: ParamCheck, where: str, params: Mapping[str, Any]) -> None:
    """``object``: an object with both a hinge and an attach; ``target``: an angle [rad]."""
    obj = str(params.get("object"))
    if obj not in c.objects:
        c.add(f"{where}.object", str(NotFoundError("object", str(obj), c.objects)))
    elif c.objects[obj].get("hinge") is None or c.objects[obj].get("attach") is None:
        c.add(f"{where}.object", f"object '{obj}' needs both a hinge and an attach")
    c.number(f"{where}.target", params.get("target"))


def build_hinge(ctx: BuildContext, params: Mapping[str, Any], name: str) -> HingeTask:
    """The hinge task of a mission task's parameters."""
    return HingeTask(ctx.state, params["object"], float(params["target"]), name)


TYPES = (
    TaskType(
        "hinge",
        frozenset({"object", "target"}),
        frozenset({"object", "target"}),
        check_hinge,
        build_hinge,
    ),
)


# -- compiled: the error kernel, then its tangent (forward sensitivities) -----------


@internal
def hinge_error(tasks, objs, place, jac, k, want_jac, E, JJ, Jw):  # type: ignore[no-untyped-def]
    """Hinge error and Jacobian (``HingeTask.compute``)."""
    tk = tasks[k]
    e = E[k]
    o = tk.obj
    ob = objs[o]
    theta, rho, z, perp = hinge_angle(objs, place, o)
    e[0] = theta - tk.angle
    J = JJ[k]
    nv = J.shape[1]
    if not ob.held:
        for r in range(1, 6):
            e[r] = 0.0
        if want_jac:
            for r in range(6):
                for col in range(nv):
                    J[r, col] = 0.0
        return STATUS_OK
    Rh, ph = robot_placement(place, ob.g_u)
    a = ob.axis
    R_obj = mul3(exp3_axis(a, theta), mat3(ob.rot0))
    # R_err = R_rel0ᵀ R_objᵀ R_hand, left to right like the reference
    R_err = mul3(mul3_nt(transpose3(mat3(ob.g_rel)), R_obj), Rh)
    e[1] = rho - ob.g_rho0
    e[2] = z - ob.g_z0
    w = log3_t(R_err)
    e[3] = w[0]
    e[4] = w[1]
    e[5] = w[2]
    if not want_jac:
        return STATUS_OK
    dtheta = Jw[2, 0]
    hinge_dtheta(objs, jac, o, perp, rho, dtheta)
    Jh = jac[ob.g_u]
    r0 = ph[0] - ob.point[0]
    r1 = ph[1] - ob.point[1]
    r2 = ph[2] - ob.point[2]
    ar = a[0] * r0 + a[1] * r1 + a[2] * r2
    den = max(rho, 1e-12)
    x0 = (r0 - ar * a[0]) / den
    x1 = (r1 - ar * a[1]) / den
    x2 = (r2 - ar * a[2]) / den
    M = mul3_nt(jlog3_t(w), Rh)
    for col in range(nv):
        J[0, col] = dtheta[col]
        J[1, col] = x0 * Jh[0, col] + x1 * Jh[1, col] + x2 * Jh[2, col]
        J[2, col] = a[0] * Jh[0, col] + a[1] * Jh[1, col] + a[2] * Jh[2, col]
        v = mv3(
            M,
            (
                Jh[3, col] - a[0] * dtheta[col],
                Jh[4, col] - a[1] * dtheta[col],
                Jh[5, col] - a[2] * dtheta[col],
            ),
        )
        J[3, col] = v[0]
        J[4, col] = v[1]
        J[5, col] = v[2]
    return STATUS_OK


@internal
def hinge_tangent_setup(tk, objs, place, jac, zoff, OG, OT, e, LX, Y, geo):  # type: ignore[no-untyped-def]
    """Extended Jacobian rows of a hinge task (``hinge_error``): θ, ρ − ρ₀, z − z₀, log₃."""
    nz = LX.shape[1]
    nv = jac.shape[2]
    for r in range(6):
        for c in range(nz):
            LX[r, c] = 0.0
    o = tk.obj
    ob = objs[o]
    if not ob.held:
        if ob.g_u == RELEASED:  # the angle frozen at the release moves with it
            LX[0, zoff[o]] = 1.0
        return
    z = zoff[o]
    a = ob.axis
    P = place[ob.g_u]
    Jh = jac[ob.g_u]
    th = OT[o]
    x0, x1, x2 = OG[o, 3], OG[o, 4], OG[o, 5]
    for c in range(nz):
        Y[0, c] = Y[1, c] = Y[2, c] = 0.0
    for c in range(nv):
        LX[0, c] = th[c]
        LX[1, c] = x0 * Jh[0, c] + x1 * Jh[1, c] + x2 * Jh[2, c]
        LX[2, c] = a[0] * Jh[0, c] + a[1] * Jh[1, c] + a[2] * Jh[2, c]
        Y[0, c], Y[1, c], Y[2, c] = mtv3(
            P, (Jh[3, c] - a[0] * th[c], Jh[4, c] - a[1] * th[c], Jh[5, c] - a[2] * th[c])
        )
    LX[0, z] = -1.0
    LX[1, z + 1] = -1.0
    LX[2, z + 2] = -1.0
    Y[0, z], Y[1, z], Y[2, z] = mtv3(P, (a[0], a[1], a[2]))
    # R_err = g_relᵀ R_objᵀ R_h; the body rotation ω_b of g_rel moves w by −Jlog₃ R_errᵀ ω_b
    R_obj = mul3(exp3_axis(a, e[0] + tk.angle), mat3(ob.rot0))
    Rh, _ = robot_placement(place, ob.g_u)
    R_err = mul3(mul3_nt(transpose3(mat3(ob.g_rel)), R_obj), Rh)
    for k in range(3):
        Y[0, z + 3 + k] = -R_err[3 * k]
        Y[1, z + 3 + k] = -R_err[3 * k + 1]
        Y[2, z + 3 + k] = -R_err[3 * k + 2]
    Jl = rot_rows(e[3], e[4], e[5], Y, LX, 3)
    geo[0], geo[1], geo[2] = e[3], e[4], e[5]
    for k in range(9):
        geo[3 + k] = Jl[k]


@internal
def hinge_tangent_dJ(tk, objs, place, jac, OG, HdJ, Hth, Y, geo, j, DW, dJ):  # type: ignore[no-untyped-def]
    """∂/∂y_j of a hinge task's Jacobian (q columns) into ``dJ``; ``DW`` is workspace."""
    nv = dJ.shape[1]
    for r in range(6):
        for c in range(nv):
            dJ[r, c] = 0.0
    o = tk.obj
    ob = objs[o]
    if not ob.held:
        return
    a = ob.axis
    P = place[ob.g_u]
    yr = (0.0, 0.0, 0.0)
    if j < nv:
        Jh = jac[ob.g_u]
        dJh = HdJ[o]
        H = Hth[o]
        x0, x1, x2 = OG[o, 3], OG[o, 4], OG[o, 5]
        rho = OG[o, 6]
        r0, r1, r2 = Jh[0, j], Jh[1, j], Jh[2, j]
        ar = a[0] * r0 + a[1] * r1 + a[2] * r2
        p0, p1, p2 = r0 - ar * a[0], r1 - ar * a[1], r2 - ar * a[2]
        xd = x0 * p0 + x1 * p1 + x2 * p2
        dx0, dx1, dx2 = (p0 - x0 * xd) / rho, (p1 - x1 * xd) / rho, (p2 - x2 * xd) / rho
        for c in range(nv):
            dJ[0, c] = H[c]
            dJ[1, c] = (
                dx0 * Jh[0, c]
                + dx1 * Jh[1, c]
                + dx2 * Jh[2, c]
                + x0 * dJh[0, c]
                + x1 * dJh[1, c]
                + x2 * dJh[2, c]
            )
            dJ[2, c] = a[0] * dJh[0, c] + a[1] * dJh[1, c] + a[2] * dJh[2, c]
            DW[0, c] = dJh[3, c] - a[0] * H[c]
            DW[1, c] = dJh[4, c] - a[1] * H[c]
            DW[2, c] = dJh[5, c] - a[2] * H[c]
        yr = mtv3(P, (Jh[3, j], Jh[4, j], Jh[5, j]))
    else:
        for r in range(3):
            for c in range(nv):
                DW[r, c] = 0.0
    rot_dJ(geo, Y, j, yr, P, DW, dJ, 3)
