"""Compiled (Numba) forward kinematics, frame Jacobians and SO(3) log, mirroring Pinocchio.

A :class:`KinematicTree` holds a Pinocchio model of 1-DOF revolute/prismatic joints as plain
NumPy arrays; the ``@njit`` functions below work on those arrays only (no jitclass, no Python
objects), so they can be called from other ``@njit`` code. Conventions follow Pinocchio
exactly: joint 0 is the universe, ``oR[i], op[i]`` are ``data.oMi[i]``, a frame placement is
``data.oMf[fid]`` and a frame Jacobian is ``pin.getFrameJacobian(..., LOCAL_WORLD_ALIGNED)``
(rows 0-2 linear velocity of the frame origin, rows 3-5 angular velocity, both in world axes).
Every function is tested against Pinocchio to 1e-10 (``tests/test_fast_kinematics.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numba import njit

from sotseq.errors import SotseqError

__all__ = [
    "KinematicTree",
    "build_tree",
    "compute_frame_jacobian",
    "compute_frame_placement",
    "forward_kinematics",
    "frame_jacobian",
    "frame_placement",
    "jlog3",
    "log3",
    "placements",
    "point_jacobian",
]

EPS = float(np.finfo(np.float64).eps)
#: Pinocchio's ``TaylorSeriesExpansion<double>::precision<2>()`` = eps^(1/3).
TAYLOR_PREC2 = EPS ** (1.0 / 3.0)
#: Pinocchio's ``TaylorSeriesExpansion<double>::precision<3>()`` = eps^(1/4).
TAYLOR_PREC3 = EPS ** (1.0 / 4.0)

_REVOLUTE_AXES = {"RX": 0, "RY": 1, "RZ": 2}
_PRISMATIC_AXES = {"PX": 0, "PY": 1, "PZ": 2}


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class KinematicTree:
    """A Pinocchio model of 1-DOF joints as plain (read-only, C-contiguous) NumPy arrays.

    Index ``j`` runs over Pinocchio's joints (``0`` is the universe, with an identity
    placement, a zero axis and ``idx_q = idx_v = -1``); index ``f`` over its frames.

    Attributes:
        parents: Parent joint of each joint, ``(njoints,)`` int64 (``parents[0] = 0``).
        placement_rotation: Rotation of ``model.jointPlacements[j]``, ``(njoints, 3, 3)``.
        placement_translation: Translation of ``model.jointPlacements[j]``, ``(njoints, 3)``.
        axis: Unit motion axis in the joint frame, ``(njoints, 3)``.
        is_prismatic: True for prismatic joints, False for revolute, ``(njoints,)`` bool.
        idx_q: Index of each joint in ``q``, ``(njoints,)`` int64.
        idx_v: Index of each joint in ``v`` (Jacobian column), ``(njoints,)`` int64.
        frame_parent: Parent joint of each frame, ``(nframes,)`` int64.
        frame_rotation: Rotation of each frame in its parent joint, ``(nframes, 3, 3)``.
        frame_translation: Translation of each frame in its parent joint, ``(nframes, 3)``.
        nq: Configuration size.
        nv: Velocity size.
    """

    parents: np.ndarray
    placement_rotation: np.ndarray
    placement_translation: np.ndarray
    axis: np.ndarray
    is_prismatic: np.ndarray
    idx_q: np.ndarray
    idx_v: np.ndarray
    frame_parent: np.ndarray
    frame_rotation: np.ndarray
    frame_translation: np.ndarray
    nq: int
    nv: int

    @property
    def njoints(self) -> int:
        """Number of joints, the universe included (Pinocchio's ``model.njoints``)."""
        return int(self.parents.shape[0])

    @property
    def nframes(self) -> int:
        """Number of frames (Pinocchio's ``model.nframes``)."""
        return int(self.frame_parent.shape[0])


def build_tree(model: pin.Model) -> KinematicTree:
    """Extract the kinematic arrays of a Pinocchio model of 1-DOF joints.

    Args:
        model: A model whose joints (the universe aside) are all revolute or prismatic:
            ``JointModelRX/RY/RZ/RevoluteUnaligned/PX/PY/PZ/PrismaticUnaligned``.

    Returns:
        The model's tree, frames included, with Pinocchio's joint and frame indices.

    Raises:
        SotseqError: A joint of another type (free-flyer, spherical, planar, mimic, ...),
            or an unaligned joint whose axis is not of unit norm.
    """
    nj = int(model.njoints)
    parents = np.zeros(nj, dtype=np.int64)
    rot = np.zeros((nj, 3, 3))
    trans = np.zeros((nj, 3))
    axis = np.zeros((nj, 3))
    prismatic = np.zeros(nj, dtype=np.bool_)
    idx_q = np.full(nj, -1, dtype=np.int64)
    idx_v = np.full(nj, -1, dtype=np.int64)
    rot[0] = np.eye(3)
    for j in range(1, nj):
        joint = model.joints[j]
        short = joint.shortname().replace("JointModel", "")
        if short in _REVOLUTE_AXES:
            axis[j, _REVOLUTE_AXES[short]] = 1.0
        elif short in _PRISMATIC_AXES:
            axis[j, _PRISMATIC_AXES[short]] = 1.0
            prismatic[j] = True
        elif short in ("RevoluteUnaligned", "PrismaticUnaligned"):
            a = np.asarray(joint.extract().axis, dtype=float).reshape(3)
            norm = float(np.linalg.norm(a))
            if not abs(norm - 1.0) <= 1e-9:
                # Pinocchio does not normalize it: its joint motion would not be rigid.
                raise SotseqError(
                    f"joint '{model.names[j]}' has an axis of norm {norm:.6g}; a unit axis "
                    "is required"
                )
            axis[j] = a / norm
            prismatic[j] = short == "PrismaticUnaligned"
        else:
            raise SotseqError(
                f"joint '{model.names[j]}' is of type {short}; the compiled kinematics "
                "support 1-DOF revolute and prismatic joints only"
            )
        if joint.nq != 1 or joint.nv != 1:  # pragma: no cover - implied by the types above
            raise SotseqError(f"joint '{model.names[j]}' is not 1-DOF")
        parents[j] = int(model.parents[j])
        if not 0 <= parents[j] < j:  # pragma: no cover - Pinocchio guarantees it
            raise SotseqError(f"joint '{model.names[j]}' comes before its parent")
        placement = model.jointPlacements[j]
        rot[j] = placement.rotation
        trans[j] = placement.translation
        idx_q[j] = int(joint.idx_q)
        idx_v[j] = int(joint.idx_v)

    nf = int(model.nframes)
    frame_parent = np.zeros(nf, dtype=np.int64)
    frame_rot = np.zeros((nf, 3, 3))
    frame_trans = np.zeros((nf, 3))
    for f, frame in enumerate(model.frames):
        frame_parent[f] = int(frame.parentJoint)
        frame_rot[f] = frame.placement.rotation
        frame_trans[f] = frame.placement.translation

    return KinematicTree(
        parents=_readonly(parents),
        placement_rotation=_readonly(rot),
        placement_translation=_readonly(trans),
        axis=_readonly(axis),
        is_prismatic=_readonly(prismatic),
        idx_q=_readonly(idx_q),
        idx_v=_readonly(idx_v),
        frame_parent=_readonly(frame_parent),
        frame_rotation=_readonly(frame_rot),
        frame_translation=_readonly(frame_trans),
        nq=int(model.nq),
        nv=int(model.nv),
    )


# ---------------------------------------------------------------------------------------
# Compiled core: plain arrays in, plain arrays out.
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def forward_kinematics(
    parents: np.ndarray,
    placement_rotation: np.ndarray,
    placement_translation: np.ndarray,
    axis: np.ndarray,
    is_prismatic: np.ndarray,
    idx_q: np.ndarray,
    q: np.ndarray,
    oR: np.ndarray,
    op: np.ndarray,
) -> None:
    """World placement of every joint, like ``pin.forwardKinematics`` -> ``data.oMi``.

    ``oMi[j] = oMi[parents[j]] * jointPlacements[j] * M_j(q[idx_q[j]])``, where ``M_j`` is a
    rotation about ``axis[j]`` (Rodrigues) or a translation along it.

    Args:
        parents: ``KinematicTree.parents``.
        placement_rotation: ``KinematicTree.placement_rotation``.
        placement_translation: ``KinematicTree.placement_translation``.
        axis: ``KinematicTree.axis``.
        is_prismatic: ``KinematicTree.is_prismatic``.
        idx_q: ``KinematicTree.idx_q``.
        q: Configuration, ``(nq,)``.
        oR: Output, world rotation of each joint, ``(njoints, 3, 3)``.
        op: Output, world position of each joint origin, ``(njoints, 3)``.
    """
    nj = parents.shape[0]
    for a in range(3):
        op[0, a] = 0.0
        for b in range(3):
            oR[0, a, b] = 1.0 if a == b else 0.0
    for j in range(1, nj):
        par = parents[j]
        qj = q[idx_q[j]]
        ux = axis[j, 0]
        uy = axis[j, 1]
        uz = axis[j, 2]
        # oMi = oMi[parent] * jointPlacement * M_j(q), without temporaries: first
        # oR[j] = oR[par] @ Rp and op[j] = op[par] + oR[par] @ tp ...
        for a in range(3):
            o0 = oR[par, a, 0]
            o1 = oR[par, a, 1]
            o2 = oR[par, a, 2]
            op[j, a] = (
                op[par, a]
                + o0 * placement_translation[j, 0]
                + o1 * placement_translation[j, 1]
                + o2 * placement_translation[j, 2]
            )
            for b in range(3):
                oR[j, a, b] = (
                    o0 * placement_rotation[j, 0, b]
                    + o1 * placement_rotation[j, 1, b]
                    + o2 * placement_rotation[j, 2, b]
                )
        # ... then the joint motion: op[j] += q oR[j] @ u, or oR[j] = oR[j] @ exp(q [u]x).
        if is_prismatic[j]:
            for a in range(3):
                op[j, a] += qj * (oR[j, a, 0] * ux + oR[j, a, 1] * uy + oR[j, a, 2] * uz)
        else:
            s = math.sin(qj)
            c = math.cos(qj)
            t = 1.0 - c
            j00 = c + t * ux * ux
            j01 = t * ux * uy - s * uz
            j02 = t * ux * uz + s * uy
            j10 = t * ux * uy + s * uz
            j11 = c + t * uy * uy
            j12 = t * uy * uz - s * ux
            j20 = t * ux * uz - s * uy
            j21 = t * uy * uz + s * ux
            j22 = c + t * uz * uz
            for a in range(3):
                m0 = oR[j, a, 0]
                m1 = oR[j, a, 1]
                m2 = oR[j, a, 2]
                oR[j, a, 0] = m0 * j00 + m1 * j10 + m2 * j20
                oR[j, a, 1] = m0 * j01 + m1 * j11 + m2 * j21
                oR[j, a, 2] = m0 * j02 + m1 * j12 + m2 * j22


@njit(cache=True)
def frame_placement(
    frame_parent: np.ndarray,
    frame_rotation: np.ndarray,
    frame_translation: np.ndarray,
    oR: np.ndarray,
    op: np.ndarray,
    fid: int,
) -> tuple[np.ndarray, np.ndarray]:
    """World placement of frame ``fid``, like ``data.oMf[fid]`` after ``updateFramePlacements``.

    Args:
        frame_parent: ``KinematicTree.frame_parent``.
        frame_rotation: ``KinematicTree.frame_rotation``.
        frame_translation: ``KinematicTree.frame_translation``.
        oR: Joint world rotations from :func:`forward_kinematics`.
        op: Joint world positions from :func:`forward_kinematics`.
        fid: Frame index (Pinocchio's).

    Returns:
        ``(R, p)``: the frame's world rotation ``(3, 3)`` and origin position ``(3,)``.
    """
    j = frame_parent[fid]
    R = np.empty((3, 3))
    p = np.empty(3)
    for a in range(3):
        o0 = oR[j, a, 0]
        o1 = oR[j, a, 1]
        o2 = oR[j, a, 2]
        p[a] = (
            op[j, a]
            + o0 * frame_translation[fid, 0]
            + o1 * frame_translation[fid, 1]
            + o2 * frame_translation[fid, 2]
        )
        for b in range(3):
            R[a, b] = (
                o0 * frame_rotation[fid, 0, b]
                + o1 * frame_rotation[fid, 1, b]
                + o2 * frame_rotation[fid, 2, b]
            )
    return R, p


@njit(cache=True)
def point_jacobian(
    parents: np.ndarray,
    axis: np.ndarray,
    is_prismatic: np.ndarray,
    idx_v: np.ndarray,
    oR: np.ndarray,
    op: np.ndarray,
    joint: int,
    point: np.ndarray,
    J: np.ndarray,
) -> None:
    """Jacobian of a point rigidly attached to joint ``joint``, in world-aligned axes.

    Rows 0-2 map ``v`` to the world velocity of the point (whose current world position is
    ``point``), rows 3-5 to the angular velocity of the body, in world axes: Pinocchio's
    ``LOCAL_WORLD_ALIGNED`` Jacobian of a frame at ``point`` on that joint. Only the joints
    from ``joint`` up to the root contribute; every other column is set to zero.

    Args:
        parents: ``KinematicTree.parents``.
        axis: ``KinematicTree.axis``.
        is_prismatic: ``KinematicTree.is_prismatic``.
        idx_v: ``KinematicTree.idx_v``.
        oR: Joint world rotations from :func:`forward_kinematics`.
        op: Joint world positions from :func:`forward_kinematics`.
        joint: The joint the point moves with (0: the universe, a zero Jacobian).
        point: World position of the point, ``(3,)``.
        J: Output, ``(6, nv)``.
    """
    _point_jacobian(
        parents, axis, is_prismatic, idx_v, oR, op, joint, point[0], point[1], point[2], J
    )


@njit(cache=True)
def _point_jacobian(
    parents: np.ndarray,
    axis: np.ndarray,
    is_prismatic: np.ndarray,
    idx_v: np.ndarray,
    oR: np.ndarray,
    op: np.ndarray,
    joint: int,
    px: float,
    py: float,
    pz: float,
    J: np.ndarray,
) -> None:
    """:func:`point_jacobian` with the point as three scalars (no array allocation)."""
    J[:, :] = 0.0
    j = joint
    while j > 0:
        col = idx_v[j]
        ux = axis[j, 0]
        uy = axis[j, 1]
        uz = axis[j, 2]
        wx = oR[j, 0, 0] * ux + oR[j, 0, 1] * uy + oR[j, 0, 2] * uz
        wy = oR[j, 1, 0] * ux + oR[j, 1, 1] * uy + oR[j, 1, 2] * uz
        wz = oR[j, 2, 0] * ux + oR[j, 2, 1] * uy + oR[j, 2, 2] * uz
        if is_prismatic[j]:
            J[0, col] = wx
            J[1, col] = wy
            J[2, col] = wz
        else:
            dx = px - op[j, 0]
            dy = py - op[j, 1]
            dz = pz - op[j, 2]
            J[0, col] = wy * dz - wz * dy
            J[1, col] = wz * dx - wx * dz
            J[2, col] = wx * dy - wy * dx
            J[3, col] = wx
            J[4, col] = wy
            J[5, col] = wz
        j = parents[j]


@njit(cache=True)
def frame_jacobian(
    parents: np.ndarray,
    axis: np.ndarray,
    is_prismatic: np.ndarray,
    idx_v: np.ndarray,
    frame_parent: np.ndarray,
    frame_translation: np.ndarray,
    oR: np.ndarray,
    op: np.ndarray,
    fid: int,
    J: np.ndarray,
) -> None:
    """Frame Jacobian in Pinocchio's ``LOCAL_WORLD_ALIGNED`` convention.

    Equal to ``pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)`` after
    ``pin.computeJointJacobians(model, data, q)`` and ``pin.updateFramePlacements``: rows 0-2
    give the world velocity of the frame origin, rows 3-5 the angular velocity, both in world
    axes.

    Args:
        parents: ``KinematicTree.parents``.
        axis: ``KinematicTree.axis``.
        is_prismatic: ``KinematicTree.is_prismatic``.
        idx_v: ``KinematicTree.idx_v``.
        frame_parent: ``KinematicTree.frame_parent``.
        frame_translation: ``KinematicTree.frame_translation``.
        oR: Joint world rotations from :func:`forward_kinematics`.
        op: Joint world positions from :func:`forward_kinematics`.
        fid: Frame index (Pinocchio's).
        J: Output, ``(6, nv)``; fully overwritten.
    """
    j = frame_parent[fid]
    tx = frame_translation[fid, 0]
    ty = frame_translation[fid, 1]
    tz = frame_translation[fid, 2]
    px = op[j, 0] + oR[j, 0, 0] * tx + oR[j, 0, 1] * ty + oR[j, 0, 2] * tz
    py = op[j, 1] + oR[j, 1, 0] * tx + oR[j, 1, 1] * ty + oR[j, 1, 2] * tz
    pz = op[j, 2] + oR[j, 2, 0] * tx + oR[j, 2, 1] * ty + oR[j, 2, 2] * tz
    _point_jacobian(parents, axis, is_prismatic, idx_v, oR, op, j, px, py, pz, J)


@njit(cache=True)
def theta_axis(i0: int, val: float, R: np.ndarray) -> tuple[float, np.ndarray]:
    """Pinocchio's ``internal::compute_theta_axis<i0>`` (log3 near pi)."""
    i1 = (i0 + 1) % 3
    i2 = (i0 + 2) % 3
    sign = 1.0 if R[i2, i1] >= R[i1, i2] else -1.0
    s = math.sqrt(val + EPS + EPS * EPS) * sign
    ax = np.empty(3)
    ax[i0] = s / 2.0
    ax[i1] = 1.0 / (2.0 * s) * (R[i1, i0] + R[i0, i1])
    ax[i2] = 1.0 / (2.0 * s) * (R[i2, i0] + R[i0, i2])
    w = 1.0 / (2.0 * s) * (R[i2, i1] - R[i1, i2])
    norm = math.sqrt(ax[0] * ax[0] + ax[1] * ax[1] + ax[2] * ax[2])
    angle = 2.0 * math.atan2(norm, w)
    return angle, ax / norm


@njit(cache=True)
def log3(R: np.ndarray) -> np.ndarray:
    """Logarithm of a rotation matrix, like ``pin.log3`` (same branches and expansions).

    Args:
        R: Rotation matrix ``(3, 3)`` (re-orthonormalized first, as Pinocchio does).

    Returns:
        The rotation vector ``w`` ``(3,)``, ``|w|`` in ``[0, pi]``.
    """
    # renormalize_rotation_matrix
    Rn = np.empty((3, 3))
    n0 = math.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2 + R[2, 0] ** 2)
    n1 = math.sqrt(R[0, 1] ** 2 + R[1, 1] ** 2 + R[2, 1] ** 2)
    c0 = R[:, 0] / n0
    c1 = R[:, 1] / n1
    c2 = np.cross(c0, c1)
    c0 = np.cross(c1, c2)
    Rn[:, 0] = c0
    Rn[:, 1] = c1
    Rn[:, 2] = c2

    tr = Rn[0, 0] + Rn[1, 1] + Rn[2, 2]
    cos_value = (tr - 1.0) / 2.0
    w = np.empty(3)
    if cos_value < -1.0 + TAYLOR_PREC2:
        # Singular case, theta close to pi.
        best = 0
        v0 = 2.0 * Rn[0, 0] - tr + 1.0
        v1 = 2.0 * Rn[1, 1] - tr + 1.0
        v2 = 2.0 * Rn[2, 2] - tr + 1.0
        if v0 >= v1:
            best = 0 if v0 >= v2 else 2
        else:
            best = 1 if v1 >= v2 else 2
        val = v0 if best == 0 else (v1 if best == 1 else v2)
        theta, ax = theta_axis(best, val, Rn)
        for k in range(3):
            w[k] = theta * ax[k]
        return w
    if tr <= 3.0 - TAYLOR_PREC2:
        if tr >= -1.0 + TAYLOR_PREC2:
            theta = math.acos(cos_value)
        else:
            theta = math.pi - math.sqrt(2.0 * (1.0 - cos_value) + EPS * EPS)
    else:
        theta = math.sqrt(2.0 * (1.0 - cos_value) + EPS * EPS)
    a0 = 0.5 * (Rn[2, 1] - Rn[1, 2])
    a1 = 0.5 * (Rn[0, 2] - Rn[2, 0])
    a2 = 0.5 * (Rn[1, 0] - Rn[0, 1])
    if theta >= TAYLOR_PREC2:
        t = theta / math.sin(theta)
    else:
        n2 = a0 * a0 + a1 * a1 + a2 * a2
        t = 1.0 + n2 / 6.0 + n2 * n2 * 3.0 / 40.0
    w[0] = t * a0
    w[1] = t * a1
    w[2] = t * a2
    return w


