"""A robot configuration with its kinematics computed: the per-step workspace.

The task functions read frame placements and Jacobians from here, so that one call to
Pinocchio per step serves every task in the stack.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from sotseq.errors import InvalidConfiguration
from sotseq.robot.model import RobotModel


class Configuration:
    """Robot model, Pinocchio data and a configuration q with kinematics up to date.

    Args:
        robot: The robot model.
        q: Configuration [rad or m], shape (nq,).
    """

    def __init__(self, robot: RobotModel, q: np.ndarray) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.create_data()
        self.q = np.zeros(robot.nq)
        self.version = 0  # counts updates: what is derived from q may be cached by it
        self.update(q)

    def update(self, q: np.ndarray) -> None:
        """Set q and compute joint Jacobians and frame placements (one Pinocchio pass)."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.nq,):
            raise InvalidConfiguration(f"q has shape {q.shape}, expected ({self.robot.nq},)")
        self.q = q.copy()
        self.version += 1
        pin.computeJointJacobians(self.model, self.data, self.q)
        pin.updateFramePlacements(self.model, self.data)

    def frame_placement(self, frame_id: int) -> pin.SE3:
        """World placement of frame ``frame_id``."""
        return self.data.oMf[frame_id]

    def frame_jacobian(self, frame_id: int) -> np.ndarray:
        """Frame Jacobian, 6 × nv: origin velocity and angular velocity, in world axes.

        This is Pinocchio's ``LOCAL_WORLD_ALIGNED`` convention, linear rows first.
        """
        return pin.getFrameJacobian(self.model, self.data, frame_id, pin.LOCAL_WORLD_ALIGNED)
