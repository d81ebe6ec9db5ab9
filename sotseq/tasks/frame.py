"""Frame tasks: position (3D), orientation (3D, SO(3) log), pose (6D) and relative pose.

All four share one formula. With a frame a and a reference frame b (the world for
absolute tasks), the relative placement is R = R_bᵀ R_a, p = R_bᵀ (p_a − p_b). The error
is e = [p − p*; log₃(R*ᵀ R)] and its Jacobian

    J_p = R_bᵀ (Jv_a − Jv_b + [p_a − p_b]× Jω_b),
    J_R = Jlog₃(e_R) R_aᵀ (Jω_a − Jω_b),

where Jv, Jω are the ``LOCAL_WORLD_ALIGNED`` frame Jacobians. Position and orientation
are decoupled (not the SE(3) log), so each part is the usual 3D task of the field.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from sotseq.robot.configuration import Configuration
from sotseq.tasks.base import Frame, Task, as_rotation, as_vector, skew


def relative_pose_error(
    conf: Configuration, frame: Frame, reference: Frame | None, target: pin.SE3
) -> tuple[np.ndarray, np.ndarray]:
    """6D error [p − p*; log₃(R*ᵀ R)] of ``frame`` in ``reference``, and its Jacobian.

    Args:
        conf: Configuration with kinematics computed.
        frame: The controlled frame a.
        reference: Frame b the target is expressed in; ``None`` for the world.
        target: Desired placement of a in b.
    """
    oMa = frame.placement(conf)
    Ja = frame.jacobian(conf)
    if reference is None:
        R_b, p_b = np.eye(3), np.zeros(3)
        Jb = None
    else:
        oMb = reference.placement(conf)
        R_b, p_b = oMb.rotation, oMb.translation
        Jb = reference.jacobian(conf)
    d = oMa.translation - p_b
    p_rel = R_b.T @ d
    R_rel = R_b.T @ oMa.rotation
    R_err = target.rotation.T @ R_rel
    e_rot = pin.log3(R_err)
    e = np.concatenate([p_rel - target.translation, e_rot])
    jv, jw = Ja[:3], Ja[3:]
    if Jb is not None:
        jv = jv - Jb[:3] + skew(d) @ Jb[3:]
        jw = jw - Jb[3:]
    J = np.vstack([R_b.T @ jv, pin.Jlog3(R_err) @ oMa.rotation.T @ jw])
    return e, J


class PositionTask(Task):
    """e = p(q) − p*: the origin of a frame at a world point (3D).

    Args:
        frame: The controlled frame.
        target: Desired world position [m].
        name: Task name.
    """

    dim = 3

    def __init__(self, frame: Frame, target: np.ndarray, name: str = "position") -> None:
        self.name = name
        self.frame = frame
        self.target = as_vector(target, 3, f"task '{name}' target position")

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """Position error and the linear rows of the frame Jacobian."""
        oMa = self.frame.placement(conf)
        return oMa.translation - self.target, self.frame.jacobian(conf)[:3].copy()


class OrientationTask(Task):
    """e = log₃(R*ᵀ R(q)): a frame's orientation (3D, in the frame's local axes).

    Args:
        frame: The controlled frame.
        target: Desired world rotation (3 × 3).
        name: Task name.
    """

    dim = 3

    def __init__(self, frame: Frame, target: np.ndarray, name: str = "orientation") -> None:
        self.name = name
        self.frame = frame
        self.target = as_rotation(target, f"task '{name}' target rotation")

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """Orientation error and Jlog₃ Rᵀ Jω."""
        oMa = self.frame.placement(conf)
        R_err = self.target.T @ oMa.rotation
        e = pin.log3(R_err)
        return e, pin.Jlog3(R_err) @ oMa.rotation.T @ self.frame.jacobian(conf)[3:]


class PoseTask(Task):
    """e = [p − p*; log₃(R*ᵀ R)]: a frame's full placement in the world (6D).

    Args:
        frame: The controlled frame.
        target: Desired world placement.
        name: Task name.
    """

    dim = 6

    def __init__(self, frame: Frame, target: pin.SE3, name: str = "pose") -> None:
        if not isinstance(target, pin.SE3):
            raise TypeError(f"task '{name}' target must be a pinocchio.SE3")
        self.name = name
        self.frame = frame
        self.target = target

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """6D error and Jacobian (see the module docstring)."""
        return relative_pose_error(conf, self.frame, None, self.target)


class RelativeTask(Task):
    """A frame's placement relative to another frame (6D), e.g. a hand at an object.

    Args:
        frame: The controlled frame a.
        reference: The frame b the target is expressed in; it may move.
        target: Desired placement of a in b (identity: a coincides with b).
        name: Task name.
    """

    dim = 6

    def __init__(
        self, frame: Frame, reference: Frame, target: pin.SE3 | None = None, name: str = "relative"
    ) -> None:
        self.name = name
        self.frame = frame
        self.reference = reference
        self.target = target if target is not None else pin.SE3.Identity()

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """6D relative error and Jacobian (see the module docstring)."""
        return relative_pose_error(conf, self.frame, self.reference, self.target)
