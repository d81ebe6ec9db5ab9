"""Missions: tasks, temporal relations, world objects and constraints, read from YAML.

A :class:`Mission` is an immutable description; it never changes while a simulation
runs. :func:`load_mission` reads and validates a file and reports *every* problem it
finds, one line each, in a :class:`~sotseq.errors.MissionError`. The format is
documented in ``docs/mission-format.md``.
"""

from __future__ import annotations

import math
import os
import reprlib
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import yaml

from sotseq._io import read_text_limited
from sotseq._yaml import load_yaml
from sotseq.control.gain import AdaptiveGain
from sotseq.errors import MissionError, NotFoundError, SotseqError
from sotseq.limits import MAX_MAGNITUDE, finite
from sotseq.robot.model import RobotModel, load_robot
from sotseq.tasks.base import rpy_pose
from sotseq.tasks.registry import TASK_TYPES as REGISTRY

#: The task types (their one registration: :mod:`sotseq.tasks.registry`).
TASK_TYPES = tuple(REGISTRY)
#: Relation type -> (event of `before`, event of `after`), eq. (6) and Fig. 1.
RELATION_TYPES: dict[str, tuple[str, str]] = {
    "begin-begin": ("entry", "entry"),
    "regulated-begin": ("regulated", "entry"),
    "end-begin": ("removal", "entry"),
    "regulated-end": ("regulated", "removal"),
    "end-end": ("removal", "removal"),
}
EVENTS = ("entry", "regulated", "removal")
SHAPES = ("box", "sphere", "capsule", "cylinder")
GAIN_PARAMETERS = ("lambda_i", "lambda_f", "beta")
TIMING_PARAMETERS = ("entry", "removal")


@dataclass(frozen=True)
class Hinge:
    """A revolute hinge of a world object (e.g. a door).

    Attributes:
        axis: Unit axis in the world [-].
        point: A point of the axis in the world [m].
        range: Allowed angles (min, max) [rad], 0 at the object's initial pose.
    """

    axis: np.ndarray
    point: np.ndarray
    range: tuple[float, float]


@dataclass(frozen=True)
class Attachment:
    """An object held by a robot frame between two task events.

    Attributes:
        frame: Robot frame that holds the object.
        start: (task, event) at which the frame grasps the object.
        end: (task, event) at which it lets go, or None to hold until the end.
    """

    frame: str
    start: tuple[str, str]
    end: tuple[str, str] | None


@dataclass(frozen=True)
class ObjectSpec:
    """A world object: one primitive shape, optionally hinged, attached or parented.

    Attributes:
        name: Unique name.
        shape: Kind, one of :data:`SHAPES`.
        size: Box side lengths, sphere radius, or capsule/cylinder (radius, length) [m].
        pose: Initial world placement.
        frames: Named sub-frames in the object's coordinates (e.g. a grasp frame).
        hinge: Hinge, for a door.
        attach: Robot frame that carries it between two events.
        parent: Object this one is rigidly fixed to (a handle on a door).
        color: RGBA for figures and replays.
        mass: Mass [kg] (default 0: massless). A rigidly held object loads the joint of
            the frame that holds it (torque limits); a hinged one is carried by its hinge.
        inertia: Rotational inertia about the object's origin, in its axes, 3 × 3
            [kg m²]; None: that of a solid body of the shape with ``mass``
            (:func:`sotseq.constraints.dynamics.shape_inertia`).
    """

    name: str
    shape: str
    size: tuple[float, ...]
    pose: pin.SE3
    frames: Mapping[str, pin.SE3] = field(default_factory=dict)
    hinge: Hinge | None = None
    attach: Attachment | None = None
    parent: str | None = None
    color: tuple[float, float, float, float] = (0.7, 0.7, 0.75, 1.0)
    mass: float = 0.0
    inertia: np.ndarray | None = None


@dataclass(frozen=True)
class TaskSpec:
    """One task of the mission, as written in the file.

    Attributes:
        name: Unique name.
        type: One of :data:`TASK_TYPES`.
        priority: Rank in the stack, 0 = highest.
        tolerance: ε, regulated when ‖e‖ ≤ ε.
        optional: Optional tasks need not be regulated before removal (8b).
        gain: Initial gain, eq. (5).
        entry: Initial entry time tI [s], if given.
        removal: Initial removal time tF [s], if given.
        fixed: Parameters the optimizer must not change (``entry``, ``removal``,
            ``lambda_i``, ``lambda_f``, ``beta``).
        params: Type-specific fields (frame, target, joints, object...).
        group: Body-part label for figures ("right arm", "grippers"...).
        transition: Duration τ [s] of the task's activation ramps at entry and removal
            (``sotseq.control.transition``); 0 is the paper's hard switch.
    """

    name: str
    type: str
    priority: int
    tolerance: float
    optional: bool
    gain: AdaptiveGain
    entry: float | None
    removal: float | None
    fixed: tuple[str, ...]
    params: Mapping[str, Any]
    group: str
    transition: float = 0.0


@dataclass(frozen=True)
class Relation:
    """A temporal relation: ``<event of before> <= <event of after>``, eq. (6)."""

    before: str
    after: str
    type: str

    @property
    def events(self) -> tuple[str, str]:
        """(event of before, event of after)."""
        return RELATION_TYPES[self.type]


@dataclass(frozen=True)
class CollisionSpec:
    """Robot links that must keep ``margin`` away from some objects or links, eq. (11c).

    Attributes:
        links: Robot links (those with collision geometry).
        objects: Mission objects they are checked against (environment collision).
        margin: Smallest distance allowed [m].
        other_links: Robot links they are checked against instead (self-collision,
            ``robot_other``); the pairs are those of
            :func:`sotseq.robot.collision_pairs.self_collision_pairs` (SRDF-disabled and
            adjacent pairs left out).
    """

    links: tuple[str, ...]
    objects: tuple[str, ...]
    margin: float
    other_links: tuple[str, ...] = ()

    @property
    def is_self(self) -> bool:
        """Whether this is a self-collision constraint (robot links on both sides)."""
        return bool(self.other_links)


