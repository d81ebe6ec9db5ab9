"""Compiled (Numba) kernels: kinematics, frame Jacobians, SO(3) log, and the simulator."""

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
from sotseq.fast.linalg import hierarchical_solve_fast
from sotseq.fast.simulator import FastModel, fast_model, simulate_fast

__all__ = [
    "FastModel",
    "KinematicTree",
    "build_tree",
    "compute_frame_jacobian",
    "compute_frame_placement",
    "fast_model",
    "forward_kinematics",
    "frame_jacobian",
    "frame_placement",
    "hierarchical_solve_fast",
    "jlog3",
    "log3",
    "placements",
    "point_jacobian",
    "simulate_fast",
]
