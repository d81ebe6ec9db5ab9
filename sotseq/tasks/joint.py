"""Joint-space tasks: a subset of joints (e.g. a gripper), or the whole posture."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from sotseq._jit import internal
from sotseq.errors import NotFoundError
from sotseq.robot.configuration import Configuration
from sotseq.robot.model import RobotModel
from sotseq.tasks.base import BuildContext, Encoding, ParamCheck, Task, TaskType, as_vector
from sotseq.tasks.layout import TASK_JOINTS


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

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Compiled record: the joints' velocity indices and targets (a row selection)."""
        rec["type"], rec["dim"] = TASK_JOINTS, self.dim
        enc.joints([int(i) for i in self.indices], [float(v) for v in self.target])


class PostureTask(JointTask):
    """e = q − q*: the whole posture (every free joint)."""

    def __init__(
        self, robot: RobotModel, target: Sequence[float] | np.ndarray, name: str = "posture"
    ) -> None:
        super().__init__(robot, robot.joint_names, target, name)


def check_joints(c: ParamCheck, where: str, params: Mapping[str, Any]) -> None:
    """``joints``: a non-empty list of distinct joint names; ``target``: one value each."""
    joints = params.get("joints")
    if not isinstance(joints, list) or not joints:
        c.add(f"{where}.joints", "must be a non-empty list of joint names")
        return
    for j in joints:
        if j not in c.joint_names:
            c.add(f"{where}.joints", str(NotFoundError("joint", str(j), c.joint_names)))
    twice = sorted({str(j) for j in joints if joints.count(j) > 1})
    if twice:
        c.add(f"{where}.joints", f"joint named more than once: {', '.join(twice)}")
    c.vector(f"{where}.target", params.get("target"), len(joints))


def check_posture(c: ParamCheck, where: str, params: Mapping[str, Any]) -> None:
    """``target`` (optional): joint name → value; unnamed joints keep the initial value."""
    target = params.get("target")
    if target is None:
        return
    if not isinstance(target, Mapping):
        c.add(f"{where}.target", "must map joint names to values [rad]")
        return
    for j, v in target.items():
        if j not in c.joint_names:
            c.add(f"{where}.target", str(NotFoundError("joint", str(j), c.joint_names)))
        c.number(f"{where}.target.{j}", v)


def build_joints(ctx: BuildContext, params: Mapping[str, Any], name: str) -> JointTask:
    """The joint task of a mission task's parameters."""
    return JointTask(ctx.robot, params["joints"], params["target"], name)


def build_posture(ctx: BuildContext, params: Mapping[str, Any], name: str) -> PostureTask:
    """The posture task: the initial configuration with the named joints replaced."""
    q = ctx.q0.copy()
    for j, v in (params.get("target") or {}).items():
        q[ctx.robot.joint_index(j)] = float(v)
    return PostureTask(ctx.robot, q, name)


TYPES = (
    TaskType(
        "joints",
        frozenset({"joints", "target"}),
        frozenset({"joints", "target"}),
        check_joints,
        build_joints,
    ),
    TaskType("posture", frozenset({"target"}), frozenset(), check_posture, build_posture),
)


# -- compiled: the error kernel (its Jacobian is the row selection) -----------------


@internal
def joint_error(tasks, jidx, jtarget, q, k, e):  # type: ignore[no-untyped-def]
    """E = q[joints] − q* of joint task ``k``."""
    j0 = tasks[k].jptr
    for a in range(tasks[k].dim):
        e[a] = q[jidx[j0 + a]] - jtarget[j0 + a]
