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
from typing import NamedTuple

import numpy as np
from numba import njit

from sotseq._jit import internal, phase
from sotseq.control.gain import gain_and_derivatives
from sotseq.control.linalg import JACOBI_MAX_ROWS, jacobi_rows
from sotseq.simulation.compiled import blend_solve, compute_tasks, error_norm
from sotseq.tasks.compiled import task_error
from sotseq.tasks.frame import frame_tangent_dJ, frame_tangent_setup
from sotseq.tasks.gaze import gaze_tangent_dJ, gaze_tangent_setup
from sotseq.tasks.hinge import hinge_tangent_dJ, hinge_tangent_setup
from sotseq.tasks.joint import joint_error
from sotseq.tasks.kernels import (
    STATUS_OK,
    cross3,
    fire,
    hinge_angle,
    hinge_dtheta,
    mtv3,
    root_pose,
    slot_pose,
    update_frame_cache,
)
from sotseq.tasks.layout import (
    FRAME_OBJECT,
    FRAME_ROBOT,
    RELEASED,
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
    "Grasps",
    "PrimalRun",
    "Requests",
    "Slopes",
    "attach_at",
    "frame_hessian_column",
    "tangent_kernel",
    "velocity_at",
]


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


class PrimalRun(NamedTuple):
    """The primal run that the tangent follows, and what its solve used.

    Attributes:
        t: Integration points, (N,).
        q: Configuration at each point, (N, nv).
        qd: Joint velocity on each step, (N, nv).
        activation: Activation h of every task at every point (> 0: in the stack), (N, nt).
        activation_entry: ∂h/∂tI of every task at every point, (N, nt).
        activation_removal: ∂h/∂tF of every task at every point, (N, nt).
        lambda_i: λI of every task (eq. 5), (nt,).
        lambda_f: λF of every task, (nt,).
        beta: β of every task, (nt,).
        rank_threshold: The rank threshold of the exact inverse.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    activation: np.ndarray
    activation_entry: np.ndarray
    activation_removal: np.ndarray
    lambda_i: np.ndarray
    lambda_f: np.ndarray
    beta: np.ndarray
    rank_threshold: float


class Slopes(NamedTuple):
    """How the schedule variables x move the run, and the switching terms of its points.

    Attributes:
        points: T_n = ∂t_n/∂x, the slope of every point (N × n_x).
        entry: ∂tI/∂x of every task (nt × n_x).
        removal: ∂tF/∂x of every task (nt × n_x).
        gain_columns: The column of λI, λF, β of each task in x (−1: fixed), (nt × 3).
        switch_ptr: Switching terms of point n: rows ``switch_ptr[n]`` to
            ``switch_ptr[n + 1]`` (CSR over the points), (N + 1,).
        switch_column: The column of Q_n that each switching term is added to.
        switch_vector: Each switching term (n_terms × nv).
    """

    points: np.ndarray
    entry: np.ndarray
    removal: np.ndarray
    gain_columns: np.ndarray
    switch_ptr: np.ndarray
    switch_column: np.ndarray
    switch_vector: np.ndarray


class Grasps(NamedTuple):
    """The held objects' extension z of the state, and the grasps and releases of the run.

    Attributes:
        z_offset: Per object, the first of the six z rows of a grasped root object (−1:
            none).
        nz: The number of z rows.
        rows: The grasps and releases (G × 8 floats: point, mode, s, task, event, object,
            frame-cache entry, 1 for a grasp or 0 for a release), fired at the start of
            their point (mode 1, at q_n) or inside the step before it (mode 0, at
            q_{n−1} + s q̇_{n−1}, the regulation instant moving by the implicit function
            theorem). A released object keeps its z rows: they become the motion of its
            frozen pose.
        fix: Per row (G × nv × n_x), the move of a grasp at a point where events meet to
            its event's own sub-point.
    """

    z_offset: np.ndarray
    nz: int
    rows: np.ndarray
    fix: np.ndarray


class Requests(NamedTuple):
    """The derivatives asked at each point, and where they go.

    Attributes:
        ptr: Requests of point n: ``ptr[n]`` to ``ptr[n + 1]`` (CSR over the points).
        kind: The kind of each request (``REQUEST_*``).
        item: What each request is of: a row of Q or q̇, a task, a vector, a geometry
            row, an object.
        coef: Its coefficient.
        row: Its row of ``out``: ``out[row] += coef · (derivative of kind, item)``.
        vector: The vectors of the ``REQUEST_VECTOR`` requests (n_vec × (nv + nz)).
        geometry: The rows of the ``REQUEST_OBJECT`` requests (object, n, p).
        out: The requested rows (n_rows × n_x), accumulated.
        gradients: The gradient in y of each request but the DQ and DV ones
            (n_req × (nv + nz)).
    """

    ptr: np.ndarray
    kind: np.ndarray
    item: np.ndarray
    coef: np.ndarray
    row: np.ndarray
    vector: np.ndarray
    geometry: np.ndarray
    out: np.ndarray
    gradients: np.ndarray


class _TangentWork(NamedTuple):
    """The tangent state and its terms at one point.

    Q: ∂y_n/∂x (ny × n_x). A: ∂q̇_n/∂y (nv × ny). B: ∂q̇_n/∂x at constant y (nv × n_x).
    dV: ∂q̇_n/∂x = A Q + B. A_blend, B_blend, dw: A and B summed over the subsets of the
    continuous inverse, and the derivative of one subset's weight. DG: ∂q/∂x at each
    grasp row's instant (G × nv × n_x). Xi, Jpt: workspace of the seeds and of a point's
    Jacobian. depends: whether q̇ depends on each direction of y. g: q̇ of the levels so
    far, then a request's gradient in y; gy: the gradient of a regulated task's error.
    """

    Q: np.ndarray
    A: np.ndarray
    B: np.ndarray
    dV: np.ndarray
    A_blend: np.ndarray
    B_blend: np.ndarray
    dw: np.ndarray
    DG: np.ndarray
    Xi: np.ndarray
    Jpt: np.ndarray
    depends: np.ndarray
    g: np.ndarray
    gy: np.ndarray


class _LevelWork(NamedTuple):
    """The hierarchical solve of one subset of the stack, level by level (see :func:`_jvp`).

    Lk, dims: the task and row count of each level; mask, moving, fac: the subset's
    tasks, the tasks in transition and their weight factors. LX: extended Jacobian
    ∂e/∂y of each level (row nt: a request's); LJ, LA, LAp, Lu, Lw, Lz, Lvp, LJAp, LJN:
    as in :func:`_jvp`; lam: λ and its derivatives
    (:func:`~sotseq.control.gain.gain_and_derivatives`); dJ, db, dA, dv: a direction of
    J, ė*, A and the result; c_, Bw, G, wk, DW: workspace.
    """

    LX: np.ndarray
    LJ: np.ndarray
    LA: np.ndarray
    LAp: np.ndarray
    Lu: np.ndarray
    Lw: np.ndarray
    Lz: np.ndarray
    Lvp: np.ndarray
    LJAp: np.ndarray
    LJN: np.ndarray
    Lk: np.ndarray
    dims: np.ndarray
    lam: np.ndarray
    dJ: np.ndarray
    db: np.ndarray
    dA: np.ndarray
    dv: np.ndarray
    c_: np.ndarray
    Bw: np.ndarray
    G: np.ndarray
    wk: np.ndarray
    DW: np.ndarray
    mask: np.ndarray
    moving: np.ndarray
    fac: np.ndarray


class _GeometryWork(NamedTuple):
    """The geometry that the derivatives of the task Jacobians use.

    GX, GY, GDV, GT, geo: per level (row nt: a request's), of a frame, hinge or gaze task
    (:func:`_task_ext`). SP, SJ, SdJ: pose, extended Jacobian and its direction of each
    frame slot. OG, OT, HdJ, Hth: per root object, its grasp geometry, ∂θ/∂q, and their
    direction (:func:`_held_setup`, :func:`_held_dir`).
    """

    GX: np.ndarray
    GY: np.ndarray
    GDV: np.ndarray
    GT: np.ndarray
    geo: np.ndarray
    SP: np.ndarray
    SJ: np.ndarray
    SdJ: np.ndarray
    OG: np.ndarray
    OT: np.ndarray
    HdJ: np.ndarray
    Hth: np.ndarray


@internal
def _new_tangent_work(state, nv, ny, nx, n_grasp):  # type: ignore[no-untyped-def]
    """The zeroed workspaces of a tangent pass: (tangent, levels, geometry)."""
    nt = state.tables.tasks.shape[0]
    n_obj = state.objects.shape[0]
    n_slot = state.tables.frames.shape[0]
    mmax = state.work.E.shape[1]
    tangent = _TangentWork(
        np.zeros((ny, nx)),
        np.zeros((nv, ny)),
        np.zeros((nv, nx)),
        np.zeros((nv, nx)),
        np.zeros((nv, ny)),
        np.zeros((nv, nx)),
        np.zeros(nx),
        np.zeros((max(n_grasp, 1), nv, nx)),
        np.zeros((6, nx)),
        np.zeros((6, ny)),
        np.zeros(ny, dtype=np.bool_),
        np.zeros(ny),
        np.zeros(ny),
    )
    levels = _LevelWork(
        np.zeros((nt + 1, mmax, ny)),
        np.zeros((nt, mmax, nv)),
        np.zeros((nt, mmax, nv)),
        np.zeros((nt, nv, mmax)),
        np.zeros((nt, nv)),
        np.zeros((nt, mmax)),
        np.zeros((nt, mmax)),
        np.zeros((nt, nv)),
        np.zeros((nt, nt, mmax, mmax)),
        np.zeros((nt, nt, mmax, nv)),
        np.zeros(nt, dtype=np.int64),
        np.zeros(nt, dtype=np.int64),
        np.zeros((nt, 5)),
        np.zeros((nt, mmax, nv)),
        np.zeros((nt, mmax)),
        np.zeros((nt, mmax, nv)),
        np.zeros(nv),
        np.zeros(mmax),
        np.zeros((max(mmax, 1), nv)),
        np.zeros((max(mmax, 1), max(mmax, 1))),
        np.zeros((8, max(mmax, 1), max(nv, mmax))),
        np.zeros((3, nv)),
        np.zeros(nt, dtype=np.bool_),
        np.zeros(nt, dtype=np.int64),
        np.zeros(nt),
    )
    geometry = _GeometryWork(
        np.zeros((nt + 1, 3, ny)),
        np.zeros((nt + 1, 3, ny)),
        np.zeros((nt + 1, 3, ny)),
        np.zeros((nt + 1, 3, ny)),
        np.zeros((nt + 1, 13)),
        np.zeros((n_slot, 12)),
        np.zeros((n_slot, 6, ny)),
        np.zeros((n_slot, 6, nv)),
        np.zeros((n_obj, 7)),
        np.zeros((n_obj, nv)),
        np.zeros((n_obj, 6, nv)),
        np.zeros((n_obj, nv)),
    )
    return tangent, levels, geometry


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
            x0, x1, x2 = cross3(w0, w1, w2, Jf[0, c], Jf[1, c], Jf[2, c])
            y0, y1, y2 = cross3(w0, w1, w2, Jf[3, c], Jf[4, c], Jf[5, c])
        else:
            x0, x1, x2 = cross3(Jf[3, c], Jf[4, c], Jf[5, c], l0, l1, l2)
            y0 = y1 = y2 = 0.0
        dJf[0, c] = x0
        dJf[1, c] = x1
        dJf[2, c] = x2
        dJf[3, c] = y0
        dJf[4, c] = y1
        dJf[5, c] = y2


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
    hinge_dtheta(objs, jac, o, perp, rho, OT[o])
    a = ob.axis
    den2 = max(rho * rho, 1e-12)
    den = max(rho, 1e-12)
    g0, g1, g2 = cross3(a[0], a[1], a[2], perp[0], perp[1], perp[2])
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
            s0, s1, s2 = cross3(a[0], a[1], a[2], p[0] - c[0], p[1] - c[1], p[2] - c[2])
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
            x0, x1, x2 = cross3(Jh[3, c], Jh[4, c], Jh[5, c], d0, d1, d2)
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
            x0, x1, x2 = cross3(e0, e1, e2, d0, d1, d2)
            J[0, z + 3 + k] = x0
            J[1, z + 3 + k] = x1
            J[2, z + 3 + k] = x2
            J[3, z + 3 + k] = e0
            J[4, z + 3 + k] = e1
            J[5, z + 3 + k] = e2
        return
    a = ob.axis
    s0, s1, s2 = cross3(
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
    c0, c1, c2 = cross3(a[0], a[1], a[2], p0, p1, p2)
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
    s0, s1, s2 = cross3(
        a[0], a[1], a[2], P[9] - ob.point[0], P[10] - ob.point[1], P[11] - ob.point[2]
    )
    t0, t1, t2 = cross3(a[0], a[1], a[2], s0, s1, s2)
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
        bw = mtv3(P, (w0, w1, w2))
        if not ob.hinged:
            bv = mtv3(P, (v0, v1, v2))
            for k in range(3):
                Q[z + k, x] = -bv[k]
                Q[z + 3 + k, x] = -bw[k]
            continue
        a = ob.axis
        r0, r1, r2 = P[9] - ob.point[0], P[10] - ob.point[1], P[11] - ob.point[2]
        ar = a[0] * r0 + a[1] * r1 + a[2] * r2
        p0, p1, p2 = r0 - ar * a[0], r1 - ar * a[1], r2 - ar * a[2]
        rho = max(math.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-12)
        g0, g1, g2 = cross3(a[0], a[1], a[2], p0, p1, p2)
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
def _probe_at(tree, used_fids, probe, qR, q, qd, s):  # type: ignore[no-untyped-def]
    """The frame cache ``probe`` (with Jacobians) at qR = q + s q̇, on a step's line."""
    for c in range(q.shape[0]):
        qR[c] = q[c] + s * qd[c]
    update_frame_cache(
        tree, used_fids, qR, probe.oR, probe.op, probe.place, probe.jac, np.bool_(True)
    )


@njit(cache=True)
def attach_at(tree, used_fids, cache, events, objs, task, event, q):  # type: ignore[no-untyped-def]
    """Fire ``task``'s ``event`` (its grasps and releases) with the robot at ``q``.

    ``cache`` is a frame cache, set to ``q`` (without Jacobians).
    """
    update_frame_cache(
        tree, used_fids, q, cache.oR, cache.op, cache.place, cache.jac, np.bool_(False)
    )
    fire(events, objs, cache.place, task, event)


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
def _jvp(lw, L, has_dJ):  # type: ignore[no-untyped-def]
    """Directional derivative of the hierarchical solve (eq. 4) into ``lw.dv``.

    Of ``lw`` (a :class:`_LevelWork`), per level i (``L`` levels of ``dims`` rows): ``LJ``
    J_i, ``LA`` A_i = J_i P_{i−1}, ``LAp`` A_i⁺; ``Lu``, ``Lw``, ``Lz`` u = A⁺ c,
    w = c − A u, z = A⁺ᵀ u (c = ė* − J_i q̇_{i−1}); ``Lvp`` q̇ before the level; ``LJAp``,
    ``LJN`` J_i A_l⁺ and J_i (I − A_l⁺ A_l) for l < i. The direction is ``dJ``, ``db``
    (of J_i and ė*_i; ``has_dJ`` false: every dJ is zero). ``dA`` (out) and ``wk``
    (8 × m × max(nv, m)) are workspace; the result goes to ``dv``.
    """
    dims, LJ, LA, LAp, Lu, Lw, Lz, Lvp = (
        lw.dims,
        lw.LJ,
        lw.LA,
        lw.LAp,
        lw.Lu,
        lw.Lw,
        lw.Lz,
        lw.Lvp,
    )
    LJAp, LJN, dJ, db, dA, dv, wk = lw.LJAp, lw.LJN, lw.dJ, lw.db, lw.dA, lw.dv, lw.wk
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
def _blend_terms(primal, slopes, lw, tw, n, sub, n_mv, w):  # type: ignore[no-untyped-def]
    """Add subset ``sub``'s weighted A, B (weight ``w``) and the term of its weight's derivative.

    q̇ = Σ_P w_P v_P: ∂q̇/∂y = Σ_P w_P A_P, and ∂q̇/∂x gains Σ_P v_P ∂w_P/∂x, with
    ∂h_k/∂x = ∂h_k/∂tI (∂tI/∂x − T_n) + ∂h_k/∂tF (∂tF/∂x − T_n) (h depends on t_n − tI and
    t_n − tF). The subset's A, B and v are ``tw.A``, ``tw.B``, ``tw.g``; the sums go to
    ``tw.A_blend`` and ``tw.B_blend``.
    """
    A, Bm, v, Aacc, Bacc, dw = tw.A, tw.B, tw.g, tw.A_blend, tw.B_blend, tw.dw
    moving, fac = lw.moving, lw.fac
    dh_entry, dh_removal = primal.activation_entry, primal.activation_removal
    s_entry, s_removal, slopes_n = slopes.entry, slopes.removal, slopes.points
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
                dh_entry[n, k] * (s_entry[k, x] - slopes_n[n, x])
                + dh_removal[n, k] * (s_removal[k, x] - slopes_n[n, x])
            )
    for c in range(nv):
        for x in range(nx):
            Bacc[c, x] += dw[x] * v[c]


@njit(cache=True)
def velocity_at(tree, used_fids, tables, objs, cache, work, solve, q, h, li, lf, beta, threshold):  # type: ignore[no-untyped-def]
    """q̇ of eq. (4) at ``q`` with the tasks of activation ``h`` > 0 (into ``solve.qd``).

    The continuous inverse where some h < 1 (:func:`sotseq.simulation.compiled.blend_solve`).
    """
    update_frame_cache(
        tree, used_fids, q, cache.oR, cache.op, cache.place, cache.jac, np.bool_(True)
    )
    for k in range(h.shape[0]):
        work.active[k] = h[k] > 0.0
    st, _ = compute_tasks(tables, objs, cache, work, q)
    if st != STATUS_OK:
        return st
    w = work
    blend_solve(
        tables.tasks, tables.jidx, h, w.active, w.norms, w.E, w.JJ, solve, li, lf, beta, threshold
    )
    return STATUS_OK


@internal
def _task_ext(tables, objs, place, jac, zoff, geom, work, k, r, LX):  # type: ignore[no-untyped-def]
    """Extended Jacobian ∂e_k/∂(q, z) into ``LX`` (with the geometry its derivative uses).

    ``work.E[k]`` must hold the error at the configuration of ``place``; row ``r`` of
    ``geom``'s ``GX``, ``GY``, ``GDV``, ``GT``, ``geo`` gets the geometry of a frame, hinge
    or gaze task.
    """
    OG, OT, SP, SJ = geom.OG, geom.OT, geom.SP, geom.SJ
    GXw, Y, GDVw, GTw, geo = geom.GX[r], geom.GY[r], geom.GDV[r], geom.GT[r], geom.geo[r]
    tasks = tables.tasks
    tk = tasks[k]
    m = tk.dim
    for a in range(m):
        for c in range(LX.shape[1]):
            LX[a, c] = 0.0
    if tk.type == TASK_JOINTS:
        for a in range(m):
            LX[a, tables.jidx[tk.jptr + a]] = 1.0
    elif tk.type == TASK_FRAME:
        _slot_setup(tables.frames, objs, place, jac, zoff, tk.frame, OT, SP, SJ)
        if tk.ref >= 0:
            _slot_setup(tables.frames, objs, place, jac, zoff, tk.ref, OT, SP, SJ)
        frame_tangent_setup(tk, work.E[k], SP, SJ, LX, Y, geo)
    elif tk.type == TASK_HINGE:
        hinge_tangent_setup(tk, objs, place, jac, zoff, OG, OT, work.E[k], LX, Y, geo)
    else:  # gaze: a frame slot at a point, or at another slot
        _slot_setup(tables.frames, objs, place, jac, zoff, tk.frame, OT, SP, SJ)
        pt = (tk.pos[0], tk.pos[1], tk.pos[2])
        look = max(tk.look, 0)
        if tk.look >= 0:
            _slot_setup(tables.frames, objs, place, jac, zoff, tk.look, OT, SP, SJ)
            pt = (SP[look, 9], SP[look, 10], SP[look, 11])
        gaze_tangent_setup(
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
def _error_gradient(tables, objs, place, jac, zoff, geom, work, k, nk, LX, g):  # type: ignore[no-untyped-def]
    """∂‖e_k‖/∂y into ``g`` (norm ``nk``, ``work.E[k]`` at ``place``).

    ``LX`` and the last rows of ``geom`` (those of the requests) are workspace.
    """
    r = tables.tasks.shape[0]
    _task_ext(tables, objs, place, jac, zoff, geom, work, k, r, LX)
    _norm_gradient(work.E[k], LX, tables.tasks[k].dim, nk, g)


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


@phase
def _point_setup(state, primal, slopes, grasps, geom, tw, n):  # type: ignore[no-untyped-def]
    """Point n up to its solve: switching terms, frames, the events at q_n, tasks, objects.

    Adds the switching terms of point n to Q, seeds and fires the grasps and releases at
    q_n (each at its own sub-point), computes every task at q_n and marks the directions
    of y that the held objects' poses read.

    Returns:
        ``STATUS_OK`` or the first task error.
    """
    tables = state.tables
    objs = state.objects
    cache = state.cache
    work = state.work
    zoff = grasps.z_offset
    rows = grasps.rows
    Q = tw.Q
    nv = primal.q.shape[1]
    ny = Q.shape[0]
    nx = Q.shape[1]
    for i in range(slopes.switch_ptr[n], slopes.switch_ptr[n + 1]):
        col = slopes.switch_column[i]
        for c in range(nv):
            Q[c, col] += slopes.switch_vector[i, c]
    q = primal.q[n]
    place = cache.place
    jac = cache.jac
    update_frame_cache(
        state.tree, state.used_fids, q, cache.oR, cache.op, place, jac, np.bool_(True)
    )
    for gi in range(rows.shape[0]):  # grasps and releases at q_n, at their own sub-point
        if int(rows[gi, 0]) == n and int(rows[gi, 1]) == 1:
            for c in range(nv):
                for x in range(nx):
                    tw.DG[gi, c, x] = Q[c, x] + grasps.fix[gi, c, x]
    _event_seeds(objs, place, jac, zoff, geom.OG, geom.OT, rows, n, 1, tw.DG, Q, tw.Jpt, tw.Xi)
    _fire_events(tables.events, objs, place, rows, n, 1)
    for k in range(tables.tasks.shape[0]):  # in the stack: active, or still ramping out
        work.active[k] = primal.activation[n, k] > 0.0
    st, _ = compute_tasks(tables, objs, cache, work, q)
    if st != STATUS_OK:
        return st
    for c in range(ny):
        tw.depends[c] = False
    for o in range(objs.shape[0]):
        if objs[o].root == o and (objs[o].held or objs[o].g_u == RELEASED):
            _held_setup(objs, place, jac, o, geom.OG, geom.OT)
            for c in range(6):
                tw.depends[zoff[o] + c] = True
    return STATUS_OK


@phase
def _subset_stack(tasks, active, h, lw, n_mv, sub):  # type: ignore[no-untyped-def]
    """Subset ``sub`` of the tasks in transition: its weight Π h Π (1 − h) and levels.

    ``lw.mask`` gets the subset's tasks, ``lw.fac`` the weight's factors, ``lw.Lk`` and
    ``lw.dims`` the task and row count of each level.

    Returns:
        (weight, number of levels).
    """
    w = 1.0
    for k in range(tasks.shape[0]):
        lw.mask[k] = active[k]
    for b in range(n_mv):
        k = lw.moving[b]
        if (sub >> b) & 1:
            lw.fac[b] = h[k]
        else:
            lw.fac[b] = 1.0 - h[k]
            lw.mask[k] = False
        w *= lw.fac[b]
    L = 0
    for k in range(tasks.shape[0]):
        if lw.mask[k]:
            lw.Lk[L] = k
            lw.dims[L] = tasks[k].dim
            L += 1
    return w, L


@phase
def _solve_levels(state, primal, zoff, lw, geom, tw, L):  # type: ignore[no-untyped-def]
    """The primal solve of eq. (4), level by level, keeping what its derivative reads.

    Per level i: the extended Jacobian ``LX[i]`` (its q columns ``LJ[i]``, which mark
    ``tw.depends``), λ and its derivatives, A_i = J_i − Σ_l (J_i A_l⁺) A_l and A_i⁺, and
    u, w, z of :func:`_jvp`; ``tw.g`` ends as the subset's q̇.
    """
    tables = state.tables
    work = state.work
    cache = state.cache
    LX, LJ, LA, LAp = lw.LX, lw.LJ, lw.LA, lw.LAp
    LJAp, LJN, Lu, Lw, Lz = lw.LJAp, lw.LJN, lw.Lu, lw.Lw, lw.Lz
    dims = lw.dims
    lam = lw.lam
    c_ = lw.c_
    g = tw.g
    nv = LJ.shape[2]
    for c in range(nv):
        g[c] = 0.0  # q̇ of the levels so far
    for i in range(L):
        k = lw.Lk[i]
        m = dims[i]
        _task_ext(tables, state.objects, cache.place, cache.jac, zoff, geom, work, k, i, LX[i])
        for a in range(m):
            for c in range(nv):
                LJ[i, a, c] = LX[i, a, c]
                if LX[i, a, c] != 0.0:
                    tw.depends[c] = True
        lm, dln, dli, dlf, dlb = gain_and_derivatives(
            primal.lambda_i[k], primal.lambda_f[k], primal.beta[k], work.norms[k]
        )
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
        _pinv(LA[i], m, nv, primal.rank_threshold, lw.Bw, lw.G, LAp[i])
        for a in range(m):
            s = -lm * work.E[k, a]
            for c in range(nv):
                s -= LJ[i, a, c] * g[c]
            c_[a] = s
        for c in range(nv):
            lw.Lvp[i, c] = g[c]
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


@phase
def _level_direction(state, zoff, lw, geom, i, j):  # type: ignore[no-untyped-def]
    """dJ_i and dė*_i of level i in direction j of y, into ``lw.dJ[i]`` and ``lw.db[i]``.

    ``geom.HdJ`` and ``geom.Hth`` must hold the held objects' direction j
    (:func:`_held_dir`).
    """
    tables = state.tables
    frames = tables.frames
    objs = state.objects
    work = state.work
    k = lw.Lk[i]
    tk = tables.tasks[k]
    m = lw.dims[i]
    nv = lw.dJ.shape[2]
    SP, SJ, SdJ, OT, HdJ, Hth = geom.SP, geom.SJ, geom.SdJ, geom.OT, geom.HdJ, geom.Hth
    dJ = lw.dJ
    LX = lw.LX
    if tk.type == TASK_JOINTS:
        for a in range(m):
            for c in range(nv):
                dJ[i, a, c] = 0.0
    elif tk.type == TASK_FRAME:
        _slot_dJ(frames, objs, zoff, tk.frame, j, SP, SJ, OT, HdJ, Hth, SdJ[tk.frame])
        if tk.ref >= 0:
            _slot_dJ(frames, objs, zoff, tk.ref, j, SP, SJ, OT, HdJ, Hth, SdJ[tk.ref])
        frame_tangent_dJ(tk, SP, SJ, SdJ, LX[i], geom.GY[i], geom.geo[i], j, lw.DW, dJ[i])
    elif tk.type == TASK_HINGE:
        cache = state.cache
        hinge_tangent_dJ(
            tk,
            objs,
            cache.place,
            cache.jac,
            geom.OG,
            HdJ,
            Hth,
            geom.GY[i],
            geom.geo[i],
            j,
            lw.DW,
            dJ[i],
        )
    elif tk.type == TASK_GAZE:
        _slot_dJ(frames, objs, zoff, tk.frame, j, SP, SJ, OT, HdJ, Hth, SdJ[tk.frame])
        look = max(tk.look, 0)
        if tk.look >= 0:
            _slot_dJ(frames, objs, zoff, look, j, SP, SJ, OT, HdJ, Hth, SdJ[look])
        gaze_tangent_dJ(
            tk,
            SP[tk.frame],
            j,
            geom.GX[i],
            geom.GY[i],
            geom.GDV[i],
            geom.GT[i],
            geom.geo[i],
            SdJ[tk.frame],
            SdJ[look],
            tk.look >= 0,
            dJ[i],
        )
    else:
        for a in range(m):
            for c in range(nv):
                dJ[i, a, c] = 0.0
    nk = work.norms[k]
    dn = 0.0
    if nk > 0.0:
        for a in range(m):
            dn += work.E[k, a] * LX[i, a, j]
        dn /= nk
    dl = lw.lam[i, 1] * dn
    for a in range(m):
        lw.db[i, a] = -dl * work.E[k, a] - lw.lam[i, 0] * LX[i, a, j]


@phase
def _state_jacobian(state, zoff, lw, geom, tw, L):  # type: ignore[no-untyped-def]
    """A_n = ∂q̇/∂(q, z) of the subset's solve, one direction of y at a time."""
    tasks = state.tables.tasks
    objs = state.objects
    A = tw.A
    nv = A.shape[0]
    has_dJ = False
    for i in range(L):
        if tasks[lw.Lk[i]].type != TASK_JOINTS:
            has_dJ = True
    for j in range(A.shape[1]):
        if not tw.depends[j] or L == 0:
            for c in range(nv):
                A[c, j] = 0.0
            continue
        for o in range(objs.shape[0]):
            if objs[o].held and objs[o].root == o:
                _held_dir(objs, state.cache.jac, o, j, geom.OG, geom.HdJ, geom.Hth)
        for i in range(L):
            _level_direction(state, zoff, lw, geom, i, j)
        _jvp(lw, L, has_dJ)
        for c in range(nv):
            A[c, j] = lw.dv[c]


@phase
def _gain_jacobian(work, gain_columns, lw, B, L):  # type: ignore[no-untyped-def]
    """B_n = ∂q̇/∂(λI, λF, β) of the subset's solve, one free gain at a time."""
    nv = B.shape[0]
    nx = B.shape[1]
    for c in range(nv):
        for x in range(nx):
            B[c, x] = 0.0
    for i in range(L):
        k = lw.Lk[i]
        for p in range(3):
            col = gain_columns[k, p]
            if col < 0:
                continue
            for i2 in range(L):
                for a in range(lw.dims[i2]):
                    lw.db[i2, a] = 0.0
            for a in range(lw.dims[i]):
                lw.db[i, a] = -lw.lam[i, 2 + p] * work.E[k, a]
            _jvp(lw, L, False)
            for c in range(nv):
                B[c, col] += lw.dv[c]


@phase
def _velocity_jacobians(state, primal, slopes, zoff, lw, geom, tw, n):  # type: ignore[no-untyped-def]
    """A_n = ∂q̇_n/∂y and B_n = ∂q̇_n/∂x at constant y, into ``tw.A`` and ``tw.B``.

    The continuous inverse: eq. (4) on each subset of the tasks in transition, weighted
    by Π h Π (1 − h); one subset (the stack itself) without transitions.
    """
    tasks = state.tables.tasks
    work = state.work
    h = primal.activation[n]
    A, B = tw.A, tw.B
    nv = A.shape[0]
    n_mv = 0
    for k in range(tasks.shape[0]):
        if work.active[k] and h[k] < 1.0:
            lw.moving[n_mv] = k
            n_mv += 1
    if n_mv > 0:
        for c in range(nv):
            for j in range(A.shape[1]):
                tw.A_blend[c, j] = 0.0
            for x in range(B.shape[1]):
                tw.B_blend[c, x] = 0.0
    for sub in range(1 << n_mv):
        w, L = _subset_stack(tasks, work.active, h, lw, n_mv, sub)
        _solve_levels(state, primal, zoff, lw, geom, tw, L)
        _state_jacobian(state, zoff, lw, geom, tw, L)
        _gain_jacobian(work, slopes.gain_columns, lw, B, L)
        if n_mv == 0:
            break
        _blend_terms(primal, slopes, lw, tw, n, sub, n_mv, w)
    if n_mv > 0:
        for c in range(nv):
            for j in range(A.shape[1]):
                A[c, j] = tw.A_blend[c, j]
            for x in range(B.shape[1]):
                B[c, x] = tw.B_blend[c, x]


@phase
def _velocity_tangent(tw, last):  # type: ignore[no-untyped-def]
    """∂q̇_n/∂x = A Q + B into ``tw.dV``; zero at the ``last`` point (the run stops)."""
    A, B, Q, dV = tw.A, tw.B, tw.Q, tw.dV
    nv = dV.shape[0]
    nx = dV.shape[1]
    for c in range(nv):
        for x in range(nx):
            dV[c, x] = B[c, x]
    for j in range(Q.shape[0]):
        if not tw.depends[j]:
            continue
        for c in range(nv):
            a = A[c, j]
            if a != 0.0:
                for x in range(nx):
                    dV[c, x] += a * Q[j, x]
    if last:  # the run stops: q̇ is zero at the last point
        for c in range(nv):
            for x in range(nx):
                dV[c, x] = 0.0


@phase
def _evaluate_requests(state, requests, zoff, lw, geom, tw, n):  # type: ignore[no-untyped-def]
    """The requests of point n: ``out[row] += coef · (derivative of kind, item)``."""
    tables = state.tables
    objs = state.objects
    place = state.cache.place
    jac = state.cache.jac
    work = state.work
    nt = tables.tasks.shape[0]
    Q, dV, g, Jpt = tw.Q, tw.dV, tw.g, tw.Jpt
    ny = Q.shape[0]
    nx = Q.shape[1]
    out = requests.out
    for r in range(requests.ptr[n], requests.ptr[n + 1]):
        kind = requests.kind[r]
        idx = requests.item[r]
        coef = requests.coef[r]
        row = requests.row[r]
        if kind == REQUEST_DQ:
            for x in range(nx):
                out[row, x] += coef * Q[idx, x]
            continue
        if kind == REQUEST_DV:
            for x in range(nx):
                out[row, x] += coef * dV[idx, x]
            continue
        if kind == REQUEST_ERROR:
            nk = work.norms[idx]
            _error_gradient(tables, objs, place, jac, zoff, geom, work, idx, nk, lw.LX[nt], g)
        elif kind == REQUEST_OBJECT:
            geo_r = requests.geometry[idx]
            _point_jacobian(objs, place, jac, zoff, int(geo_r[0]), geo_r[4:7], geom.OT, Jpt)
            for c in range(ny):
                g[c] = geo_r[1] * Jpt[0, c] + geo_r[2] * Jpt[1, c] + geo_r[3] * Jpt[2, c]
        elif kind == REQUEST_ANGLE or kind == REQUEST_GAP:
            _hinge_gradient(objs, place, jac, zoff, geom.OG, geom.OT, idx, kind == REQUEST_GAP, g)
        else:
            for c in range(ny):
                g[c] = requests.vector[idx, c]
        for c in range(ny):
            requests.gradients[r, c] = g[c]
        for c in range(ny):
            gc = coef * g[c]
            if gc != 0.0:
                for x in range(nx):
                    out[row, x] += gc * Q[c, x]


@phase
def _regulation_grasp(state, primal, grasps, lw, geom, tw, n, gi):  # type: ignore[no-untyped-def]
    """∂q(tR)/∂x of grasp row ``gi``, at q(tR) inside the step after point n, into DG.

    ‖e_k(q(tR))‖ = ε on the step's line: ∂tR/∂x by the implicit function theorem.

    Returns:
        ``STATUS_OK`` or the task error at q(tR).
    """
    tables = state.tables
    tasks = tables.tasks
    objs = state.objects
    probe = state.probe_cache
    work = state.work
    zoff = grasps.z_offset
    nt = tasks.shape[0]
    Q, dV, gy = tw.Q, tw.dV, tw.gy
    ny = Q.shape[0]
    nx = Q.shape[1]
    q = primal.q[n]
    qd = primal.qd[n]
    nv = q.shape[0]
    s = grasps.rows[gi, 2]
    kk = int(grasps.rows[gi, 3])
    qR = work.q_probe
    _probe_at(state.tree, state.used_fids, probe, qR, q, qd, s)
    D = tw.DG[gi]
    for c in range(nv):
        for x in range(nx):
            D[c, x] = Q[c, x] + s * dV[c, x]
    for o in range(objs.shape[0]):
        if objs[o].held and objs[o].root == o:
            _held_setup(objs, probe.place, probe.jac, o, geom.OG, geom.OT)
    tk = tasks[kk]
    if tk.type == TASK_JOINTS:
        joint_error(tasks, tables.jidx, tables.jtarget, qR, kk, work.E[kk])
    else:
        st = task_error(
            tasks,
            tables.frames,
            objs,
            probe.place,
            probe.jac,
            kk,
            np.bool_(True),
            work.E,
            work.JJ,
            work.Jw,
        )
        if st != STATUS_OK:
            return st
    nk = error_norm(work.E[kk], tk.dim)
    _error_gradient(tables, objs, probe.place, probe.jac, zoff, geom, work, kk, nk, lw.LX[nt], gy)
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
    return STATUS_OK


@phase
def _grasps_in_step(state, primal, grasps, lw, geom, tw, n):  # type: ignore[no-untyped-def]
    """The grasps inside the step after point n, at q(tR) on its line.

    Every ∂q(tR)/∂x with the objects as they are (the simulator finds every root of the
    step first), then the seeds, each at its own q(tR), then the events.

    Returns:
        ``STATUS_OK`` or the first task error.
    """
    rows = grasps.rows
    probe = state.probe_cache
    q = primal.q[n]
    qd = primal.qd[n]
    for gi in range(rows.shape[0]):
        if int(rows[gi, 0]) != n + 1 or int(rows[gi, 1]) != 0:
            continue
        st = _regulation_grasp(state, primal, grasps, lw, geom, tw, n, gi)
        if st != STATUS_OK:
            return st
    zoff = grasps.z_offset
    for gi in range(rows.shape[0]):
        if int(rows[gi, 0]) == n + 1 and int(rows[gi, 1]) == 0:
            _probe_at(state.tree, state.used_fids, probe, state.work.q_probe, q, qd, rows[gi, 2])
            _seed_row(
                state.objects,
                probe.place,
                probe.jac,
                zoff,
                geom.OG,
                geom.OT,
                rows,
                gi,
                tw.DG,
                tw.Q,
                tw.Jpt,
                tw.Xi,
            )
    for gi in range(rows.shape[0]):
        if int(rows[gi, 0]) == n + 1 and int(rows[gi, 1]) == 0:
            if _first_of_event(rows, gi, n + 1):
                _probe_at(
                    state.tree, state.used_fids, probe, state.work.q_probe, q, qd, rows[gi, 2]
                )
                _fire_one(state.tables.events, state.objects, probe.place, rows, gi)
    return STATUS_OK


@phase
def _step_tangent(primal, points, tw, n):  # type: ignore[no-untyped-def]
    """Q_{n+1} = Q_n + h_n ∂q̇_n/∂x + (T_{n+1} − T_n) q̇_nᵀ (the q rows; z is constant)."""
    Q, dV = tw.Q, tw.dV
    nx = Q.shape[1]
    h = primal.t[n + 1] - primal.t[n]
    for c in range(primal.q.shape[1]):
        vc = primal.qd[n, c]
        for x in range(nx):
            Q[c, x] += h * dV[c, x] + (points[n + 1, x] - points[n, x]) * vc


@njit(cache=True)
def tangent_kernel(state, primal, slopes, grasps, requests):  # type: ignore[no-untyped-def]
    """Propagate Q_n = ∂(q_n, z)/∂x along a primal run and evaluate the requested derivatives.

    Args:
        state: The encoded mission and the compiled simulator's workspaces
            (:class:`sotseq.simulation.compiled.KernelState`; its probe cache holds frames
            on a step's line, with their Jacobians).
        primal: The primal run (:class:`PrimalRun`).
        slopes: How x moves the points, the transitions and the gains, and the
            switching terms of each point (:class:`Slopes`).
        grasps: The held objects' z rows, the grasps and releases (:class:`Grasps`).
        requests: The derivatives asked at each point, and their outputs
            (:class:`Requests`).

    Returns:
        (status, point): ``STATUS_OK`` or the first task error and where.
    """
    N = primal.t.shape[0]
    nv = primal.q.shape[1]
    ny = nv + grasps.nz
    nx = slopes.points.shape[1]
    tw, lw, geom = _new_tangent_work(state, nv, ny, nx, grasps.rows.shape[0])
    zoff = grasps.z_offset
    for n in range(N):
        st = _point_setup(state, primal, slopes, grasps, geom, tw, n)
        if st != STATUS_OK:
            return st, n
        _velocity_jacobians(state, primal, slopes, zoff, lw, geom, tw, n)
        _velocity_tangent(tw, n == N - 1)
        _evaluate_requests(state, requests, zoff, lw, geom, tw, n)
        st = _grasps_in_step(state, primal, grasps, lw, geom, tw, n)
        if st != STATUS_OK:
            return st, n
        if n < N - 1:  # the step
            _step_tangent(primal, slopes.points, tw, n)
    return STATUS_OK, -1