@dataclass(frozen=True)
class ConstraintSpec:
    """Robot constraints of eq. (11).

    Attributes:
        joint_limits: Enforce the URDF position limits.
        velocity_scale: Fraction of the URDF velocity limits allowed, or None (off).
        collisions: Link/object distance constraints.
        grasp_gap: Largest distance between a hinged object's grasp point and the hand
            that holds it [m].
        acceleration_limits: |q̈| bound of every free joint [rad/s² or m/s²] (inf: none),
            or None (off).
        torque_limits: |τ| bound of every free joint [N m or N] (inf: none), or None
            (off).
    """

    joint_limits: bool = True
    velocity_scale: float | None = 1.0
    collisions: tuple[CollisionSpec, ...] = ()
    grasp_gap: float = 0.01
    acceleration_limits: tuple[float, ...] | None = None
    torque_limits: tuple[float, ...] | None = None


@dataclass(frozen=True)
class Mission:
    """A whole mission, validated. Immutable.

    Attributes:
        name: Mission name.
        robot: The robot model (locked joints removed).
        q0: Initial configuration.
        dt: Euler step [s].
        tasks: Tasks in priority order (highest first).
        relations: Temporal relations.
        objects: World objects.
        constraints: Robot constraints.
        end: Initial tEnd [s], if given.
        source: File it was read from.
        robot_spec: The ``robot`` section as written (for reports).
    """

    name: str
    robot: RobotModel
    q0: np.ndarray
    dt: float
    tasks: tuple[TaskSpec, ...]
    relations: tuple[Relation, ...]
    objects: tuple[ObjectSpec, ...]
    constraints: ConstraintSpec
    end: float | None = None
    source: Path | None = None
    robot_spec: Mapping[str, Any] = field(default_factory=dict)

    @property
    def task_names(self) -> list[str]:
        """Task names in priority order."""
        return [t.name for t in self.tasks]

    def task(self, name: str) -> TaskSpec:
        """The task called ``name``."""
        for t in self.tasks:
            if t.name == name:
                return t
        raise NotFoundError("task", name, self.task_names)

    def task_index(self, name: str) -> int:
        """Index of task ``name`` in :attr:`tasks`."""
        return self.task_names.index(self.task(name).name)

    def object(self, name: str) -> ObjectSpec:
        """The object called ``name``."""
        for o in self.objects:
            if o.name == name:
                return o
        raise NotFoundError("object", name, [o.name for o in self.objects])

    def with_transition(self, tau: float) -> Mission:
        """The same mission with every task's transition duration set to ``tau`` [s]."""
        if not (math.isfinite(tau) and tau >= 0.0):
            raise MissionError([f"mission.transition: must be >= 0, got {tau}"])
        return replace(self, tasks=tuple(replace(t, transition=float(tau)) for t in self.tasks))

    @property
    def parameter_count(self) -> int:
        """Free schedule parameters: 5 per task (timing and gains) minus fixed, plus tEnd."""
        return sum(5 - len(t.fixed) for t in self.tasks) + 1


# ---------------------------------------------------------------------------------------
# Loading and validation
# ---------------------------------------------------------------------------------------

_TOP = {
    "name",
    "robot",
    "dt",
    "transition",
    "objects",
    "tasks",
    "relations",
    "constraints",
    "end",
    "description",
}
#: Mission-wide default of the tasks' ``transition`` [s] (0: the paper's hard switch).
DEFAULT_TRANSITION = 0.0
_ROBOT = {"model", "urdf", "srdf", "package_dirs", "locked_joints", "initial", "base"}
_OBJECT = {
    "name",
    "shape",
    "pose",
    "frames",
    "hinge",
    "attach",
    "parent",
    "color",
    "mass",
    "inertia",
}
_TASK_COMMON = {
    "name",
    "type",
    "priority",
    "tolerance",
    "optional",
    "gain",
    "schedule",
    "fixed",
    "group",
    "transition",
}
_TASK_FIELDS: dict[str, set[str]] = {name: set(t.fields) for name, t in REGISTRY.items()}
_REQUIRED: dict[str, set[str]] = {name: set(t.required) for name, t in REGISTRY.items()}


class _Problems:
    """Collects validation problems, one line each."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def add(self, where: str, what: str) -> None:
        self.lines.append(f"{where}: {what}")

    def keys(
        self,
        where: str,
        data: Mapping[str, Any],
        allowed: set[str],
        required: frozenset[str] | set[str] = frozenset(),
    ) -> None:
        for key in data:
            if key not in allowed:
                self.add(where, f"unknown field '{key}'; valid: {', '.join(sorted(allowed))}")
        for key in sorted(required - set(data)):
            self.add(where, f"missing field '{key}'")


def _shown(value: Any) -> str:
    """A short repr of a value read from a file (an alias can make it huge)."""
    text = reprlib.repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(
    p: _Problems, where: str, value: Any, *, positive: bool = False, nonnegative: bool = False
) -> float | None:
    if finite(value) is None:
        p.add(where, f"must be a number, got {_shown(value)} (finite, |x| <= {MAX_MAGNITUDE:g})")
        return None
    if positive and value <= 0:
        p.add(where, f"must be > 0, got {value}")
        return None
    if nonnegative and value < 0:
        p.add(where, f"must be >= 0, got {value}")
        return None
    return float(value)


def _vector(p: _Problems, where: str, value: Any, size: int | None) -> np.ndarray | None:
    if not isinstance(value, list | tuple) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in value
    ):
        p.add(where, f"must be a list of {size if size else 'some'} numbers, got {_shown(value)}")
        return None
    if size is not None and len(value) != size:
        p.add(where, f"must have {size} numbers, got {len(value)}")
        return None
    values = [finite(v) for v in value]
    if any(v is None for v in values):
        bad = next(v for v, f in zip(value, values, strict=True) if f is None)
        p.add(
            where, f"numbers must be finite, of magnitude <= {MAX_MAGNITUDE:g}; got {_shown(bad)}"
        )
        return None
    return np.asarray(values, dtype=float)


def _inertia(p: _Problems, where: str, value: Any) -> np.ndarray | None:
    """An object's ``inertia:``: [Ixx, Iyy, Izz] (principal, in its axes) or a 3 × 3 list."""
    if value is None:
        return None
    rows = value if isinstance(value, list) and value and isinstance(value[0], list) else None
    vec = _vector(p, where, [v for r in rows for v in r] if rows else value, 9 if rows else 3)
    if vec is None:
        return None
    inertia = vec.reshape(3, 3) if rows else np.diag(vec)
    if not np.allclose(inertia, inertia.T) or np.any(np.linalg.eigvalsh(inertia) < 0):
        p.add(where, "must be symmetric positive semi-definite [kg m^2]")
        return None
    return inertia


