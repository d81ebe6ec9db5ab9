"""Forward sensitivities of the compiled simulation: the tangent of Algorithm 1.

The run is the discrete map q_{n+1} = q_n + h_n q̇_n, q̇_n = v(q_n; active set, gains) of
eq. (4). Its exact derivative with respect to the schedule variables x is propagated
along the stored trajectory of a primal run (:func:`sotseq.simulation.compiled.simulate_fast`):

    Q_{n+1} = Q_n + (T_{n+1} − T_n) q̇_nᵀ + h_n (A_n Q_n + B_n),

with Q_n = ∂q_n/∂x (nv × n_x), T_n = ∂t_n/∂x the slope of point n (an event instant moves
with its time, a grid point does not), A_n = ∂v/∂q and B_n = ∂v/∂(λI, λF, β). The caller
(:mod:`sotseq.optimization.gradients`) adds, at points where events with different slopes meet, the
switching terms of the sub-steps that open there.

Held objects extend the state to y = (q, z). A grasp records, at q(tR), what the held
object's pose will depend on (the grasp offset of a rigid object; the angle, radius, height
and relative orientation of a hinged one's grasp); z is those six numbers per grasped root
object, constant after the grasp, and Z = ∂z/∂x is seeded there from ∂q(tR)/∂x. A grasp at
a regulation found inside a step moves with the regulation instant, which the implicit
function theorem gives: ‖e_k(q(tR))‖ = ε on the step's line, so
∂q(tR)/∂x = Q_n + s ∂q̇_n/∂x + α q̇_n with α = −∇‖e_k‖ · (Q_n + s ∂q̇_n/∂x) / (∇‖e_k‖ · q̇_n).
A rigid grasp is a virtual free joint after the hand's chain, so the kinematic Hessian of
its frames is the same formula; a hinged one turns its frames by θ(q, z) = θ_g + φ(p_hand)
− φ_R, whose second derivatives come from those of the hand.

``A_n`` is built column by column (one direction of y each) from exact directional
derivatives: of the task errors (their extended Jacobians), of the task Jacobians (the
kinematic Hessian of a ``LOCAL_WORLD_ALIGNED`` frame Jacobian, from its own columns, for
the frame and for the reference of a relative task), of the adaptive gains (eq. 5), and of
the hierarchical solve (eq. 4) through the derivative of the pseudo-inverse at constant
rank (Golub and Pereyra):

    d(A⁺) = −A⁺ dA A⁺ + A⁺ A⁺ᵀ dAᵀ (I − A A⁺) + (I − A⁺ A) dAᵀ A⁺ᵀ A⁺,

with A = J_i P_{i−1}, P_{i−1} = I − Σ_{l<i} A_l⁺ A_l, so that only m_i × nv products are
needed per level and direction.

A released object keeps its z rows: at the release they become the motion of its frozen
pose (a twist; for a hinged object, its angle), so that frames on it stay differentiable.
Every task type is covered, on any frame: robot, fixed, object (held, hinged, released).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sotseq._jit import internal
from sotseq.control.linalg import JACOBI_MAX_ROWS, jacobi_rows
from sotseq.robot.kinematics import _PREC3
from sotseq.simulation.compiled import _blend_solve, _compute_all, _joint_error, _norm
from sotseq.tasks.compiled import task_error
from sotseq.tasks.gaze import gaze_tangent_dJ as _gaze_dJ
from sotseq.tasks.gaze import gaze_tangent_setup as _gaze_setup
from sotseq.tasks.kernels import (
    STATUS_OK,
    _cross,
    _hinge_dtheta,
    _mat,
    _mtv,
    _mul,
    _mul_nt,
    _mv,
    _robot,
    _transpose,
    exp3_axis,
    fire,
    hinge_angle,
    jlog3_t,
    root_pose,
    slot_pose,
    update_frame_cache,
)
from sotseq.tasks.layout import (
    FRAME_OBJECT,
    FRAME_ROBOT,
    TASK_FRAME,
    TASK_GAZE,
    TASK_HINGE,
    TASK_JOINTS,
)

__all__ = [
    "REQUEST_ANGLE",
    "REQUEST_DQ",
    "REQUEST_DV",
    "REQUEST_ERROR",
    "REQUEST_GAP",
    "REQUEST_OBJECT",
    "REQUEST_VECTOR",
    "attach_at",
    "frame_hessian_column",
    "tangent_kernel",
    "velocity_at",
]

#: ``g_u`` of a root object released during the tangent pass (its frozen pose moves with
#: the release: z rows of its own).
RELEASED = -2

#: Request kinds: ``coef · Q_n[j]``, ``coef · (∂q̇_n/∂x)[j]``, ``coef · ∂‖e_k(q_n)‖/∂x``,
#: ``coef · vecᵀ Q_n``, ``coef · nᵀ ∂p/∂x`` of a point p fixed to an object (``req_geo``
#: row: object, n, p), ``coef · ∂θ/∂x`` and ``coef · ∂(grasp gap)/∂x`` of a hinged object.
REQUEST_DQ = 0
REQUEST_DV = 1
REQUEST_ERROR = 2
REQUEST_VECTOR = 3
REQUEST_OBJECT = 4
REQUEST_ANGLE = 5
REQUEST_GAP = 6


@njit(cache=True)
def frame_hessian_column(Jf, j, dJf):  # type: ignore[no-untyped-def]
    """∂J/∂q_j of a ``LOCAL_WORLD_ALIGNED`` frame Jacobian ``Jf`` (6 × nv), into ``dJf``.

    For 1-DOF joints numbered parent before child (Pinocchio's order), with ω_c the
    angular part of column c (zero for a prismatic joint):
    column c ≥ j: ω_j × J_c (both halves); column c < j: (ω_c × Jv_j, 0).

    Only ``dJf``'s columns are filled: ``Jf`` may be an extended Jacobian whose columns
    beyond them are virtual joints after the whole chain (the grasp of a held object),
    for which every column is a c < j one.
    """
    nv = dJf.shape[1]
    w0, w1, w2 = Jf[3, j], Jf[4, j], Jf[5, j]
    l0, l1, l2 = Jf[0, j], Jf[1, j], Jf[2, j]
    for c in range(nv):
        if c >= j:
            x0, x1, x2 = _cross(w0, w1, w2, Jf[0, c], Jf[1, c], Jf[2, c])
            y0, y1, y2 = _cross(w0, w1, w2, Jf[3, c], Jf[4, c], Jf[5, c])
        else:
            x0, x1, x2 = _cross(Jf[3, c], Jf[4, c], Jf[5, c], l0, l1, l2)
            y0 = y1 = y2 = 0.0
        dJf[0, c] = x0
        dJf[1, c] = x1
        dJf[2, c] = x2
        dJf[3, c] = y0
        dJf[4, c] = y1
        dJf[5, c] = y2


@internal
def _dww(d_alpha, alpha, wa, wb, dwa, dwb):  # type: ignore[no-untyped-def]
    """Entry (a, b) of δ(α w wᵀ) = δα w wᵀ + α (δw wᵀ + w δwᵀ)."""
    return d_alpha * wa * wb + alpha * (dwa * wb + wa * dwb)


@internal
def _djlog3(w0, w1, w2, dw0, dw1, dw2):  # type: ignore[no-untyped-def]
    """δJlog₃ (row-major) along δw.

    Jlog₃(w) = α w wᵀ + d I + ½ [w]×, d = (θ/2) cot(θ/2), α = (1 − d)/θ²
    (:func:`sotseq.tasks.compiled.jlog3_t`, the same series below ``_PREC3``).
    """
    th2 = w0 * w0 + w1 * w1 + w2 * w2
    th = math.sqrt(th2)
    s = w0 * dw0 + w1 * dw1 + w2 * dw2  # θ δθ
    if th < _PREC3:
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
        _dww(d_alpha, alpha, w0, w0, dw0, dw0) + d_diag,
        _dww(d_alpha, alpha, w0, w1, dw0, dw1) - 0.5 * dw2,
        _dww(d_alpha, alpha, w0, w2, dw0, dw2) + 0.5 * dw1,
        _dww(d_alpha, alpha, w1, w0, dw1, dw0) + 0.5 * dw2,
        _dww(d_alpha, alpha, w1, w1, dw1, dw1) + d_diag,
        _dww(d_alpha, alpha, w1, w2, dw1, dw2) - 0.5 * dw0,
        _dww(d_alpha, alpha, w2, w0, dw2, dw0) - 0.5 * dw1,
        _dww(d_alpha, alpha, w2, w1, dw2, dw1) + 0.5 * dw0,
        _dww(d_alpha, alpha, w2, w2, dw2, dw2) + d_diag,
    )


@internal
def _rot_rows(w0, w1, w2, Y, LX, r):  # type: ignore[no-untyped-def]
    """Rows r..r+2 of LX = Jlog₃(w) Y (every column); returns Jlog₃(w)."""
    Jl = jlog3_t((w0, w1, w2))
    for c in range(Y.shape[1]):
        v = _mv(Jl, (Y[0, c], Y[1, c], Y[2, c]))
        LX[r, c] = v[0]
        LX[r + 1, c] = v[1]
        LX[r + 2, c] = v[2]
    return Jl


@internal
def _rot_dJ(geo, Y, j, yr, R, DW, dJ, r):  # type: ignore[no-untyped-def]
    """∂/∂y_j of the rows Jlog₃(w) Y_c of a log₃ error, into rows r..r+2 of ``dJ``.

    Y_c = Rᵀ ω_c is the error's body angular velocity per column (ω_c relative, in the
    world); w moves by Jlog₃ Y_j, and Y_c by −y_r × Y_c + Rᵀ δω_c, with y_r = Rᵀ ω_R,j
    the rotation of R itself and ``DW`` (3 × nv) the δω_c. ``geo`` = [w (3), Jlog₃ (9)].
    """
    nv = dJ.shape[1]
    w0, w1, w2 = geo[0], geo[1], geo[2]
    Jl = geo[3:12]
    dw0, dw1, dw2 = _mv(Jl, (Y[0, j], Y[1, j], Y[2, j]))
    dJl = _djlog3(w0, w1, w2, dw0, dw1, dw2)
    for c in range(nv):
        y = (Y[0, c], Y[1, c], Y[2, c])
        x0, x1, x2 = _cross(yr[0], yr[1], yr[2], y[0], y[1], y[2])
        rz = _mtv(R, (DW[0, c], DW[1, c], DW[2, c]))
        a = _mv(dJl, y)
        b = _mv(Jl, (rz[0] - x0, rz[1] - x1, rz[2] - x2))
        dJ[r, c] = a[0] + b[0]
        dJ[r + 1, c] = a[1] + b[1]
        dJ[r + 2, c] = a[2] + b[2]


# -- moving frames: held objects ----------------------------------------------------------
#
# The extended state is y = (q, z): z holds, per grasped root object, the six numbers its
# grasp record depends on (constant after the grasp; their sensitivity Z = ∂z/∂x is seeded
# at the grasp from ∂q(tR)/∂x). A rigidly held object: z is the hand's body twist that
# perturbs the grasp offset (a virtual free joint after the hand's chain: δT_obj =
# T_hand [ζ] O); its frames' extended Jacobian columns are (R_h e_k, 0) and
# (R_h e_k × (p − p_h), R_h e_k). A hinged one: z = (φ at the grasp, ρ₀, z₀, the body
# rotation of the relative orientation of the hand), θ = θ_g + φ(p_hand) − φ_R, and a door
# frame at p moves by s = (a × (p − c), a) per radian.


@internal
def _held_setup(objs, place, jac, o, OG, OT):  # type: ignore[no-untyped-def]
    """Geometry of hinged root ``o`` held at ``place``: OG = [g (3), x̂ (3), ρ], OT = ∂θ/∂q.

    g = a × r⊥ / ρ² (∂θ/∂p_hand), x̂ = r⊥ / ρ.
    """
    ob = objs[o]
    if not (ob.held and ob.hinged):
        return
    _, rho, _, perp = hinge_angle(objs, place, o)
    _hinge_dtheta(objs, jac, o, perp, rho, OT[o])
    a = ob.axis
    den2 = max(rho * rho, 1e-12)
    den = max(rho, 1e-12)
    g0, g1, g2 = _cross(a[0], a[1], a[2], perp[0], perp[1], perp[2])
    OG[o, 0] = g0 / den2
    OG[o, 1] = g1 / den2
    OG[o, 2] = g2 / den2
    OG[o, 3] = perp[0] / den
    OG[o, 4] = perp[1] / den
    OG[o, 5] = perp[2] / den
    OG[o, 6] = den


@internal
def _point_jacobian(objs, place, jac, zoff, o, p, OT, J):  # type: ignore[no-untyped-def]
    """Extended Jacobian (6 × (nv + nz)) of world point ``p`` fixed to object ``o``."""
    nv = jac.shape[2]
    for r in range(6):
        for c in range(J.shape[1]):
            J[r, c] = 0.0
    root = objs[o].root
    ob = objs[root]
    z = zoff[root]
    if not ob.held:
        if ob.g_u != RELEASED:
            return
        if ob.hinged:  # frozen at θ + δθ: s = (a × (p − c), a) per radian
            a = ob.axis
            c = ob.point
            s0, s1, s2 = _cross(a[0], a[1], a[2], p[0] - c[0], p[1] - c[1], p[2] - c[2])
            J[0, z], J[1, z], J[2, z] = s0, s1, s2
            J[3, z], J[4, z], J[5, z] = a[0], a[1], a[2]
            return
        pr = ob.pose_pos  # frozen pose moved by the twist (v at its origin, ω)
        d0, d1, d2 = p[0] - pr[0], p[1] - pr[1], p[2] - pr[2]
        for k in range(3):
            J[k, z + k] = 1.0
            J[3 + k, z + 3 + k] = 1.0
        J[0, z + 4], J[0, z + 5] = d2, -d1
        J[1, z + 3], J[1, z + 5] = -d2, d0
        J[2, z + 3], J[2, z + 4] = d1, -d0
        return
    if not ob.hinged:
        Jh = jac[ob.g_u]
        P = place[ob.g_u]
        d0, d1, d2 = p[0] - P[9], p[1] - P[10], p[2] - P[11]
        for c in range(nv):
            x0, x1, x2 = _cross(Jh[3, c], Jh[4, c], Jh[5, c], d0, d1, d2)
            J[0, c] = Jh[0, c] + x0
            J[1, c] = Jh[1, c] + x1
            J[2, c] = Jh[2, c] + x2
            J[3, c] = Jh[3, c]
            J[4, c] = Jh[4, c]
            J[5, c] = Jh[5, c]
        for k in range(3):
            e0, e1, e2 = P[k], P[3 + k], P[6 + k]  # R_h e_k
            J[0, z + k] = e0
            J[1, z + k] = e1
            J[2, z + k] = e2
            x0, x1, x2 = _cross(e0, e1, e2, d0, d1, d2)
            J[0, z + 3 + k] = x0
            J[1, z + 3 + k] = x1
            J[2, z + 3 + k] = x2
            J[3, z + 3 + k] = e0
            J[4, z + 3 + k] = e1
            J[5, z + 3 + k] = e2
        return
    a = ob.axis
    s0, s1, s2 = _cross(
        a[0], a[1], a[2], p[0] - ob.point[0], p[1] - ob.point[1], p[2] - ob.point[2]
    )
    th = OT[root]
    for c in range(nv):
        J[0, c] = s0 * th[c]
        J[1, c] = s1 * th[c]
        J[2, c] = s2 * th[c]
        J[3, c] = a[0] * th[c]
        J[4, c] = a[1] * th[c]
        J[5, c] = a[2] * th[c]
    J[0, z] = -s0
    J[1, z] = -s1
    J[2, z] = -s2
    J[3, z] = -a[0]
    J[4, z] = -a[1]
    J[5, z] = -a[2]


@internal
def _slot_setup(frames, objs, place, jac, zoff, slot, OT, SP, SJ):  # type: ignore[no-untyped-def]
    """Pose ``SP[slot]`` (R row-major, p) and extended Jacobian ``SJ[slot]`` of a slot."""
    R, p = slot_pose(frames, objs, place, slot)
    for a in range(9):
        SP[slot, a] = R[a]
    for a in range(3):
        SP[slot, 9 + a] = p[a]
    fr = frames[slot]
    J = SJ[slot]
    if fr.kind == FRAME_OBJECT:
        _point_jacobian(objs, place, jac, zoff, fr.obj, p, OT, J)
        return
    for r in range(6):
        for c in range(J.shape[1]):
            J[r, c] = 0.0
    if fr.kind == FRAME_ROBOT:
        Jr = jac[fr.u]
        for r in range(6):
            for c in range(Jr.shape[1]):
                J[r, c] = Jr[r, c]


@internal
def _held_dir(objs, jac, o, j, OG, HdJ, Hth):  # type: ignore[no-untyped-def]
    """Per direction y_j: the holding hand's ∂J/∂y_j (HdJ[o]) and, hinged, ∂²θ/∂q∂y_j."""
    ob = objs[o]
    nv = jac.shape[2]
    if j >= nv:
        for r in range(6):
            for c in range(nv):
                HdJ[o, r, c] = 0.0
        for c in range(nv):
            Hth[o, c] = 0.0
        return
    Jh = jac[ob.g_u]
    frame_hessian_column(Jh, j, HdJ[o])
    if not ob.hinged:
        return
    a = ob.axis
    g0, g1, g2 = OG[o, 0], OG[o, 1], OG[o, 2]
    x0, x1, x2 = OG[o, 3], OG[o, 4], OG[o, 5]
    rho = OG[o, 6]
    r0, r1, r2 = Jh[0, j], Jh[1, j], Jh[2, j]
    ar = a[0] * r0 + a[1] * r1 + a[2] * r2
    p0, p1, p2 = r0 - ar * a[0], r1 - ar * a[1], r2 - ar * a[2]  # δr⊥
    xd = x0 * p0 + x1 * p1 + x2 * p2
    c0, c1, c2 = _cross(a[0], a[1], a[2], p0, p1, p2)
    # δg = a × δr⊥ / ρ² − 2 g (x̂ · δr⊥) / ρ
    d0 = c0 / (rho * rho) - 2.0 * g0 * xd / rho
    d1 = c1 / (rho * rho) - 2.0 * g1 * xd / rho
    d2 = c2 / (rho * rho) - 2.0 * g2 * xd / rho
    dJ = HdJ[o]
    for c in range(nv):
        Hth[o, c] = (
            d0 * Jh[0, c]
            + d1 * Jh[1, c]
            + d2 * Jh[2, c]
            + g0 * dJ[0, c]
            + g1 * dJ[1, c]
            + g2 * dJ[2, c]
        )


