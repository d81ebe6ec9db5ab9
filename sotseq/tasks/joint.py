"""Joint-space tasks: a subset of joints (e.g. a gripper), or the whole posture."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sotseq.robot.configuration import Configuration
from sotseq.robot.model import RobotModel
from sotseq.tasks.base import Task, as_vector


class JointTask(Task):
    """e = q[joints] − q*: drive some joints to target values.

    Args:
        robot: The robot model.
        joints: Joint names.
        target: One value per joint [rad or m].
        name: Task name.

    Raises:
        JointNotFound: An unknown joint name.
        InvalidTarget: A target that does not have one value per joint.
    """

    def __init__(
        self,
        robot: RobotModel,
        joints: Sequence[str],
        target: Sequence[float] | np.ndarray,
        name: str = "joints",
    ) -> None:
        self.name = name
        self.joints = list(joints)
        self.indices = np.array([robot.joint_index(j) for j in self.joints], dtype=int)
        self.dim = len(self.joints)
        self.target = as_vector(target, self.dim, f"task '{name}' target")
        self._jacobian = np.zeros((self.dim, robot.nv))
        self._jacobian[np.arange(self.dim), self.indices] = 1.0

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """Error q[joints] − q* and the row-selection Jacobian."""
        return conf.q[self.indices] - self.target, self._jacobian.copy()


class PostureTask(JointTask):
    """e = q − q*: the whole posture (every free joint)."""

    def __init__(
        self, robot: RobotModel, target: Sequence[float] | np.ndarray, name: str = "posture"
    ) -> None:
        super().__init__(robot, robot.joint_names, target, name)
