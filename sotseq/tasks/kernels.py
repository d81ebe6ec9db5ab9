"""Compiled frames that tasks read: robot frame cache, object poses, events, 3×3 algebra.

The ``@njit`` twins of :mod:`sotseq.scene.model` (held, hinged and parented objects, attach and
release) and of :mod:`sotseq.tasks` (joint, frame, gaze and hinge tasks), on the tables of
:mod:`sotseq.simulation.encode`. Conventions:

- ``frames``, ``tasks``, ``events``: the record arrays of :class:`~sotseq.simulation.encode.Tables`;
  ``objs``: the object records of the run (constants and scene state);
- ``place`` (nu, 12) and ``jac`` (nu, 6, nv): the *frame cache*, world placement (rotation
  row-major, then position) and ``LOCAL_WORLD_ALIGNED`` Jacobian of every robot frame that
  the mission reads, from :func:`update_frame_cache`;
- small quantities are tuples (values, not arrays): a rotation is a 9-tuple (row-major), a
  vector a 3-tuple, a placement a pair ``(R, p)``. Nothing is allocated per step.

The arithmetic follows the reference's (same formulas, in the same order), so that results
agree to round-off. The per-step functions take as few arrays as possible: every array
argument of a compiled call costs two reference-count updates.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sotseq._jit import internal
from sotseq.robot.kinematics import (
    EPS,
    TAYLOR_PREC2,
    TAYLOR_PREC3,
    forward_kinematics,
    frame_jacobian,
    theta_axis,
)
from sotseq.tasks.layout import FRAME_OBJECT, FRAME_ROBOT

__all__ = [
    "STATUS_GAZE_AT_ORIGIN",
    "STATUS_OK",
    "exp3_axis",
    "fire",
    "hinge_angle",
    "jlog3_t",
    "log3_t",
    "object_pose",
    "root_pose",
    "slot_jacobian",
    "slot_pose",
    "update_frame_cache",
]

STATUS_OK = 0
#: A gaze target at the gaze frame's origin (the reference raises ValueError).
STATUS_GAZE_AT_ORIGIN = 1


@njit(cache=True)
def update_frame_cache(tree, used_fids, q, oR, op, place, jac, with_jacobians):  # type: ignore[no-untyped-def]
    """Forward kinematics at ``q``, then the placements (and Jacobians) of the cached frames.

    Args:
        tree: :class:`~sotseq.simulation.encode.Tree`.
        used_fids: Pinocchio frame of each cache entry, (nu,).
        q: Configuration.
        oR: Joint rotations (out), (njoints, 3, 3).
        op: Joint positions (out), (njoints, 3).
        place: Frame placements (out), (nu, 12).
        jac: Frame Jacobians (out, if ``with_jacobians``), (nu, 6, nv).
        with_jacobians: Whether to compute ``jac``.
    """
    forward_kinematics(
        tree.parents,
        tree.placement_rotation,
        tree.placement_translation,
        tree.axis,
        tree.is_prismatic,
        tree.idx_q,
        q,
        oR,
        op,
    )
    for u in range(used_fids.shape[0]):
        fid = used_fids[u]
        j = tree.frame_parent[fid]
        for a in range(3):
            o0 = oR[j, a, 0]
            o1 = oR[j, a, 1]
            o2 = oR[j, a, 2]
            place[u, 9 + a] = (
                op[j, a]
                + o0 * tree.frame_translation[fid, 0]
                + o1 * tree.frame_translation[fid, 1]
                + o2 * tree.frame_translation[fid, 2]
            )
            for b in range(3):
                place[u, 3 * a + b] = (
                    o0 * tree.frame_rotation[fid, 0, b]
                    + o1 * tree.frame_rotation[fid, 1, b]
                    + o2 * tree.frame_rotation[fid, 2, b]
                )
        if with_jacobians:
            frame_jacobian(
                tree.parents,
                tree.axis,
                tree.is_prismatic,
                tree.idx_v,
                tree.frame_parent,
                tree.frame_translation,
                oR,
                op,
                fid,
                jac[u],
            )


# -- small linear algebra on tuples -----------------------------------------------------


@internal
def mat3(A):  # type: ignore[no-untyped-def]
    """A 3 × 3 array as a row-major 9-tuple."""
    return (A[0, 0], A[0, 1], A[0, 2], A[1, 0], A[1, 1], A[1, 2], A[2, 0], A[2, 1], A[2, 2])


@internal
def vec3(a):  # type: ignore[no-untyped-def]
    return (a[0], a[1], a[2])


@internal
def robot_placement(place, u):  # type: ignore[no-untyped-def]
    """Placement of cached frame ``u``."""
    P = place[u]
    return (
        (P[0], P[1], P[2], P[3], P[4], P[5], P[6], P[7], P[8]),
        (P[9], P[10], P[11]),
    )


@internal
def store_placement(R, p, Rout, pout):  # type: ignore[no-untyped-def]
    for a in range(3):
        pout[a] = p[a]
        for b in range(3):
            Rout[a, b] = R[3 * a + b]


@internal
def mul3(A, B):  # type: ignore[no-untyped-def]
    """A B."""
    return (
        A[0] * B[0] + A[1] * B[3] + A[2] * B[6],
        A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
        A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
        A[3] * B[0] + A[4] * B[3] + A[5] * B[6],
        A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
        A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
        A[6] * B[0] + A[7] * B[3] + A[8] * B[6],
        A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
        A[6] * B[2] + A[7] * B[5] + A[8] * B[8],
    )


@internal
def mul3_tn(A, B):  # type: ignore[no-untyped-def]
    """Aᵀ B."""
    return (
        A[0] * B[0] + A[3] * B[3] + A[6] * B[6],
        A[0] * B[1] + A[3] * B[4] + A[6] * B[7],
        A[0] * B[2] + A[3] * B[5] + A[6] * B[8],
        A[1] * B[0] + A[4] * B[3] + A[7] * B[6],
        A[1] * B[1] + A[4] * B[4] + A[7] * B[7],
        A[1] * B[2] + A[4] * B[5] + A[7] * B[8],
        A[2] * B[0] + A[5] * B[3] + A[8] * B[6],
        A[2] * B[1] + A[5] * B[4] + A[8] * B[7],
        A[2] * B[2] + A[5] * B[5] + A[8] * B[8],
    )


@internal
def mul3_nt(A, B):  # type: ignore[no-untyped-def]
    """A Bᵀ."""
    return (
        A[0] * B[0] + A[1] * B[1] + A[2] * B[2],
        A[0] * B[3] + A[1] * B[4] + A[2] * B[5],
        A[0] * B[6] + A[1] * B[7] + A[2] * B[8],
        A[3] * B[0] + A[4] * B[1] + A[5] * B[2],
        A[3] * B[3] + A[4] * B[4] + A[5] * B[5],
        A[3] * B[6] + A[4] * B[7] + A[5] * B[8],
        A[6] * B[0] + A[7] * B[1] + A[8] * B[2],
        A[6] * B[3] + A[7] * B[4] + A[8] * B[5],
        A[6] * B[6] + A[7] * B[7] + A[8] * B[8],
    )


@internal
def mv3(A, v):  # type: ignore[no-untyped-def]
    """A v."""
    return (
        A[0] * v[0] + A[1] * v[1] + A[2] * v[2],
        A[3] * v[0] + A[4] * v[1] + A[5] * v[2],
        A[6] * v[0] + A[7] * v[1] + A[8] * v[2],
    )


@internal
def mtv3(A, v):  # type: ignore[no-untyped-def]
    """Aᵀ v."""
    return (
        A[0] * v[0] + A[3] * v[1] + A[6] * v[2],
        A[1] * v[0] + A[4] * v[1] + A[7] * v[2],
        A[2] * v[0] + A[5] * v[1] + A[8] * v[2],
    )


@internal
def compose3(R1, p1, R2, p2):  # type: ignore[no-untyped-def]
    """(R1, p1) * (R2, p2)."""
    t = mv3(R1, p2)
    return mul3(R1, R2), (p1[0] + t[0], p1[1] + t[1], p1[2] + t[2])


@internal
def log3_t(R):  # type: ignore[no-untyped-def]
    """``log3`` of a 9-tuple: :func:`sotseq.robot.kinematics.log3`, same operations."""
    n0 = math.sqrt(R[0] ** 2 + R[3] ** 2 + R[6] ** 2)
    n1 = math.sqrt(R[1] ** 2 + R[4] ** 2 + R[7] ** 2)
    a0 = R[0] / n0
    a1 = R[3] / n0
    a2 = R[6] / n0
    b0 = R[1] / n1
    b1 = R[4] / n1
    b2 = R[7] / n1
    # re-orthonormalized columns: x = b × z, b, z = a × b (np.cross order)
    z0 = a1 * b2 - a2 * b1
    z1 = a2 * b0 - a0 * b2
    z2 = a0 * b1 - a1 * b0
    x0 = b1 * z2 - b2 * z1
    x1 = b2 * z0 - b0 * z2
    x2 = b0 * z1 - b1 * z0
    tr = x0 + b1 + z2
    cos_value = (tr - 1.0) / 2.0
    if cos_value < -1.0 + TAYLOR_PREC2:  # theta close to pi (rare: allocating is fine)
        v0 = 2.0 * x0 - tr + 1.0
        v1 = 2.0 * b1 - tr + 1.0
        v2 = 2.0 * z2 - tr + 1.0
        if v0 >= v1:
            best = 0 if v0 >= v2 else 2
        else:
            best = 1 if v1 >= v2 else 2
        val = v0 if best == 0 else (v1 if best == 1 else v2)
        Rn = np.empty((3, 3))
        Rn[0, 0], Rn[1, 0], Rn[2, 0] = x0, x1, x2
        Rn[0, 1], Rn[1, 1], Rn[2, 1] = b0, b1, b2
        Rn[0, 2], Rn[1, 2], Rn[2, 2] = z0, z1, z2
        theta, ax = theta_axis(best, val, Rn)
        return (theta * ax[0], theta * ax[1], theta * ax[2])
    if tr <= 3.0 - TAYLOR_PREC2:
        if tr >= -1.0 + TAYLOR_PREC2:
            theta = math.acos(cos_value)
        else:
            theta = math.pi - math.sqrt(2.0 * (1.0 - cos_value) + EPS * EPS)
    else:
        theta = math.sqrt(2.0 * (1.0 - cos_value) + EPS * EPS)
    e0 = 0.5 * (b2 - z1)
    e1 = 0.5 * (z0 - x2)
    e2 = 0.5 * (x1 - b0)
    if theta >= TAYLOR_PREC2:
        t = theta / math.sin(theta)
    else:
        n2 = e0 * e0 + e1 * e1 + e2 * e2
        t = 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0
    return (t * e0, t * e1, t * e2)


@internal
def jlog3_t(w):  # type: ignore[no-untyped-def]
    """``Jlog3`` at ``exp3(w)`` as a 9-tuple: :func:`sotseq.robot.kinematics.jlog3`."""
    theta = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < TAYLOR_PREC3:
        alpha = 1.0 / 12.0 + theta * theta / 720.0
        diag = 0.5 * (2.0 - theta * theta / 6.0)
    else:
        half_theta_cot = 0.5 * theta / math.tan(0.5 * theta)
        alpha = (1.0 - half_theta_cot) / (theta * theta)
        diag = half_theta_cot
    hx = 0.5 * w[0]
    hy = 0.5 * w[1]
    hz = 0.5 * w[2]
    return (
        alpha * w[0] * w[0] + diag,
        alpha * w[0] * w[1] - hz,
        alpha * w[0] * w[2] + hy,
        alpha * w[1] * w[0] + hz,
        alpha * w[1] * w[1] + diag,
        alpha * w[1] * w[2] - hx,
        alpha * w[2] * w[0] - hy,
        alpha * w[2] * w[1] + hx,
        alpha * w[2] * w[2] + diag,
    )


@internal
def exp3_axis(a, angle):  # type: ignore[no-untyped-def]
    """``exp3(a · angle)`` for a unit axis ``a`` (Rodrigues), as a 9-tuple."""
    c = math.cos(angle)
    s = math.sin(angle)
    t = 1.0 - c
    return (
        c + t * a[0] * a[0],
        t * a[0] * a[1] - s * a[2],
        t * a[0] * a[2] + s * a[1],
        t * a[0] * a[1] + s * a[2],
        c + t * a[1] * a[1],
        t * a[1] * a[2] - s * a[0],
        t * a[0] * a[2] - s * a[1],
        t * a[1] * a[2] + s * a[0],
        c + t * a[2] * a[2],
    )


# -- scene ------------------------------------------------------------------------------


@internal
def hinge_angle(objs, place, o):  # type: ignore[no-untyped-def]
    """Hinge angle θ, radius ρ, height z and r⊥ of the hand holding root object ``o``.

    Mirrors ``SceneState.hinge_geometry`` (without ∂θ/∂q). Not held: (stored θ, 0, 0, 0).
    """
    ob = objs[o]
    if not ob.held:
        return ob.angle, 0.0, 0.0, (0.0, 0.0, 0.0)
    P = place[ob.g_u]
    a = ob.axis
    c = ob.point
    r0 = P[9] - c[0]
    r1 = P[10] - c[1]
    r2 = P[11] - c[2]
    z = a[0] * r0 + a[1] * r1 + a[2] * r2
    x0 = r0 - z * a[0]
    x1 = r1 - z * a[1]
    x2 = r2 - z * a[2]
    rho = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    u0 = ob.g_u0
    c0 = u0[1] * x2 - u0[2] * x1
    c1 = u0[2] * x0 - u0[0] * x2
    c2 = u0[0] * x1 - u0[1] * x0
    angle = ob.g_angle + math.atan2(
        c0 * a[0] + c1 * a[1] + c2 * a[2], u0[0] * x0 + u0[1] * x1 + u0[2] * x2
    )
    return angle, rho, z, (x0, x1, x2)


@internal
def hinge_dtheta(objs, jac, o, perp, rho, dtheta):  # type: ignore[no-untyped-def]
    """∂θ/∂q = ((a × r⊥) / ‖r⊥‖²)ᵀ Jv of the holding hand, into ``dtheta``."""
    ob = objs[o]
    a = ob.axis
    den = max(rho * rho, 1e-12)
    w0 = (a[1] * perp[2] - a[2] * perp[1]) / den
    w1 = (a[2] * perp[0] - a[0] * perp[2]) / den
    w2 = (a[0] * perp[1] - a[1] * perp[0]) / den
    J = jac[ob.g_u]
    for col in range(dtheta.shape[0]):
        dtheta[col] = w0 * J[0, col] + w1 * J[1, col] + w2 * J[2, col]


@internal
def root_pose(objs, place, o):  # type: ignore[no-untyped-def]
    """World placement ``(R, p)`` of root object ``o`` (``SceneState.root_pose``)."""
    ob = objs[o]
    if not ob.held:
        return mat3(ob.pose_rot), vec3(ob.pose_pos)
    if not ob.hinged:
        Rh, ph = robot_placement(place, ob.g_u)
        return compose3(Rh, ph, mat3(ob.g_rot), vec3(ob.g_pos))
    angle, _, _, _ = hinge_angle(objs, place, o)
    Ra = exp3_axis(ob.axis, angle)
    c = ob.point
    t = mv3(Ra, (ob.pos0[0] - c[0], ob.pos0[1] - c[1], ob.pos0[2] - c[2]))
    return mul3(Ra, mat3(ob.rot0)), (c[0] + t[0], c[1] + t[1], c[2] + t[2])


@internal
def object_pose(objs, place, o):  # type: ignore[no-untyped-def]
    """World placement of any object ``o``: its root's pose times its place in the root."""
    Rr, pr = root_pose(objs, place, objs[o].root)
    return compose3(Rr, pr, mat3(objs[o].in_root_rot), vec3(objs[o].in_root_pos))


