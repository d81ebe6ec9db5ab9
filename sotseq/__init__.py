"""sotseq: time-optimal realization of a robot mission executed by a Stack of Tasks."""

from sotseq.configuration import Configuration
from sotseq.errors import SotseqError
from sotseq.gain import AdaptiveGain
from sotseq.robot import RobotModel, load_robot, robot_names
from sotseq.stack import Stack, hierarchical_solve

__all__ = [
    "AdaptiveGain",
    "Configuration",
    "RobotModel",
    "SotseqError",
    "Stack",
    "hierarchical_solve",
    "load_robot",
    "robot_names",
]

__version__ = "0.1.0"