def _pose(p: _Problems, where: str, value: Any) -> pin.SE3 | None:
    if value is None:
        return pin.SE3.Identity()
    if not isinstance(value, Mapping):
        p.add(where, "must be a mapping with 'position' and/or 'rpy'")
        return None
    p.keys(where, value, {"position", "rpy"})
    pos = _vector(p, f"{where}.position", value.get("position", [0, 0, 0]), 3)
    rpy = _vector(p, f"{where}.rpy", value.get("rpy", [0, 0, 0]), 3)
    if pos is None or rpy is None:
        return None
    return rpy_pose(pos, rpy)


def _event(p: _Problems, where: str, value: Any) -> tuple[str, str] | None:
    if not isinstance(value, str) or value.count(".") != 1:
        p.add(
            where,
            f"must be '<task>.<event>' with event in {', '.join(EVENTS)}, got {_shown(value)}",
        )
        return None
    task, event = value.split(".")
    if event not in EVENTS:
        p.add(where, f"unknown event '{event}'; valid: {', '.join(EVENTS)}")
        return None
    return task, event


def _read_yaml(path: Path) -> Any:
    """Parse a mission file within the limits of :mod:`sotseq.limits`."""
    try:
        text = read_text_limited(path)
    except SotseqError as exc:
        raise MissionError([str(exc)]) from exc
    try:
        return load_yaml(text)
    except ValueError as exc:  # an integer of more than 4300 digits
        raise MissionError([f"{path}: malformed YAML: {exc}"]) from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f" line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MissionError([f"{path}{line}: malformed YAML: {problem}"]) from exc


def load_mission(path: str | os.PathLike[str]) -> Mission:
    """Read, validate and build a mission file.

    Raises:
        MissionError: Every problem found, in ``.problems`` (one line each).
    """
    path = Path(path)
    data = _read_yaml(path)
    return mission_from_dict(data, base_dir=path.parent, source=path)


def _load_robot(p: _Problems, spec: Any, base_dir: Path) -> RobotModel | None:
    if not isinstance(spec, Mapping):
        p.add("robot", "must be a mapping with 'model' or 'urdf'")
        return None
    p.keys("robot", spec, _ROBOT)
    if ("model" in spec) == ("urdf" in spec):
        p.add("robot", "give exactly one of 'model' (an example-robot-data name) or 'urdf'")
        return None
    locked = spec.get("locked_joints", [])
    if not isinstance(locked, list | Mapping):
        p.add("robot.locked_joints", "must be a list of joint names or a name -> value map")
        return None
    if isinstance(locked, Mapping) and any(
        _number(p, f"robot.locked_joints.{j}", v) is None for j, v in locked.items()
    ):
        return None
    base = _pose(p, "robot.base", spec["base"]) if "base" in spec else None
    dirs = spec.get("package_dirs", [])
    if not isinstance(dirs, list) or not all(isinstance(d, str) for d in dirs):
        p.add("robot.package_dirs", f"must be a list of folder names, got {_shown(dirs)}")
        return None
    for key in ("model", "urdf"):
        if key in spec and (not isinstance(spec[key], str) or not spec[key]):
            p.add(f"robot.{key}", f"must be a name, got {_shown(spec[key])}")
            return None
    source = spec.get("model") if "model" in spec else str(base_dir / str(spec["urdf"]))
    srdf = spec.get("srdf")
    if srdf is not None and (not isinstance(srdf, str) or not (base_dir / srdf).is_file()):
        p.add("robot.srdf", f"must be an SRDF file (relative to the mission), got {_shown(srdf)}")
        return None
    try:
        robot = load_robot(
            str(source),
            locked or None,
            base_placement=base,
            package_dirs=[str(base_dir / d) for d in dirs],
            srdf=base_dir / srdf if srdf is not None else None,
        )
    except NotFoundError as exc:
        p.add("robot.model" if exc.kind == "robot" else "robot.locked_joints", str(exc))
        return None
    except SotseqError as exc:
        p.add("robot", str(exc))
        return None
    if robot.nv == 0:
        p.add("robot.locked_joints", "every joint is locked: 0 degrees of freedom are left")
        return None
    return robot


def _target_frame_ok(
    p: _Problems, where: str, name: Any, robot: RobotModel, frames: set[str]
) -> None:
    if not isinstance(name, str):
        p.add(where, f"must be a frame name, got {_shown(name)}")
    elif name not in frames and not robot.model.existFrame(name):
        # 'can.grsp': list the frames of object 'can' (the robot's would hide them)
        own = [f for f in frames if f.partition(".")[0] == name.partition(".")[0]]
        valid = own or sorted(frames) + robot.frame_names
        p.add(where, str(NotFoundError("frame", name, valid)))


