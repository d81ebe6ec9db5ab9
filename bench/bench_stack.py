"""Time one Stack-of-Tasks step on the Talos upper body (20 DOF, 4 active tasks).

Covers kinematics, task Jacobians and the hierarchical solve; prints µs per step and
the share spent in Pinocchio's kinematics.  Run: ``python bench/bench_stack.py``.
"""

from __future__ import annotations

import platform
import time

import numpy as np
import pinocchio as pin

from sotseq import AdaptiveGain, Configuration, Stack, load_robot
from sotseq.tasks import JointTask, PoseTask, PostureTask, RobotFrame


def main(steps: int = 2000) -> None:
    full = load_robot("talos")
    robot = load_robot("talos", [n for n in full.joint_names if n.startswith("leg")])
    conf = Configuration(robot, robot.q_reference)
    left = RobotFrame(robot, "gripper_left_base_link")
    right = RobotFrame(robot, "gripper_right_base_link")
    tl, tr = left.placement(conf), right.placement(conf)
    stack = Stack()
    stack.add(
        PoseTask(left, pin.SE3(tl.rotation, tl.translation + [0.2, 0.1, 0.1]), "left"),
        AdaptiveGain(0.5, 3.0, 5.0),
    )
    stack.add(
        PoseTask(right, pin.SE3(tr.rotation, tr.translation + [0.2, -0.1, 0.1]), "right"),
        AdaptiveGain(0.5, 3.0, 5.0),
    )
    stack.add(JointTask(robot, ["gripper_left_joint"], [-0.9], "grip"), AdaptiveGain.constant(2))
    stack.add(PostureTask(robot, robot.q_reference), AdaptiveGain.constant(1.0))
    dt, q = 0.005, robot.q_reference.copy()

    t0 = time.perf_counter()
    for _ in range(steps):
        conf.update(q)
        q = q + dt * stack.solve(conf)
    per_step = (time.perf_counter() - t0) / steps

    t0 = time.perf_counter()
    for _ in range(steps):
        conf.update(q)
    kin = (time.perf_counter() - t0) / steps

    print(f"machine: {platform.processor() or platform.machine()}, {platform.python_version()}")
    print(
        f"Talos upper body: {robot.nv} DOF, {len(stack)} tasks "
        f"({', '.join(stack.names)}), {steps} steps"
    )
    print(f"stack step (kinematics + Jacobians + hierarchical solve): {per_step * 1e6:8.1f} µs")
    print(
        f"  of which Pinocchio kinematics (computeJointJacobians + frames): {kin * 1e6:6.1f} µs"
        f" ({kin / per_step:.1%})"
    )
    print(f"final left-hand error: {np.linalg.norm(stack.entries[0].task.error(conf)):.2e}")


if __name__ == "__main__":
    main()
