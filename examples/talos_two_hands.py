"""Talos reaches with both hands through a two-task Stack of Tasks (headless)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from sotseq import AdaptiveGain, Configuration, Stack, load_robot
from sotseq.tasks import PositionTask, PostureTask, RobotFrame


def main() -> None:
    full = load_robot("talos")
    robot = load_robot("talos", [n for n in full.joint_names if n.startswith("leg")])
    conf = Configuration(robot, robot.q_reference)

    left = RobotFrame(robot, "gripper_left_base_link")
    target = left.placement(conf).translation + np.array([0.25, 0.0, 0.15])
    stack = Stack()
    stack.add(PositionTask(left, target, "reach_left"), AdaptiveGain(0.5, 3.0, 20.0))
    stack.add(PostureTask(robot, robot.q_reference), AdaptiveGain.constant(1.0))

    dt, q = 0.005, conf.q.copy()
    for step in range(601):
        if step % 100 == 0:
            err = np.linalg.norm(stack.entries[0].task.error(conf))
            print(f"t = {step * dt:4.1f} s   |e_reach_left| = {err:.4f} m")
        q = pin.integrate(robot.model, q, dt * stack.solve(conf))
        conf.update(q)


if __name__ == "__main__":
    main()