class _TaskCheck:
    """The :class:`~sotseq.tasks.base.ParamCheck` a task type's check sees."""

    def __init__(
        self,
        p: _Problems,
        robot: RobotModel,
        object_frames: set[str],
        objects: Mapping[str, Any],
    ) -> None:
        self.p, self.robot, self.object_frames = p, robot, object_frames
        self.joint_names = robot.joint_names
        self.objects = objects

    def add(self, where: str, what: str) -> None:
        self.p.add(where, what)

    def keys(
        self, where: str, data: Mapping[str, Any], allowed: set[str], required: set[str]
    ) -> None:
        self.p.keys(where, data, allowed, required)

    def number(self, where: str, value: Any) -> float | None:
        return _number(self.p, where, value)

    def vector(self, where: str, value: Any, size: int) -> np.ndarray | None:
        return _vector(self.p, where, value, size)

    def pose(self, where: str, value: Any) -> pin.SE3 | None:
        return _pose(self.p, where, value)

    def frame(self, where: str, name: Any) -> None:
        _target_frame_ok(self.p, where, name, self.robot, self.object_frames)


def _check_task_params(
    p: _Problems,
    where: str,
    ttype: str,
    params: Mapping[str, Any],
    robot: RobotModel,
    object_frames: set[str],
    objects: Mapping[str, Any],
) -> None:
    if "frame" in params:
        _target_frame_ok(p, f"{where}.frame", params["frame"], robot, object_frames)
    if "reference" in params:
        _target_frame_ok(p, f"{where}.reference", params["reference"], robot, object_frames)
    REGISTRY[ttype].check(_TaskCheck(p, robot, object_frames, objects), where, params)


def _parse_objects(p: _Problems, raw: Any, robot: RobotModel | None) -> list[ObjectSpec]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        p.add("objects", "must be a list")
        return []
    out: list[ObjectSpec] = []
    names: set[str] = set()
    for k, obj in enumerate(raw):
        spec = _parse_object(p, f"objects[{k}]", obj, robot, names)
        if spec is not None:
            out.append(spec)
    _check_parents(p, out)
    return out


def _parse_object(
    p: _Problems, where: str, obj: Any, robot: RobotModel | None, names: set[str]
) -> ObjectSpec | None:
    """One entry of ``objects``; None if it has a problem (reported), or no shape or pose.

    ``names`` are those of the objects before it; the object's own is added.
    """
    if not isinstance(obj, Mapping):
        p.add(where, "must be a mapping")
        return None
    name = obj.get("name")
    where = f"object '{name}'" if isinstance(name, str) else where
    p.keys(where, obj, _OBJECT, {"name", "shape"})
    if not isinstance(name, str) or not name or "." in name:
        p.add(where, "needs a 'name' without dots")
        return None
    if name in names:
        p.add(where, "duplicate object name")
    names.add(name)
    kind, size = _parse_shape(p, f"{where}.shape", obj.get("shape"))
    pose = _pose(p, f"{where}.pose", obj.get("pose"))
    frames = _parse_frames(p, f"{where}.frames", obj.get("frames") or {})
    hinge = (
        _parse_hinge(p, f"{where}.hinge", obj["hinge"]) if obj.get("hinge") is not None else None
    )
    attach = None
    if obj.get("attach") is not None:
        attach = _parse_attach(p, f"{where}.attach", obj["attach"], robot)
    color = obj.get("color", (0.7, 0.7, 0.75, 1.0))
    col = _vector(p, f"{where}.color", color, 4)
    if col is not None and not np.all((col >= 0) & (col <= 1)):
        p.add(f"{where}.color", f"RGBA values must be in [0, 1], got {_shown(color)}")
    parent = obj.get("parent")
    if parent is not None and (not isinstance(parent, str) or not parent):
        p.add(f"{where}.parent", f"must be an object name, got {_shown(parent)}")
        return None
    mass = _number(p, f"{where}.mass", obj.get("mass", 0.0), nonnegative=True) or 0.0
    inertia = _inertia(p, f"{where}.inertia", obj.get("inertia"))
    if kind not in SHAPES or size is None or pose is None:
        return None
    return ObjectSpec(
        name=name,
        shape=kind,
        size=size,
        pose=pose,
        frames=frames,
        hinge=hinge,
        attach=attach,
        parent=obj.get("parent"),
        color=tuple(col) if col is not None else (0.7, 0.7, 0.75, 1.0),
        mass=mass,
        inertia=inertia,
    )


def _parse_shape(p: _Problems, where: str, shape: Any) -> tuple[Any, tuple[float, ...] | None]:
    """An object's ``shape: {kind: sizes}``: (kind, sizes [m]); sizes None if invalid."""
    if not isinstance(shape, Mapping) or len(shape) != 1:
        p.add(where, f"must be one of: {', '.join(SHAPES)} (e.g. box: [x, y, z])")
        return None, None
    kind, value = next(iter(shape.items()))
    expected = {"box": 3, "sphere": 1, "capsule": 2, "cylinder": 2}.get(kind)
    if expected is None:
        p.add(where, f"unknown shape '{kind}'; valid: {', '.join(SHAPES)}")
        return kind, None
    vec = _vector(
        p,
        f"{where}.{kind}",
        [value] if isinstance(value, int | float) else value,
        expected,
    )
    if vec is not None and np.any(vec <= 0):
        p.add(f"{where}.{kind}", "sizes must be > 0")
        return kind, None
    return kind, None if vec is None else tuple(float(v) for v in vec)


def _parse_frames(p: _Problems, where: str, raw: Any) -> dict[str, pin.SE3]:
    """An object's named sub-frames ``{name: {position, rpy}}``, in its coordinates."""
    frames: dict[str, pin.SE3] = {}
    if not isinstance(raw, Mapping):
        p.add(where, "must map frame names to {position, rpy}")
        return frames
    for fname, fpose in raw.items():
        sub = _pose(p, f"{where}.{fname}", fpose)
        if sub is not None:
            frames[str(fname)] = sub
    return frames


