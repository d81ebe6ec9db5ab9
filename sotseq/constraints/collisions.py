"""Collision constraints reduced to c_V with few exact coal queries.

The reference :class:`~sotseq.constraints.evaluate.CollisionModel` computes, at every integration
point, c(t) = max over (link geometry, object) pairs of (margin − coal distance), then
:func:`~sotseq.constraints.evaluate.reduce_semi_infinite` keeps only a few of those values: the
largest one when the constraint always holds, else the weighted sum of the positive ones.
:class:`FastCollisionModel` gives the same c_V values (bit for bit: the very same coal
calls on the very same transforms, at the points that matter) while querying coal at few
points:

1. A cheap lower bound lb(t) ≤ d(t) of every pair's signed distance, at every point at
   once (compiled, one pass over the points). The link geometry (its convex hull) is
   enclosed in a bounding sphere and an oriented bounding box (OBB), placed by the compiled
   forward kinematics; the object is its own primitive (a cylinder: its bounding capsule).
   lb is the best of the sphere's exact signed distance to the primitive and a few
   separating-axis gaps of the OBB and the primitive. Both enclose the hull, so either
   bound is below the hull's signed distance, penetration depth included. The same pass
   sums a swept length per pair (how far any point of the hull and of the object moved),
   so that |d(n) − d(m)| ≤ |sweep(n) − sweep(m)|.
2. c_ub(t) = max over pairs (margin − lb) ≥ c(t). Where c_ub > 0 the constraint may be
   violated: c is computed there, exactly when it is > 0. When it is not violated over a
   mask, c_V is the largest c, found best-first: points in decreasing c_ub, stopping once
   the next c_ub is no larger than the best exact c so far. Inside a point, pairs go in
   decreasing bound too, and a pair whose bound cannot beat the value so far is never
   queried.
3. Before a point is queried its bound is tightened, in compiled code: by the Lipschitz
   bound from the nearest evaluated points (their distances less coal's error, plus the
   swept length in between), then by separating-axis gaps computed on the hull's own
   vertices, along the separating directions coal returned at those points (near-optimal
   for small motions) or, the first time, along the object's axes. A point whose bound is
   not above the value to beat is passed over without a query.
4. A run of points where a pair's state is bit-for-bit the same (joint coordinates up its
   chain, object pose) has one coal value: only its first point is a candidate.

Exact distances go through Pinocchio's forward kinematics and the reference model's own
hulls, shapes, request and transform arithmetic, so they equal the reference's values.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin
from numba import njit

from sotseq.constraints.evaluate import CollisionModel, step_weights
from sotseq.errors import SotseqError
from sotseq.mission.model import Mission
from sotseq.robot.kinematics import KinematicTree, forward_kinematics
from sotseq.simulation.result import SimulationResult
from sotseq.simulation.resume import Kept, shared_rows

__all__ = [
    "COAL_ABSOLUTE_ERROR",
    "COAL_RELATIVE_ERROR",
    "LOWER_BOUND_SLACK",
    "CollisionStats",
    "FastCollisionModel",
]

#: Subtracted from every lower bound [m]: covers the round-off of the compiled kinematics
#: (~1e-15 m) and coal's own underestimates (~5e-11 m seen between boxes; against Talos'
#: hulls coal was never below its converged value) many times over.
LOWER_BOUND_SLACK = 1e-7

#: How much coal may overstate a distance d [m]: COAL_ABSOLUTE_ERROR + COAL_RELATIVE_ERROR
#: × |d|. Its GJK and EPA stop at a relative gap of 1e-6, from above: against its converged
#: value (tolerances 1e-14), on Talos' hulls and every object primitive, coal's distance was
#: never below, and above by at most 1.8e-6 m (1.5e-6 × d) and 8e-7 m near contact. Used by
#: the Lipschitz bounds in time (a distance at one point bounds it at the neighbouring ones).
COAL_ABSOLUTE_ERROR = 1e-5
COAL_RELATIVE_ERROR = 1e-5

#: Points evaluated between two calls of the compiled walk, when summing violations.
_BATCH = 32

# Object primitive codes for the compiled bound (a cylinder is bounded by its capsule).
_BOX, _SPHERE, _CAPSULE, _UNKNOWN = 0, 1, 2, -1


@dataclass
class CollisionStats:
    """What the last :meth:`FastCollisionModel.reduced` call did.

    Attributes:
        points: Integration points N.
        pairs: (link geometry, object) pairs over all collision constraints.
        exact_calls: coal distance queries made.
        exact_points: Points where at least one query was made.
    """

    points: int = 0
    pairs: int = 0
    exact_calls: int = 0
    exact_points: int = 0

    @property
    def fraction(self) -> float:
        """exact_calls / (points × pairs), the share of the brute-force queries made."""
        total = self.points * self.pairs
        return self.exact_calls / total if total else 0.0


# ---------------------------------------------------------------------------------------
# Enclosing volumes of the link geometries, in the geometry frame.
# ---------------------------------------------------------------------------------------


def _points_volumes(
    pts: np.ndarray,
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """Bounding sphere (centre, radius) and OBB (centre, axes, half sides) of points."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    best_c, best_r = np.full(3, np.inf), np.inf
    for c in (0.5 * (lo + hi), pts.mean(axis=0)):
        r = float(np.max(np.linalg.norm(pts - c, axis=1)))
        if r < best_r:
            best_c, best_r = c, r
    # OBB: the axis-aligned box or the principal-axes box, whichever is smaller.
    axes_aabb = np.eye(3)
    centred = pts - pts.mean(axis=0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    best: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
    for axes in (axes_aabb, vecs):
        local = pts @ axes
        a, b = local.min(axis=0), local.max(axis=0)
        half = 0.5 * (b - a)
        volume = float(np.prod(2.0 * half + 1e-9))
        if best is None or volume < best[0]:
            best = (volume, axes @ (0.5 * (a + b)), axes.copy(), half)
    assert best is not None
    return best_c, best_r, best[1], best[2], best[3]


def _enclosing_volumes(
    shape: coal.CollisionGeometry,
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]:
    """Bounding sphere and OBB of a link geometry, in its own frame (inf: unbounded).

    Returns:
        (sphere centre, sphere radius, OBB centre, OBB axes as columns, OBB half sides).
    """
    swept = float(shape.getSweptSphereRadius()) if hasattr(shape, "getSweptSphereRadius") else 0.0
    zero, eye = np.zeros(3), np.eye(3)
    if isinstance(shape, coal.ConvexBase):
        pts = np.asarray(shape.points(), dtype=float).reshape(-1, 3)
        if pts.shape[0] == 0:
            return zero, math.inf, zero, eye, np.full(3, math.inf)
        sc, sr, oc, axes, half = _points_volumes(pts)
        return sc, sr + swept, oc, axes, half + swept
    if isinstance(shape, coal.Box):
        h = np.asarray(shape.halfSide, dtype=float)
        return zero, float(np.linalg.norm(h)) + swept, zero, eye, h + swept
    if isinstance(shape, coal.Sphere):
        r = float(shape.radius) + swept
        return zero, r, zero, eye, np.full(3, r)
    if isinstance(shape, coal.Capsule):
        r, hl = float(shape.radius) + swept, float(shape.halfLength)
        return zero, r + hl, zero, eye, np.array([r, r, r + hl])
    if isinstance(shape, coal.Cylinder):
        r, hl = float(shape.radius), float(shape.halfLength)
        return zero, math.hypot(r, hl) + swept, zero, eye, np.array([r, r, hl]) + swept
    return zero, math.inf, zero, eye, np.full(3, math.inf)  # no bound: always exact


def _hull_vertices(shape: coal.CollisionGeometry) -> np.ndarray:
    """Vertices whose convex hull is the link geometry, ``(V, 3)`` (none: not a polytope)."""
    swept = float(shape.getSweptSphereRadius()) if hasattr(shape, "getSweptSphereRadius") else 0.0
    if swept != 0.0:
        return np.zeros((0, 3))
    if isinstance(shape, coal.ConvexBase):
        return np.asarray(shape.points(), dtype=float).reshape(-1, 3)
    if isinstance(shape, coal.Box):
        h = np.asarray(shape.halfSide, dtype=float)
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        return signs * h
    return np.zeros((0, 3))


def _object_primitive(shape: coal.CollisionGeometry) -> tuple[int, np.ndarray]:
    """Code and parameters of an object's primitive for the compiled bound."""
    swept = float(shape.getSweptSphereRadius()) if hasattr(shape, "getSweptSphereRadius") else 0.0
    if isinstance(shape, coal.Box) and swept == 0.0:
        return _BOX, np.asarray(shape.halfSide, dtype=float).copy()
    if isinstance(shape, coal.Sphere):
        return _SPHERE, np.array([float(shape.radius) + swept, 0.0, 0.0])
    if isinstance(shape, coal.Capsule | coal.Cylinder):
        # a cylinder lies inside the capsule of the same radius and segment
        return _CAPSULE, np.array([float(shape.radius) + swept, float(shape.halfLength), 0.0])
    return _UNKNOWN, np.zeros(3)


# ---------------------------------------------------------------------------------------
# Compiled lower bound.
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def _support(kind: int, p: np.ndarray, ux: float, uy: float, uz: float) -> float:
    """Support of an object primitive (centred at its origin) along u, in its frame."""
    if kind == 0:
        return p[0] * abs(ux) + p[1] * abs(uy) + p[2] * abs(uz)
    if kind == 1:
        return p[0]
    return p[1] * abs(uz) + p[0]


@njit(cache=True)
def _support_radius(
    kind: int, param: np.ndarray, R: np.ndarray, nx: float, ny: float, nz: float
) -> float:
    """Half-width of an object primitive along unit world direction n (R: its rotation)."""
    return _support(
        kind,
        param,
        R[0, 0] * nx + R[1, 0] * ny + R[2, 0] * nz,  # n in the object frame: Rᵀ n
        R[0, 1] * nx + R[1, 1] * ny + R[2, 1] * nz,
        R[0, 2] * nx + R[1, 2] * ny + R[2, 2] * nz,
    )


class PairVolumes(NamedTuple):
    """The first (link) body of every pair, for the compiled bound.

    Attributes:
        joint: Sub-tree index of the joint that carries the link geometry.
        body: Index of the pair's second body (an object, then the link bodies).
        sphere_centre: Bounding sphere centre, in the joint frame, ``(P, 3)``.
        sphere_radius: Its radius, ``(P,)`` (inf: no bound).
        obb_centre: Oriented box centre, in the joint frame, ``(P, 3)``.
        obb_axes: Its axes (columns), in the joint frame, ``(P, 3, 3)``.
        obb_half: Its half sides, ``(P, 3)``.
        link: The pair's link volumes (its first body on its joint), ``(P,)``: pairs of
            one link share them (on the fridge, 465 pairs on 30 links).
        link_pair: A pair of each link, ``(L,)``.
    """

    joint: np.ndarray
    body: np.ndarray
    sphere_centre: np.ndarray
    sphere_radius: np.ndarray
    obb_centre: np.ndarray
    obb_axes: np.ndarray
    obb_half: np.ndarray
    link: np.ndarray
    link_pair: np.ndarray


class BodyPrimitives(NamedTuple):
    """The second bodies of the pairs, as primitives centred at their frame.

    An object's frame is its pose, a link body's its enclosing box. ``kind``: the code
    (box, sphere, capsule, unknown); ``param``: its parameters; ``radius``: the radius of
    a ball about the frame's origin that holds the body.
    """

    kind: np.ndarray
    param: np.ndarray
    radius: np.ndarray


@njit(cache=True, inline="always")
def _place_volumes(
    oR: np.ndarray,
    op: np.ndarray,
    pairs: PairVolumes,
    i: int,
    cw: np.ndarray,
    bw: np.ndarray,
    uw: np.ndarray,
) -> None:
    """World sphere centre ``cw``, OBB centre ``bw`` and OBB axes ``uw`` of pair i's link."""
    j = pairs.joint[i]
    sc = pairs.sphere_centre
    oc = pairs.obb_centre
    axes = pairs.obb_axes
    for a in range(3):
        cw[a] = op[j, a] + oR[j, a, 0] * sc[i, 0] + oR[j, a, 1] * sc[i, 1] + oR[j, a, 2] * sc[i, 2]
        bw[a] = op[j, a] + oR[j, a, 0] * oc[i, 0] + oR[j, a, 1] * oc[i, 1] + oR[j, a, 2] * oc[i, 2]
        for b in range(3):
            uw[a, b] = (
                oR[j, a, 0] * axes[i, 0, b]
                + oR[j, a, 1] * axes[i, 1, b]
                + oR[j, a, 2] * axes[i, 2, b]
            )


@njit(cache=True, inline="always")
def _link_motion(
    cw: np.ndarray, uw: np.ndarray, prev_cw: np.ndarray, prev_uw: np.ndarray, radius: float
) -> float:
    """How far any point of a link moved: ``|Δ centre| + r ‖ΔR‖_F`` of its sphere."""
    dc = 0.0
    dr = 0.0
    for a in range(3):
        dc += (cw[a] - prev_cw[a]) ** 2
        for b in range(3):
            dr += (uw[a, b] - prev_uw[a, b]) ** 2
    if dc > 0.0 or dr > 0.0:
        return math.sqrt(dc) + radius * math.sqrt(dr)
    return 0.0


@njit(cache=True, inline="always")
def _body_motion(poses: np.ndarray, n: int, k: int, body_radius: float) -> tuple[bool, float]:
    """Whether body k moved from point n − 1 to n, and how far any of its points did."""
    dc = 0.0
    dr = 0.0
    for a in range(3):
        dc += (poses[n, k, a, 3] - poses[n - 1, k, a, 3]) ** 2
        for b in range(3):
            dr += (poses[n, k, a, b] - poses[n - 1, k, a, b]) ** 2
    if dc > 0.0 or dr > 0.0:
        return True, math.sqrt(dc) + body_radius * math.sqrt(dr)
    return False, 0.0


@njit(cache=True, inline="always")
def _sphere_distance(kind: int, p: np.ndarray, d: np.ndarray, closest: np.ndarray) -> float:
    """Signed distance from point d (in a primitive's frame) to the primitive.

    ``closest`` gets the primitive's point closest to d (for a box: d clamped to it).
    """
    if kind == 0:
        outside = 0.0
        inside = -math.inf
        for a in range(3):
            e = abs(d[a]) - p[a]
            if e > 0.0:
                outside += e * e
            if e > inside:
                inside = e
            closest[a] = min(max(d[a], -p[a]), p[a])
        return math.sqrt(outside) if outside > 0.0 else inside
    if kind == 1:
        closest[0] = 0.0
        closest[1] = 0.0
        closest[2] = 0.0
        return math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) - p[0]
    closest[0] = 0.0
    closest[1] = 0.0
    closest[2] = min(max(d[2], -p[1]), p[1])
    dz = d[2] - closest[2]
    return math.sqrt(d[0] * d[0] + d[1] * d[1] + dz * dz) - p[0]