@njit(cache=True)
def jlog3(w: np.ndarray) -> np.ndarray:
    """Jacobian of ``log3`` at ``R = exp3(w)``, like ``pin.Jlog3(R)``.

    Same formula and Taylor branch (``|w| < eps^(1/4)``) as Pinocchio, with ``theta = |w|``.
    For ``1e-4 < |w| < 1e-2`` this is more accurate than ``pin.Jlog3``, whose ``1 - cos``
    loses up to ~1e-8 there; elsewhere both agree to ~1e-15.

    Args:
        w: Rotation vector ``(3,)`` with ``|w|`` in ``[0, pi]`` (e.g. :func:`log3`'s output).

    Returns:
        ``Jlog`` ``(3, 3)``, mapping the local tangent of SO(3) at ``R`` to the tangent at the
        identity.
    """
    theta = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    if theta < TAYLOR_PREC3:
        alpha = 1.0 / 12.0 + theta * theta / 720.0
        diag = 0.5 * (2.0 - theta * theta / 6.0)
    else:
        # Pinocchio writes sin/(1 - cos); cot(theta/2) is the same value without the
        # cancellation of 1 - cos near 0 (which costs Pinocchio ~eps/theta^2 of accuracy).
        half_theta_cot = 0.5 * theta / math.tan(0.5 * theta)
        alpha = (1.0 - half_theta_cot) / (theta * theta)
        diag = half_theta_cot
    J = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            J[a, b] = alpha * w[a] * w[b]
        J[a, a] += diag
    hx = 0.5 * w[0]
    hy = 0.5 * w[1]
    hz = 0.5 * w[2]
    J[0, 1] -= hz
    J[0, 2] += hy
    J[1, 0] += hz
    J[1, 2] -= hx
    J[2, 0] -= hy
    J[2, 1] += hx
    return J