def _parse_hinge(p: _Problems, where: str, h: Any) -> Hinge | None:
    """An object's ``hinge: {axis, point, range}``; None if invalid."""
    if not isinstance(h, Mapping):
        p.add(where, "must be {axis, point, range}")
        return None
    p.keys(where, h, {"axis", "point", "range"}, {"axis", "point"})
    axis = _vector(p, f"{where}.axis", h.get("axis"), 3)
    point = _vector(p, f"{where}.point", h.get("point"), 3)
    rng = _vector(p, f"{where}.range", h.get("range", [-math.pi, math.pi]), 2)
    if axis is not None and np.linalg.norm(axis) < 1e-9:
        p.add(f"{where}.axis", "must be non-zero")
    elif rng is not None and rng[0] >= rng[1]:
        p.add(f"{where}.range", "must be [min, max] with min < max")
    elif axis is not None and point is not None and rng is not None:
        return Hinge(axis / np.linalg.norm(axis), point, (rng[0], rng[1]))
    return None


def _parse_attach(p: _Problems, where: str, a: Any, robot: RobotModel | None) -> Attachment | None:
    """An object's ``attach: {frame, from, until}``; None if invalid."""
    if not isinstance(a, Mapping):
        p.add(where, "must be {frame, from, until}")
        return None
    p.keys(where, a, {"frame", "from", "until"}, {"frame", "from"})
    if robot is not None and "frame" in a and not robot.model.existFrame(str(a["frame"])):
        p.add(f"{where}.frame", str(NotFoundError("frame", str(a["frame"]), robot.frame_names)))
    start = _event(p, f"{where}.from", a.get("from"))
    until = a.get("until", "end")
    end = None if until == "end" else _event(p, f"{where}.until", until)
    return None if start is None else Attachment(str(a.get("frame")), start, end)


def _check_parents(p: _Problems, objects: list[ObjectSpec]) -> None:
    """Each parent is a known object, parents form no cycle, a child has no hinge/attach."""
    known = {o.name for o in objects}
    parents = {o.name: o.parent for o in objects}
    for o in objects:
        if o.parent is not None and o.parent not in known:
            p.add(f"object '{o.name}'.parent", str(NotFoundError("object", o.parent, known)))
        chain, r = [o.name], o.parent
        while r in parents and r not in chain:
            chain.append(r)
            r = parents[r]
        if r is not None and r in chain:
            p.add(
                f"object '{o.name}'.parent",
                f"parents form a cycle ({' -> '.join([*chain, r])}); a chain must end at an "
                "object without a parent",
            )
        if o.parent is not None and (o.hinge is not None or o.attach is not None):
            p.add(
                f"object '{o.name}'",
                "an object with a parent moves with it: give hinge/attach to the parent only",
            )


def _parse_gain(p: _Problems, where: str, raw: Any, dt: float) -> AdaptiveGain:
    """Eq. (5)'s gains; λ·dt must not exceed 1 (the Euler step would overshoot)."""
    default = AdaptiveGain(1.0, 1.0, 1.0)
    if raw is None:
        return default
    if isinstance(raw, int | float) and not isinstance(raw, bool):
        value = _number(p, where, raw, positive=True)
        if value is not None and value * dt > 1.0:
            p.add(where, f"{value:g} exceeds 1/dt = {1 / dt:g} 1/s: the Euler step overshoots")
            return default
        return AdaptiveGain.constant(value) if value else default
    if not isinstance(raw, Mapping):
        p.add(where, "must be a number or {lambda_i, lambda_f, beta}")
        return default
    p.keys(where, raw, set(GAIN_PARAMETERS), {"lambda_i", "lambda_f"})
    vals = [_number(p, f"{where}.{k}", raw.get(k, 1.0), positive=True) for k in GAIN_PARAMETERS]
    if any(v is None for v in vals):
        return default
    li, lf, beta = (float(v) for v in vals)  # type: ignore[arg-type]
    if li > lf:
        p.add(where, f"lambda_i ({li}) must not exceed lambda_f ({lf}), eq. (8c)")
        return default
    if lf * dt > 1.0:
        p.add(
            f"{where}.lambda_f", f"{lf:g} exceeds 1/dt = {1 / dt:g} 1/s: the Euler step overshoots"
        )
        return default
    return AdaptiveGain(li, lf, beta)


def _initial_configuration(p: _Problems, robot: RobotModel | None, robot_spec: Any) -> np.ndarray:
    """q0: the robot's reference configuration, with ``robot.initial``'s joint values."""
    q0 = robot.q_reference.copy() if robot is not None else np.zeros(0)
    initial = robot_spec.get("initial", {}) if robot_spec else {}
    if robot is None:
        return q0
    if not isinstance(initial, Mapping):
        p.add("robot.initial", "must map joint names to values [rad]")
        return q0
    for j, v in initial.items():
        if j not in robot.joint_names:
            p.add("robot.initial", str(NotFoundError("joint", str(j), robot.joint_names)))
        elif _number(p, f"robot.initial.{j}", v) is not None:
            i = robot.joint_index(j)
            lo, hi = robot.model.lowerPositionLimit[i], robot.model.upperPositionLimit[i]
            if not lo <= float(v) <= hi:
                p.add(
                    f"robot.initial.{j}",
                    f"{v} is outside the joint limits [{lo:g}, {hi:g}]",
                )
            q0[i] = float(v)
    return q0


@dataclass(frozen=True)
class _TaskContext:
    """What the tasks of a mission are checked against.

    Attributes:
        robot: The robot, None if it could not be loaded (task fields go unchecked).
        object_frames: Object names and their ``object.frame`` sub-frames.
        raw_objects: Each object's entry as written, by name.
        dt: The mission's Euler step [s] (gains must keep λ·dt ≤ 1).
        transition: The mission's default activation ramp τ [s]; None if invalid.
    """

    robot: RobotModel | None
    object_frames: set[str]
    raw_objects: dict[str, Any]
    dt: float
    transition: float | None