@internal
def slot_pose(frames, objs, place, slot):  # type: ignore[no-untyped-def]
    """World placement of frame slot ``slot`` (robot, object or fixed frame)."""
    fr = frames[slot]
    if fr.kind == FRAME_ROBOT:
        return robot_placement(place, fr.u)
    if fr.kind == FRAME_OBJECT:
        Ro, po = object_pose(objs, place, fr.obj)
        return compose3(Ro, po, mat3(fr.rot), vec3(fr.pos))
    return mat3(fr.rot), vec3(fr.pos)


@internal
def slot_jacobian(frames, objs, place, jac, slot, point, J, dtheta):  # type: ignore[no-untyped-def]
    """6 × nv Jacobian of frame slot ``slot`` whose world origin is ``point``, into ``J``.

    Robot frames: Pinocchio's frame Jacobian. Object frames: through the holding hand
    (``SceneState.point_jacobian``), zero while the root is not held. Fixed frames: zero.
    ``dtheta`` (nv,) is workspace.
    """
    fr = frames[slot]
    nv = J.shape[1]
    if fr.kind == FRAME_ROBOT:
        Jr = jac[fr.u]
        for r in range(6):
            for col in range(nv):
                J[r, col] = Jr[r, col]
        return
    held = False
    root = 0
    if fr.kind == FRAME_OBJECT:
        root = objs[fr.obj].root
        held = objs[root].held
    if not held:
        for r in range(6):
            for col in range(nv):
                J[r, col] = 0.0
        return
    ob = objs[root]
    if not ob.hinged:
        Jh = jac[ob.g_u]
        P = place[ob.g_u]
        d0 = point[0] - P[9]
        d1 = point[1] - P[10]
        d2 = point[2] - P[11]
        for col in range(nv):
            w0 = Jh[3, col]
            w1 = Jh[4, col]
            w2 = Jh[5, col]
            J[0, col] = Jh[0, col] - (d1 * w2 - d2 * w1)
            J[1, col] = Jh[1, col] - (d2 * w0 - d0 * w2)
            J[2, col] = Jh[2, col] - (d0 * w1 - d1 * w0)
            J[3, col] = w0
            J[4, col] = w1
            J[5, col] = w2
        return
    _, rho, _, perp = hinge_angle(objs, place, root)
    hinge_dtheta(objs, jac, root, perp, rho, dtheta)
    a = ob.axis
    r0 = point[0] - ob.point[0]
    r1 = point[1] - ob.point[1]
    r2 = point[2] - ob.point[2]
    v0 = a[1] * r2 - a[2] * r1
    v1 = a[2] * r0 - a[0] * r2
    v2 = a[0] * r1 - a[1] * r0
    for col in range(nv):
        J[0, col] = v0 * dtheta[col]
        J[1, col] = v1 * dtheta[col]
        J[2, col] = v2 * dtheta[col]
        J[3, col] = a[0] * dtheta[col]
        J[4, col] = a[1] * dtheta[col]
        J[5, col] = a[2] * dtheta[col]