@internal
def _slot_dJ(frames, objs, zoff, slot, j, SP, SJ, OT, HdJ, Hth, out):  # type: ignore[no-untyped-def]
    """∂J_slot/∂y_j (its q columns) into ``out`` (6 × nv)."""
    nv = out.shape[1]
    fr = frames[slot]
    hinged = False
    root = 0
    if fr.kind == FRAME_OBJECT:
        root = objs[fr.obj].root
        hinged = objs[root].hinged and objs[root].held
    if not hinged:  # robot frame, rigidly held object (virtual joints last), or still
        frame_hessian_column(SJ[slot], j, out)
        return
    ob = objs[root]
    a = ob.axis
    P = SP[slot]
    s0, s1, s2 = _cross(
        a[0], a[1], a[2], P[9] - ob.point[0], P[10] - ob.point[1], P[11] - ob.point[2]
    )
    t0, t1, t2 = _cross(a[0], a[1], a[2], s0, s1, s2)
    th = OT[root]
    th_j = 0.0
    if j < nv:
        th_j = th[j]
    elif j == zoff[root]:
        th_j = -1.0
    for c in range(nv):
        hc = Hth[root, c] if j < nv else 0.0
        f = th_j * th[c]
        out[0, c] = t0 * f + s0 * hc
        out[1, c] = t1 * f + s1 * hc
        out[2, c] = t2 * f + s2 * hc
        out[3, c] = a[0] * hc
        out[4, c] = a[1] * hc
        out[5, c] = a[2] * hc