def _parse_tasks(
    p: _Problems, data: Mapping[str, Any], ctx: _TaskContext
) -> tuple[list[TaskSpec], list[str]]:
    """The mission's ``tasks`` by priority (highest first, distinct), and the known names.

    Tasks with a problem of their own are left out of the list, but their names are
    known (listed after the others), so that a reference to one adds no misleading line.
    """
    raw_tasks = data.get("tasks")
    tasks: list[TaskSpec] = []
    if not isinstance(raw_tasks, list) or not raw_tasks:
        if "tasks" in data:
            p.add("mission.tasks", "must be a non-empty list")
        raw_tasks = []
    seen: set[str] = set()
    for k, raw in enumerate(raw_tasks):
        spec = _parse_task(p, k, raw, ctx, seen)
        if spec is not None:
            tasks.append(spec)
    prios = [t.priority for t in tasks]
    if len(set(prios)) != len(prios):
        dup = sorted({t.name for t in tasks if prios.count(t.priority) > 1})
        p.add("tasks", f"tasks {', '.join(dup)} share a priority; priorities must be distinct")
    tasks.sort(key=lambda t: t.priority)
    task_names = [t.name for t in tasks]
    return tasks, task_names + sorted(seen - set(task_names))


def _parse_task(
    p: _Problems, k: int, raw: Any, ctx: _TaskContext, seen: set[str]
) -> TaskSpec | None:
    """Task ``k`` of ``tasks``; None if it has no valid name or type (reported).

    ``seen`` holds the names of the tasks before it; the task's own is added.
    """
    where = f"tasks[{k}]"
    if not isinstance(raw, Mapping):
        p.add(where, "must be a mapping")
        return None
    tname = raw.get("name")
    if not isinstance(tname, str) or not tname or "." in tname:
        p.add(where, "needs a 'name' without dots")
        return None
    where = f"task '{tname}'"
    if tname in seen:
        p.add(where, "duplicate task name")
    seen.add(tname)
    ttype = raw.get("type")
    if ttype not in TASK_TYPES:
        p.add(
            f"{where}.type",
            f"unknown task type {_shown(ttype)}; valid: {', '.join(TASK_TYPES)}",
        )
        return None
    p.keys(where, raw, _TASK_COMMON | _TASK_FIELDS[ttype], {"name", "type"} | _REQUIRED[ttype])
    params = {key: raw[key] for key in _TASK_FIELDS[ttype] if key in raw}
    if ctx.robot is not None:
        _check_task_params(p, where, ttype, params, ctx.robot, ctx.object_frames, ctx.raw_objects)
    tol = _number(p, f"{where}.tolerance", raw.get("tolerance", 0.01), positive=True)
    prio = raw.get("priority", k)
    if isinstance(prio, bool) or not isinstance(prio, int) or prio < 0:
        p.add(f"{where}.priority", f"must be an integer >= 0, got {_shown(prio)}")
        prio = k
    optional = raw.get("optional", False)
    if not isinstance(optional, bool):
        p.add(f"{where}.optional", "must be true or false")
        optional = False
    gain = _parse_gain(p, f"{where}.gain", raw.get("gain"), ctx.dt)
    entry, removal = _parse_task_schedule(p, f"{where}.schedule", raw.get("schedule"))
    fixed = raw.get("fixed", [])
    valid_fixed = (*TIMING_PARAMETERS, *GAIN_PARAMETERS)
    if not isinstance(fixed, list) or any(f not in valid_fixed for f in fixed):
        p.add(f"{where}.fixed", f"must be a list among: {', '.join(valid_fixed)}")
        fixed = []
    group = raw.get("group", _default_group(ttype, params))
    if not isinstance(group, str):
        p.add(f"{where}.group", f"must be a label, got {_shown(group)}")
    tau = raw.get("transition", ctx.transition)
    tau = _number(p, f"{where}.transition", tau, nonnegative=True) if tau is not None else 0.0
    return TaskSpec(
        name=tname,
        type=ttype,
        priority=int(prio),
        tolerance=tol or 0.01,
        optional=optional,
        gain=gain,
        entry=entry,
        removal=removal,
        fixed=tuple(fixed),
        params=params,
        group=str(group),
        transition=tau or 0.0,
    )


def _parse_task_schedule(p: _Problems, where: str, sched: Any) -> tuple[float | None, float | None]:
    """A task's initial ``schedule: {entry, removal}`` [s], (None, None) if not given."""
    if sched is None:
        return None, None
    if not isinstance(sched, Mapping):
        p.add(where, "must be {entry, removal} [s]")
        return None, None
    p.keys(where, sched, {"entry", "removal"}, {"entry", "removal"})
    entry = _number(p, f"{where}.entry", sched.get("entry"), nonnegative=True)
    removal = _number(p, f"{where}.removal", sched.get("removal"), positive=True)
    if entry is not None and removal is not None and removal <= entry:
        p.add(where, f"removal ({removal}) must come after entry ({entry}), eq. (8a)")
    return entry, removal


def _check_attachments(p: _Problems, objects: list[ObjectSpec], known_tasks: list[str]) -> None:
    """The events that grasp and release an object name known tasks."""
    for o in objects:
        if o.attach is None:
            continue
        for ev in (o.attach.start, o.attach.end):
            if ev is not None and ev[0] not in known_tasks:
                p.add(f"object '{o.name}'.attach", str(NotFoundError("task", ev[0], known_tasks)))


