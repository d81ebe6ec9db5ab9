"""Compiled task errors: the frame and hinge kernels and the dispatch on a task's kind.

Each kernel is the ``@njit`` twin of a reference task's ``compute`` (same formulas, same
order) on the tables of :mod:`sotseq.tasks.layout`; conventions in
:mod:`sotseq.tasks.kernels`. The gaze kernel lives with the gaze task
(:func:`sotseq.tasks.gaze.gaze_error`).
"""

from __future__ import annotations

from sotseq._jit import internal
from sotseq.tasks.gaze import gaze_error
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
    mul3_tn,
    mv3,
    robot_placement,
    slot_jacobian,
    slot_pose,
    transpose3,
)
from sotseq.tasks.layout import TASK_FRAME, TASK_GAZE, TASK_HINGE

__all__ = ["task_error"]


@internal
def _frame_task(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw):  # type: ignore[no-untyped-def]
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
def _hinge_task(tasks, objs, place, jac, k, want_jac, E, JJ, Jw):  # type: ignore[no-untyped-def]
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
def task_error(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw):  # type: ignore[no-untyped-def]
    """Error of frame, gaze or hinge task ``k`` into ``E[k, :dim]`` (and ``JJ[k, :dim]``).

    Joint tasks are the caller's (a row selection). ``Jw`` (3, 6, nv) is workspace.

    Returns:
        ``STATUS_OK`` or an error status.
    """
    kind = tasks[k].type
    if kind == TASK_FRAME:
        return _frame_task(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw)
    if kind == TASK_GAZE:
        return gaze_error(tasks, frames, objs, place, jac, k, want_jac, E, JJ, Jw)
    if kind == TASK_HINGE:
        return _hinge_task(tasks, objs, place, jac, k, want_jac, E, JJ, Jw)
    return STATUS_OK
