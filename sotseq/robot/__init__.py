"""The robot: a Pinocchio model with locked joints, its kinematics and configurations.

- :mod:`~sotseq.robot.model`: :class:`RobotModel`, :func:`load_robot` (URDF or example-robot-data);
- :mod:`~sotseq.robot.configuration`: :class:`Configuration`, kinematics computed once per step;
- :mod:`~sotseq.robot.kinematics`: the compiled (Numba) forward kinematics, mirroring Pinocchio.
"""

from sotseq.robot.configuration import Configuration
from sotseq.robot.model import RobotModel, load_robot, robot_names

__all__ = ["Configuration", "RobotModel", "load_robot", "robot_names"]