# -- events -----------------------------------------------------------------------------


@internal
def attach_object(objs, place, o, u):  # type: ignore[no-untyped-def]
    """Cached robot frame ``u`` grasps root object ``o`` (``SceneState.attach``)."""
    ob = objs[o]
    Rh, ph = robot_placement(place, u)
    angle = ob.angle
    rho0 = 0.0
    z0 = 0.0
    u0 = (0.0, 0.0, 0.0)
    rel = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    if ob.hinged:
        ax = ob.axis
        r0 = ph[0] - ob.point[0]
        r1 = ph[1] - ob.point[1]
        r2 = ph[2] - ob.point[2]
        z = ax[0] * r0 + ax[1] * r1 + ax[2] * r2
        x0 = r0 - z * ax[0]
        x1 = r1 - z * ax[1]
        x2 = r2 - z * ax[2]
        rho0 = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        den = max(rho0, 1e-12)
        u0 = (x0 / den, x1 / den, x2 / den)
        z0 = z
        rel = mul3_tn(mul3(exp3_axis(ax, angle), mat3(ob.rot0)), Rh)
    # offset = oMh⁻¹ · pose
    d = (ob.pose_pos[0] - ph[0], ob.pose_pos[1] - ph[1], ob.pose_pos[2] - ph[2])
    store_placement(mul3_tn(Rh, mat3(ob.pose_rot)), mtv3(Rh, d), ob.g_rot, ob.g_pos)
    store_placement(rel, u0, ob.g_rel, ob.g_u0)
    ob.g_rho0 = rho0
    ob.g_z0 = z0
    ob.g_u = u
    ob.g_angle = angle
    ob.held = True