@njit(cache=True, inline="always")
def _axis_gaps(
    kind: int,
    p: np.ndarray,
    R: np.ndarray,
    t: np.ndarray,
    cw: np.ndarray,
    bw: np.ndarray,
    uw: np.ndarray,
    half: np.ndarray,
    i: int,
    closest: np.ndarray,
    cand: np.ndarray,
    best: float,
) -> float:
    """The largest of ``best`` and the separating-axis gaps of the OBB and the primitive.

    The OBB's half sides are ``half[i]``. |n·(c_obb − c_obj)| − r_obb(n) − r_obj(n) ≤ sd
    for any unit n: along the OBB's axes, the object's, and from the primitive's point
    closest to the sphere centre towards that centre (``closest``, in the primitive's
    frame). Inlined (as are the kernel's other helpers): a call per pair and point costs
    as much as the bound.
    """
    na = 0
    for a in range(3):
        for b in range(3):
            cand[na, b] = uw[b, a]
        na += 1
    for b in range(3):
        closest_w = t[b] + R[b, 0] * closest[0] + R[b, 1] * closest[1] + R[b, 2] * closest[2]
        cand[na, b] = cw[b] - closest_w
    g = math.sqrt(cand[na, 0] ** 2 + cand[na, 1] ** 2 + cand[na, 2] ** 2)
    if g > 1e-12:
        for b in range(3):
            cand[na, b] /= g
        na += 1
    if kind == 0:
        for a in range(3):
            for b in range(3):
                cand[na, b] = R[b, a]
            na += 1
    for c in range(na):
        nx = cand[c, 0]
        ny = cand[c, 1]
        nz = cand[c, 2]
        ra = (
            half[i, 0] * abs(uw[0, 0] * nx + uw[1, 0] * ny + uw[2, 0] * nz)
            + half[i, 1] * abs(uw[0, 1] * nx + uw[1, 1] * ny + uw[2, 1] * nz)
            + half[i, 2] * abs(uw[0, 2] * nx + uw[1, 2] * ny + uw[2, 2] * nz)
        )
        centre = abs((bw[0] - t[0]) * nx + (bw[1] - t[1]) * ny + (bw[2] - t[2]) * nz)
        gap = centre - ra - _support_radius(kind, p, R, nx, ny, nz)
        if gap > best:
            best = gap
    return best


