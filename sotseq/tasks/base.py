"""Task function base class and frame features ("Task function formalism" of the paper).

A task gives an error e(q) = s(q) − s* and its Jacobian J = ∂e/∂q, eq. (1): ė = J q̇.
Frames are abstracted by :class:`Frame` so that a task may act on a robot frame or on a
world object's frame (static, or carried by the robot's hand).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from sotseq.errors import InvalidTarget, SotseqError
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


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross product a × b of 3-vectors, the same float operations as ``np.cross``.

    ``np.cross`` spends tens of microseconds on axis handling per call; the reference
    simulator calls this several times per step.
    """
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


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


def rpy_pose(position: Sequence[float] | np.ndarray, rpy: Sequence[float] | np.ndarray) -> pin.SE3:
    """SE(3) placement from a position [m] and roll-pitch-yaw angles [rad]."""
    return pin.SE3(pin.rpy.rpyToMatrix(*map(float, rpy)), np.asarray(position, dtype=float))


class Encoding(Protocol):
    """Where a task writes its compiled record (:func:`sotseq.simulation.encode.encode_mission`)."""

    def frame(self, frame: Frame) -> int:
        """A new frame slot for ``frame``; its index."""

    def object(self, name: str) -> int:
        """Index of object ``name`` in mission order."""

    def joints(self, indices: Sequence[int], targets: Sequence[float]) -> None:
        """Append a joint task's velocity indices and targets."""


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

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Fill this task's compiled record ``rec`` (:data:`sotseq.tasks.layout.TASK_DTYPE`).

        Raises:
            SotseqError: The task has no compiled twin.
        """
        raise SotseqError(
            f"task '{self.name}' of type {type(self).__name__} is not supported by the "
            "compiled simulator"
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, dim={self.dim})"


# -- task types: what the mission format, the runtime and the compiled path need ----------


class ParamCheck(Protocol):
    """What a task type's parameter check sees (the mission reader implements it).

    Each method records a one-line problem at ``where`` (a path such as ``tasks[2].target``)
    instead of raising, so that a mission reports every problem at once.
    """

    @property
    def joint_names(self) -> Sequence[str]:
        """The robot's free joints."""

    @property
    def objects(self) -> Mapping[str, Mapping[str, Any]]:
        """The mission's objects as read (name → fields)."""

    def add(self, where: str, what: str) -> None:
        """Record a problem."""

    def keys(
        self, where: str, data: Mapping[str, Any], allowed: set[str], required: set[str]
    ) -> None:
        """Unknown and missing fields of a mapping."""

    def number(self, where: str, value: Any) -> float | None:
        """A finite number, or None (problem recorded)."""

    def vector(self, where: str, value: Any, size: int) -> np.ndarray | None:
        """A list of ``size`` finite numbers, or None (problem recorded)."""

    def pose(self, where: str, value: Any) -> pin.SE3 | None:
        """``{position, rpy}`` (each optional), or None (problem recorded)."""

    def frame(self, where: str, name: Any) -> None:
        """A robot frame, an object or an object's sub-frame (``can.grasp``)."""


class BuildContext(Protocol):
    """What a task type needs to build its runtime task (:mod:`sotseq.simulation.instantiate`)."""

    @property
    def robot(self) -> RobotModel:
        """The mission's robot."""

    @property
    def q0(self) -> np.ndarray:
        """The mission's initial configuration."""

    @property
    def state(self) -> Any:
        """The run's scene state (:class:`sotseq.scene.model.SceneState`), for object tasks."""

    def frame(self, name: str) -> Frame:
        """A robot frame, an object or an object's sub-frame, as a :class:`Frame`."""


@dataclass(frozen=True)
class TaskType:
    """A task type of the mission format: its fields, their check, its runtime task.

    Each type lives in one module of :mod:`sotseq.tasks` (reference e(q) and J(q), its
    ``encode`` to the compiled tables, its compiled kernel and its tangent derivative), which
    declares its types in ``TYPES``; :mod:`sotseq.tasks.registry` collects them.

    Attributes:
        name: The ``type:`` of a mission task.
        fields: Parameters the type accepts (besides the common ones).
        required: Parameters it needs.
        check: ``check(c, where, params)`` records problems of the parameters.
        build: ``build(ctx, params, name)`` gives the runtime :class:`Task`.
    """

    name: str
    fields: frozenset[str]
    required: frozenset[str]
    check: Callable[[ParamCheck, str, Mapping[str, Any]], None]
    build: Callable[[BuildContext, Mapping[str, Any], str], Task]
