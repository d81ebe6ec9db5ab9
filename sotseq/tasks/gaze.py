"""Gaze task: a head (camera) frame's axis pointing at a point in space (2D)."""

from __future__ import annotations

import numpy as np

from sotseq.robot.configuration import Configuration
from sotseq.tasks.base import Frame, Task, as_vector, skew


class GazeTask(Task):
    """A frame's axis pointing at a point: e = Bᵀ u, u = v / ‖v‖, v = Rᵀ (p* − p).

    u is the unit direction to the target seen from the frame; B holds the two axes
    orthogonal to the gaze axis, so e is 2D.

    e = 0 when the gaze axis points at the target. Its Jacobian is
    J = Bᵀ (I − u uᵀ) / ‖v‖ · (Rᵀ (Jv* − Jv) + [v]× Rᵀ Jω).

    Args:
        frame: The head or camera frame.
        target: World point to look at [m], or a :class:`Frame` whose origin is looked at.
        axis: Gaze axis in the frame's local axes (default x, forward on Talos's head).
        name: Task name.

    Note: like every 2D gaze task, e also vanishes when the target is exactly behind.
    """

    dim = 2

    def __init__(
        self,
        frame: Frame,
        target: np.ndarray | Frame,
        axis: np.ndarray | None = None,
        name: str = "gaze",
    ) -> None:
        self.name = name
        self.frame = frame
        self.target: np.ndarray | Frame = (
            target
            if hasattr(target, "placement")
            else as_vector(target, 3, f"task '{name}' target point")
        )
        a = as_vector(axis if axis is not None else [1.0, 0.0, 0.0], 3, f"task '{name}' axis")
        if np.linalg.norm(a) < 1e-9:
            raise ValueError(f"task '{name}' axis must be non-zero")
        a = a / np.linalg.norm(a)
        helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        b1 = np.cross(helper, a)
        b1 /= np.linalg.norm(b1)
        self.axis = a
        self.basis = np.stack([b1, np.cross(a, b1)])  # 2 × 3, rows orthogonal to a

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """2D gaze error and Jacobian."""
        oMf = self.frame.placement(conf)
        Jf = self.frame.jacobian(conf)
        if isinstance(self.target, np.ndarray):
            p_t, Jt = self.target, None
        else:
            p_t = self.target.placement(conf).translation
            Jt = self.target.jacobian(conf)[:3]
        R = oMf.rotation
        v = R.T @ (p_t - oMf.translation)
        dist = float(np.linalg.norm(v))
        if dist < 1e-9:
            raise ValueError(f"task '{self.name}': the target is at the frame's origin")
        u = v / dist
        dv = -R.T @ Jf[:3] + skew(v) @ R.T @ Jf[3:]
        if Jt is not None:
            dv = dv + R.T @ Jt
        J = self.basis @ ((np.eye(3) - np.outer(u, u)) / dist) @ dv
        return self.basis @ u, J