@njit(cache=True)
def _lower_bounds_kernel(
    tree: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    q: np.ndarray,
    poses: np.ndarray,
    pairs: PairVolumes,
    bodies: BodyPrimitives,
    slack: float,
    enough: float,
    out: np.ndarray,
    sweep: np.ndarray,
    start: int,
) -> None:
    """Lower bounds and swept lengths of every pair at every point from ``start`` on.

    The points before ``start`` are in ``out`` and ``sweep`` already (from a run that
    they are the same in); the one just before it is placed again, for the next sweep.

    ``out[n, i]`` ≤ signed distance of pair i at point n: the best of the link sphere's
    exact signed distance to the body's primitive and the separating-axis gaps of
    :func:`_axis_gaps`; the gaps are skipped where the sphere's bound already exceeds
    ``enough`` (a caller that only asks whether a bound is below it gets the same answer
    sooner; ``inf`` always tightens). ``sweep[n, i]`` is a path length: over the steps up to
    point n, the sum of bounds on how far any point of the link geometry moved plus how far
    any point of the body moved (:func:`_motion`), so that the distance at n and at m
    differs by at most ``|sweep[n, i] − sweep[m, i]|``. ``poses``: the bodies' frames
    (:meth:`FastCollisionModel.body_poses`).
    """
    parents, placement_rotation, placement_translation, axis, is_prismatic, idx_q = tree
    nj = parents.shape[0]
    oR = np.empty((nj, 3, 3))
    op = np.empty((nj, 3))
    n_links = pairs.link_pair.shape[0]
    n_bodies = bodies.kind.shape[0]
    cw = np.empty((n_links, 3))  # sphere centres, world
    bw = np.empty((n_links, 3))  # OBB centres, world
    uw = np.empty((n_links, 3, 3))  # OBB axes (columns), world
    prev_cw = np.zeros((n_links, 3))
    prev_uw = np.zeros((n_links, 3, 3))
    link_move = np.zeros(n_links)
    body_moved = np.zeros(n_bodies, dtype=np.bool_)
    body_move = np.zeros(n_bodies)
    d = np.empty(3)
    closest = np.empty(3)
    cand = np.empty((7, 3))  # separating axes
    n_pairs = pairs.joint.shape[0]
    for n in range(max(start - 1, 0), q.shape[0]):
        forward_kinematics(
            parents, placement_rotation, placement_translation, axis, is_prismatic, idx_q,
            q[n], oR, op,
        )  # fmt: skip
        for ln in range(n_links):
            i = pairs.link_pair[ln]
            _place_volumes(oR, op, pairs, i, cw[ln], bw[ln], uw[ln])
            if n >= start and n > 0:
                link_move[ln] = _link_motion(
                    cw[ln], uw[ln], prev_cw[ln], prev_uw[ln], pairs.sphere_radius[i]
                )
            for a in range(3):
                prev_cw[ln, a] = cw[ln, a]
                for b in range(3):
                    prev_uw[ln, a, b] = uw[ln, a, b]
        if n < start:  # the point before the start: kept, its volumes for the sweep
            continue
        if n > 0:
            for k in range(n_bodies):
                body_moved[k], body_move[k] = _body_motion(poses, n, k, bodies.radius[k])
        for i in range(n_pairs):
            k = pairs.body[i]
            ln = pairs.link[i]
            kind = bodies.kind[k]
            if n == 0:
                sweep[n, i] = 0.0
            else:
                move = link_move[ln]
                if body_moved[k]:
                    move += body_move[k]
                if not move >= 0.0:  # NaN
                    move = math.inf
                sweep[n, i] = sweep[n - 1, i] + move
            if kind < 0 or not math.isfinite(pairs.sphere_radius[i]):
                out[n, i] = -math.inf
                continue
            R = poses[n, k, :3, :3]
            t = poses[n, k, :3, 3]
            p = bodies.param[k]
            c = cw[ln]
            # the sphere centre in the body's frame
            for a in range(3):
                d[a] = R[0, a] * (c[0] - t[0]) + R[1, a] * (c[1] - t[1]) + R[2, a] * (c[2] - t[2])
            best = _sphere_distance(kind, p, d, closest) - pairs.sphere_radius[i]
            if best - slack <= enough:
                best = _axis_gaps(
                    kind, p, R, t, c, bw[ln], uw[ln], pairs.obb_half, i, closest, cand, best
                )
            out[n, i] = best - slack


def _same_enough_rows(
    kept: tuple[float, np.ndarray, np.ndarray], run: tuple[float, np.ndarray, np.ndarray]
) -> int:
    """The points two runs bounded with the same ``enough`` share (:func:`shared_rows`)."""
    return shared_rows(kept[1:], run[1:]) if kept[0] == run[0] else 0


@njit(cache=True)
def _body_poses_kernel(
    parents: np.ndarray,
    placement_rotation: np.ndarray,
    placement_translation: np.ndarray,
    axis: np.ndarray,
    is_prismatic: np.ndarray,
    idx_q: np.ndarray,
    q: np.ndarray,
    body_joint: np.ndarray,
    body_frame: np.ndarray,
    out: np.ndarray,
) -> None:
    """World frames of the link bodies, after the objects in ``out[:, :n_objects]``.

    Body m is placed at ``body_frame[m]`` in the frame of sub-tree joint ``body_joint[m]``.
    """
    nj = parents.shape[0]
    oR = np.empty((nj, 3, 3))
    op = np.empty((nj, 3))
    first = out.shape[1] - body_joint.shape[0]
    for n in range(q.shape[0]):
        forward_kinematics(
            parents, placement_rotation, placement_translation, axis, is_prismatic, idx_q,
            q[n], oR, op,
        )  # fmt: skip
        for m in range(body_joint.shape[0]):
            j = body_joint[m]
            F = body_frame[m]
            k = first + m
            for a in range(3):
                for b in range(4):
                    x = oR[j, a, 0] * F[0, b] + oR[j, a, 1] * F[1, b] + oR[j, a, 2] * F[2, b]
                    out[n, k, a, b] = x + op[j, a] if b == 3 else x
                out[n, k, 3, a] = 0.0
            out[n, k, 3, 3] = 1.0


@njit(cache=True)
def _repeats_kernel(
    q: np.ndarray,
    poses: np.ndarray,
    chains: np.ndarray,
    pair_chain: np.ndarray,
    pair_object: np.ndarray,
    out: np.ndarray,
) -> None:
    """out[n, i]: pair i is in the very same state at points n and n − 1.

    The same state: bit-for-bit equal coordinates of every joint from the pair's link to
    the root (``chains[pair_chain[i]]``, padded with −1) and the same object pose, so that
    the reference makes the very same coal query and gets the very same distance. Each
    distinct chain and each pose is compared once per point (pairs share them).
    """
    n_pts = q.shape[0]
    n_pairs = pair_chain.shape[0]
    chain_same = np.empty(chains.shape[0], dtype=np.bool_)
    pose_same = np.empty(poses.shape[1], dtype=np.bool_)
    for i in range(n_pairs):
        out[0, i] = False
    for n in range(1, n_pts):
        for c in range(chains.shape[0]):
            same = True
            for j in range(chains.shape[1]):
                v = chains[c, j]
                if v < 0:
                    break
                if q[n, v] != q[n - 1, v]:
                    same = False
                    break
            chain_same[c] = same
        for k in range(poses.shape[1]):
            same = True
            for a in range(4):
                for b in range(4):
                    if poses[n, k, a, b] != poses[n - 1, k, a, b]:
                        same = False
            pose_same[k] = same
        for i in range(n_pairs):
            out[n, i] = chain_same[pair_chain[i]] and pose_same[pair_object[i]]


@njit(cache=True)
def _lipschitz(n: int, m: int, A: np.ndarray, S: np.ndarray, margin: np.ndarray) -> float:
    """Upper bound of c at point n from the distance lower bounds A at point m (inf: none)."""
    if m < 0:
        return math.inf
    b = -math.inf
    for i in range(margin.shape[0]):
        x = margin[i] - A[m, i] + abs(S[n, i] - S[m, i])
        if not x == x:  # NaN: inf − inf
            return math.inf
        if x > b:
            b = x
    return b


@njit(cache=True)
def _surely_above(n: int, m: int, dist: np.ndarray, sweep: np.ndarray, margin: np.ndarray) -> float:
    """A value that c at point n is sure to exceed, from coal's distances at point m.

    d(n) ≤ d(m) + |Δsweep| + coal's error, so c(n) ≥ margin − that, for each queried pair
    (−inf: nothing known). A point sure to exceed the floor is queried without trying a
    tighter bound first (this only saves work: results do not depend on it).
    """
    low = -math.inf
    if m < 0:
        return low
    for i in range(margin.shape[0]):
        d = dist[m, i]
        if d == d:
            x = margin[i] - (
                d
                + COAL_ABSOLUTE_ERROR
                + COAL_RELATIVE_ERROR * abs(d)
                + abs(sweep[n, i] - sweep[m, i])
            )
            if x > low:
                low = x
    return low


@njit(cache=True)
def _plan(
    n: int,
    bound: np.ndarray,
    margin: np.ndarray,
    sweep: np.ndarray,
    lower: np.ndarray,
    prev_eval: np.ndarray,
    next_eval: np.ndarray,
    tb: np.ndarray,
    order: np.ndarray,
) -> None:
    """Pair bounds tb[i] ≥ margin − d_i at point n, and the pairs by decreasing bound.

    The pointwise bound, tightened by the Lipschitz bounds from the nearest evaluated
    points; ``order`` gets the pairs by decreasing bound (stable).
    """
    ns = margin.shape[0]
    for i in range(ns):
        b = bound[n, i]
        for m in (prev_eval[n], next_eval[n]):
            if m >= 0:
                x = margin[i] - lower[m, i] + abs(sweep[n, i] - sweep[m, i])
                if x < b:  # False for NaN
                    b = x
        tb[i] = b
        # insertion sort, stable, decreasing
        j = i
        while j > 0 and tb[order[j - 1]] < b:
            order[j] = order[j - 1]
            j -= 1
        order[j] = i


