"""The robot model: a thin, typed layer over Pinocchio.

A :class:`RobotModel` is immutable once built (a Pinocchio ``Model`` with locked joints
removed, plus its collision geometry); per-configuration workspaces are created with
:meth:`RobotModel.create_data`, as Pinocchio does with ``model.createData()``.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from sotseq.errors import FrameNotFound, JointNotFound, ModelDataMissing, RobotNotFound, SotseqError

if TYPE_CHECKING:
    from sotseq.robot.kinematics import KinematicTree


@dataclass(frozen=True)
class _Entry:
    urdf: str
    srdf: str | None = None
    reference: str | None = None
    base_height: float = 0.0


#: Robots of example-robot-data that load by name, with their reference posture.
ROBOTS: dict[str, _Entry] = {
    "talos": _Entry(
        "talos_data/robots/talos_reduced.urdf",
        "talos_data/srdf/talos.srdf",
        "half_sitting",
        1.01927,
    ),
    "talos_full": _Entry(
        "talos_data/robots/talos_full_v2.urdf",
        "talos_data/srdf/talos.srdf",
        "half_sitting",
        1.01927,
    ),
    "panda": _Entry(
        "panda_description/urdf/panda.urdf", "panda_description/srdf/panda.srdf", "default"
    ),
    "ur5": _Entry("ur_description/urdf/ur5_robot.urdf"),
    "ur5_gripper": _Entry("ur_description/urdf/ur5_gripper.urdf"),
    "kinova": _Entry("kinova_description/robots/kinova.urdf"),
    "tiago": _Entry("tiago_description/robots/tiago.urdf"),
}

_SUPPORTED_JOINTS = ("RX", "RY", "RZ", "RevoluteUnaligned", "PX", "PY", "PZ", "PrismaticUnaligned")


def example_robot_data_dir() -> Path:
    """Locate example-robot-data's ``robots`` folder.

    Looks at ``$EXAMPLE_ROBOT_DATA_DIR`` first, then under every ``sys.path`` entry for the
    wheel's ``cmeel.prefix/share/example-robot-data/robots`` prefix.

    Raises:
        ModelDataMissing: The data is not installed.
    """
    candidates: list[Path] = []
    env = os.environ.get("EXAMPLE_ROBOT_DATA_DIR")
    if env:
        candidates.append(Path(env))
    prefixes = [Path(p) for p in sys.path if p] + [Path(sys.prefix)]
    for prefix in prefixes:
        candidates.append(prefix / "cmeel.prefix" / "share" / "example-robot-data" / "robots")
    candidates.append(Path(sys.prefix) / "share" / "example-robot-data" / "robots")
    for cand in candidates:
        if (cand / "talos_data").is_dir():
            return cand
    raise ModelDataMissing(
        "example-robot-data is not installed (looked for cmeel.prefix/share/example-robot-data"
        "/robots on sys.path); install it with 'pip install example-robot-data' or set "
        "EXAMPLE_ROBOT_DATA_DIR"
    )


def robot_names() -> list[str]:
    """Names accepted by :func:`load_robot`."""
    return sorted(ROBOTS)


@dataclass(frozen=True)
class RobotModel:
    """A robot with locked joints removed, its limits and its geometry.

    Attributes:
        model: Pinocchio model of the free joints (fixed base).
        urdf_path: URDF the model was built from.
        package_dirs: Folders that resolve ``package://`` mesh paths.
        locked_joints: Locked joint name -> value [rad or m].
        q_reference: Reference configuration of the free joints (SRDF posture or neutral).
        name: Robot name (example-robot-data name or URDF stem).
        base_placement: Placement of the robot's root link in the world.
        srdf_path: The robot's SRDF (its disabled collision pairs), if it has one.
    """

    model: pin.Model
    urdf_path: Path
    package_dirs: tuple[str, ...]
    locked_joints: Mapping[str, float]
    q_reference: np.ndarray
    name: str
    base_placement: pin.SE3 = field(default_factory=pin.SE3.Identity)
    srdf_path: Path | None = None

    # -- sizes and names ---------------------------------------------------------------
    @property
    def nq(self) -> int:
        """Configuration size."""
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        """Velocity size (equal to ``nq``: 1-DOF joints only)."""
        return int(self.model.nv)

    @property
    def joint_names(self) -> list[str]:
        """Free joint names in configuration order."""
        return list(self.model.names[1:])

    @cached_property
    def frame_names(self) -> list[str]:
        """Every frame name of the model."""
        return [f.name for f in self.model.frames]

    # -- limits ------------------------------------------------------------------------
    @property
    def lower_limits(self) -> np.ndarray:
        """Lower joint position limits [rad or m]."""
        return np.asarray(self.model.lowerPositionLimit).copy()

    @property
    def upper_limits(self) -> np.ndarray:
        """Upper joint position limits [rad or m]."""
        return np.asarray(self.model.upperPositionLimit).copy()

    @property
    def velocity_limits(self) -> np.ndarray:
        """Symmetric joint velocity limits [rad/s or m/s]."""
        return np.asarray(self.model.velocityLimit).copy()

    @property
    def effort_limits(self) -> np.ndarray:
        """URDF effort limits [N m or N], ``inf`` where the URDF gives none (0 or missing)."""
        limits = np.asarray(self.model.effortLimit, dtype=float)
        return np.where(np.isfinite(limits) & (limits > 0), limits, np.inf)

    # -- lookups -----------------------------------------------------------------------
    def frame_id(self, name: str) -> int:
        """Index of frame ``name``.

        Raises:
            FrameNotFound: Unknown name; the error lists the valid ones.
        """
        if not self.model.existFrame(name):
            raise FrameNotFound(name, self.frame_names)
        return int(self.model.getFrameId(name))

    def joint_index(self, name: str) -> int:
        """Index of joint ``name`` in q (and in v).

        Raises:
            JointNotFound: Unknown or locked name; the error lists the free joints.
        """
        if name not in self.joint_names:
            raise JointNotFound(name, self.joint_names)
        return int(self.model.joints[self.model.getJointId(name)].idx_q)

    def configuration(self, values: Mapping[str, float] | None = None) -> np.ndarray:
        """The reference configuration with some joints set by name."""
        q = self.q_reference.copy()
        for name, value in (values or {}).items():
            q[self.joint_index(name)] = float(value)
        return q

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        """A uniform random configuration within the joint limits (seeded by ``rng``)."""
        lo, hi = self.lower_limits, self.upper_limits
        return rng.uniform(lo, hi)

    def create_data(self) -> pin.Data:
        """A fresh Pinocchio workspace for this model."""
        return self.model.createData()

    @cached_property
    def kinematic_tree(self) -> KinematicTree:
        """The model as the compiled kinematics' arrays (read-only), built on first use."""
        from sotseq.robot.kinematics import build_tree

        return build_tree(self.model)

    # -- geometry ----------------------------------------------------------------------
    @cached_property
    def collision_model(self) -> pin.GeometryModel:
        """Collision geometry (coal shapes), loaded on first use."""
        return self._geometry(pin.GeometryType.COLLISION)

    @cached_property
    def visual_model(self) -> pin.GeometryModel:
        """Visual geometry, loaded on first use."""
        return self._geometry(pin.GeometryType.VISUAL)

    def _geometry(self, kind: pin.GeometryType) -> pin.GeometryModel:
        try:
            geom = pin.buildGeomFromUrdf(
                self.model, str(self.urdf_path), kind, package_dirs=list(self.package_dirs)
            )
        except ValueError as exc:
            raise ModelDataMissing(f"cannot load the meshes of {self.urdf_path}: {exc}") from exc
        return geom  # frames on the universe already carry the base placement

    def link_geometries(self, link: str) -> list[int]:
        """Collision geometry indices attached to link (frame) ``link``.

        Raises:
            FrameNotFound: Unknown link, or a link with no collision geometry.
        """
        fid = self.frame_id(link)
        ids = [
            i for i, g in enumerate(self.collision_model.geometryObjects) if g.parentFrame == fid
        ]
        if not ids:
            with_geom = {
                self.model.frames[g.parentFrame].name for g in self.collision_model.geometryObjects
            }
            raise FrameNotFound(link, with_geom)
        return ids


