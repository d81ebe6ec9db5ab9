"""Compiled hierarchical solve, eq. (4), twin of :func:`~sotseq.control.stack.hierarchical_solve`.

The least-squares inverse is exact, with the same absolute rank threshold
(:data:`sotseq.control.stack.RANK_THRESHOLD`). It comes from an SVD: one-sided (Hestenes) Jacobi on
the rows of ``J P`` for tasks of up to :data:`JACOBI_MAX_ROWS` rows, LAPACK's (through
``np.linalg.svd``) for larger ones. One-sided Jacobi has the high relative accuracy of the
SVD (small singular values included), needs no allocation, and for the 1–6 rows of a task
costs far less than a LAPACK call.

With the rows orthogonalized, ``G (J P) = B`` (``G`` orthogonal, rows ``b_i`` of ``B``
orthogonal, ``σ_i = ‖b_i‖``), so ``(J P)⁺ r = Σ b_i (g_i · r) / σ_i²`` and
``(J P)⁺ (J P) = Σ v_i v_iᵀ`` with ``v_i = b_i / σ_i``, over ``σ_i > threshold``. The
projector ``P = I − Σ v vᵀ`` is kept as its removed directions ``v`` (orthonormal): ``J P``
costs ``m · r · nv`` instead of ``m · nv²``, and no ``nv × nv`` update is needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit

from sotseq._jit import internal
from sotseq.control.stack import RANK_THRESHOLD
from sotseq.errors import SotseqError

__all__ = [
    "JACOBI_MAX_ROWS",
    "hierarchical_solve_fast",
    "jacobi_rows",
    "level_update",
    "project_rows",
]

#: Tasks with more rows than this use LAPACK's SVD instead of one-sided Jacobi.
JACOBI_MAX_ROWS = 8
#: One-sided Jacobi stops when every pair of rows has |cos| below this.
_JACOBI_TOL = 1e-15
_JACOBI_SWEEPS = 60


@njit(cache=True, error_model="numpy")
def jacobi_rows(B, m, G):  # type: ignore[no-untyped-def]
    """Orthogonalize the first ``m`` rows of ``B`` in place by plane rotations.

    On return ``B[:m] = G[:m, :m] · B0[:m]`` with ``G`` orthogonal and the rows of ``B``
    mutually orthogonal (to ~1e-15 relative): the singular values of ``B0[:m]`` are the row
    norms, its right singular vectors the normalized rows, its left ones the rows of ``G``.

    Returns:
        The number of sweeps done.
    """
    n = B.shape[1]
    for a in range(m):
        for b in range(m):
            G[a, b] = 1.0 if a == b else 0.0
    sweep = 0
    while sweep < _JACOBI_SWEEPS:
        sweep += 1
        rotated = False
        for p in range(m - 1):
            for q in range(p + 1, m):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for c in range(n):
                    x = B[p, c]
                    y = B[q, c]
                    alpha += x * x
                    beta += y * y
                    gamma += x * y
                if gamma == 0.0 or abs(gamma) <= _JACOBI_TOL * math.sqrt(alpha * beta):
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = 1.0 / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                if zeta < 0.0:
                    t = -t
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for c in range(n):
                    x = B[p, c]
                    y = B[q, c]
                    B[p, c] = cs * x - sn * y
                    B[q, c] = sn * x + cs * y
                for c in range(m):
                    x = G[p, c]
                    y = G[q, c]
                    G[p, c] = cs * x - sn * y
                    G[q, c] = sn * x + cs * y
        if not rotated:
            break
    return sweep


@internal
def project_rows(Jt, m, Vb, nb):  # type: ignore[no-untyped-def]
    """``Jt[:m] ← Jt[:m] P`` with ``P = I − Vbᵀ Vb``, the rows of ``Vb[:nb]`` orthonormal.

    ``P`` is the reference's projector ``P_{i−1}`` (Baerlocher and Boulic): the previous
    levels removed ``(J P)⁺ (J P) = Σ v vᵀ`` from it, and their ``v`` are the rows of
    ``Vb``. Applied row by row (modified Gram–Schmidt).
    """
    nv = Jt.shape[1]
    for a in range(m):
        for j in range(nb):
            d = 0.0
            for c in range(nv):
                d += Jt[a, c] * Vb[j, c]
            if d != 0.0:
                for c in range(nv):
                    Jt[a, c] -= d * Vb[j, c]


@internal
def level_update(Jt, m, r, qd, Vb, nb, extend_basis, threshold, G, sig2):  # type: ignore[no-untyped-def]
    """One level of eq. (4): ``qd += (J P)⁺ r``, and the new directions of ``P``.

    Args:
        Jt: ``J P`` in its first ``m`` rows (overwritten).
        m: Rows of the task.
        r: ``ė* − J q̇`` (m,).
        qd: Joint velocity, updated in place.
        Vb: Orthonormal rows removed from the projector so far (nv, nv).
        nb: Number of rows of ``Vb`` in use.
        extend_basis: Whether a lower-priority task follows (then the right singular
            vectors above the threshold are appended to ``Vb``).
        threshold: Absolute rank threshold.
        G: Workspace, at least (m, m).
        sig2: Workspace, at least (m,).

    Returns:
        The new ``nb``.
    """
    nv = Jt.shape[1]
    if m <= JACOBI_MAX_ROWS:
        jacobi_rows(Jt, m, G)
        for i in range(m):
            s2 = 0.0
            for c in range(nv):
                s2 += Jt[i, c] * Jt[i, c]
            sig2[i] = s2
    else:
        U, s, Vt = np.linalg.svd(np.ascontiguousarray(Jt[:m]), full_matrices=False)
        k = s.shape[0]
        for i in range(m):
            if i < k:
                sig2[i] = s[i] * s[i]
                for c in range(nv):
                    Jt[i, c] = s[i] * Vt[i, c]
                for c in range(m):
                    G[i, c] = U[c, i]
            else:
                sig2[i] = 0.0
    for i in range(m):
        s2 = sig2[i]
        sigma = math.sqrt(s2)
        if not sigma > threshold:
            continue
        coef = 0.0
        for a in range(m):
            coef += G[i, a] * r[a]
        coef /= s2
        for c in range(nv):
            qd[c] += coef * Jt[i, c]
        if extend_basis:
            for c in range(nv):
                Vb[nb, c] = Jt[i, c] / sigma
            nb += 1
    return nb


@njit(cache=True)
def _solve_dense(Js, refs, dims, threshold, qd):  # type: ignore[no-untyped-def]
    n_tasks = dims.shape[0]
    nv = qd.shape[0]
    qd[:] = 0.0
    Vb = np.zeros((nv, nv))
    nb = 0
    mmax = Js.shape[1]
    Jt = np.empty((mmax, nv))
    r = np.empty(mmax)
    G = np.empty((mmax, mmax))
    sig2 = np.empty(mmax)
    for i in range(n_tasks):
        m = dims[i]
        for a in range(m):
            acc = 0.0
            for c in range(nv):
                acc += Js[i, a, c] * qd[c]
            r[a] = refs[i, a] - acc
            for c in range(nv):
                Jt[a, c] = Js[i, a, c]
        project_rows(Jt, m, Vb, nb)
        nb = level_update(Jt, m, r, qd, Vb, nb, i < n_tasks - 1, threshold, G, sig2)


def hierarchical_solve_fast(
    jacobians: Sequence[np.ndarray],
    references: Sequence[np.ndarray],
    *,
    threshold: float = RANK_THRESHOLD,
) -> np.ndarray:
    """Compiled :func:`sotseq.control.stack.hierarchical_solve` (exact inverse, no damping).

    Args:
        jacobians: J_i, highest priority first, each (m_i × nv).
        references: ė*_i, each (m_i,).
        threshold: Rank threshold of the exact inverse.

    Returns:
        q̇ (nv,).
    """
    if len(jacobians) != len(references):
        raise SotseqError("one reference per Jacobian is needed")
    if not jacobians:
        raise SotseqError("at least one task is needed")
    nv = int(np.asarray(jacobians[0]).shape[1])
    dims = np.array([np.asarray(J).shape[0] for J in jacobians], dtype=np.int64)
    mmax = max(int(dims.max()), 1)
    Js = np.zeros((len(jacobians), mmax, nv))
    refs = np.zeros((len(jacobians), mmax))
    for i, (J, ref) in enumerate(zip(jacobians, references, strict=True)):
        Js[i, : dims[i]] = J
        refs[i, : dims[i]] = np.asarray(ref, dtype=float).reshape(-1)
    qd = np.zeros(nv)
    _solve_dense(Js, refs, dims, float(threshold), qd)
    return qd