def mission_from_dict(data: Any, base_dir: Path = Path("."), source: Path | None = None) -> Mission:
    """Validate and build a mission from its parsed YAML content.

    Raises:
        MissionError: Every problem found, one line each.
    """
    p = _Problems()
    if not isinstance(data, Mapping):
        raise MissionError(["mission: must be a mapping with name, robot, tasks"])
    p.keys("mission", data, _TOP, {"name", "robot", "tasks"})
    name = data.get("name")
    if "name" in data and (not isinstance(name, str) or not name):
        p.add("mission.name", "must be a non-empty string")
    robot = _load_robot(p, data.get("robot"), base_dir) if "robot" in data else None
    dt = _number(p, "mission.dt", data.get("dt", 0.005), positive=True) or 0.005
    transition = _number(
        p, "mission.transition", data.get("transition", DEFAULT_TRANSITION), nonnegative=True
    )
    end = data.get("end")
    end_value = _number(p, "mission.end", end, positive=True) if end is not None else None
    robot_spec = data.get("robot") if isinstance(data.get("robot"), Mapping) else {}
    q0 = _initial_configuration(p, robot, robot_spec)

    objects = _parse_objects(p, data.get("objects"), robot)
    object_names = {o.name for o in objects}
    object_frames = object_names | {f"{o.name}.{f}" for o in objects for f in o.frames}
    listed = data.get("objects")
    listed = listed if isinstance(listed, list) else []
    raw_objects = {str(o.get("name")): o for o in listed if isinstance(o, Mapping)}
    ctx = _TaskContext(robot, object_frames, raw_objects, float(dt), transition)
    tasks, known_tasks = _parse_tasks(p, data, ctx)
    _check_attachments(p, objects, known_tasks)  # attachments refer to tasks

    relations = _parse_relations(p, data.get("relations"), known_tasks)
    if not p.lines:
        _check_orderings(p, tasks, relations)
    # an object with its own problem is still a known name (no second, misleading line)
    declared = object_names | set(raw_objects)
    constraints = _parse_constraints(p, data.get("constraints"), robot, declared)
    if p.lines:
        raise MissionError(p.lines)
    assert robot is not None  # for mypy: any robot problem was reported above
    return Mission(
        name=str(name),
        robot=robot,
        q0=q0,
        dt=float(dt),
        tasks=tuple(tasks),
        relations=tuple(relations),
        objects=tuple(objects),
        constraints=constraints,
        end=end_value,
        source=source,
        robot_spec=dict(robot_spec or {}),
    )


def _default_group(ttype: str, params: Mapping[str, Any]) -> str:
    text = " ".join(str(v) for v in params.values()).lower()
    if ttype == "joints" and "gripper" in text:
        return "grippers"
    for side in ("left", "right"):
        if side in text:
            return f"{side} arm"
    return "other" if ttype != "gaze" else "head"


def _parse_relations(p: _Problems, raw: Any, task_names: list[str]) -> list[Relation]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        p.add("relations", "must be a list of {before, after, type}")
        return []
    out = []
    for k, rel in enumerate(raw):
        where = f"relations[{k}]"
        if not isinstance(rel, Mapping):
            p.add(where, "must be {before, after, type}")
            continue
        p.keys(where, rel, {"before", "after", "type"}, {"before", "after", "type"})
        ok = True
        for key in ("before", "after"):
            if key in rel and rel[key] not in task_names:
                p.add(f"{where}.{key}", str(NotFoundError("task", str(rel[key]), task_names)))
                ok = False
        rtype = rel.get("type")
        if "type" in rel and (not isinstance(rtype, str) or rtype not in RELATION_TYPES):
            p.add(
                f"{where}.type",
                f"unknown relation type {_shown(rtype)}; valid: {', '.join(RELATION_TYPES)}",
            )
            ok = False
        if ok and {"before", "after", "type"} <= set(rel):
            if rel["before"] == rel["after"]:
                p.add(where, "a relation links two different tasks")
                continue
            out.append(Relation(str(rel["before"]), str(rel["after"]), str(rtype)))
    return out


def _check_orderings(
    p: _Problems, tasks: Sequence[TaskSpec], relations: Sequence[Relation]
) -> None:
    """Find contradictions visible before simulation: a cycle through a strict ordering.

    Nodes are the events (entry, regulated, removal) of each task. Edges: entry < removal
    (strict, eq. 8a), entry <= regulated, regulated <= removal for main tasks (8b), and
    one edge per relation. A strongly connected component that holds a strict edge cannot
    be satisfied. Relative timing (eq. 12) also needs the begin-begin and end-begin graph
    of tasks to be acyclic.
    """
    edges: list[tuple[str, str, bool]] = []
    for t in tasks:
        edges.append((f"{t.name}.entry", f"{t.name}.removal", True))
        edges.append((f"{t.name}.entry", f"{t.name}.regulated", False))
        if not t.optional:
            edges.append((f"{t.name}.regulated", f"{t.name}.removal", False))
    for r in relations:
        eb, ea = r.events
        edges.append((f"{r.before}.{eb}", f"{r.after}.{ea}", False))
    comp = _scc([e[:2] for e in edges])
    for a, b, strict in edges:
        if strict and comp[a] == comp[b]:
            members = sorted({n.split(".")[0] for n, c in comp.items() if c == comp[a]})
            p.add(
                "relations",
                f"cannot all hold: a cycle of orderings through "
                f"{', '.join(members)} requires a task to end before it begins",
            )
            return
    dep = [(r.before, r.after) for r in relations if r.type in ("begin-begin", "end-begin")]
    comp_t = _scc(dep)
    groups: dict[int, list[str]] = {}
    for n, c in comp_t.items():
        groups.setdefault(c, []).append(n)
    for members in groups.values():
        if len(members) > 1:
            p.add(
                "relations",
                f"cycle of begin-begin/end-begin relations through "
                f"{', '.join(sorted(members))}: the relative delays of "
                f"eq. (12) need an acyclic order",
            )


