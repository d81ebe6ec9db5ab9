"""Task functions: errors e(q) and Jacobians ∂e/∂q."""

from sotseq.tasks.base import FixedFrame, Frame, RobotFrame, Task
from sotseq.tasks.frame import OrientationTask, PoseTask, PositionTask, RelativeTask
from sotseq.tasks.gaze import GazeTask
from sotseq.tasks.joint import JointTask, PostureTask

__all__ = [
    "FixedFrame",
    "Frame",
    "GazeTask",
    "JointTask",
    "OrientationTask",
    "PoseTask",
    "PositionTask",
    "PostureTask",
    "RelativeTask",
    "RobotFrame",
    "Task",
]
