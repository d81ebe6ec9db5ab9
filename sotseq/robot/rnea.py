"""Compiled inverse dynamics (RNEA) over a whole run, held to Pinocchio's ``pin.rnea``.

τ(q, q̇, q̈) of a model of 1-DOF joints (:class:`~sotseq.robot.kinematics.KinematicTree`)
at many points in one compiled call, instead of one Python call of ``pin.rnea`` per point.
The recursion is Featherstone's RNEA written in the world frame: with S_j the joint's
motion axis at the world origin (a Plücker vector: (p_j × u_j, u_j) for a revolute joint
through p_j, (u_j, 0) for a prismatic one),

- forward: v_j = v_λ(j) + S_j q̇_j; a_j = a_λ(j) + S_j q̈_j + v_j ×ₘ S_j q̇_j, with
  a_0 = −g (gravity as a fictitious acceleration of the base);
- f_j = I_j a_j + v_j ×_f I_j v_j (I_j the body's spatial inertia in world axes);
- backward: τ_j = S_jᵀ f_j, f_λ(j) += f_j.

``tests/test_dynamics.py`` holds it to ``pin.rnea`` on random states, loads included.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numba import njit

from sotseq.robot.kinematics import KinematicTree, forward_kinematics

__all__ = ["body_inertias", "rnea_points"]


def body_inertias(inertias: list[pin.Inertia]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each joint's body as arrays, from Pinocchio ``Inertia`` objects.

    Returns:
        Mass (nj,), centre of mass in the joint frame (nj, 3), rotational inertia about
        it (nj, 3, 3).
    """
    mass = np.array([float(i.mass) for i in inertias])
    lever = np.array([np.asarray(i.lever, dtype=float) for i in inertias]).reshape(-1, 3)
    rot = np.array([np.asarray(i.inertia, dtype=float) for i in inertias]).reshape(-1, 3, 3)
    return mass, lever, rot


@njit(cache=True)
def _inertia_times(m, c, R, Ic, x, out):  # type: ignore[no-untyped-def]
    """``out`` = I x, the body's spatial inertia times a motion x = (x_lin, x_ang).

    I x = (h, R I_c Rᵀ x_ang + c × h), h = m (x_lin − c × x_ang), with c the centre of
    mass in the world and x_lin taken at the world origin.
    """
    w0, w1, w2 = x[3], x[4], x[5]
    h0 = m * (x[0] - (c[1] * w2 - c[2] * w1))
    h1 = m * (x[1] - (c[2] * w0 - c[0] * w2))
    h2 = m * (x[2] - (c[0] * w1 - c[1] * w0))
    # y = Rᵀ w, z = I_c y, R z
    y0 = R[0, 0] * w0 + R[1, 0] * w1 + R[2, 0] * w2
    y1 = R[0, 1] * w0 + R[1, 1] * w1 + R[2, 1] * w2
    y2 = R[0, 2] * w0 + R[1, 2] * w1 + R[2, 2] * w2
    z0 = Ic[0, 0] * y0 + Ic[0, 1] * y1 + Ic[0, 2] * y2
    z1 = Ic[1, 0] * y0 + Ic[1, 1] * y1 + Ic[1, 2] * y2
    z2 = Ic[2, 0] * y0 + Ic[2, 1] * y1 + Ic[2, 2] * y2
    out[0], out[1], out[2] = h0, h1, h2
    out[3] = R[0, 0] * z0 + R[0, 1] * z1 + R[0, 2] * z2 + (c[1] * h2 - c[2] * h1)
    out[4] = R[1, 0] * z0 + R[1, 1] * z1 + R[1, 2] * z2 + (c[2] * h0 - c[0] * h2)
    out[5] = R[2, 0] * z0 + R[2, 1] * z1 + R[2, 2] * z2 + (c[0] * h1 - c[1] * h0)


