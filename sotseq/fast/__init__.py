"""Compiled (Numba) kernels: forward kinematics, frame Jacobians and SO(3) log."""

from sotseq.fast.kinematics import (
    KinematicTree,
    build_tree,
    compute_frame_jacobian,
    compute_frame_placement,
    forward_kinematics,
    frame_jacobian,
    frame_placement,
    jlog3,
    log3,
    placements,
    point_jacobian,
)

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