# ---------------------------------------------------------------------------------------
# Python convenience wrappers.
# ---------------------------------------------------------------------------------------


def placements(tree: KinematicTree, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World placements of every joint at ``q`` (Pinocchio's ``data.oMi``).

    Args:
        tree: The robot's kinematic tree.
        q: Configuration, ``(nq,)``.

    Returns:
        ``(oR, op)``: rotations ``(njoints, 3, 3)`` and origins ``(njoints, 3)``.
    """
    qa = np.ascontiguousarray(q, dtype=np.float64)
    if qa.shape != (tree.nq,):
        raise SotseqError(f"q has shape {qa.shape}, expected ({tree.nq},)")
    oR = np.empty((tree.njoints, 3, 3))
    op = np.empty((tree.njoints, 3))
    forward_kinematics(
        tree.parents,
        tree.placement_rotation,
        tree.placement_translation,
        tree.axis,
        tree.is_prismatic,
        tree.idx_q,
        qa,
        oR,
        op,
    )
    return oR, op


def _check_frame(tree: KinematicTree, fid: int) -> int:
    f = int(fid)
    if not 0 <= f < tree.nframes:
        raise SotseqError(f"frame index {fid} out of range [0, {tree.nframes})")
    return f


def compute_frame_placement(
    tree: KinematicTree, q: np.ndarray, fid: int
) -> tuple[np.ndarray, np.ndarray]:
    """World placement of frame ``fid`` at ``q`` (Pinocchio's ``data.oMf[fid]``).

    Args:
        tree: The robot's kinematic tree.
        q: Configuration, ``(nq,)``.
        fid: Frame index (``model.getFrameId(name)``).

    Returns:
        ``(R, p)``: rotation ``(3, 3)`` and origin ``(3,)``.
    """
    f = _check_frame(tree, fid)
    oR, op = placements(tree, q)
    R, p = frame_placement(
        tree.frame_parent, tree.frame_rotation, tree.frame_translation, oR, op, f
    )
    return R, p


def compute_frame_jacobian(tree: KinematicTree, q: np.ndarray, fid: int) -> np.ndarray:
    """Frame Jacobian at ``q`` in Pinocchio's ``LOCAL_WORLD_ALIGNED`` convention.

    Args:
        tree: The robot's kinematic tree.
        q: Configuration, ``(nq,)``.
        fid: Frame index (``model.getFrameId(name)``).

    Returns:
        ``J`` ``(6, nv)``: rows 0-2 linear velocity of the frame origin, rows 3-5 angular
        velocity, in world axes.
    """
    f = _check_frame(tree, fid)
    oR, op = placements(tree, q)
    J = np.empty((6, tree.nv))
    frame_jacobian(
        tree.parents,
        tree.axis,
        tree.is_prismatic,
        tree.idx_v,
        tree.frame_parent,
        tree.frame_translation,
        oR,
        op,
        f,
        J,
    )
    return J