@internal
def release_object(objs, place, o):  # type: ignore[no-untyped-def]
    """Let go of root object ``o``: it stays where it is (``SceneState.release``)."""
    ob = objs[o]
    if not ob.held:
        return
    if ob.hinged:
        angle, _, _, _ = hinge_angle(objs, place, o)
        ob.angle = angle
    R, p = root_pose(objs, place, o)
    store_placement(R, p, ob.pose_rot, ob.pose_pos)
    ob.held = False


@internal
def fire(events, objs, place, task, event):  # type: ignore[no-untyped-def]
    """Apply the attach/release actions of ``task``'s ``event``; whether there were any."""
    any_event = False
    for i in range(events.shape[0]):
        ev = events[i]
        if ev.task == task and ev.event == event:
            any_event = True
            if ev.attach:
                attach_object(objs, place, ev.obj, ev.u)
            else:
                release_object(objs, place, ev.obj)
    return any_event


@internal
def cross3(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@internal
def transpose3(A):  # type: ignore[no-untyped-def]
    return (A[0], A[3], A[6], A[1], A[4], A[7], A[2], A[5], A[8])


# -- derivatives of the SO(3) log (the tangent of frame and hinge errors) ------------


@internal
def dww(d_alpha, alpha, wa, wb, dwa, dwb):  # type: ignore[no-untyped-def]
    """Entry (a, b) of δ(α w wᵀ) = δα w wᵀ + α (δw wᵀ + w δwᵀ)."""
    return d_alpha * wa * wb + alpha * (dwa * wb + wa * dwb)


@internal
def djlog3(w0, w1, w2, dw0, dw1, dw2):  # type: ignore[no-untyped-def]
    """δJlog₃ (row-major) along δw.

    Jlog₃(w) = α w wᵀ + d I + ½ [w]×, d = (θ/2) cot(θ/2), α = (1 − d)/θ²
    (:func:`sotseq.tasks.compiled.jlog3_t`, the same series below ``TAYLOR_PREC3``).
    """
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    th = math.sqrt(th2)
    s = w0 * dw0 + w1 * dw1 + w2 * dw2  # θ δθ
    if th < TAYLOR_PREC3:
        alpha = 1.0 / 12.0 + th2 / 720.0
        d_alpha = s / 360.0
        d_diag = -s / 6.0
    else:
        half = 0.5 * th
        diag = half / math.tan(half)
        alpha = (1.0 - diag) / th2
        ddiag = 0.5 / math.tan(half) - 0.25 * th / (math.sin(half) ** 2)  # d'(θ)
        dth = s / th
        d_diag = ddiag * dth
        d_alpha = (-ddiag / th2 - 2.0 * (1.0 - diag) / (th2 * th)) * dth
    # δJlog₃ = δα w wᵀ + α (δw wᵀ + w δwᵀ) + δd I + ½ [δw]×
    return (
        dww(d_alpha, alpha, w0, w0, dw0, dw0) + d_diag,
        dww(d_alpha, alpha, w0, w1, dw0, dw1) - 0.5 * dw2,
        dww(d_alpha, alpha, w0, w2, dw0, dw2) + 0.5 * dw1,
        dww(d_alpha, alpha, w1, w0, dw1, dw0) + 0.5 * dw2,
        dww(d_alpha, alpha, w1, w1, dw1, dw1) + d_diag,
        dww(d_alpha, alpha, w1, w2, dw1, dw2) - 0.5 * dw0,
        dww(d_alpha, alpha, w2, w0, dw2, dw0) - 0.5 * dw1,
        dww(d_alpha, alpha, w2, w1, dw2, dw1) + 0.5 * dw0,
        dww(d_alpha, alpha, w2, w2, dw2, dw2) + d_diag,
    )


@internal
def rot_rows(w0, w1, w2, Y, LX, r):  # type: ignore[no-untyped-def]
    """Rows r..r+2 of LX = Jlog₃(w) Y (every column); returns Jlog₃(w)."""
    Jl = jlog3_t((w0, w1, w2))
    for c in range(Y.shape[1]):
        v = mv3(Jl, (Y[0, c], Y[1, c], Y[2, c]))
        LX[r, c] = v[0]
        LX[r + 1, c] = v[1]
        LX[r + 2, c] = v[2]
    return Jl


@internal
def rot_dJ(geo, Y, j, yr, R, DW, dJ, r):  # type: ignore[no-untyped-def]
    """∂/∂y_j of the rows Jlog₃(w) Y_c of a log₃ error, into rows r..r+2 of ``dJ``.

    Y_c = Rᵀ ω_c is the error's body angular velocity per column (ω_c relative, in the
    world); w moves by Jlog₃ Y_j, and Y_c by −y_r × Y_c + Rᵀ δω_c, with y_r = Rᵀ ω_R,j
    the rotation of R itself and ``DW`` (3 × nv) the δω_c. ``geo`` = [w (3), Jlog₃ (9)].
    """
    nv = dJ.shape[1]
    w0, w1, w2 = geo[0], geo[1], geo[2]
    Jl = geo[3:12]
    dw0, dw1, dw2 = mv3(Jl, (Y[0, j], Y[1, j], Y[2, j]))
    dJl = djlog3(w0, w1, w2, dw0, dw1, dw2)
    for c in range(nv):
        y = (Y[0, c], Y[1, c], Y[2, c])
        x0, x1, x2 = cross3(yr[0], yr[1], yr[2], y[0], y[1], y[2])
        rz = mtv3(R, (DW[0, c], DW[1, c], DW[2, c]))
        a = mv3(dJl, y)
        b = mv3(Jl, (rz[0] - x0, rz[1] - x1, rz[2] - x2))
        dJ[r, c] = a[0] + b[0]
        dJ[r + 1, c] = a[1] + b[1]
        dJ[r + 2, c] = a[2] + b[2]
