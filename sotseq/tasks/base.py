"""Task function base class and frame features ("Task function formalism" of the paper).

A task gives an error e(q) = s(q) − s* and its Jacobian J = ∂e/∂q, eq. (1): ė = J q̇.
Frames are abstracted by :class:`Frame` so that a task may act on a robot frame or on a
world object's frame (static, or carried by the robot's hand).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Protocol

import numpy as np
import pinocchio as pin

from sotseq.errors import InvalidTarget
from sotseq.robot.configuration import Configuration
from sotseq.robot.model import RobotModel


class Frame(Protocol):
    """Anything with a world placement and a 6 × nv Jacobian at a configuration.

    The Jacobian follows Pinocchio's ``LOCAL_WORLD_ALIGNED`` convention: rows 0–2 map q̇ to
    the frame origin's velocity in world axes, rows 3–5 to its angular velocity.
    """

    name: str

    def placement(self, conf: Configuration) -> pin.SE3:
        """World placement of the frame."""
        ...

    def jacobian(self, conf: Configuration) -> np.ndarray:
        """6 × nv Jacobian (``LOCAL_WORLD_ALIGNED``)."""
        ...


class RobotFrame:
    """A frame of the robot model, looked up by name.

    Raises:
        FrameNotFound: The robot has no such frame (the error lists the valid ones).
    """

    def __init__(self, robot: RobotModel, name: str) -> None:
        self.name = name
        self.frame_id = robot.frame_id(name)

    def placement(self, conf: Configuration) -> pin.SE3:
        """World placement of the frame."""
        return conf.frame_placement(self.frame_id)

    def jacobian(self, conf: Configuration) -> np.ndarray:
        """6 × nv frame Jacobian (``LOCAL_WORLD_ALIGNED``)."""
        return conf.frame_jacobian(self.frame_id)


class FixedFrame:
    """A frame fixed in the world (its Jacobian is zero)."""

    def __init__(self, name: str, placement: pin.SE3) -> None:
        self.name = name
        self._placement = placement

    def placement(self, conf: Configuration) -> pin.SE3:
        """World placement of the frame."""
        return self._placement

    def jacobian(self, conf: Configuration) -> np.ndarray:
        """Zero 6 × nv Jacobian."""
        return np.zeros((6, conf.robot.nv))


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix [v]×, so that [v]× w = v × w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def as_vector(value: object, size: int, what: str) -> np.ndarray:
    """A float vector of the given size, or :class:`InvalidTarget` naming ``what``."""
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InvalidTarget(f"{what} must be {size} numbers, got {value!r}") from exc
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise InvalidTarget(f"{what} must be {size} finite numbers, got {value!r}")
    return arr


def as_rotation(value: object, what: str) -> np.ndarray:
    """A 3 × 3 rotation matrix, or :class:`InvalidTarget` naming ``what``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidTarget(f"{what} must be a 3x3 rotation matrix, got {value!r}") from exc
    if (
        arr.shape != (3, 3)
        or not np.allclose(arr.T @ arr, np.eye(3), atol=1e-6)
        or np.linalg.det(arr) < 0
    ):
        raise InvalidTarget(f"{what} must be a 3x3 rotation matrix, got shape {arr.shape}")
    return arr


class Task(ABC):
    """A task function: error e(q) and Jacobian J(q) = ∂e/∂q.

    Subclasses implement :meth:`compute` only. ``dim`` is the size of e.
    """

    name: str
    dim: int

    @abstractmethod
    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """Error e (dim,) and Jacobian J (dim × nv) at ``conf``."""

    def error(self, conf: Configuration) -> np.ndarray:
        """Error e = s(q) − s*."""
        return self.compute(conf)[0]

    def jacobian(self, conf: Configuration) -> np.ndarray:
        """Jacobian J = ∂e/∂q, so that ė = J q̇ (eq. 1)."""
        return self.compute(conf)[1]

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dim={self.dim})"