@njit(cache=True)
def _finish(
    m: int,
    margin: np.ndarray,
    dist: np.ndarray,
    tb: np.ndarray,
    lower: np.ndarray,
    prev_eval: np.ndarray,
    next_eval: np.ndarray,
) -> None:
    """Record that point m was evaluated (``tb``: its pair bounds).

    Its distance lower bounds are coal's value less its error where queried, else the pair
    bound; m becomes the nearest evaluated point of its neighbours.
    """
    for i in range(margin.shape[0]):
        d = dist[m, i]
        if d == d:
            lower[m, i] = d - (COAL_ABSOLUTE_ERROR + COAL_RELATIVE_ERROR * abs(d))
        else:
            lower[m, i] = margin[i] - tb[i]
    n = m + 1
    while n < prev_eval.shape[0] and prev_eval[n] < m:
        prev_eval[n] = m
        n += 1
    n = m - 1
    while n >= 0 and (next_eval[n] < 0 or next_eval[n] > m):
        next_eval[n] = m
        n -= 1


class SearchArrays(NamedTuple):
    """The search state of one collision constraint over one run (its pairs are local).

    Attributes:
        pending: Points to evaluate, filled by :func:`_step`.
        ub: c_ub per point. bound: per (point, pair), ≥ margin − d (tightened in place).
        margin: Per pair. sweep: swept lengths, per (point, pair).
        lower: Distance lower bounds at the evaluated points (NaN elsewhere).
        dist: coal's distances where queried (NaN elsewhere).
        state: Per point: 0 unknown, 1 c = cval, 2 c ≤ cval. cval: that value.
        prev_eval, next_eval: Per point, the nearest evaluated point before and after it.
        tb, order: Per pending point, its pair bounds and its pairs by decreasing bound.
        ids: The pairs' indices in the model's flattened pairs.
        refined: Per (point, pair), the nearest evaluated points last used by
            :func:`_refine` (−2: never).
        normals: coal's normals where queried.
    """

    pending: np.ndarray
    ub: np.ndarray
    bound: np.ndarray
    margin: np.ndarray
    sweep: np.ndarray
    lower: np.ndarray
    dist: np.ndarray
    state: np.ndarray
    cval: np.ndarray
    prev_eval: np.ndarray
    next_eval: np.ndarray
    tb: np.ndarray
    order: np.ndarray
    ids: np.ndarray
    refined: np.ndarray
    normals: np.ndarray


class RunGeometry(NamedTuple):
    """What :func:`_refine` places the hulls with, for one run.

    Attributes:
        tree: The compiled kinematic sub-tree.
        geo: Per pair its sub-tree joint and body, the hulls' vertices (start, count) in
            the joint frames, and the bodies' primitive codes and parameters.
        q: Configurations of the run. poses: the bodies' frames at every point.
        oR, op: Forward kinematics of point ``fk_at[0]`` (−1: none yet).
        slack: Subtracted from every lower bound.
    """

    tree: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    geo: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    q: np.ndarray
    poses: np.ndarray
    oR: np.ndarray
    op: np.ndarray
    fk_at: np.ndarray
    slack: float


@njit(cache=True)
def _kinematics_at(n: int, run: RunGeometry) -> None:
    """The compiled forward kinematics of point n in ``run.oR``, ``run.op`` (cached)."""
    if run.fk_at[0] == n:
        return
    parents, placement_rotation, placement_translation, axis, is_prismatic, idx_q = run.tree
    forward_kinematics(
        parents, placement_rotation, placement_translation, axis, is_prismatic, idx_q,
        run.q[n], run.oR, run.op,
    )  # fmt: skip
    run.fk_at[0] = n