@njit(cache=True)
def _rnea_kernel(  # type: ignore[no-untyped-def]
    parents, prot, ptra, axis, is_prismatic, idx_q, idx_v,
    mass, lever, inertia, gravity, q, v, a, tau,
):  # fmt: skip
    nj = parents.shape[0]
    oR = np.empty((nj, 3, 3))
    op = np.empty((nj, 3))
    S = np.zeros((nj, 6))  # motion axis: (linear at the world origin, angular)
    V = np.zeros((nj, 6))
    A = np.zeros((nj, 6))
    F = np.zeros((nj, 6))
    c = np.empty(3)
    Ia = np.empty(6)
    Iv = np.empty(6)
    for n in range(q.shape[0]):
        forward_kinematics(parents, prot, ptra, axis, is_prismatic, idx_q, q[n], oR, op)
        for k in range(3):
            A[0, k] = -gravity[k]
        for j in range(1, nj):
            p = parents[j]
            qd = v[n, idx_v[j]]
            qdd = a[n, idx_v[j]]
            R = oR[j]
            u0 = R[0, 0] * axis[j, 0] + R[0, 1] * axis[j, 1] + R[0, 2] * axis[j, 2]
            u1 = R[1, 0] * axis[j, 0] + R[1, 1] * axis[j, 1] + R[1, 2] * axis[j, 2]
            u2 = R[2, 0] * axis[j, 0] + R[2, 1] * axis[j, 1] + R[2, 2] * axis[j, 2]
            if is_prismatic[j]:
                s0, s1, s2, s3, s4, s5 = u0, u1, u2, 0.0, 0.0, 0.0
            else:
                x, y, z = op[j, 0], op[j, 1], op[j, 2]
                s0, s1, s2 = y * u2 - z * u1, z * u0 - x * u2, x * u1 - y * u0
                s3, s4, s5 = u0, u1, u2
            S[j, 0], S[j, 1], S[j, 2], S[j, 3], S[j, 4], S[j, 5] = s0, s1, s2, s3, s4, s5
            v0 = V[p, 0] + s0 * qd
            v1 = V[p, 1] + s1 * qd
            v2 = V[p, 2] + s2 * qd
            w0 = V[p, 3] + s3 * qd
            w1 = V[p, 4] + s4 * qd
            w2 = V[p, 5] + s5 * qd
            V[j, 0], V[j, 1], V[j, 2], V[j, 3], V[j, 4], V[j, 5] = v0, v1, v2, w0, w1, w2
            # a_j = a_p + S q̈ + (v_j ×ₘ S) q̇, (v, w) ×ₘ (s, t) = (w × s + v × t, w × t)
            A[j, 0] = A[p, 0] + s0 * qdd + (w1 * s2 - w2 * s1 + v1 * s5 - v2 * s4) * qd
            A[j, 1] = A[p, 1] + s1 * qdd + (w2 * s0 - w0 * s2 + v2 * s3 - v0 * s5) * qd
            A[j, 2] = A[p, 2] + s2 * qdd + (w0 * s1 - w1 * s0 + v0 * s4 - v1 * s3) * qd
            A[j, 3] = A[p, 3] + s3 * qdd + (w1 * s5 - w2 * s4) * qd
            A[j, 4] = A[p, 4] + s4 * qdd + (w2 * s3 - w0 * s5) * qd
            A[j, 5] = A[p, 5] + s5 * qdd + (w0 * s4 - w1 * s3) * qd
            for k in range(3):
                c[k] = (
                    op[j, k] + R[k, 0] * lever[j, 0] + R[k, 1] * lever[j, 1] + R[k, 2] * lever[j, 2]
                )
            _inertia_times(mass[j], c, R, inertia[j], A[j], Ia)
            _inertia_times(mass[j], c, R, inertia[j], V[j], Iv)
            # f = I a + v ×_f I v, (v, w) ×_f (h, L) = (w × h, w × L + v × h)
            F[j, 0] = Ia[0] + w1 * Iv[2] - w2 * Iv[1]
            F[j, 1] = Ia[1] + w2 * Iv[0] - w0 * Iv[2]
            F[j, 2] = Ia[2] + w0 * Iv[1] - w1 * Iv[0]
            F[j, 3] = Ia[3] + w1 * Iv[5] - w2 * Iv[4] + v1 * Iv[2] - v2 * Iv[1]
            F[j, 4] = Ia[4] + w2 * Iv[3] - w0 * Iv[5] + v2 * Iv[0] - v0 * Iv[2]
            F[j, 5] = Ia[5] + w0 * Iv[4] - w1 * Iv[3] + v0 * Iv[1] - v1 * Iv[0]
        for j in range(nj - 1, 0, -1):
            s = 0.0
            for k in range(6):
                s += S[j, k] * F[j, k]
            tau[n, idx_v[j]] = s
            p = parents[j]
            if p > 0:
                for k in range(6):
                    F[p, k] += F[j, k]


def rnea_points(
    tree: KinematicTree,
    inertias: tuple[np.ndarray, np.ndarray, np.ndarray],
    gravity: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
) -> np.ndarray:
    """τ = RNEA(q_n, q̇_n, q̈_n) at every row n, (N, nv) [N m or N], as ``pin.rnea``.

    Args:
        tree: The model's kinematic tree (:func:`~sotseq.robot.kinematics.build_tree`).
        inertias: Each joint's body, from :func:`body_inertias`.
        gravity: The model's gravity, linear part (``model.gravity.linear``) [m/s²].
        q: Configurations, (N, nq).
        v: Velocities, (N, nv).
        a: Accelerations, (N, nv).
    """
    q = np.ascontiguousarray(q, dtype=float)
    tau = np.zeros((q.shape[0], tree.nv))
    mass, lever, rot = inertias
    _rnea_kernel(
        tree.parents, tree.placement_rotation, tree.placement_translation, tree.axis,
        tree.is_prismatic, tree.idx_q, tree.idx_v, mass, lever, rot,
        np.asarray(gravity, dtype=float), q,
        np.ascontiguousarray(v, dtype=float), np.ascontiguousarray(a, dtype=float), tau,
    )  # fmt: skip
    return tau
