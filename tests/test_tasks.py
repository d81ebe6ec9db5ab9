"""Every task type's Jacobian matches central finite differences of its error."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import pytest

from sotseq.errors import FrameNotFound, InvalidTarget, JointNotFound
from sotseq.robot.configuration import Configuration
from sotseq.robot.model import RobotModel
from sotseq.tasks import (
    FixedFrame,
    GazeTask,
    JointTask,
    OrientationTask,
    PoseTask,
    PositionTask,
    PostureTask,
    RelativeTask,
    RobotFrame,
    Task,
)

FRAMES = {
    "talos": (
        "gripper_left_base_link",
        "gripper_right_base_link",
        "rgbd_link",
        ["gripper_left_joint", "arm_right_4_joint"],
    ),
    "panda": ("panda_hand", "panda_link4", "panda_link7", ["panda_finger_joint1"]),
}


def _tasks(robot: RobotModel, rng: np.random.Generator) -> list[Task]:
    hand, other, head, joints = FRAMES[robot.name]
    target = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    return [
        JointTask(robot, joints, rng.normal(size=len(joints)), name="joints"),
        PostureTask(robot, rng.normal(size=robot.nq)),
        PositionTask(RobotFrame(robot, hand), rng.normal(size=3)),
        OrientationTask(RobotFrame(robot, hand), pin.exp3(rng.normal(size=3))),
        PoseTask(RobotFrame(robot, hand), target),
        RelativeTask(RobotFrame(robot, hand), RobotFrame(robot, other), target),
        RelativeTask(RobotFrame(robot, hand), FixedFrame("box", target), name="rel_fixed"),
        GazeTask(RobotFrame(robot, head), np.array([1.5, 0.3, 0.8])),
        GazeTask(RobotFrame(robot, head), RobotFrame(robot, hand), name="gaze_hand"),
    ]


def _fd_jacobian(f: Callable[[np.ndarray], np.ndarray], q: np.ndarray, h: float = 1e-6):
    cols = []
    for k in range(q.size):
        dq = np.zeros(q.size)
        dq[k] = h
        cols.append((f(q + dq) - f(q - dq)) / (2 * h))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("robot_name", ["talos", "panda"])
def test_every_task_jacobian_matches_finite_differences(robot_name, request, rng):
    robot: RobotModel = request.getfixturevalue(robot_name)
    tasks = _tasks(robot, rng)
    assert {type(t).__name__ for t in tasks} >= {
        "JointTask",
        "PostureTask",
        "PositionTask",
        "OrientationTask",
        "PoseTask",
        "RelativeTask",
        "GazeTask",
    }
    for _ in range(5):
        q = robot.random_configuration(rng)
        conf = Configuration(robot, q)
        probe = Configuration(robot, q)

        for task in tasks:
            e, J = task.compute(conf)
            assert e.shape == (task.dim,) and J.shape == (task.dim, robot.nv)

            def err(x: np.ndarray, task: Task = task, probe=probe) -> np.ndarray:
                probe.update(x)
                return task.error(probe)

            J_fd = _fd_jacobian(err, q)
            np.testing.assert_allclose(J, J_fd, atol=1e-6, rtol=1e-5, err_msg=task.name)


def test_errors_vanish_at_their_target(talos):
    conf = Configuration(talos, talos.q_reference)
    hand = RobotFrame(talos, "gripper_left_base_link")
    oMh = hand.placement(conf)
    assert np.allclose(PoseTask(hand, oMh).error(conf), 0.0, atol=1e-12)
    assert np.allclose(PositionTask(hand, oMh.translation).error(conf), 0.0)
    head = RobotFrame(talos, "rgbd_link")
    oMc = head.placement(conf)
    ahead = oMc.translation + 2.0 * oMc.rotation[:, 0]
    assert np.allclose(GazeTask(head, ahead).error(conf), 0.0, atol=1e-12)
    assert np.linalg.norm(GazeTask(head, oMc.translation + oMc.rotation[:, 1]).error(conf)) > 0.9


def test_bad_task_input_raises_library_errors(talos):
    with pytest.raises(FrameNotFound, match="gripper_left_base_link"):
        RobotFrame(talos, "gripper_lft")
    with pytest.raises(JointNotFound, match="arm_left_1_joint"):
        JointTask(talos, ["arm_left_9_joint"], [0.0])
    with pytest.raises(JointNotFound):
        JointTask(talos, ["leg_left_1_joint"], [0.0])  # locked, so not a free joint
    with pytest.raises(InvalidTarget, match="2 finite numbers"):
        JointTask(talos, ["gripper_left_joint", "gripper_right_joint"], [0.0])
    with pytest.raises(InvalidTarget, match="3 finite numbers"):
        PositionTask(RobotFrame(talos, "gripper_left_base_link"), np.zeros(2))
    with pytest.raises(InvalidTarget, match="rotation"):
        OrientationTask(RobotFrame(talos, "gripper_left_base_link"), np.ones((3, 3)))