def _resolve(
    name_or_urdf: str | os.PathLike[str], package_dirs: Sequence[str] | None
) -> tuple[Path, list[str], _Entry, str]:
    text = str(name_or_urdf)
    if text in ROBOTS:
        root = example_robot_data_dir()
        entry = ROBOTS[text]
        urdf = root / entry.urdf
        if not urdf.is_file():
            raise ModelDataMissing(f"example-robot-data has no {entry.urdf} under {root}")
        share = str(root.parent.parent)
        return urdf, [share, *(package_dirs or [])], entry, text
    path = Path(text)
    if path.suffix.lower() == ".urdf" or path.is_file():
        if not path.is_file():
            raise SotseqError(f"URDF file not found: {path}")
        dirs = list(package_dirs or [])
        try:
            dirs.append(str(example_robot_data_dir().parent.parent))
        except ModelDataMissing:
            pass
        dirs.append(str(path.parent))
        return path, dirs, _Entry(str(path)), path.stem
    raise RobotNotFound(text, robot_names())


def load_robot(
    name_or_urdf: str | os.PathLike[str],
    locked_joints: Mapping[str, float] | Sequence[str] | None = None,
    *,
    package_dirs: Sequence[str] | None = None,
    base_placement: pin.SE3 | None = None,
    srdf: str | os.PathLike[str] | None = None,
) -> RobotModel:
    """Load a robot by example-robot-data name or URDF path, with some joints locked.

    Args:
        name_or_urdf: ``"talos"``, ``"panda"``, ``"ur5"`` (see :func:`robot_names`) or a
            URDF path.
        locked_joints: Joints to remove from the model (Pinocchio's reduced model). A
            mapping gives their values; a list locks them at the reference posture.
        package_dirs: Extra folders that resolve ``package://`` URIs.
        base_placement: Placement of the root link in the world. Defaults to the robot's
            standing height for humanoids (Talos: its half-sitting base height).
        srdf: An SRDF path whose disabled collision pairs self-collision constraints
            respect; a named robot's own SRDF by default.

    Raises:
        RobotNotFound: Unknown name.
        JointNotFound: A locked joint that the URDF does not have.
        SotseqError: A joint type that sotseq does not support (only 1-DOF revolute and
            prismatic joints are; lock the others).
    """
    urdf, dirs, entry, name = _resolve(name_or_urdf, package_dirs)
    try:
        full = pin.buildModelFromUrdf(str(urdf))
    except (ValueError, RuntimeError) as exc:
        raise SotseqError(f"cannot parse URDF {urdf}: {exc}") from exc
    q_full = pin.neutral(full)
    own_srdf: Path | None = None
    if entry.srdf is not None:
        own_srdf = urdf.parents[len(Path(entry.urdf).parts) - 1] / entry.srdf
        own_srdf = own_srdf if own_srdf.is_file() else None
    if own_srdf is not None and entry.reference is not None:
        pin.loadReferenceConfigurations(full, str(own_srdf), False)
        refs = {item.key(): item.data() for item in full.referenceConfigurations}
        if entry.reference in refs:
            q_full = np.asarray(refs[entry.reference]).copy()
    base = (
        base_placement
        if base_placement is not None
        else pin.SE3(np.eye(3), np.array([0.0, 0.0, entry.base_height]))
    )
    for jid in range(1, full.njoints):
        if full.parents[jid] == 0:
            full.jointPlacements[jid] = base * full.jointPlacements[jid]
    for frame in full.frames:
        if frame.parentJoint == 0:
            frame.placement = base * frame.placement

    names = list(full.names[1:])
    if locked_joints is None:
        locked: dict[str, float] = {}
    elif isinstance(locked_joints, Mapping):
        locked = {str(k): float(v) for k, v in locked_joints.items()}
    else:
        locked = {}
        for jname in locked_joints:
            if jname not in names:
                raise JointNotFound(str(jname), names)
            jnt = full.joints[full.getJointId(jname)]
            locked[str(jname)] = float(q_full[jnt.idx_q])
    for jname, value in locked.items():
        if jname not in names:
            raise JointNotFound(jname, names)
        q_full[full.joints[full.getJointId(jname)].idx_q] = value
    ids = [full.getJointId(j) for j in locked]
    model = pin.buildReducedModel(full, ids, q_full) if ids else full
    for jid in range(1, model.njoints):
        short = model.joints[jid].shortname().replace("JointModel", "")
        if short not in _SUPPORTED_JOINTS:
            raise SotseqError(
                f"joint '{model.names[jid]}' is of type {short}; sotseq supports 1-DOF "
                f"revolute and prismatic joints: lock it with locked_joints"
            )
    q_ref = np.array(
        [q_full[full.joints[full.getJointId(n)].idx_q] for n in model.names[1:]], dtype=float
    )
    return RobotModel(
        model=model,
        urdf_path=urdf,
        package_dirs=tuple(dirs),
        locked_joints=locked,
        q_reference=q_ref,
        name=name,
        base_placement=base,
        srdf_path=Path(srdf) if srdf is not None else own_srdf,
    )