def _scc(edges: Sequence[tuple[str, str]]) -> dict[str, int]:
    """Strongly connected components (Tarjan), node -> component id."""
    graph: dict[str, list[str]] = {}
    for a, b in edges:
        graph.setdefault(a, []).append(b)
        graph.setdefault(b, [])
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    comp: dict[str, int] = {}
    stack: list[str] = []
    counter = [0, 0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w not in comp:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            while True:
                w = stack.pop()
                comp[w] = counter[1]
                if w == v:
                    break
            counter[1] += 1

    for v in graph:
        if v not in index:
            visit(v)
    return comp


def _parse_constraints(
    p: _Problems, raw: Any, robot: RobotModel | None, object_names: set[str]
) -> ConstraintSpec:
    if raw is None:
        return ConstraintSpec()
    if not isinstance(raw, Mapping):
        p.add("constraints", "must be a mapping")
        return ConstraintSpec()
    p.keys(
        "constraints",
        raw,
        {
            "joint_limits",
            "velocity_limits",
            "acceleration_limits",
            "torque_limits",
            "collisions",
            "grasp_gap",
        },
    )
    jl = raw.get("joint_limits", True)
    if not isinstance(jl, bool):
        p.add("constraints.joint_limits", "must be true or false")
        jl = True
    vl = raw.get("velocity_limits", True)
    scale: float | None
    if isinstance(vl, bool):
        scale = 1.0 if vl else None
    elif isinstance(vl, int | float) and 0 < vl <= 1:
        scale = float(vl)
    else:
        p.add(
            "constraints.velocity_limits",
            f"must be true, false or a number in (0, 1], got {_shown(vl)}",
        )
        scale = 1.0
    gap = _number(p, "constraints.grasp_gap", raw.get("grasp_gap", 0.01), positive=True)
    collisions = []
    raw_collisions = raw.get("collisions") or []
    if not isinstance(raw_collisions, list):
        p.add("constraints.collisions", "must be a list of {robot: [links], object, margin}")
        raw_collisions = []
    for k, col in enumerate(raw_collisions):
        spec = _collision(p, f"constraints.collisions[{k}]", col, object_names, robot)
        if spec is not None:
            collisions.append(spec)
    accel = _joint_bounds(
        p, "constraints.acceleration_limits", raw.get("acceleration_limits"), robot
    )
    torque = _joint_bounds(p, "constraints.torque_limits", raw.get("torque_limits"), robot, True)
    return ConstraintSpec(bool(jl), scale, tuple(collisions), gap or 0.01, accel, torque)


def _collision(
    p: _Problems, where: str, col: Any, object_names: Collection[str], robot: RobotModel | None
) -> CollisionSpec | None:
    """One entry of ``constraints.collisions``: links against objects or other links."""
    usage = "must be {robot: [links], object: name or [names] | robot_other: [links], margin}"
    if not isinstance(col, Mapping):
        p.add(where, usage)
        return None
    p.keys(where, col, {"robot", "object", "robot_other", "margin"}, {"robot"})
    if ("object" in col) == ("robot_other" in col):
        p.add(where, "give exactly one of 'object' (environment) or 'robot_other' (self-collision)")
        return None
    groups = {}
    for key in ("robot", "object", "robot_other"):
        value = col.get(key, [])
        value = [value] if isinstance(value, str) else value
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            p.add(f"{where}.{key}", f"must be a name or a list of names, got {_shown(value)}")
            return None
        groups[key] = tuple(value)
    for o in groups["object"]:
        if o not in object_names:
            p.add(f"{where}.object", str(NotFoundError("object", o, object_names)))
    margin = _number(p, f"{where}.margin", col.get("margin", 0.0), nonnegative=True)
    spec = CollisionSpec(groups["robot"], groups["object"], margin or 0.0, groups["robot_other"])
    if robot is None:
        return spec
    valid = True
    for key in ("robot", "robot_other"):
        for link in groups[key]:
            try:
                robot.link_geometries(link)
            except NotFoundError as exc:
                p.add(f"{where}.{key}", f"link without collision geometry: {exc}")
                valid = False
            except SotseqError as exc:
                p.add(f"{where}.{key}", str(exc))
                valid = False
    if valid and spec.is_self:
        from sotseq.robot.collision_pairs import self_collision_pairs

        try:
            self_collision_pairs(robot, spec.links, spec.other_links)
        except SotseqError as exc:
            p.add(f"{where}.robot_other", str(exc))
    return spec


def _joint_bounds(
    p: _Problems, where: str, value: Any, robot: RobotModel | None, effort: bool = False
) -> tuple[float, ...] | None:
    """A bound per free joint (inf: none) from one value or a mapping joint -> value.

    ``effort``: one value is a fraction in (0, 1] of the URDF effort limits (``true``:
    1), and a joint without an effort limit in the URDF (0 or inf) has no bound.
    """
    if value is None or value is False:
        return None
    if robot is None:
        return None
    names = robot.joint_names
    nv = robot.nv
    if isinstance(value, Mapping):
        out = np.full(nv, np.inf)
        for joint, v in value.items():
            if str(joint) not in names:
                p.add(where, str(NotFoundError("joint", str(joint), names)))
                continue
            b = _number(p, f"{where}.{joint}", v, positive=True)
            if b is not None:
                out[robot.joint_index(str(joint))] = b
        return tuple(float(b) for b in out)
    if effort:
        if value is True:
            value = 1.0
        if isinstance(value, bool) or not isinstance(value, int | float) or not 0 < value <= 1:
            p.add(
                where,
                "must be a fraction in (0, 1] of the URDF effort limits or a mapping "
                f"joint: N m, got {value!r}",
            )
            return None
        return tuple(float(value * b) for b in robot.effort_limits)
    b = _number(p, where, value, positive=True)
    if b is None:
        return None
    return tuple(float(b) for _ in range(nv))