@njit(cache=True)
def _hull_in_body(
    oR: np.ndarray, op: np.ndarray, j: int, pose: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(M, o): hull vertices x in joint j's frame are y = M x + o in the body's frame."""
    M = np.empty((3, 3))
    o = np.empty(3)
    for a in range(3):
        o[a] = 0.0
        for c in range(3):
            o[a] += pose[c, a] * (op[j, c] - pose[c, 3])
            M[a, c] = pose[0, a] * oR[j, 0, c] + pose[1, a] * oR[j, 1, c] + pose[2, a] * oR[j, 2, c]
    return M, o


@njit(cache=True)
def _box_gap(hull: np.ndarray, M: np.ndarray, o: np.ndarray, kind: int, p: np.ndarray) -> float:
    """Signed distance of the hull's box to the primitive's box, both on the body's axes."""
    lo = np.full(3, math.inf)
    hi = np.full(3, -math.inf)
    for v in range(hull.shape[0]):
        x0 = hull[v, 0]
        x1 = hull[v, 1]
        x2 = hull[v, 2]
        for a in range(3):
            y = M[a, 0] * x0 + M[a, 1] * x1 + M[a, 2] * x2 + o[a]
            if y < lo[a]:
                lo[a] = y
            if y > hi[a]:
                hi[a] = y
    out2 = 0.0
    inner = -math.inf
    for a in range(3):
        if kind == 0:
            h = p[a]
        elif kind == 1 or a < 2:
            h = p[0]
        else:
            h = p[1] + p[0]
        sep = max(lo[a] - h, -hi[a] - h)
        if sep > 0.0:
            out2 += sep * sep
        if sep > inner:
            inner = sep
    return math.sqrt(out2) if out2 > 0.0 else inner


@njit(cache=True)
def _direction_gap(
    hull: np.ndarray,
    M: np.ndarray,
    o: np.ndarray,
    kind: int,
    p: np.ndarray,
    pose_m: np.ndarray,
    normal: np.ndarray,
) -> float:
    """Separating-axis gap along coal's world normal at another point m (−inf: none).

    The direction is taken in the body's frame at m (``pose_m``), where the body was.
    """
    nx = normal[0]
    ny = normal[1]
    nz = normal[2]
    ux = pose_m[0, 0] * nx + pose_m[1, 0] * ny + pose_m[2, 0] * nz
    uy = pose_m[0, 1] * nx + pose_m[1, 1] * ny + pose_m[2, 1] * nz
    uz = pose_m[0, 2] * nx + pose_m[1, 2] * ny + pose_m[2, 2] * nz
    g = math.sqrt(ux * ux + uy * uy + uz * uz)
    if not g > 1e-9:
        return -math.inf
    ux /= g
    uy /= g
    uz /= g
    # u·y = w·x + u·o with w = Mᵀ u
    w0 = M[0, 0] * ux + M[1, 0] * uy + M[2, 0] * uz
    w1 = M[0, 1] * ux + M[1, 1] * uy + M[2, 1] * uz
    w2 = M[0, 2] * ux + M[1, 2] * uy + M[2, 2] * uz
    uo = ux * o[0] + uy * o[1] + uz * o[2]
    low = math.inf
    high = -math.inf
    for v in range(hull.shape[0]):
        y = w0 * hull[v, 0] + w1 * hull[v, 1] + w2 * hull[v, 2]
        if y < low:
            low = y
        if y > high:
            high = y
    h = _support(kind, p, ux, uy, uz)
    return max(low + uo - h, -(high + uo) - h)  # along u and along −u


@njit(cache=True)
def _refine(n: int, li: int, s: SearchArrays, run: RunGeometry) -> None:
    """Tighten the bound of pair li at point n with the hull's own vertices.

    For any unit u, min over the hull of u·y − max over the body of u·b is a lower bound
    of the signed distance (a separating-axis gap). The directions tried, in the body's
    frame: the separating directions coal found at the nearest evaluated points (whenever
    those change; near-optimal when the motion in between is small), else, once, the
    body's axes (the hull's axis-aligned box against the primitive's).
    ``s.refined[n, li]`` records the nearest evaluated points last used (−2: never).
    """
    pm = s.prev_eval[n]
    nm = s.next_eval[n]
    was_prev = s.refined[n, li, 0]
    was_next = s.refined[n, li, 1]
    first = was_prev == -2
    if not first and was_prev == pm and was_next == nm:
        return
    s.refined[n, li, 0] = pm
    s.refined[n, li, 1] = nm
    pair_joint, pair_object, hull_pts, hull_start, hull_count, object_kind, object_param = run.geo
    i = s.ids[li]
    count = hull_count[i]
    k = pair_object[i]
    kind = object_kind[k]
    if count == 0 or kind < 0:
        return
    normals = s.normals
    use_prev = pm >= 0 and normals[pm, li, 0] == normals[pm, li, 0]
    use_next = nm >= 0 and normals[nm, li, 0] == normals[nm, li, 0]
    if not first:  # directions already tried
        use_prev = use_prev and pm != was_prev and pm != was_next
        use_next = use_next and nm != was_prev and nm != was_next
    use_axes = first and not (use_prev or use_next)
    if not (use_prev or use_next or use_axes):
        return
    _kinematics_at(n, run)
    p = object_param[k]
    hull = hull_pts[hull_start[i] : hull_start[i] + count]
    M, o = _hull_in_body(run.oR, run.op, pair_joint[i], run.poses[n, k])
    lbv = _box_gap(hull, M, o, kind, p) if use_axes else -math.inf
    for m in (pm, nm):
        if (m == pm and not use_prev) or (m == nm and m != pm and not use_next) or m < 0:
            continue
        if m == nm and m == pm and not (use_prev or use_next):
            continue
        gap = _direction_gap(hull, M, o, kind, p, run.poses[m, k], normals[m, li])
        if gap > lbv:
            lbv = gap
    if lbv > -math.inf:
        b = s.margin[li] - (lbv - run.slack)
        if b < s.bound[n, li]:
            s.bound[n, li] = b


@njit(cache=True)
def _passed_over(n: int, floor: float, row: int, s: SearchArrays, run: RunGeometry) -> bool:
    """Whether point n's bound is at most the floor (n not yet exactly known).

    Its bound: c_ub, a value it is known to stay under, the Lipschitz bounds from the
    nearest evaluated points, then, per pair above the floor, the bound from the hull's
    vertices of :func:`_refine`, until one pair stays above the floor.
    """
    b = s.ub[n]
    if s.state[n] == 2 and s.cval[n] < b:
        b = s.cval[n]
    if b > floor:
        b = min(b, _lipschitz(n, s.prev_eval[n], s.lower, s.sweep, s.margin))
    if b > floor:
        b = min(b, _lipschitz(n, s.next_eval[n], s.lower, s.sweep, s.margin))
    if (
        b > floor
        and _surely_above(n, s.prev_eval[n], s.dist, s.sweep, s.margin) <= floor
        and _surely_above(n, s.next_eval[n], s.dist, s.sweep, s.margin) <= floor
    ):
        # per pair, tighten the bounds above the floor until one stays above it
        tbr = s.tb[row]
        _plan(n, s.bound, s.margin, s.sweep, s.lower, s.prev_eval, s.next_eval, tbr, s.order[row])
        b = -math.inf
        for r in range(s.margin.shape[0]):
            li = s.order[row, r]
            if tbr[li] <= floor:
                break
            _refine(n, li, s, run)
            if s.bound[n, li] > floor and tbr[li] > floor:
                b = s.bound[n, li]
                break
    return b <= floor


@njit(cache=True)
def _step(
    cand: np.ndarray,
    pos: int,
    best: float,
    positive: bool,
    above: float,
    n_pending: int,
    s: SearchArrays,
    run: RunGeometry,
) -> tuple[int, float, int]:
    """Walk the candidates (decreasing c_ub) to the next point that needs exact distances.

    ``positive``: find every point where c may be > ``above`` (the floor); else find the largest c
    (floor: the best exact value so far, updated here from the points already known).
    A point is passed over once its bound (:func:`_passed_over`) is at most the floor.
    The points evaluated since the last call, ``s.pending[:n_pending]``, are recorded
    first.

    Returns:
        ``(pos, best, count)``: where the walk stopped, the best value, and how many points
        to evaluate (0: done), left in ``pending`` with their pair bounds and order in the
        rows of ``tb`` and ``order``. In the search for the largest c, one at a time (each
        raises the floor); for the violations, up to ``pending.size`` at a time.
    """
    for r in range(n_pending):
        _finish(s.pending[r], s.margin, s.dist, s.tb[r], s.lower, s.prev_eval, s.next_eval)
    count = 0
    while pos < cand.shape[0]:
        n = cand[pos]
        floor = above if positive else best
        if not positive and s.ub[n] <= best:
            return pos, best, count
        if s.state[n] == 1:
            if not positive and s.cval[n] > best:
                best = s.cval[n]
            pos += 1
            continue
        if _passed_over(n, floor, count, s, run):
            pos += 1
            continue
        _plan(
            n, s.bound, s.margin, s.sweep, s.lower, s.prev_eval, s.next_eval,
            s.tb[count], s.order[count],
        )  # fmt: skip
        s.pending[count] = n
        count += 1
        if not positive:
            return pos, best, count  # evaluated, then seen again: it may raise best
        pos += 1
        if count == s.pending.shape[0]:
            return pos, best, count
    return pos, best, count


# ---------------------------------------------------------------------------------------
# The model.
# ---------------------------------------------------------------------------------------


class FastCollisionModel:
    """The collision constraints of a mission, reduced to c_V with few coal queries.

    Same labels, hulls, shapes, margins and coal calls as the reference
    :class:`~sotseq.constraints.evaluate.CollisionModel` (built inside, as :attr:`reference`).

    Attributes:
        reference: The reference model whose geometry and queries are reused.
        labels: Collision constraint labels, ``collision:<objects>|<links>``, in the
            reference's order.
        spec_pairs: Per constraint, the indices of its (link geometry, object) pairs in
            the flattened list used by :meth:`lower_bounds` and :meth:`distance`.
        n_pairs: Number of pairs over all constraints.
        stats: What the last :meth:`reduced` call did.
        exact_calls: coal queries made since construction.
    """

    def __init__(self, mission: Mission, slack: float = LOWER_BOUND_SLACK) -> None:
        self.reference = CollisionModel(mission)
        self.model = mission.robot.model
        self.data = mission.robot.create_data()
        self.tree: KinematicTree = mission.robot.kinematic_tree
        self.slack = float(slack)
        #: The last runs bounded, to resume from: (enough, q, bodies' poses) -> (lb, sweep).
        self._bounded: Kept[tuple[float, np.ndarray, np.ndarray], tuple[np.ndarray, ...]] = Kept(
            _same_enough_rows
        )
        self.labels = [label for label, _, _ in self.reference.specs]
        self.n_objects = len(mission.objects)
        self._pairs()
        self._primitives()
        # the compiled kinematics only need the joints that carry a pair's bodies, and
        # their ancestors: a sub-tree, in Pinocchio's (topological) order
        body_joints = [int(j) for j, _ in self.reference.link_bodies]
        remap = self._subtree([*self._joint.tolist(), *body_joints])
        self._sub_joint = np.array([remap[int(j)] for j in self._joint], dtype=np.int64)
        self._link, self._link_pair = self._links()
        self._body_joint = np.array([remap[j] for j in body_joints], dtype=np.int64)
        self._geo = (
            self._sub_joint,
            self._object,
            self._hull_pts,
            self._hull_start,
            self._hull_count,
            self._object_kind,
            self._object_param,
        )
        # the distinct chains that place the pairs' bodies, and each pair's
        distinct, which = np.unique(self._chains(body_joints), axis=0, return_inverse=True)
        self._chain = (np.ascontiguousarray(distinct), which.reshape(-1).astype(np.int64))
        self.stats = CollisionStats()
        self.exact_calls = 0
        self._fk_q: np.ndarray | None = None

    def _links(self) -> tuple[np.ndarray, np.ndarray]:
        """Each pair's link, and a pair of each link (:class:`PairVolumes`).

        Pairs share a link where their first bodies have the same volumes on one joint.
        """
        rows = np.column_stack(
            [
                self._sub_joint.astype(float),
                self._sphere_centre,
                self._sphere_radius,
                self._obb_centre,
                self._obb_axes.reshape(-1, 9),
                self._obb_half,
            ]
        )
        if rows.shape[0] == 0:
            return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        _, first, link = np.unique(rows, axis=0, return_index=True, return_inverse=True)
        return link.reshape(-1).astype(np.int64), first.astype(np.int64)

    def _pairs(self) -> None:
        """Flatten the reference's pairs; enclosing volumes of their first (link) body."""
        joints: list[int] = []
        objects: list[int] = []
        margins: list[float] = []
        self._placement: list[pin.SE3] = []
        self._shape: list[coal.CollisionGeometry] = []
        sc, sr, oc, oa, oh, hulls = [], [], [], [], [], []
        self.spec_pairs: list[np.ndarray] = []
        volumes: dict[int, tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray]] = {}
        for _, pairs, margin in self.reference.specs:
            ids = []
            for joint, placement, shape, k in pairs:
                ids.append(len(joints))
                joints.append(int(joint))
                objects.append(int(k))
                margins.append(float(margin))
                self._placement.append(placement)
                self._shape.append(shape)
                if id(shape) not in volumes:
                    volumes[id(shape)] = _enclosing_volumes(shape)
                c, r, bc, axes, half = volumes[id(shape)]
                Rp, tp = np.asarray(placement.rotation), np.asarray(placement.translation)
                sc.append(Rp @ c + tp)  # in the joint frame
                sr.append(r)
                oc.append(Rp @ bc + tp)
                oa.append(Rp @ axes)
                oh.append(half)
                hulls.append(_hull_vertices(shape) @ Rp.T + tp)
            self.spec_pairs.append(np.array(ids, dtype=np.int64))
        self.n_pairs = len(joints)
        self._joint = np.array(joints, dtype=np.int64)
        self._object = np.array(objects, dtype=np.int64)
        self._margin = np.array(margins, dtype=float)
        self._sphere_centre = np.array(sc, dtype=float).reshape(-1, 3)
        self._sphere_radius = np.array(sr, dtype=float)
        self._obb_centre = np.array(oc, dtype=float).reshape(-1, 3)
        self._obb_axes = np.ascontiguousarray(np.array(oa, dtype=float).reshape(-1, 3, 3))
        self._obb_half = np.array(oh, dtype=float).reshape(-1, 3)
        counts = np.array([h.shape[0] for h in hulls], dtype=np.int64)
        self._hull_count = counts
        self._hull_start = np.concatenate(([0], np.cumsum(counts)[:-1])).astype(np.int64)
        self._hull_pts = np.ascontiguousarray(
            np.concatenate(hulls) if hulls else np.zeros((0, 3)), dtype=float
        ).reshape(-1, 3)

    def _primitives(self) -> None:
        """The second bodies as the compiled bound sees them: a primitive and its frame.

        An object is its own primitive at its pose. A robot link body (self-collision) is
        the oriented box that encloses its hull, placed at ``_body_frame`` in its joint's
        frame (the box centre and axes): it moves with q as a held object moves with the
        hand, so the bounds, swept lengths and hull-vertex gaps treat it like an object.
        """
        kinds, params, radii = [], [], []
        for shape in self.reference.object_shapes[: self.n_objects]:
            kind, param = _object_primitive(shape)
            kinds.append(kind)
            params.append(param)
            if kind == _BOX:
                radii.append(float(np.linalg.norm(param)))
            elif kind == _SPHERE:
                radii.append(float(param[0]))
            elif kind == _CAPSULE:
                radii.append(float(param[0] + param[1]))
            else:
                radii.append(math.inf)
        frames = []
        for (_, placement), shape in zip(
            self.reference.link_bodies, self.reference.object_shapes[self.n_objects :], strict=True
        ):
            _, _, centre, axes, half = _enclosing_volumes(shape)
            finite = bool(np.all(np.isfinite(half)))
            kinds.append(_BOX if finite else _UNKNOWN)
            params.append(half if finite else np.zeros(3))
            radii.append(float(np.linalg.norm(half)) if finite else math.inf)
            axes = axes * np.sign(np.linalg.det(axes))  # a rotation, not a reflection
            frame = np.eye(4)
            frame[:3, :3] = np.asarray(placement.rotation) @ axes
            frame[:3, 3] = np.asarray(placement.rotation) @ centre + placement.translation
            frames.append(frame)
        self._object_kind = np.array(kinds, dtype=np.int64)
        self._object_param = np.array(params, dtype=float).reshape(-1, 3)
        self._object_radius = np.array(radii, dtype=float)
        self._body_frame = np.array(frames, dtype=float).reshape(-1, 4, 4)

    def _subtree(self, joints: list[int]) -> dict[int, int]:
        """Set ``_tree`` to the joints and their ancestors; returns joint -> sub-tree index."""
        t = self.tree
        needed = {0}
        for j in joints:
            while j not in needed:
                needed.add(j)
                j = int(t.parents[j])
        sub = sorted(needed)
        remap = {j: r for r, j in enumerate(sub)}
        self._tree = (
            np.array([remap[int(t.parents[j])] for j in sub], dtype=np.int64),
            np.ascontiguousarray(t.placement_rotation[sub]),
            np.ascontiguousarray(t.placement_translation[sub]),
            np.ascontiguousarray(t.axis[sub]),
            np.ascontiguousarray(t.is_prismatic[sub]),
            np.ascontiguousarray(t.idx_q[sub]),
        )
        return remap

    def _chains(self, body_joints: list[int]) -> np.ndarray:
        """Per pair, the q indices that place its bodies (padded with −1)."""

        def chain(j: int) -> list[int]:
            out = []
            while j > 0:
                out.append(int(self.tree.idx_q[j]))
                j = int(self.tree.parents[j])
            return out

        chains = []
        for j, k in zip(self._joint.tolist(), self._object.tolist(), strict=True):
            own = chain(j)
            if k >= self.n_objects:  # a link body: its chain too
                own += [v for v in chain(body_joints[k - self.n_objects]) if v not in own]
            chains.append(own)
        width = max((len(c) for c in chains), default=0)
        out = np.full((self.n_pairs, max(width, 1)), -1, dtype=np.int64)
        for i, c in enumerate(chains):
            out[i, : len(c)] = c
        return out

    # -- bounds ---------------------------------------------------------------------------
    def bounds(
        self, q: np.ndarray, object_poses: np.ndarray, enough: float = math.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """Distance lower bounds and swept lengths of every pair at every point [m].

        Args:
            q: Configurations, ``(N, nq)``.
            object_poses: World pose of every object, ``(N, n_objects, 4, 4)``.
            enough: Bounds above this are not tightened further (whether a bound is
                below it is decided as with the tightest bounds, sooner).

        Returns:
            ``(lb, sweep)``, both ``(N, n_pairs)``: ``lb`` ≤ coal's distance (``-inf``
            where no bound is known); the distance of a pair changes by at most
            ``|sweep[n] − sweep[m]|`` between points n and m (up to coal's own error).
        """
        qa, poses = self._checked(q, object_poses)
        return self._bounds(qa, self.body_poses(qa, poses), enough)

    def _checked(self, q: np.ndarray, object_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        qa = np.ascontiguousarray(q, dtype=np.float64)
        poses = np.ascontiguousarray(object_poses, dtype=np.float64)
        if qa.ndim != 2 or qa.shape[1] != self.tree.nq:
            raise SotseqError(f"q has shape {qa.shape}, expected (N, {self.tree.nq})")
        if poses.shape != (qa.shape[0], self.n_objects, 4, 4):
            raise SotseqError(
                f"object_poses has shape {poses.shape}, expected "
                f"({qa.shape[0]}, {self.n_objects}, 4, 4)"
            )
        return qa, poses

    def body_poses(self, q: np.ndarray, object_poses: np.ndarray) -> np.ndarray:
        """The second bodies' bound frames at every point, ``(N, n_bodies, 4, 4)``.

        The objects' poses, then (self-collision) each link body's enclosing box, placed
        by the compiled forward kinematics. With no link body: ``object_poses`` itself.
        """
        if self._body_joint.size == 0:
            return object_poses
        n_pts = q.shape[0]
        out = np.empty((n_pts, self.n_objects + self._body_joint.size, 4, 4))
        out[:, : self.n_objects] = object_poses
        if n_pts:
            _body_poses_kernel(*self._tree, q, self._body_joint, self._body_frame, out)
        return out

    def _bounds(
        self, qa: np.ndarray, poses: np.ndarray, enough: float = math.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`bounds` with the bodies' poses of :meth:`body_poses`.

        The points that a run shares with one of the last runs bounded with the same
        ``enough`` (the same q and bodies' poses from the first point on: a trial resumed
        from the iterate, :mod:`sotseq.simulation.resume`) are taken from it, to the bit.
        """
        lb = np.empty((qa.shape[0], self.n_pairs))
        sweep = np.empty((qa.shape[0], self.n_pairs))
        if self.n_pairs == 0 or qa.shape[0] == 0:
            return lb, sweep
        kept, start = self._bounded.best((enough, qa, poses))
        if kept is not None:
            lb[:start] = kept[1][0][:start]
            sweep[:start] = kept[1][1][:start]
        pairs = PairVolumes(
            self._sub_joint,
            self._object,
            self._sphere_centre,
            self._sphere_radius,
            self._obb_centre,
            self._obb_axes,
            self._obb_half,
            self._link,
            self._link_pair,
        )
        bodies = BodyPrimitives(self._object_kind, self._object_param, self._object_radius)
        _lower_bounds_kernel(
            self._tree, qa, poses, pairs, bodies, self.slack, enough, lb, sweep, start
        )
        copies = (qa.copy(), poses.copy(), lb.copy(), sweep.copy())
        self._bounded.add((enough, *copies[:2]), copies[2:], sum(a.nbytes for a in copies))
        return lb, sweep

    def lower_bounds(
        self, q: np.ndarray, object_poses: np.ndarray, enough: float = math.inf
    ) -> np.ndarray:
        """Lower bounds lb ≤ coal's distance of every pair at every point, ``(N, n_pairs)``.

        ``enough``: as in :meth:`bounds`.
        """
        return self.bounds(q, object_poses, enough)[0]

    def repeats(self, q: np.ndarray, object_poses: np.ndarray) -> np.ndarray:
        """Whether each pair is in the very same state as at the previous point, (N, n_pairs).

        The same state (bit-for-bit equal joint coordinates up its chain and object pose)
        gives the very same coal query, hence the very same distance.
        """
        qa = np.ascontiguousarray(q, dtype=np.float64)
        poses = np.ascontiguousarray(object_poses, dtype=np.float64)
        return self._repeats(qa, self.body_poses(qa, poses))

    def _repeats(self, qa: np.ndarray, poses: np.ndarray) -> np.ndarray:
        out = np.zeros((qa.shape[0], self.n_pairs), dtype=np.bool_)
        if self.n_pairs and qa.shape[0]:
            _repeats_kernel(qa, poses, *self._chain, self._object, out)
        return out

    def upper_bounds(self, result: SimulationResult) -> dict[str, np.ndarray]:
        """c_ub(t) ≥ c(t) of every collision constraint, at every point [m]."""
        bound = self._margin - self.lower_bounds(result.q, result.object_poses)
        return {
            label: np.max(bound[:, ids], axis=1) if ids.size else np.full(result.t.size, -np.inf)
            for label, ids in zip(self.labels, self.spec_pairs, strict=True)
        }

    # -- exact queries --------------------------------------------------------------------
    def distance(self, q: np.ndarray, object_poses: np.ndarray, pair: int) -> float:
        """The coal distance of pair ``pair`` at one configuration, as the reference gets it.

        Args:
            q: Configuration ``(nq,)``.
            object_poses: World pose of every object ``(n_objects, 4, 4)``.
            pair: Index in the flattened pairs.
        """
        if self._fk_q is None or not np.array_equal(self._fk_q, q):
            pin.forwardKinematics(self.model, self.data, q)
            self._fk_q = np.array(q, dtype=float, copy=True)
        oMg = self.data.oMi[int(self._joint[pair])] * self._placement[pair]
        T1 = coal.Transform3s(oMg.rotation, oMg.translation)
        k = int(self._object[pair])
        ref = self.reference
        T2 = ref.body_transform(self.data, object_poses, k)
        ref.result.clear()
        self.exact_calls += 1
        return float(
            coal.distance(self._shape[pair], T1, ref.object_shapes[k], T2, ref.request, ref.result)
        )

    def signals_at(
        self, result: SimulationResult, points: Sequence[int] | np.ndarray
    ) -> dict[str, np.ndarray]:
        """Exact c at some points, per collision constraint (pairs pruned by the bounds)."""
        pts = np.asarray(points, dtype=np.int64).reshape(-1)
        work = _RunSearch(self, result)
        out = {
            label: np.array([work.value(s, int(n)) for n in pts])
            for s, label in enumerate(self.labels)
        }
        self.exact_calls += work.exact_calls
        return out

    # -- reductions -----------------------------------------------------------------------
    def task_reductions(
        self,
        result: SimulationResult,
        floors: Mapping[str, Sequence[float | None]] | None = None,
    ) -> dict[str, list[float]]:
        """c_V over the whole run, then over each task's stack time (``result.active``).

        The sets of :func:`~sotseq.constraints.evaluate.evaluate_constraints`: label -> ``[whole
        run, task 0, task 1, ...]``; ``floors`` as in :meth:`reduced`.
        """
        masks = [None, *(result.active[:, k] for k in range(result.active.shape[1]))]
        return self.reduced(result, masks, floors)

    def reduced(
        self,
        result: SimulationResult,
        masks: Sequence[np.ndarray | None],
        floors: Mapping[str, Sequence[float | None]] | None = None,
    ) -> dict[str, list[float]]:
        """c_V of every collision constraint over each mask, as the reference gives it.

        Equal to ``reduce_semi_infinite(c[mask], step_weights(result)[mask])`` with c from
        :meth:`CollisionModel.signals`: the violations are summed exactly (c is computed
        wherever it may be > 0) and the largest c is found best-first.

        Args:
            result: A simulated run.
            masks: Boolean masks over the points, ``None`` for the whole run.
            floors: For a verdict: label -> one floor ≤ 0 (or None) per mask. Where every
                c is proven ≤ its floor, c_V is given as −inf (fewer coal queries);
                elsewhere it is exact.

        Returns:
            label -> one c_V per mask, in the order of ``masks``.
        """
        n_pts = result.t.size
        idx: list[np.ndarray] = []
        for m in masks:
            if m is None:
                idx.append(np.arange(n_pts))
                continue
            mask = np.asarray(m)
            if mask.dtype != np.bool_ or mask.shape != (n_pts,):
                raise SotseqError(f"a mask must be a boolean array of shape ({n_pts},)")
            idx.append(np.flatnonzero(mask))
        weights = step_weights(result)
        work = _RunSearch(self, result, self._enough(floors))
        none = [None] * len(idx)
        out = {
            label: [
                work.reduce(s, pts, weights, f)
                for pts, f in zip(idx, (floors or {}).get(label, none), strict=True)
            ]
            for s, label in enumerate(self.labels)
        }
        queried = np.zeros(n_pts, dtype=np.bool_)
        for sp in work.specs:
            queried |= np.any(np.isfinite(sp.dist), axis=1)
        self.exact_calls += work.exact_calls
        self.stats = CollisionStats(
            points=n_pts,
            pairs=self.n_pairs,
            exact_calls=work.exact_calls,
            exact_points=int(np.count_nonzero(queried)),
        )
        return out

    def _enough(self, floors: Mapping[str, Sequence[float | None]] | None) -> float:
        """How tight the bounds of a verdict with these floors need to be (:meth:`bounds`).

        Pair i's c = margin_i − d is proven ≤ a floor F where d ≥ margin_i − F: a bound
        above the largest such threshold decides every row as the tightest bound would,
        so it need not be tightened. Infinite where a row has no floor (exact values).
        """
        if not floors:
            return math.inf
        thresholds = []
        for label, ids in zip(self.labels, self.spec_pairs, strict=True):
            rows = floors.get(label)
            if ids.size == 0:
                continue
            if rows is None or any(f is None for f in rows):
                return math.inf
            thresholds.append(float(np.max(self._margin[ids])) - min(float(f) for f in rows))  # type: ignore[arg-type]
        return max(thresholds, default=math.inf)

    # -- derivatives ----------------------------------------------------------------------
    def reduction_terms(
        self, result: SimulationResult, masks: Sequence[np.ndarray | None]
    ) -> dict[str, list[tuple[bool, list[tuple[int, int, float]]]]]:
        """What each c_V of :meth:`reduced` is made of, for its derivative.

        Returns:
            label -> per mask ``(violated, terms)``. When the constraint holds
            (``violated`` false), ``terms`` is the largest c as ``[(point, pair, c)]``;
            otherwise one ``(point, pair, c)`` per point where c > 0, whose time weights
            are the mask's step weights. ``pair`` is the pair that sets c at the point.
        """
        n_pts = result.t.size
        weights = step_weights(result)
        work = _RunSearch(self, result)
        out: dict[str, list[tuple[bool, list[tuple[int, int, float]]]]] = {}
        for s, label in enumerate(self.labels):
            sp = work.specs[s]
            per_mask: list[tuple[bool, list[tuple[int, int, float]]]] = []
            for m in masks:
                pts = np.arange(n_pts) if m is None else np.flatnonzero(np.asarray(m))
                if pts.size == 0:
                    per_mask.append((False, []))
                    continue
                value = work.reduce(s, pts, weights)
                rp = sp.rep[pts]
                exact = sp.state[rp] == 1
                positive = exact & (sp.cval[rp] > 0.0)
                if np.any(positive):
                    chosen = pts[positive]
                else:
                    hit = exact & (sp.cval[rp] == value)
                    chosen = pts[np.flatnonzero(hit)[:1]]
                terms = []
                for n in chosen.tolist():
                    r = int(sp.rep[n])
                    c = np.array(sp.margins) - sp.dist[r]
                    i = int(np.nanargmax(c))
                    terms.append((n, sp.ids[i], float(c[i])))
                per_mask.append((bool(np.any(positive)), terms))
            out[label] = per_mask
        self.exact_calls += work.exact_calls
        return out

    def distance_gradient(
        self, q: np.ndarray, object_poses: np.ndarray, pair: int
    ) -> tuple[np.ndarray, int, np.ndarray]:
        """∂(margin − d)/∂q of a pair through its robot bodies, and an object's witness.

        From coal's witness points p₁ (link) and p₂ (second body) and its normal n (from
        the link to the body): moving p₁ by δp changes d by −nᵀ δp, moving p₂ by δp
        changes it by nᵀ δp. The link's part of the gradient is nᵀ J_a(p₁), with J_a(p₁)
        the Jacobian of the link point p₁ (Pinocchio). A robot link body
        (self-collision) adds −nᵀ J_b(p₂): the gradient is nᵀ (J_a(p₁) − J_b(p₂)), and
        the object index returned is −1. For an object, its part is returned as (object
        index, [n, p₂]) for a caller whose objects move.
        """
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q)
        self._fk_q = None
        joint = int(self._joint[pair])
        oMg = data.oMi[joint] * self._placement[pair]
        T1 = coal.Transform3s(oMg.rotation, oMg.translation)
        k = int(self._object[pair])
        ref = self.reference
        T2 = ref.body_transform(data, object_poses, k)
        res = coal.DistanceResult()
        coal.distance(self._shape[pair], T1, ref.object_shapes[k], T2, ref.request, res)
        p1 = np.asarray(res.getNearestPoint1(), dtype=float)
        p2 = np.asarray(res.getNearestPoint2(), dtype=float)
        gap = p2 - p1
        dist = float(np.linalg.norm(gap))
        normal = gap / dist if res.min_distance > 0 and dist > 0 else np.asarray(res.normal)
        grad = normal @ _point_jacobian(model, data, joint, p1)
        if k >= self.n_objects:
            body_joint = ref.link_bodies[k - self.n_objects][0]
            grad = grad - normal @ _point_jacobian(model, data, body_joint, p2)
            return np.asarray(grad, dtype=float), -1, np.concatenate([normal, p2])
        return np.asarray(grad, dtype=float), k, np.concatenate([normal, p2])


def _point_jacobian(model: pin.Model, data: pin.Data, joint: int, point: np.ndarray) -> np.ndarray:
    """∂p/∂q of a world point p fixed to a joint (after ``computeJointJacobians``)."""
    J = pin.getJointJacobian(model, data, joint, pin.LOCAL_WORLD_ALIGNED)
    r = point - data.oMi[joint].translation
    return J[:3] - pin.skew(r) @ J[3:]


class _ConstraintSearch:
    """Search state of one collision constraint over one run (pair indices are local)."""

    def __init__(
        self,
        ids: np.ndarray,
        margin: np.ndarray,
        lb: np.ndarray,
        sweep: np.ndarray,
        same: np.ndarray,
    ) -> None:
        n_pts = lb.shape[0]
        ns = ids.size
        self.ids = [int(i) for i in ids]
        self.margins = [float(m) for m in margin]
        self.margin = np.ascontiguousarray(margin, dtype=float)
        self.bound = np.ascontiguousarray(margin - lb)  # ≥ margin − d
        self.ub = np.max(self.bound, axis=1) if ns else np.full(n_pts, -np.inf)
        self.order = np.argsort(-self.ub, kind="stable")  # best-first
        dup = np.all(same, axis=1) if n_pts else np.zeros(0, dtype=np.bool_)
        # c(n) = c(rep[n]) bit for bit: rep is the first point of a run of equal states
        self.rep = np.maximum.accumulate(np.where(dup, 0, np.arange(n_pts)))
        self.sweep = np.ascontiguousarray(sweep)
        self.lower = np.full((n_pts, ns), np.nan)  # true-distance bounds, evaluated points
        self.dist = np.full((n_pts, ns), np.nan)  # coal's distances, where queried
        self.state = np.zeros(n_pts, dtype=np.int8)  # 0 unknown, 1 c = cval, 2 c ≤ cval
        self.cval = np.full(n_pts, np.nan)
        self.prev_eval = np.full(n_pts, -1, dtype=np.int64)  # nearest evaluated point
        self.next_eval = np.full(n_pts, -1, dtype=np.int64)
        self.pending = np.zeros(_BATCH, dtype=np.int64)  # points to evaluate
        self.tb = np.empty((_BATCH, ns))  # their pair bounds
        self.pair_order = np.zeros((_BATCH, ns), dtype=np.int64)  # their pairs by bound
        self.ids_array = np.ascontiguousarray(ids, dtype=np.int64)
        self.refined = np.full((n_pts, ns, 2), -2, dtype=np.int64)  # see _refine
        self.normals = np.full((n_pts, ns, 3), np.nan)  # coal's normals, where queried

    def arrays(self) -> SearchArrays:
        """The state as the compiled walk (:func:`_step`) takes it."""
        return SearchArrays(
            self.pending,
            self.ub,
            self.bound,
            self.margin,
            self.sweep,
            self.lower,
            self.dist,
            self.state,
            self.cval,
            self.prev_eval,
            self.next_eval,
            self.tb,
            self.pair_order,
            self.ids_array,
            self.refined,
            self.normals,
        )


class _RunSearch:
    """The search of one run: its bounds, exact distances and every constraint's state."""

    def __init__(
        self, model: FastCollisionModel, result: SimulationResult, enough: float = math.inf
    ) -> None:
        self.model = model
        self.result = result
        q = np.ascontiguousarray(result.q, dtype=np.float64)
        bodies = model.body_poses(q, np.ascontiguousarray(result.object_poses, dtype=np.float64))
        lb, sweep = model._bounds(q, bodies, enough)
        same = model._repeats(q, bodies)
        self.specs = [
            _ConstraintSearch(ids, model._margin[ids], lb[:, ids], sweep[:, ids], same[:, ids])
            for ids in model.spec_pairs
        ]
        self.exact_calls = 0
        self._fk_point = -1
        # objects that never move: one transform for all points
        poses = result.object_poses
        self._static: dict[int, coal.Transform3s] = {}
        for k in range(model.n_objects):
            if poses.shape[0] and np.array_equal(
                poses[:, k], np.broadcast_to(poses[0, k], poses[:, k].shape)
            ):
                self._static[k] = coal.Transform3s(poses[0, k, :3, :3], poses[0, k, :3, 3])
        nj = model._tree[0].shape[0]
        self._geometry = RunGeometry(
            model._tree,
            model._geo,
            q,
            bodies,
            np.empty((nj, 3, 3)),
            np.empty((nj, 3)),
            np.full(1, -1, dtype=np.int64),  # the point whose kinematics are in oR, op
            model.slack,
        )

    def _query(self, n: int, pair: int) -> float:
        """The coal distance of a pair at point n, exactly as the reference computes it."""
        model = self.model
        if self._fk_point != n:
            pin.forwardKinematics(model.model, model.data, self.result.q[n])
            model._fk_q = None  # model.data now holds point n
            self._fk_point = n
        oMg = model.data.oMi[int(model._joint[pair])] * model._placement[pair]
        T1 = coal.Transform3s(oMg.rotation, oMg.translation)
        k = int(model._object[pair])
        ref = model.reference
        T2 = self._static.get(k)
        if T2 is None:
            T2 = ref.body_transform(model.data, self.result.object_poses[n], k)
        ref.result.clear()
        self.exact_calls += 1
        return float(
            coal.distance(model._shape[pair], T1, ref.object_shapes[k], T2, ref.request, ref.result)
        )

    def evaluate(self, s: int, n: int, floor: float, row: int) -> None:
        """Query pairs at n until c is known, or known to be ≤ ``floor``.

        The pair bounds and their order must be in row ``row`` of ``tb`` and ``pair_order``
        (:func:`_plan`).
        """
        sp = self.specs[s]
        tb = sp.tb[row].tolist()
        drow = sp.dist[n]
        cur = -math.inf
        exact = True
        for i in sp.pair_order[row].tolist():
            b = tb[i]
            if b <= cur:
                break
            if b <= floor:
                exact = False
                cur = max(cur, b)  # c ≤ this
                break
            d = float(drow[i])
            if d != d:
                d = self._query(n, sp.ids[i])
                drow[i] = d
                sp.normals[n, i] = self.model.reference.result.normal
            v = sp.margins[i] - d
            if v > cur:
                cur = v
        sp.state[n] = 1 if exact else 2
        sp.cval[n] = cur

    def value(self, s: int, n: int) -> float:
        """Exact c of constraint s at point n."""
        sp = self.specs[s]
        r = int(sp.rep[n])
        if sp.state[r] != 1:
            _plan(
                r,
                sp.bound,
                sp.margin,
                sp.sweep,
                sp.lower,
                sp.prev_eval,
                sp.next_eval,
                sp.tb[0],
                sp.pair_order[0],
            )
            self.evaluate(s, r, -math.inf, 0)
            _finish(r, sp.margin, sp.dist, sp.tb[0], sp.lower, sp.prev_eval, sp.next_eval)
        return float(sp.cval[r])

    def _walk(self, s: int, cand: np.ndarray, positive: bool, above: float = 0.0) -> float:
        sp = self.specs[s]
        arrays = sp.arrays()
        pos, best, count = 0, -math.inf, 0
        geometry = self._geometry
        while True:
            pos, best, count = _step(cand, pos, best, positive, above, count, arrays, geometry)
            if count == 0:
                return best
            floor = above if positive else best
            for row, n in enumerate(sp.pending[:count].tolist()):
                self.evaluate(s, n, floor, row)

    def reduce(
        self, s: int, pts: np.ndarray, weights: np.ndarray, floor: float | None = None
    ) -> float:
        """reduce_semi_infinite(c[pts], weights[pts]), with few exact values of c.

        With a ``floor`` ≤ 0: −inf when c ≤ floor is proven at every point (the exact
        value is then not sought), else the exact value.
        """
        if pts.size == 0:
            return 0.0
        sp = self.specs[s]
        ub = sp.ub
        rp = sp.rep[pts]  # nondecreasing
        inside = np.zeros(ub.size, dtype=np.bool_)
        inside[rp] = True
        cand = sp.order[inside[sp.order]]  # the mask's distinct states, by decreasing c_ub
        if floor is not None and floor <= 0.0:
            n_above = int(np.count_nonzero(ub[cand] > floor))
            if n_above:
                self._walk(s, cand[:n_above], positive=True, above=floor)
            exact = sp.state[rp] == 1
            if not np.any(exact & (sp.cval[rp] > floor)):
                return -math.inf  # every c ≤ floor: c_V ≤ floor
        # possible violations: c exactly wherever it may be > 0
        n_pos = int(np.count_nonzero(ub[cand] > 0.0))
        if n_pos:
            self._walk(s, cand[:n_pos], positive=True)
            pos = np.where(sp.state[rp] == 1, np.maximum(sp.cval[rp], 0.0), 0.0)
            if np.any(pos > 0.0):
                return float(np.sum(weights[pts] * pos))
        # it holds: the largest c, best-first
        return float(self._walk(s, cand, positive=False))