@internal
def _frame_setup(tk, e, SP, SJ, LX, Y, geo):  # type: ignore[no-untyped-def]
    """Extended Jacobian rows ``LX`` of a frame task (``_frame_task``, every column).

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
                x0, x1, x2 = _cross(d0, d1, d2, Jb[3, c], Jb[4, c], Jb[5, c])
                v0 += x0 - Jb[0, c]
                v1 += x1 - Jb[1, c]
                v2 += x2 - Jb[2, c]
            LX[0, c], LX[1, c], LX[2, c] = _mtv(Rb, (v0, v1, v2))
        r = 3
    if tk.row0 + tk.dim > 3:
        for c in range(nz):
            w0, w1, w2 = Ja[3, c], Ja[4, c], Ja[5, c]
            if fb >= 0:
                w0 -= Jb[3, c]
                w1 -= Jb[4, c]
                w2 -= Jb[5, c]
            Y[0, c], Y[1, c], Y[2, c] = _mtv(Pa, (w0, w1, w2))
        Jl = _rot_rows(e[r], e[r + 1], e[r + 2], Y, LX, r)
        geo[0], geo[1], geo[2] = e[r], e[r + 1], e[r + 2]
        for a in range(9):
            geo[3 + a] = Jl[a]


@internal
def _frame_dJ(tk, SP, SJ, SdJ, LX, Y, geo, j, DW, dJ):  # type: ignore[no-untyped-def]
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
            yb = _mtv(Pb, (Jb[3, j], Jb[4, j], Jb[5, j]))
            for c in range(nv):
                x0, x1, x2 = _cross(dd0, dd1, dd2, Jb[3, c], Jb[4, c], Jb[5, c])
                z0, z1, z2 = _cross(d0, d1, d2, dJb[3, c], dJb[4, c], dJb[5, c])
                v = _mtv(
                    Pb,
                    (
                        dJa[0, c] - dJb[0, c] + x0 + z0,
                        dJa[1, c] - dJb[1, c] + x1 + z1,
                        dJa[2, c] - dJb[2, c] + x2 + z2,
                    ),
                )
                k0, k1, k2 = _cross(yb[0], yb[1], yb[2], LX[0, c], LX[1, c], LX[2, c])
                dJ[0, c] = v[0] - k0
                dJ[1, c] = v[1] - k1
                dJ[2, c] = v[2] - k2
        r = 3
    if tk.row0 + tk.dim > 3:
        for c in range(nv):
            for a in range(3):
                DW[a, c] = dJa[3 + a, c] - (dJb[3 + a, c] if moving else 0.0)
        yr = _mtv(Pa, (Ja[3, j], Ja[4, j], Ja[5, j]))
        _rot_dJ(geo, Y, j, yr, Pa, DW, dJ, r)


@internal
def _hinge_setup(tk, objs, place, jac, zoff, OG, OT, e, LX, Y, geo):  # type: ignore[no-untyped-def]
    """Extended Jacobian rows of a hinge task (``_hinge_task``): θ, ρ − ρ₀, z − z₀, log₃."""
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
        Y[0, c], Y[1, c], Y[2, c] = _mtv(
            P, (Jh[3, c] - a[0] * th[c], Jh[4, c] - a[1] * th[c], Jh[5, c] - a[2] * th[c])
        )
    LX[0, z] = -1.0
    LX[1, z + 1] = -1.0
    LX[2, z + 2] = -1.0
    Y[0, z], Y[1, z], Y[2, z] = _mtv(P, (a[0], a[1], a[2]))
    # R_err = g_relᵀ R_objᵀ R_h; the body rotation ω_b of g_rel moves w by −Jlog₃ R_errᵀ ω_b
    R_obj = _mul(exp3_axis(a, e[0] + tk.angle), _mat(ob.rot0))
    Rh, _ = _robot(place, ob.g_u)
    R_err = _mul(_mul_nt(_transpose(_mat(ob.g_rel)), R_obj), Rh)
    for k in range(3):
        Y[0, z + 3 + k] = -R_err[3 * k]
        Y[1, z + 3 + k] = -R_err[3 * k + 1]
        Y[2, z + 3 + k] = -R_err[3 * k + 2]
    Jl = _rot_rows(e[3], e[4], e[5], Y, LX, 3)
    geo[0], geo[1], geo[2] = e[3], e[4], e[5]
    for k in range(9):
        geo[3 + k] = Jl[k]


@internal
def _hinge_dJ(tk, objs, place, jac, OG, HdJ, Hth, Y, geo, j, DW, dJ):  # type: ignore[no-untyped-def]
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
        yr = _mtv(P, (Jh[3, j], Jh[4, j], Jh[5, j]))
    else:
        for r in range(3):
            for c in range(nv):
                DW[r, c] = 0.0
    _rot_dJ(geo, Y, j, yr, P, DW, dJ, 3)


@internal
def _grasp_seed(objs, place, jac, o, u, zoff, D, Q):  # type: ignore[no-untyped-def]
    """Z rows of root ``o`` grasped by cached frame ``u`` at q_R, ∂q_R/∂x = ``D``.

    Rigid: ζ = −(R_hᵀ Jv_h D, R_hᵀ Jω_h D). Hinged: (gᵀ Jv_h D, x̂ᵀ Jv_h D, aᵀ Jv_h D,
    R_hᵀ Jω_h D), the changes of φ_R, ρ₀, z₀ and of the hand's rotation in g_rel.
    """
    ob = objs[o]
    z = zoff[o]
    P = place[u]
    Jh = jac[u]
    nv = D.shape[0]
    nx = D.shape[1]
    for x in range(nx):
        v0 = v1 = v2 = w0 = w1 = w2 = 0.0
        for c in range(nv):
            dc = D[c, x]
            if dc != 0.0:
                v0 += Jh[0, c] * dc
                v1 += Jh[1, c] * dc
                v2 += Jh[2, c] * dc
                w0 += Jh[3, c] * dc
                w1 += Jh[4, c] * dc
                w2 += Jh[5, c] * dc
        bw = _mtv(P, (w0, w1, w2))
        if not ob.hinged:
            bv = _mtv(P, (v0, v1, v2))
            for k in range(3):
                Q[z + k, x] = -bv[k]
                Q[z + 3 + k, x] = -bw[k]
            continue
        a = ob.axis
        r0, r1, r2 = P[9] - ob.point[0], P[10] - ob.point[1], P[11] - ob.point[2]
        ar = a[0] * r0 + a[1] * r1 + a[2] * r2
        p0, p1, p2 = r0 - ar * a[0], r1 - ar * a[1], r2 - ar * a[2]
        rho = max(math.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-12)
        g0, g1, g2 = _cross(a[0], a[1], a[2], p0, p1, p2)
        Q[z, x] = (g0 * v0 + g1 * v1 + g2 * v2) / (rho * rho)
        Q[z + 1, x] = (p0 * v0 + p1 * v1 + p2 * v2) / rho
        Q[z + 2, x] = a[0] * v0 + a[1] * v1 + a[2] * v2
        for k in range(3):
            Q[z + 3 + k, x] = bw[k]


@internal
def _release_seed(objs, place, jac, o, zoff, OG, OT, D, Q, Jx, Xi):  # type: ignore[no-untyped-def]
    """Z rows of root ``o`` released at q_R, ∂q_R/∂x = ``D``: its frozen pose's motion.

    Rigid: the twist (v at the root's origin, ω) of the pose at the release; hinged: the
    frozen angle's δθ. Read from the root's extended Jacobian (through the grasp, its
    z rows included) before they are overwritten. ``Jx``, ``Xi`` are workspace.
    """
    ob = objs[o]
    _held_setup(objs, place, jac, o, OG, OT)
    _, p = root_pose(objs, place, o)
    _point_jacobian(objs, place, jac, zoff, o, p, OT, Jx)
    nv = D.shape[0]
    nx = D.shape[1]
    ny = Q.shape[0]
    for r in range(6):
        for x in range(nx):
            acc = 0.0
            for c in range(nv):
                acc += Jx[r, c] * D[c, x]
            for c in range(nv, ny):
                acc += Jx[r, c] * Q[c, x]
            Xi[r, x] = acc
    z = zoff[o]
    a = ob.axis
    for x in range(nx):
        if ob.hinged:  # δθ = aᵀ ω
            Q[z, x] = a[0] * Xi[3, x] + a[1] * Xi[4, x] + a[2] * Xi[5, x]
            for r in range(1, 6):
                Q[z + r, x] = 0.0
        else:
            for r in range(6):
                Q[z + r, x] = Xi[r, x]


@internal
def _event_seeds(objs, place, jac, zoff, OG, OT, grasps, n, mode, DG, Q, Jx, Xi):  # type: ignore[no-untyped-def]
    """Seed the Z rows of every grasp and release of point ``n`` fired in ``mode``.

    The seeds read the objects as they are: the caller fires the events afterwards.
    """
    for gi in range(grasps.shape[0]):
        if int(grasps[gi, 0]) == n and int(grasps[gi, 1]) == mode:
            _seed_row(objs, place, jac, zoff, OG, OT, grasps, gi, DG, Q, Jx, Xi)


@internal
def _seed_row(objs, place, jac, zoff, OG, OT, grasps, gi, DG, Q, Jx, Xi):  # type: ignore[no-untyped-def]
    """Seed the Z rows of grasp or release ``gi`` (robot at ``place``), ∂q/∂x = ``DG[gi]``."""
    o = int(grasps[gi, 5])
    if grasps[gi, 7] > 0.0:
        _grasp_seed(objs, place, jac, o, int(grasps[gi, 6]), zoff, DG[gi], Q)
    else:
        _release_seed(objs, place, jac, o, zoff, OG, OT, DG[gi], Q, Jx, Xi)


@internal
def _probe_at(tree, used_fids, C2, qR, q, qd, s):  # type: ignore[no-untyped-def]
    """``C2`` (with Jacobians) at qR = q + s q̇, a point on a step's line."""
    for c in range(q.shape[0]):
        qR[c] = q[c] + s * qd[c]
    update_frame_cache(tree, used_fids, qR, C2.oR, C2.op, C2.place, C2.jac, np.bool_(True))


@njit(cache=True)
def attach_at(tree, used_fids, C, events, objs, task, event, q):  # type: ignore[no-untyped-def]
    """Fire ``task``'s ``event`` (its grasps and releases) with the robot at ``q``."""
    update_frame_cache(tree, used_fids, q, C.oR, C.op, C.place, C.jac, np.bool_(False))
    fire(events, objs, C.place, task, event)


@internal
def _pinv(A, m, nv, threshold, Bw, G, Ap):  # type: ignore[no-untyped-def]
    """Exact least-squares inverse A⁺ (nv × m) of A (m × nv), σ > ``threshold`` kept."""
    for c in range(nv):
        for a in range(m):
            Ap[c, a] = 0.0
    if m <= JACOBI_MAX_ROWS:
        for a in range(m):
            for c in range(nv):
                Bw[a, c] = A[a, c]
        jacobi_rows(Bw, m, G)
        for i in range(m):
            s2 = 0.0
            for c in range(nv):
                s2 += Bw[i, c] * Bw[i, c]
            if not math.sqrt(s2) > threshold:
                continue
            for c in range(nv):
                f = Bw[i, c] / s2
                for a in range(m):
                    Ap[c, a] += f * G[i, a]
        return
    U, s, Vt = np.linalg.svd(np.ascontiguousarray(A[:m]), full_matrices=False)
    for i in range(s.shape[0]):
        if not s[i] > threshold:
            continue
        for c in range(nv):
            f = Vt[i, c] / s[i]
            for a in range(m):
                Ap[c, a] += f * U[a, i]


@internal
def _jvp(L, dims, LJ, LA, LAp, Lu, Lw, Lz, Lvp, LJAp, LJN, dJ, db, has_dJ, dA, dv, wk):  # type: ignore[no-untyped-def]
    """Directional derivative of the hierarchical solve (eq. 4) into ``dv``.

    Per level i (``L`` levels of ``dims`` rows): ``LJ`` J_i, ``LA`` A_i = J_i P_{i−1},
    ``LAp`` A_i⁺; ``Lu``, ``Lw``, ``Lz`` u = A⁺ c, w = c − A u, z = A⁺ᵀ u
    (c = ė* − J_i q̇_{i−1}); ``Lvp`` q̇ before the level; ``LJAp``, ``LJN`` J_i A_l⁺ and
    J_i (I − A_l⁺ A_l) for l < i. The direction is ``dJ``, ``db`` (of J_i and ė*_i;
    ``has_dJ`` false: every dJ is zero). ``dA`` (out) and ``wk`` (8 × m × max(nv, m))
    are workspace; the result goes to ``dv``.
    """
    nv = dv.shape[0]
    for c in range(nv):
        dv[c] = 0.0
    t1 = wk[0]
    s1 = wk[1]
    yAp = wk[2]
    y = wk[3]
    dc = wk[4, 0]
    x1 = wk[5, 0]
    x2 = wk[6, 0]
    r1 = wk[7, 0]
    for i in range(L):
        m = dims[i]
        if has_dJ:
            for a in range(m):
                for c in range(nv):
                    dA[i, a, c] = dJ[i, a, c]
            for lv in range(i):
                ml = dims[lv]
                for a in range(m):
                    for b in range(ml):
                        s = 0.0
                        s_ = 0.0
                        for c in range(nv):
                            s += dJ[i, a, c] * LAp[lv, c, b]
                            s_ += LJN[i, lv, a, c] * dA[lv, b, c]
                        t1[a, b] = s
                        s1[a, b] = s_
                    for c in range(nv):
                        s = 0.0
                        for b in range(ml):
                            s += LJAp[i, lv, a, b] * dA[lv, b, c]
                        y[a, c] = s
                    for b in range(ml):
                        s = 0.0
                        for c in range(nv):
                            s += y[a, c] * LAp[lv, c, b]
                        yAp[a, b] = s
                # dA_i = dJ_i P − Σ_l J_i dΠ_l, dΠ_l = Ñ_l dA_lᵀ A_l⁺ᵀ + A_l⁺ dA_l Ñ_l
                for a in range(m):
                    for c in range(nv):
                        s = y[a, c]
                        for b in range(ml):
                            s += (t1[a, b] - yAp[a, b]) * LA[lv, b, c] + s1[a, b] * LAp[lv, c, b]
                        dA[i, a, c] -= s
        for a in range(m):
            s = db[i, a]
            for c in range(nv):
                s -= LJ[i, a, c] * dv[c]
                if has_dJ:
                    s -= dJ[i, a, c] * Lvp[i, c]
            dc[a] = s
        if has_dJ:
            # δu = −A⁺ (dA u) + A⁺ A⁺ᵀ (dAᵀ w) + (I − A⁺A) (dAᵀ z) + A⁺ δc
            for c in range(nv):
                s = 0.0
                s_ = 0.0
                for a in range(m):
                    s += dA[i, a, c] * Lw[i, a]
                    s_ += dA[i, a, c] * Lz[i, a]
                x1[c] = s
                x2[c] = s_
            for a in range(m):
                s = 0.0
                for c in range(nv):
                    s += -dA[i, a, c] * Lu[i, c] + LAp[i, c, a] * x1[c] - LA[i, a, c] * x2[c]
                r1[a] = dc[a] + s
            for c in range(nv):
                s = x2[c]
                for a in range(m):
                    s += LAp[i, c, a] * r1[a]
                dv[c] += s
        else:
            for c in range(nv):
                s = 0.0
                for a in range(m):
                    s += LAp[i, c, a] * dc[a]
                dv[c] += s


@internal
def _gain(li, lf, beta, n):  # type: ignore[no-untyped-def]
    """λ(‖e‖) of eq. (5) and its derivatives: (λ, ∂λ/∂‖e‖, ∂λ/∂λI, ∂λ/∂λF, ∂λ/∂β)."""
    span = lf - li
    if span <= 0.0:
        return li, 0.0, 1.0, 0.0, 0.0
    E = math.exp(-n * beta / span)
    k = E * (1.0 + n * beta / span)
    return span * E + li, -beta * E, 1.0 - k, k, -n * E


@internal
def _blend_terms(  # type: ignore[no-untyped-def]
    n,
    sub,
    n_mv,
    moving,
    fac,
    w,
    h_log,
    dh_entry,
    dh_removal,
    s_entry,
    s_removal,
    slopes,
    A,
    Bm,
    v,
    Aacc,
    Bacc,
    dw,
):
    """Add subset ``sub``'s weighted A, B and the term of its weight's derivative.

    q̇ = Σ_P w_P v_P: ∂q̇/∂y = Σ_P w_P A_P, and ∂q̇/∂x gains Σ_P v_P ∂w_P/∂x, with
    ∂h_k/∂x = ∂h_k/∂tI (∂tI/∂x − T_n) + ∂h_k/∂tF (∂tF/∂x − T_n) (h depends on t_n − tI and
    t_n − tF).
    """
    nv = A.shape[0]
    ny = A.shape[1]
    nx = Bm.shape[1]
    for c in range(nv):
        for j in range(ny):
            Aacc[c, j] += w * A[c, j]
        for x in range(nx):
            Bacc[c, x] += w * Bm[c, x]
    for x in range(nx):
        dw[x] = 0.0
    for b in range(n_mv):
        k = moving[b]
        d = 1.0 if (sub >> b) & 1 else -1.0
        for b2 in range(n_mv):
            if b2 != b:
                d *= fac[b2]
        for x in range(nx):
            dw[x] += d * (
                dh_entry[n, k] * (s_entry[k, x] - slopes[n, x])
                + dh_removal[n, k] * (s_removal[k, x] - slopes[n, x])
            )
    for c in range(nv):
        for x in range(nx):
            Bacc[c, x] += dw[x] * v[c]


@njit(cache=True)
def velocity_at(tree, used_fids, T, objs, C, W, V, q, h, li, lf, beta, threshold):  # type: ignore[no-untyped-def]
    """q̇ of eq. (4) at ``q`` with the tasks of activation ``h`` > 0 (into ``V.qd``).

    The continuous inverse where some h < 1 (:func:`sotseq.simulation.compiled._blend_solve`).
    """
    update_frame_cache(tree, used_fids, q, C.oR, C.op, C.place, C.jac, np.bool_(True))
    for k in range(h.shape[0]):
        W.active[k] = h[k] > 0.0
    st, _ = _compute_all(T, objs, C, W, q)
    if st != STATUS_OK:
        return st
    _blend_solve(T.tasks, T.jidx, h, W.active, W.norms, W.E, W.JJ, V, li, lf, beta, threshold)
    return STATUS_OK


@internal
def _task_ext(T, objs, place, jac, zoff, OG, OT, SP, SJ, W, k, LX, GXw, Y, GDVw, GTw, geo):  # type: ignore[no-untyped-def]
    """Extended Jacobian ∂e_k/∂(q, z) into ``LX`` (with the geometry its derivative uses).

    ``W.E[k]`` must hold the error at the configuration of ``place``; ``GXw``, ``Y``,
    ``GDVw``, ``GTw``, ``geo`` get the geometry of a frame, hinge or gaze task.
    """
    tasks = T.tasks
    tk = tasks[k]
    m = tk.dim
    for a in range(m):
        for c in range(LX.shape[1]):
            LX[a, c] = 0.0
    if tk.type == TASK_JOINTS:
        for a in range(m):
            LX[a, T.jidx[tk.jptr + a]] = 1.0
    elif tk.type == TASK_FRAME:
        _slot_setup(T.frames, objs, place, jac, zoff, tk.frame, OT, SP, SJ)
        if tk.ref >= 0:
            _slot_setup(T.frames, objs, place, jac, zoff, tk.ref, OT, SP, SJ)
        _frame_setup(tk, W.E[k], SP, SJ, LX, Y, geo)
    elif tk.type == TASK_HINGE:
        _hinge_setup(tk, objs, place, jac, zoff, OG, OT, W.E[k], LX, Y, geo)
    else:  # gaze: a frame slot at a point, or at another slot
        _slot_setup(T.frames, objs, place, jac, zoff, tk.frame, OT, SP, SJ)
        pt = (tk.pos[0], tk.pos[1], tk.pos[2])
        look = max(tk.look, 0)
        if tk.look >= 0:
            _slot_setup(T.frames, objs, place, jac, zoff, tk.look, OT, SP, SJ)
            pt = (SP[look, 9], SP[look, 10], SP[look, 11])
        _gaze_setup(
            tk, SP[tk.frame], SJ[tk.frame], pt, SJ[look], tk.look >= 0, GXw, Y, GDVw, GTw, geo, LX
        )


@internal
def _norm_gradient(E, LX, m, nk, g):  # type: ignore[no-untyped-def]
    """∂‖e‖/∂y = eᵀ LX / ‖e‖ into ``g`` (zero at e = 0)."""
    for c in range(g.shape[0]):
        g[c] = 0.0
    if nk > 0.0:
        for a in range(m):
            f = E[a] / nk
            if f != 0.0:
                for c in range(g.shape[0]):
                    g[c] += f * LX[a, c]


@internal
def _error_gradient(  # type: ignore[no-untyped-def]
    T, objs, place, jac, zoff, OG, OT, SP, SJ, W, k, nk, LX, GX, GY, GDV, GT, geo, g
):
    """∂‖e_k‖/∂y into ``g`` (norm ``nk``, ``W.E[k]`` at ``place``); the rest is workspace."""
    _task_ext(T, objs, place, jac, zoff, OG, OT, SP, SJ, W, k, LX, GX, GY, GDV, GT, geo)
    _norm_gradient(W.E[k], LX, T.tasks[k].dim, nk, g)


@internal
def _hinge_gradient(objs, place, jac, zoff, OG, OT, o, gap, g):  # type: ignore[no-untyped-def]
    """∂θ/∂y (``gap`` false) or ∂(grasp gap)/∂y of hinged root ``o`` into ``g``."""
    for c in range(g.shape[0]):
        g[c] = 0.0
    ob = objs[o]
    if not ob.held:
        if ob.g_u == RELEASED and not gap:
            g[zoff[o]] = 1.0
        return
    nv = jac.shape[2]
    z = zoff[o]
    if not gap:
        for c in range(nv):
            g[c] = OT[o, c]
        g[z] = -1.0
        return
    _, rho, zz, _ = hinge_angle(objs, place, o)
    e1 = rho - ob.g_rho0
    e2 = zz - ob.g_z0
    d = math.hypot(e1, e2)
    if d == 0.0:
        return
    a = ob.axis
    Jh = jac[ob.g_u]
    for c in range(nv):
        x = OG[o, 3] * Jh[0, c] + OG[o, 4] * Jh[1, c] + OG[o, 5] * Jh[2, c]
        h = a[0] * Jh[0, c] + a[1] * Jh[1, c] + a[2] * Jh[2, c]
        g[c] = (e1 * x + e2 * h) / d
    g[z + 1] = -e1 / d
    g[z + 2] = -e2 / d


@internal
def _first_of_event(grasps, gi, n):  # type: ignore[no-untyped-def]
    """Whether row ``gi`` is the first grasp of its (task, event) at point ``n``."""
    for g in range(gi):
        if (
            int(grasps[g, 0]) == n
            and grasps[g, 1] == grasps[gi, 1]
            and grasps[g, 3] == grasps[gi, 3]
            and grasps[g, 4] == grasps[gi, 4]
        ):
            return False
    return True


@internal
def _fire_one(events, objs, place, grasps, gi):  # type: ignore[no-untyped-def]
    """Fire the task event of row ``gi``; a root it releases is marked ``RELEASED``."""
    task, event = int(grasps[gi, 3]), int(grasps[gi, 4])
    held = np.zeros(objs.shape[0], dtype=np.bool_)  # a release of what nobody holds: no-op
    for o in range(objs.shape[0]):
        held[o] = objs[o].held
    fire(events, objs, place, task, event)
    for g in range(grasps.shape[0]):
        if int(grasps[g, 3]) == task and int(grasps[g, 4]) == event and grasps[g, 7] <= 0.0:
            o = int(grasps[g, 5])
            if held[o] and not objs[o].held:
                objs[o].g_u = RELEASED


@internal
def _fire_events(events, objs, place, grasps, n, mode):  # type: ignore[no-untyped-def]
    """Fire the task events of point ``n`` in ``mode``, each once."""
    for gi in range(grasps.shape[0]):
        if int(grasps[gi, 0]) == n and int(grasps[gi, 1]) == mode:
            if _first_of_event(grasps, gi, n):
                _fire_one(events, objs, place, grasps, gi)


@njit(cache=True)
def tangent_kernel(  # type: ignore[no-untyped-def]
    tree,
    used_fids,
    T,
    objs,
    C,
    C2,
    W,
    t,
    q_log,
    qd_log,
    h_log,
    dh_entry,
    dh_removal,
    s_entry,
    s_removal,
    li,
    lf,
    beta,
    threshold,
    gain_cols,
    slopes,
    zoff,
    nz,
    grasps,
    grasp_fix,
    corr_ptr,
    corr_col,
    corr_vec,
    req_ptr,
    req_kind,
    req_index,
    req_coef,
    req_row,
    req_vec,
    req_geo,
    out,
    req_g,
):
    """Propagate Q_n = ∂(q_n, z)/∂x along a primal run and evaluate the requested derivatives.

    ``tree``, ``used_fids``, ``T``, ``objs``, ``C``, ``W`` are the encoded mission and
    workspaces of the compiled simulator (``C2`` a second frame cache); ``t``, ``q_log``,
    ``qd_log``, ``act_log`` the primal run (points, q, q̇, stack); ``li``, ``lf``,
    ``beta`` the gains, ``threshold`` the rank threshold of the exact inverse;
    ``gain_cols`` (nt × 3) the column of λI, λF, β of each task in x (−1: fixed);
    ``slopes`` T_n = ∂t_n/∂x (N × n_x). ``zoff`` (per object) the first of the six z rows
    of a grasped root object (−1: none), ``nz`` their number; ``grasps`` (G × 8 floats:
    point, mode, s, task, event, object, frame-cache entry, 1 for a grasp or 0 for a
    release) the grasps and releases of the run (a released object keeps its z rows: they
    become the motion of its frozen pose), fired
    at the start of their point (mode 1, at q_n) or inside the step before it (mode 0,
    at q_{n−1} + s q̇_{n−1}, the regulation instant moving by the implicit function
    theorem); ``grasp_fix`` (G × nv × n_x) moves a grasp at a point where events meet to
    its event's own sub-point. ``corr_ptr``, ``corr_col``, ``corr_vec``: switching terms
    added to column ``corr_col`` of Q_n at point n (CSR over the points). ``req_ptr``, ``req_kind``,
    ``req_index``, ``req_coef``, ``req_row``, ``req_vec``, ``req_geo``: requests at each
    point (CSR), ``out[row] += coef · (derivative of kind, index)``; ``out`` (n_rows ×
    n_x) accumulates them and ``req_g`` (n_req × (nv + nz)) gets the gradient (in y) of
    each request but the DQ and DV ones.

    Returns:
        (status, point): ``STATUS_OK`` or the first task error and where.
    """
    N = t.shape[0]
    nt = T.tasks.shape[0]
    nv = q_log.shape[1]
    ny = nv + nz
    nx = slopes.shape[1]
    tasks = T.tasks
    n_obj = objs.shape[0]
    n_slot = T.frames.shape[0]
    mmax = W.E.shape[1]
    Q = np.zeros((ny, nx))
    A = np.zeros((nv, ny))
    Bm = np.zeros((nv, nx))
    dV = np.zeros((nv, nx))
    DG = np.zeros((max(grasps.shape[0], 1), nv, nx))
    Xi = np.zeros((6, nx))
    LX = np.zeros((nt + 1, mmax, ny))
    LJ = np.zeros((nt, mmax, nv))
    LA = np.zeros((nt, mmax, nv))
    LAp = np.zeros((nt, nv, mmax))
    Lu = np.zeros((nt, nv))
    Lw = np.zeros((nt, mmax))
    Lz = np.zeros((nt, mmax))
    Lvp = np.zeros((nt, nv))
    LJAp = np.zeros((nt, nt, mmax, mmax))
    LJN = np.zeros((nt, nt, mmax, nv))
    Lk = np.zeros(nt, dtype=np.int64)
    dims = np.zeros(nt, dtype=np.int64)
    lam = np.zeros((nt, 5))
    dJ = np.zeros((nt, mmax, nv))
    db = np.zeros((nt, mmax))
    dA = np.zeros((nt, mmax, nv))
    dv = np.zeros(nv)
    c_ = np.zeros(mmax)
    Bw = np.zeros((max(mmax, 1), nv))
    G = np.zeros((max(mmax, 1), max(mmax, 1)))
    wk = np.zeros((8, max(mmax, 1), max(nv, mmax)))
    DW = np.zeros((3, nv))
    GX = np.zeros((nt + 1, 3, ny))
    GY = np.zeros((nt + 1, 3, ny))
    GDV = np.zeros((nt + 1, 3, ny))
    GT = np.zeros((nt + 1, 3, ny))
    geo = np.zeros((nt + 1, 13))
    SP = np.zeros((n_slot, 12))
    SJ = np.zeros((n_slot, 6, ny))
    SdJ = np.zeros((n_slot, 6, nv))
    OG = np.zeros((n_obj, 7))
    OT = np.zeros((n_obj, nv))
    HdJ = np.zeros((n_obj, 6, nv))
    Hth = np.zeros((n_obj, nv))
    Jpt = np.zeros((6, ny))
    depends = np.zeros(ny, dtype=np.bool_)
    g = np.zeros(ny)
    gy = np.zeros(ny)
    yes = np.bool_(True)
    n_grasp = grasps.shape[0]
    mask = np.zeros(nt, dtype=np.bool_)
    moving = np.zeros(nt, dtype=np.int64)
    fac = np.zeros(nt)
    Aacc = np.zeros((nv, ny))
    Bacc = np.zeros((nv, nx))
    dw = np.zeros(nx)
    for n in range(N):
        for i in range(corr_ptr[n], corr_ptr[n + 1]):
            col = corr_col[i]
            for c in range(nv):
                Q[c, col] += corr_vec[i, c]
        q = q_log[n]
        update_frame_cache(tree, used_fids, q, C.oR, C.op, C.place, C.jac, yes)
        for gi in range(n_grasp):  # grasps and releases at q_n, at their own sub-point
            if int(grasps[gi, 0]) == n and int(grasps[gi, 1]) == 1:
                for c in range(nv):
                    for x in range(nx):
                        DG[gi, c, x] = Q[c, x] + grasp_fix[gi, c, x]
        _event_seeds(objs, C.place, C.jac, zoff, OG, OT, grasps, n, 1, DG, Q, Jpt, Xi)
        _fire_events(T.events, objs, C.place, grasps, n, 1)
        for k in range(nt):  # in the stack: active, or still ramping out
            W.active[k] = h_log[n, k] > 0.0
        st, _ = _compute_all(T, objs, C, W, q)
        if st != STATUS_OK:
            return st, n
        for c in range(ny):
            depends[c] = False
        for o in range(n_obj):
            if objs[o].root == o and (objs[o].held or objs[o].g_u == RELEASED):
                _held_setup(objs, C.place, C.jac, o, OG, OT)
                for c in range(6):
                    depends[zoff[o] + c] = True
        # -- the continuous inverse: eq. (4) on each subset of the tasks in transition,
        # weighted by Π h Π (1 − h); one subset (the stack itself) without transitions
        n_mv = 0
        for k in range(nt):
            if W.active[k] and h_log[n, k] < 1.0:
                moving[n_mv] = k
                n_mv += 1
        if n_mv > 0:
            for c in range(nv):
                for j in range(ny):
                    Aacc[c, j] = 0.0
                for x in range(nx):
                    Bacc[c, x] = 0.0
        for sub in range(1 << n_mv):
            w = 1.0
            for k in range(nt):
                mask[k] = W.active[k]
            for b in range(n_mv):
                k = moving[b]
                if (sub >> b) & 1:
                    fac[b] = h_log[n, k]
                else:
                    fac[b] = 1.0 - h_log[n, k]
                    mask[k] = False
                w *= fac[b]
            # -- the stack's levels and the primal solve --------------------------------------
            L = 0
            for k in range(nt):
                if mask[k]:
                    Lk[L] = k
                    dims[L] = tasks[k].dim
                    L += 1
            for c in range(nv):
                g[c] = 0.0  # q̇ of the levels so far
            for i in range(L):
                k = Lk[i]
                tk = tasks[k]
                m = dims[i]
                _task_ext(
                    T,
                    objs,
                    C.place,
                    C.jac,
                    zoff,
                    OG,
                    OT,
                    SP,
                    SJ,
                    W,
                    k,
                    LX[i],
                    GX[i],
                    GY[i],
                    GDV[i],
                    GT[i],
                    geo[i],
                )
                for a in range(m):
                    for c in range(nv):
                        LJ[i, a, c] = LX[i, a, c]
                        if LX[i, a, c] != 0.0:
                            depends[c] = True
                lm, dln, dli, dlf, dlb = _gain(li[k], lf[k], beta[k], W.norms[k])
                lam[i, 0] = lm
                lam[i, 1] = dln
                lam[i, 2] = dli
                lam[i, 3] = dlf
                lam[i, 4] = dlb
                # A_i = J_i − Σ_l (J_i A_l⁺) A_l ; J_i Ñ_l
                for a in range(m):
                    for c in range(nv):
                        LA[i, a, c] = LJ[i, a, c]
                for lv in range(i):
                    ml = dims[lv]
                    for a in range(m):
                        for b in range(ml):
                            s = 0.0
                            for c in range(nv):
                                s += LJ[i, a, c] * LAp[lv, c, b]
                            LJAp[i, lv, a, b] = s
                        for c in range(nv):
                            s = 0.0
                            for b in range(ml):
                                s += LJAp[i, lv, a, b] * LA[lv, b, c]
                            LJN[i, lv, a, c] = LJ[i, a, c] - s
                            LA[i, a, c] -= s
                _pinv(LA[i], m, nv, threshold, Bw, G, LAp[i])
                for a in range(m):
                    s = -lm * W.E[k, a]
                    for c in range(nv):
                        s -= LJ[i, a, c] * g[c]
                    c_[a] = s
                for c in range(nv):
                    Lvp[i, c] = g[c]
                    s = 0.0
                    for a in range(m):
                        s += LAp[i, c, a] * c_[a]
                    Lu[i, c] = s
                    g[c] += s
                for a in range(m):
                    s = c_[a]
                    s_ = 0.0
                    for c in range(nv):
                        s -= LA[i, a, c] * Lu[i, c]
                        s_ += LAp[i, c, a] * Lu[i, c]
                    Lw[i, a] = s
                    Lz[i, a] = s_
            # -- A_n = ∂q̇/∂(q, z), one direction at a time ------------------------------------
            has_dJ = False
            for i in range(L):
                if tasks[Lk[i]].type != TASK_JOINTS:
                    has_dJ = True
            for j in range(ny):
                if not depends[j] or L == 0:
                    for c in range(nv):
                        A[c, j] = 0.0
                    continue
                for o in range(n_obj):
                    if objs[o].held and objs[o].root == o:
                        _held_dir(objs, C.jac, o, j, OG, HdJ, Hth)
                for i in range(L):
                    k = Lk[i]
                    tk = tasks[k]
                    m = dims[i]
                    if tk.type == TASK_JOINTS:
                        for a in range(m):
                            for c in range(nv):
                                dJ[i, a, c] = 0.0
                    elif tk.type == TASK_FRAME:
                        _slot_dJ(
                            T.frames, objs, zoff, tk.frame, j, SP, SJ, OT, HdJ, Hth, SdJ[tk.frame]
                        )
                        if tk.ref >= 0:
                            _slot_dJ(
                                T.frames, objs, zoff, tk.ref, j, SP, SJ, OT, HdJ, Hth, SdJ[tk.ref]
                            )
                        _frame_dJ(tk, SP, SJ, SdJ, LX[i], GY[i], geo[i], j, DW, dJ[i])
                    elif tk.type == TASK_HINGE:
                        _hinge_dJ(
                            tk, objs, C.place, C.jac, OG, HdJ, Hth, GY[i], geo[i], j, DW, dJ[i]
                        )
                    elif tk.type == TASK_GAZE:
                        _slot_dJ(
                            T.frames, objs, zoff, tk.frame, j, SP, SJ, OT, HdJ, Hth, SdJ[tk.frame]
                        )
                        look = max(tk.look, 0)
                        if tk.look >= 0:
                            _slot_dJ(T.frames, objs, zoff, look, j, SP, SJ, OT, HdJ, Hth, SdJ[look])
                        _gaze_dJ(
                            tk,
                            SP[tk.frame],
                            j,
                            GX[i],
                            GY[i],
                            GDV[i],
                            GT[i],
                            geo[i],
                            SdJ[tk.frame],
                            SdJ[look],
                            tk.look >= 0,
                            dJ[i],
                        )
                    else:
                        for a in range(m):
                            for c in range(nv):
                                dJ[i, a, c] = 0.0
                    nk = W.norms[k]
                    dn = 0.0
                    if nk > 0.0:
                        for a in range(m):
                            dn += W.E[k, a] * LX[i, a, j]
                        dn /= nk
                    dl = lam[i, 1] * dn
                    for a in range(m):
                        db[i, a] = -dl * W.E[k, a] - lam[i, 0] * LX[i, a, j]
                _jvp(L, dims, LJ, LA, LAp, Lu, Lw, Lz, Lvp, LJAp, LJN, dJ, db, has_dJ, dA, dv, wk)
                for c in range(nv):
                    A[c, j] = dv[c]
            # -- B_n = ∂q̇/∂(λI, λF, β) --------------------------------------------------------
            for c in range(nv):
                for x in range(nx):
                    Bm[c, x] = 0.0
            for i in range(L):
                k = Lk[i]
                for p in range(3):
                    col = gain_cols[k, p]
                    if col < 0:
                        continue
                    for i2 in range(L):
                        for a in range(dims[i2]):
                            db[i2, a] = 0.0
                    for a in range(dims[i]):
                        db[i, a] = -lam[i, 2 + p] * W.E[k, a]
                    _jvp(
                        L, dims, LJ, LA, LAp, Lu, Lw, Lz, Lvp, LJAp, LJN, dJ, db, False, dA, dv, wk
                    )
                    for c in range(nv):
                        Bm[c, col] += dv[c]
            if n_mv == 0:
                break
            _blend_terms(
                n,
                sub,
                n_mv,
                moving,
                fac,
                w,
                h_log,
                dh_entry,
                dh_removal,
                s_entry,
                s_removal,
                slopes,
                A,
                Bm,
                g,
                Aacc,
                Bacc,
                dw,
            )
        if n_mv > 0:
            for c in range(nv):
                for j in range(ny):
                    A[c, j] = Aacc[c, j]
                for x in range(nx):
                    Bm[c, x] = Bacc[c, x]
        # dV = A Q + B
        for c in range(nv):
            for x in range(nx):
                dV[c, x] = Bm[c, x]
        for j in range(ny):
            if not depends[j]:
                continue
            for c in range(nv):
                a = A[c, j]
                if a != 0.0:
                    for x in range(nx):
                        dV[c, x] += a * Q[j, x]
        if n == N - 1:  # the run stops: q̇ is zero at the last point
            for c in range(nv):
                for x in range(nx):
                    dV[c, x] = 0.0
        # -- requests -----------------------------------------------------------------------
        for r in range(req_ptr[n], req_ptr[n + 1]):
            kind = req_kind[r]
            idx = req_index[r]
            coef = req_coef[r]
            row = req_row[r]
            if kind == REQUEST_DQ:
                for x in range(nx):
                    out[row, x] += coef * Q[idx, x]
                continue
            if kind == REQUEST_DV:
                for x in range(nx):
                    out[row, x] += coef * dV[idx, x]
                continue
            if kind == REQUEST_ERROR:
                _error_gradient(
                    T,
                    objs,
                    C.place,
                    C.jac,
                    zoff,
                    OG,
                    OT,
                    SP,
                    SJ,
                    W,
                    idx,
                    W.norms[idx],
                    LX[nt],
                    GX[nt],
                    GY[nt],
                    GDV[nt],
                    GT[nt],
                    geo[nt],
                    g,
                )
            elif kind == REQUEST_OBJECT:
                geo_r = req_geo[idx]
                _point_jacobian(objs, C.place, C.jac, zoff, int(geo_r[0]), geo_r[4:7], OT, Jpt)
                for c in range(ny):
                    g[c] = geo_r[1] * Jpt[0, c] + geo_r[2] * Jpt[1, c] + geo_r[3] * Jpt[2, c]
            elif kind == REQUEST_ANGLE or kind == REQUEST_GAP:
                _hinge_gradient(objs, C.place, C.jac, zoff, OG, OT, idx, kind == REQUEST_GAP, g)
            else:
                for c in range(ny):
                    g[c] = req_vec[idx, c]
            for c in range(ny):
                req_g[r, c] = g[c]
            for c in range(ny):
                gc = coef * g[c]
                if gc != 0.0:
                    for x in range(nx):
                        out[row, x] += gc * Q[c, x]
        # -- grasps inside the coming step, at q(tR) on its line: every ∂q(tR)/∂x with the
        # objects as they are (the simulator finds every root of the step first), then fire
        qd = qd_log[n]
        for gi in range(n_grasp):
            if int(grasps[gi, 0]) != n + 1 or int(grasps[gi, 1]) != 0:
                continue
            s = grasps[gi, 2]
            kk = int(grasps[gi, 3])
            qR = W.q_probe
            _probe_at(tree, used_fids, C2, qR, q, qd, s)
            D = DG[gi]
            for c in range(nv):
                for x in range(nx):
                    D[c, x] = Q[c, x] + s * dV[c, x]
            # ‖e_k(q(tR))‖ = ε: ∂tR/∂x from the step's line (implicit function theorem)
            for o in range(n_obj):
                if objs[o].held and objs[o].root == o:
                    _held_setup(objs, C2.place, C2.jac, o, OG, OT)
            tk = tasks[kk]
            if tk.type == TASK_JOINTS:
                _joint_error(tasks, T.jidx, T.jtarget, qR, kk, W.E[kk])
            else:
                st = task_error(tasks, T.frames, objs, C2.place, C2.jac, kk, yes, W.E, W.JJ, W.Jw)
                if st != STATUS_OK:
                    return st, n
            _error_gradient(
                T,
                objs,
                C2.place,
                C2.jac,
                zoff,
                OG,
                OT,
                SP,
                SJ,
                W,
                kk,
                _norm(W.E[kk], tk.dim),
                LX[nt],
                GX[nt],
                GY[nt],
                GDV[nt],
                GT[nt],
                geo[nt],
                gy,
            )
            gv = 0.0
            for c in range(nv):
                gv += gy[c] * qd[c]
            if abs(gv) > 1e-12:  # else the error is tangent to ε there: no derivative
                for x in range(nx):
                    s_ = 0.0
                    for c in range(nv):
                        s_ += gy[c] * D[c, x]
                    for c in range(nv, ny):
                        s_ += gy[c] * Q[c, x]
                    alpha = -s_ / gv
                    for c in range(nv):
                        D[c, x] += alpha * qd[c]
        for gi in range(n_grasp):  # seeds, each at its own q(tR), then the events
            if int(grasps[gi, 0]) == n + 1 and int(grasps[gi, 1]) == 0:
                _probe_at(tree, used_fids, C2, W.q_probe, q, qd, grasps[gi, 2])
                _seed_row(objs, C2.place, C2.jac, zoff, OG, OT, grasps, gi, DG, Q, Jpt, Xi)
        for gi in range(n_grasp):
            if int(grasps[gi, 0]) == n + 1 and int(grasps[gi, 1]) == 0:
                if _first_of_event(grasps, gi, n + 1):
                    _probe_at(tree, used_fids, C2, W.q_probe, q, qd, grasps[gi, 2])
                    _fire_one(T.events, objs, C2.place, grasps, gi)
        # -- the step -----------------------------------------------------------------------
        if n < N - 1:
            h = t[n + 1] - t[n]
            for c in range(nv):
                vc = qd_log[n, c]
                for x in range(nx):
                    Q[c, x] += h * dV[c, x] + (slopes[n + 1, x] - slopes[n, x]) * vc
    return STATUS_OK, -1
