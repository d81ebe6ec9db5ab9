"""Robot–robot collision pairs of eq. (11c), as Pinocchio and MoveIt count them.

The paper checks "both collision with the environment and self-collision of the robot".
A self-collision constraint names two groups of links; its pairs are the (geometry of the
first group, geometry of the second) whose distance can change and that the robot's
description does not exclude:

- two geometries on the same joint of the (reduced) model are rigidly fixed to each other:
  their distance never changes (Pinocchio's ``addAllCollisionPairs`` leaves such pairs
  out too);
- links joined by one URDF joint touch at that joint (MoveIt's "Adjacent"): left out;
- pairs that the SRDF disables (``<disable_collisions link1 link2>``, MoveIt's allowed
  collision matrix) are removed by Pinocchio's ``removeCollisionPairs``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from functools import lru_cache
from pathlib import Path

import pinocchio as pin

from sotseq.errors import SotseqError
from sotseq.robot.model import RobotModel

__all__ = ["self_collision_pairs", "urdf_adjacent_links"]


@lru_cache(maxsize=16)
def urdf_adjacent_links(urdf: Path) -> frozenset[frozenset[str]]:
    """Every {parent link, child link} that one joint of the URDF joins."""
    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise SotseqError(f"cannot read the links of {urdf}: {exc}") from exc
    out = set()
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is not None and child is not None:
            out.add(frozenset((str(parent.get("link")), str(child.get("link")))))
    return frozenset(out)


def self_collision_pairs(
    robot: RobotModel, links: Sequence[str], other_links: Sequence[str]
) -> list[tuple[int, int]]:
    """Collision geometry pairs (first group, second group) of a self-collision constraint.

    Args:
        robot: The robot; its collision geometry and ``srdf_path``.
        links: Links of the first group (each with collision geometry).
        other_links: Links of the second group.

    Returns:
        ``(geometry a, geometry b)`` indices in ``robot.collision_model``, each unordered
        pair once, in the order of the groups; rigidly fixed, adjacent and SRDF-disabled
        pairs left out.

    Raises:
        FrameNotFound: A link without collision geometry (the error lists those with).
        SotseqError: No pair is left.
    """
    geom = robot.collision_model
    objects = geom.geometryObjects
    adjacent = urdf_adjacent_links(robot.urdf_path)
    candidates: list[tuple[int, int]] = []
    seen: set[frozenset[int]] = set()
    for a in dict.fromkeys(links):
        for b in dict.fromkeys(other_links):
            if frozenset((a, b)) in adjacent:
                continue
            for ga in robot.link_geometries(a):
                for gb in robot.link_geometries(b):
                    key = frozenset((ga, gb))
                    if ga == gb or key in seen:
                        continue
                    seen.add(key)
                    if objects[ga].parentJoint != objects[gb].parentJoint:
                        candidates.append((ga, gb))
    kept = _srdf_filter(robot, candidates)
    if not kept:
        srdf = f" or disabled by {robot.srdf_path.name}" if robot.srdf_path else ""
        raise SotseqError(
            f"no pair to check between [{', '.join(links)}] and [{', '.join(other_links)}]: "
            f"every pair is on one rigid body, adjacent{srdf}"
        )
    return kept


def _srdf_filter(robot: RobotModel, pairs: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """The pairs that the robot's SRDF does not disable (Pinocchio's removeCollisionPairs)."""
    if robot.srdf_path is None or not pairs:
        return pairs
    geom = robot.collision_model.copy()  # the robot's own model keeps no pairs
    for ga, gb in pairs:
        geom.addCollisionPair(pin.CollisionPair(ga, gb))
    try:
        pin.removeCollisionPairs(robot.model, geom, str(robot.srdf_path), False)
    except (RuntimeError, ValueError) as exc:
        raise SotseqError(f"cannot read the SRDF {robot.srdf_path}: {exc}") from exc
    left = {frozenset((cp.first, cp.second)) for cp in geom.collisionPairs}
    return [pair for pair in pairs if frozenset(pair) in left]
