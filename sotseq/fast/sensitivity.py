"""Forward sensitivities of the compiled simulation: the tangent of Algorithm 1.

The run is the discrete map q_{n+1} = q_n + h_n q̇_n, q̇_n = v(q_n; active set, gains) of
eq. (4). Its exact derivative with respect to the schedule variables x is propagated
along the stored trajectory of a primal run (:func:`sotseq.fast.simulator.simulate_fast`):

    Q_{n+1} = Q_n + (T_{n+1} − T_n) q̇_nᵀ + h_n (A_n Q_n + B_n),

with Q_n = ∂q_n/∂x (nv × n_x), T_n = ∂t_n/∂x the slope of point n (an event instant moves
with its time, a grid point does not), A_n = ∂v/∂q and B_n = ∂v/∂(λI, λF, β). The caller
(:mod:`sotseq.sensitivity`) adds, at points where events with different slopes meet, the
switching terms of the sub-steps that open there.

``A_n`` is built column by column (one state direction each) from exact directional
derivatives: of the task errors (their Jacobians), of the task Jacobians (the kinematic
Hessian of a ``LOCAL_WORLD_ALIGNED`` frame Jacobian, from its own columns), of the
adaptive gains (eq. 5), and of the hierarchical solve (eq. 4) through the derivative of
the pseudo-inverse at constant rank (Golub and Pereyra):

    d(A⁺) = −A⁺ dA A⁺ + A⁺ A⁺ᵀ dAᵀ (I − A A⁺) + (I − A⁺ A) dAᵀ A⁺ᵀ A⁺,

with A = J_i P_{i−1}, P_{i−1} = I − Σ_{l<i} A_l⁺ A_l, so that only m_i × nv products are
needed per level and direction.

Covered: joint tasks, and position, orientation, pose, relative and gaze tasks on robot
frames whose targets do not move (fixed frames, objects nobody holds). Held or hinged
objects are refused by :mod:`sotseq.sensitivity`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from sotseq.fast._jit import internal
from sotseq.fast.encode import TASK_GAZE, TASK_JOINTS
from sotseq.fast.kinematics import _PREC3
from sotseq.fast.linalg import JACOBI_MAX_ROWS, jacobi_rows
from sotseq.fast.simulator import _compute_all, _solve
from sotseq.fast.tasks import (
    STATUS_OK,
    _mtv,
    _mv,
    jlog3_t,
    slot_pose,
    task_error,
    update_frame_cache,
)

__all__ = [
    "REQUEST_DQ",
    "REQUEST_DV",
    "REQUEST_ERROR",
    "REQUEST_VECTOR",
    "frame_hessian_column",
    "tangent_kernel",
    "velocity_at",
]

#: Request kinds: ``coef · Q_n[j]``, ``coef · (∂q̇_n/∂x)[j]``, ``coef · ∂‖e_k(q_n)‖/∂x``,
#: ``coef · vecᵀ Q_n``.
REQUEST_DQ = 0
REQUEST_DV = 1
REQUEST_ERROR = 2
REQUEST_VECTOR = 3


@internal
def _cross(a0, a1, a2, b0, b1, b2):  # type: ignore[no-untyped-def]
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def frame_hessian_column(Jf, j, dJf):  # type: ignore[no-untyped-def]
    """∂J/∂q_j of a ``LOCAL_WORLD_ALIGNED`` frame Jacobian ``Jf`` (6 × nv), into ``dJf``.

    For 1-DOF joints numbered parent before child (Pinocchio's order), with ω_c the
    angular part of column c (zero for a prismatic joint):
    column c ≥ j: ω_j × J_c (both halves); column c < j: (ω_c × Jv_j, 0).
    """
    nv = Jf.shape[1]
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
def _gaze_setup(tk, place, u, Jf, pt, X, Y, DV, geo):  # type: ignore[no-untyped-def]
    """Gaze quantities at q: X = Rᵀ Jv, Y = Rᵀ Jω, DV = ∂v/∂q (v = Rᵀ (p* − p)).

    ``pt`` is the (fixed) target point p*; ``geo``: [v (3), u (3), dist, M (2 × 3,
    row-major)].
    """
    P = place[u]  # R = P[0:9] row-major, p = P[9:12]
    nv = Jf.shape[1]
    v0, v1, v2 = _mtv(P, (pt[0] - P[9], pt[1] - P[10], pt[2] - P[11]))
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
    for c in range(nv):
        X[0, c], X[1, c], X[2, c] = _mtv(P, (Jf[0, c], Jf[1, c], Jf[2, c]))
        Y[0, c], Y[1, c], Y[2, c] = _mtv(P, (Jf[3, c], Jf[4, c], Jf[5, c]))
        c0, c1, c2 = _cross(v0, v1, v2, Y[0, c], Y[1, c], Y[2, c])
        DV[0, c] = -X[0, c] + c0
        DV[1, c] = -X[1, c] + c1
        DV[2, c] = -X[2, c] + c2


@internal
def _gaze_dJ(tk, place, u, j, X, Y, DV, geo, dJf, dJ):  # type: ignore[no-untyped-def]
    """∂J/∂q_j of a gaze task (2 × nv) into ``dJ``; ``dJf`` holds ∂J_frame/∂q_j."""
    P = place[u]
    nv = X.shape[1]
    B = tk.basis
    v0, v1, v2 = geo[0], geo[1], geo[2]
    u0, u1, u2 = geo[3], geo[4], geo[5]
    dist = geo[6]
    dv0, dv1, dv2 = DV[0, j], DV[1, j], DV[2, j]
    yj0, yj1, yj2 = Y[0, j], Y[1, j], Y[2, j]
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
        a0, a1, a2 = _cross(yj0, yj1, yj2, X[0, c], X[1, c], X[2, c])
        b0, b1, b2 = _cross(yj0, yj1, yj2, Y[0, c], Y[1, c], Y[2, c])
        rx = _mtv(P, (dJf[0, c], dJf[1, c], dJf[2, c]))
        ry = _mtv(P, (dJf[3, c], dJf[4, c], dJf[5, c]))
        dx0, dx1, dx2 = -a0 + rx[0], -a1 + rx[1], -a2 + rx[2]
        dy0, dy1, dy2 = -b0 + ry[0], -b1 + ry[1], -b2 + ry[2]
        # δ(dv_c) = −δx_c + δv × y_c + v × δy_c
        p0, p1, p2 = _cross(dv0, dv1, dv2, Y[0, c], Y[1, c], Y[2, c])
        s0, s1, s2 = _cross(v0, v1, v2, dy0, dy1, dy2)
        g0 = -dx0 + p0 + s0
        g1 = -dx1 + p1 + s1
        g2 = -dx2 + p2 + s2
        for r in range(2):
            dJ[r, c] = (
                dM[r, 0] * DV[0, c]
                + dM[r, 1] * DV[1, c]
                + dM[r, 2] * DV[2, c]
                + geo[7 + 3 * r] * g0
                + geo[8 + 3 * r] * g1
                + geo[9 + 3 * r] * g2
            )


@internal
def _rot_setup(place, u, Jf, w0, w1, w2, Y, geo):  # type: ignore[no-untyped-def]
    """Orientation rows at q: Y = Rᵀ Jω (3 × nv); ``geo`` = [w (3), Jlog₃(w) (9)]."""
    P = place[u]
    nv = Jf.shape[1]
    for c in range(nv):
        Y[0, c], Y[1, c], Y[2, c] = _mtv(P, (Jf[3, c], Jf[4, c], Jf[5, c]))
    geo[0] = w0
    geo[1] = w1
    geo[2] = w2
    Jl = jlog3_t((w0, w1, w2))
    for a in range(9):
        geo[3 + a] = Jl[a]


@internal
def _dww(d_alpha, alpha, wa, wb, dwa, dwb):  # type: ignore[no-untyped-def]
    """Entry (a, b) of δ(α w wᵀ) = δα w wᵀ + α (δw wᵀ + w δwᵀ)."""
    return d_alpha * wa * wb + alpha * (dwa * wb + wa * dwb)


@internal
def _rot_dJ(place, u, j, Y, geo, dJf, dJ, r):  # type: ignore[no-untyped-def]
    """∂/∂q_j of the rows J = Jlog₃(w) Rᵀ Jω of log₃(R*ᵀ R), into rows r..r+2 of ``dJ``.

    Jlog₃(w) = α w wᵀ + d I + ½ [w]×, d = (θ/2) cot(θ/2), α = (1 − d)/θ²
    (:func:`sotseq.fast.tasks.jlog3_t`, the same series below ``_PREC3``).
    """
    P = place[u]
    nv = Y.shape[1]
    w0, w1, w2 = geo[0], geo[1], geo[2]
    yj0, yj1, yj2 = Y[0, j], Y[1, j], Y[2, j]
    Jl = geo[3:12]
    dw0, dw1, dw2 = _mv(Jl, (yj0, yj1, yj2))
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

    # δJlog₃ = δα w wᵀ + α (δw wᵀ + w δwᵀ) + δd I + ½ [δw]×, row-major
    dJl = (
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
    for c in range(nv):
        y = (Y[0, c], Y[1, c], Y[2, c])
        # δ(Rᵀ Jω_c) = −(Rᵀ ω_j) × (Rᵀ Jω_c) + Rᵀ δJω_c
        x0, x1, x2 = _cross(yj0, yj1, yj2, y[0], y[1], y[2])
        rz = _mtv(P, (dJf[3, c], dJf[4, c], dJf[5, c]))
        a = _mv(dJl, y)
        b = _mv(Jl, (rz[0] - x0, rz[1] - x1, rz[2] - x2))
        dJ[r, c] = a[0] + b[0]
        dJ[r + 1, c] = a[1] + b[1]
        dJ[r + 2, c] = a[2] + b[2]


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


@njit(cache=True)
def velocity_at(tree, used_fids, T, objs, C, W, V, q, active, li, lf, beta, threshold):  # type: ignore[no-untyped-def]
    """q̇ of eq. (4) at ``q`` with the tasks of ``active`` in the stack (into ``V.qd``)."""
    update_frame_cache(tree, used_fids, q, C.oR, C.op, C.place, C.jac, np.bool_(True))
    for k in range(active.shape[0]):
        W.active[k] = active[k]
    st, _ = _compute_all(T, objs, C, W, q)
    if st != STATUS_OK:
        return st
    _solve(T.tasks, T.jidx, W.active, W.norms, W.E, W.JJ, V, li, lf, beta, threshold)
    return STATUS_OK


@njit(cache=True)
def tangent_kernel(  # type: ignore[no-untyped-def]
    tree,
    used_fids,
    T,
    objs,
    C,
    W,
    t,
    q_log,
    qd_log,
    act_log,
    li,
    lf,
    beta,
    threshold,
    gain_cols,
    slopes,
    corr_ptr,
    corr_col,
    corr_vec,
    req_ptr,
    req_kind,
    req_index,
    req_coef,
    req_row,
    req_vec,
    out,
    req_g,
):
    """Propagate Q_n = ∂q_n/∂x along a primal run and evaluate the requested derivatives.

    ``tree``, ``used_fids``, ``T``, ``objs``, ``C``, ``W`` are the encoded mission and
    workspaces of the compiled simulator; ``t``, ``q_log``, ``qd_log``, ``act_log`` the
    primal run (points, q, q̇, stack); ``li``, ``lf``, ``beta`` the gains, ``threshold``
    the rank threshold of the exact inverse; ``gain_cols`` (nt × 3) the column of λI,
    λF, β of each task in x (−1: fixed); ``slopes`` T_n = ∂t_n/∂x (N × n_x).
    ``corr_ptr``, ``corr_col``, ``corr_vec``: switching terms added to column
    ``corr_col`` of Q_n at point n (CSR over the points). ``req_ptr``, ``req_kind``,
    ``req_index``, ``req_coef``, ``req_row``, ``req_vec``: requests at each point (CSR),
    ``out[row] += coef · (derivative of kind, index)``; ``out`` (n_rows × n_x)
    accumulates them and ``req_g`` (n_req × nv) gets ∂‖e_k‖/∂q of each error request.

    Returns:
        (status, point): ``STATUS_OK`` or the first task error and where.
    """
    N = t.shape[0]
    nt = T.tasks.shape[0]
    nv = q_log.shape[1]
    nx = slopes.shape[1]
    tasks = T.tasks
    mmax = W.E.shape[1]
    Q = np.zeros((nv, nx))
    A = np.zeros((nv, nv))
    Bm = np.zeros((nv, nx))
    dV = np.zeros((nv, nx))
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
    dJf = np.zeros((6, nv))
    GX = np.zeros((nt, 3, nv))
    GY = np.zeros((nt, 3, nv))
    GDV = np.zeros((nt, 3, nv))
    geo = np.zeros((nt, 13))
    depends = np.zeros(nv, dtype=np.bool_)
    g = np.zeros(nv)
    yes = np.bool_(True)
    for n in range(N):
        for i in range(corr_ptr[n], corr_ptr[n + 1]):
            col = corr_col[i]
            for c in range(nv):
                Q[c, col] += corr_vec[i, c]
        q = q_log[n]
        update_frame_cache(tree, used_fids, q, C.oR, C.op, C.place, C.jac, yes)
        for k in range(nt):
            W.active[k] = act_log[n, k]
        st, _ = _compute_all(T, objs, C, W, q)
        if st != STATUS_OK:
            return st, n
        # -- the stack's levels and the primal solve --------------------------------------
        L = 0
        for k in range(nt):
            if W.active[k]:
                Lk[L] = k
                dims[L] = tasks[k].dim
                L += 1
        for c in range(nv):
            depends[c] = False
        for c in range(nv):
            g[c] = 0.0  # q̇ of the levels so far
        for i in range(L):
            k = Lk[i]
            tk = tasks[k]
            m = dims[i]
            for a in range(m):
                for c in range(nv):
                    LJ[i, a, c] = 0.0
            if tk.type == TASK_JOINTS:
                for a in range(m):
                    LJ[i, a, T.jidx[tk.jptr + a]] = 1.0
            else:
                for a in range(m):
                    for c in range(nv):
                        LJ[i, a, c] = W.JJ[k, a, c]
            for a in range(m):
                for c in range(nv):
                    if LJ[i, a, c] != 0.0:
                        depends[c] = True
            if tk.type == TASK_GAZE:  # at a point, or at a frame that does not move
                u = T.frames[tk.frame].u
                pt = (tk.pos[0], tk.pos[1], tk.pos[2])
                if tk.look >= 0:
                    _, pt = slot_pose(T.frames, objs, C.place, tk.look)
                _gaze_setup(tk, C.place, u, C.jac[u], pt, GX[i], GY[i], GDV[i], geo[i])
            elif tk.type != TASK_JOINTS and tk.row0 + m > 3:  # orientation rows
                u = T.frames[tk.frame].u
                r = 3 - tk.row0
                e = W.E[k]
                _rot_setup(C.place, u, C.jac[u], e[r], e[r + 1], e[r + 2], GX[i], geo[i])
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
        # -- A_n = ∂q̇/∂q, one state direction at a time -----------------------------------
        has_dJ = False
        for i in range(L):
            if tasks[Lk[i]].type != TASK_JOINTS:
                has_dJ = True
        for j in range(nv):
            if not depends[j] or L == 0:
                for c in range(nv):
                    A[c, j] = 0.0
                continue
            for i in range(L):
                k = Lk[i]
                tk = tasks[k]
                m = dims[i]
                if tk.type == TASK_JOINTS:
                    for a in range(m):
                        for c in range(nv):
                            dJ[i, a, c] = 0.0
                else:
                    u = T.frames[tk.frame].u
                    frame_hessian_column(C.jac[u], j, dJf)
                    if tk.type == TASK_GAZE:
                        _gaze_dJ(tk, C.place, u, j, GX[i], GY[i], GDV[i], geo[i], dJf, dJ[i])
                    else:  # frame task: position rows, then orientation rows
                        if tk.row0 == 0:  # Rbᵀ Jv, Rb the (fixed) reference frame's
                            Rb = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
                            if tk.ref >= 0:
                                Rb, _ = slot_pose(T.frames, objs, C.place, tk.ref)
                            for c in range(nv):
                                dJ[i, 0, c], dJ[i, 1, c], dJ[i, 2, c] = _mtv(
                                    Rb, (dJf[0, c], dJf[1, c], dJf[2, c])
                                )
                        if tk.row0 + m > 3:
                            _rot_dJ(C.place, u, j, GX[i], geo[i], dJf, dJ[i], 3 - tk.row0)
                nk = W.norms[k]
                dn = 0.0
                if nk > 0.0:
                    for a in range(m):
                        dn += W.E[k, a] * LJ[i, a, j]
                    dn /= nk
                dl = lam[i, 1] * dn
                for a in range(m):
                    db[i, a] = -dl * W.E[k, a] - lam[i, 0] * LJ[i, a, j]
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
                _jvp(L, dims, LJ, LA, LAp, Lu, Lw, Lz, Lvp, LJAp, LJN, dJ, db, False, dA, dv, wk)
                for c in range(nv):
                    Bm[c, col] += dv[c]
        # dV = A Q + B
        for c in range(nv):
            for x in range(nx):
                dV[c, x] = Bm[c, x]
        for j in range(nv):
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
            elif kind == REQUEST_DV:
                for x in range(nx):
                    out[row, x] += coef * dV[idx, x]
            else:
                if kind == REQUEST_ERROR:
                    k = idx
                    tk = tasks[k]
                    m = tk.dim
                    nk = W.norms[k]
                    for c in range(nv):
                        g[c] = 0.0
                    if nk > 0.0:
                        if tk.type == TASK_JOINTS:
                            for a in range(m):
                                g[T.jidx[tk.jptr + a]] += W.E[k, a] / nk
                        else:
                            st = task_error(
                                tasks, T.frames, objs, C.place, C.jac, k, yes, W.E, W.JJ, W.Jw
                            )
                            if st != STATUS_OK:
                                return st, n
                            for a in range(m):
                                for c in range(nv):
                                    g[c] += W.E[k, a] * W.JJ[k, a, c] / nk
                    for c in range(nv):
                        req_g[r, c] = g[c]
                else:
                    for c in range(nv):
                        g[c] = req_vec[idx, c]
                for c in range(nv):
                    gc = coef * g[c]
                    if gc != 0.0:
                        for x in range(nx):
                            out[row, x] += gc * Q[c, x]
        # -- the step -----------------------------------------------------------------------
        if n < N - 1:
            h = t[n + 1] - t[n]
            for c in range(nv):
                vc = qd_log[n, c]
                for x in range(nx):
                    Q[c, x] += h * dV[c, x] + (slopes[n + 1, x] - slopes[n, x]) * vc
    return STATUS_OK, -1
