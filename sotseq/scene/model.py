"""World objects during a run: static, hinged (a door) or carried by a hand (a can).

:class:`Scene` is built once from a mission; :class:`SceneState` is the mutable part of
a simulation (which objects are held, and what was recorded at the grasp). While an
object is held, its pose is an algebraic function of q:

- a free object follows the hand rigidly: T_obj(q) = T_hand(q) · T_offset;
- a hinged object turns about its hinge so that its grasp point follows the hand: with
  r⊥ the hand position's component orthogonal to the axis a (from the hinge point c),
  θ(q) = θ_grasp + ∠(r⊥(grasp), r⊥(q)) about a, and ∂θ/∂q = ((a × r⊥) / ‖r⊥‖²)ᵀ Jv_hand.

Object frames implement the :class:`~sotseq.tasks.base.Frame` protocol, so tasks may take
an object frame as feature or target; their Jacobian goes through the holding hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from sotseq.mission.model import Mission, ObjectSpec
from sotseq.robot.configuration import Configuration
from sotseq.tasks.base import cross3, skew


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation of ``angle`` [rad] about unit ``axis``."""
    return np.asarray(pin.exp3(np.asarray(axis) * angle))


def coal_shape(obj: ObjectSpec) -> coal.ShapeBase:
    """The coal collision shape of an object (capsule/cylinder along local z)."""
    s = obj.size
    if obj.shape == "box":
        return coal.Box(*s)
    if obj.shape == "sphere":
        return coal.Sphere(s[0])
    if obj.shape == "capsule":
        return coal.Capsule(s[0], s[1])
    return coal.Cylinder(s[0], s[1])


@dataclass
class _Grasp:
    """What was recorded when a hand grasped a root object."""

    frame_id: int
    offset: pin.SE3  # hand -> object, for free objects
    angle: float  # hinge angle at grasp [rad]
    u0: np.ndarray  # unit r⊥ at grasp
    rho0: float  # ‖r⊥‖ at grasp [m]
    z0: float  # a · r at grasp [m]
    rel_rotation: np.ndarray  # R_object(θ)ᵀ R_hand at grasp


class Scene:
    """The objects of a mission, their parents, hinges and collision shapes."""

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.objects = {o.name: o for o in mission.objects}
        self.names = [o.name for o in mission.objects]
        self.robot = mission.robot
        # root (moving body) of each object and its fixed placement in the root
        self.root: dict[str, str] = {}
        self.in_root: dict[str, pin.SE3] = {}
        for o in mission.objects:
            r = o
            while r.parent is not None:
                r = self.objects[r.parent]
            self.root[o.name] = r.name
            self.in_root[o.name] = r.pose.inverse() * o.pose
        self.shapes = {o.name: coal_shape(o) for o in mission.objects}
        self.hinged = [o.name for o in mission.objects if o.hinge is not None]

    def new_state(self) -> SceneState:
        """A fresh state: nothing held, every object at its initial pose."""
        return SceneState(self)


#: θ [rad], ∂θ/∂q (nv,), ρ [m], z [m]: see :meth:`SceneState.hinge_geometry`.
HingeGeometry = tuple[float, np.ndarray, float, float]


class SceneState:
    """The mutable part of a run: held objects and the poses of released ones."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.grasp: dict[str, _Grasp] = {}
        self.angle: dict[str, float] = {n: 0.0 for n in scene.hinged}
        self.pose: dict[str, pin.SE3] = {
            n: o.pose for n, o in scene.objects.items() if o.parent is None
        }
        # hinge_geometry of the configuration last asked, by object: (conf, version, value)
        self._hinge: dict[str, tuple[Configuration, int, HingeGeometry]] = {}

    def copy(self) -> SceneState:
        """An independent copy (grasps are immutable records, shared)."""
        other = SceneState(self.scene)
        other.grasp = dict(self.grasp)
        other.angle = dict(self.angle)
        other.pose = dict(self.pose)
        return other

    def _changed(self) -> None:
        self._hinge.clear()

    # -- events -------------------------------------------------------------------------
    def attach(self, name: str, conf: Configuration) -> None:
        """The object's attach frame grasps root object ``name`` at ``conf``."""
        obj = self.scene.objects[name]
        assert obj.attach is not None
        fid = self.scene.robot.frame_id(obj.attach.frame)
        oMh = conf.frame_placement(fid)
        pose = self.pose[name]
        u0, rho0, z0, rel = np.zeros(3), 0.0, 0.0, np.eye(3)
        angle = self.angle.get(name, 0.0)
        if obj.hinge is not None:
            r = oMh.translation - obj.hinge.point
            a = obj.hinge.axis
            perp = r - (a @ r) * a
            rho0 = float(np.linalg.norm(perp))
            u0 = perp / max(rho0, 1e-12)
            z0 = float(a @ r)
            rel = self._hinge_rotation(name, angle).T @ oMh.rotation
        self.grasp[name] = _Grasp(fid, oMh.inverse() * pose, angle, u0, rho0, z0, rel)
        self._changed()

    def release(self, name: str, conf: Configuration) -> None:
        """Let go of ``name``: it stays where it is."""
        if name in self.grasp:
            if name in self.angle:
                self.angle[name] = self.hinge_angle(name, conf)
            self.pose[name] = self.root_pose(name, conf)
            del self.grasp[name]
            self._changed()

    def held(self, name: str) -> bool:
        """Whether root object ``name`` is held."""
        return name in self.grasp

    # -- kinematics ---------------------------------------------------------------------
    def _hinge_rotation(self, name: str, angle: float) -> np.ndarray:
        obj = self.scene.objects[name]
        assert obj.hinge is not None
        return rotation_about(obj.hinge.axis, angle) @ obj.pose.rotation

    def hinge_geometry(self, name: str, conf: Configuration) -> HingeGeometry:
        """Hinge angle θ, ∂θ/∂q (nv,), radius ρ and height z of the holding hand.

        Computed once per configuration update (every task and object frame asks).
        """
        cached = self._hinge.get(name)
        if cached is not None and cached[0] is conf and cached[1] == conf.version:
            return cached[2]
        value = self._hinge_geometry(name, conf)
        self._hinge[name] = (conf, conf.version, value)
        return value

    def _hinge_geometry(self, name: str, conf: Configuration) -> HingeGeometry:
        obj = self.scene.objects[name]
        assert obj.hinge is not None
        g = self.grasp.get(name)
        if g is None:
            return self.angle[name], np.zeros(self.scene.robot.nv), 0.0, 0.0
        a = obj.hinge.axis
        oMh = conf.frame_placement(g.frame_id)
        r = oMh.translation - obj.hinge.point
        z = float(a @ r)
        perp = r - z * a
        rho = float(np.linalg.norm(perp))
        angle = g.angle + math.atan2(float(cross3(g.u0, perp) @ a), float(g.u0 @ perp))
        dtheta = (cross3(a, perp) / max(rho * rho, 1e-12)) @ conf.frame_jacobian(g.frame_id)[:3]
        return angle, dtheta, rho, z

    def hinge_angle(self, name: str, conf: Configuration) -> float:
        """Current hinge angle of ``name`` [rad]."""
        return self.hinge_geometry(name, conf)[0]

    def grasp_gap(self, name: str, conf: Configuration) -> float:
        """How far the hand holding hinged ``name`` is from its grasp circle [m] (0: not held).

        The distance, in the hinge's radius and height, from where the hand grasped it.
        """
        g = self.grasp.get(name)
        if g is None:
            return 0.0
        _, _, rho, z = self.hinge_geometry(name, conf)
        return float(np.hypot(rho - g.rho0, z - g.z0))

    def root_pose(self, name: str, conf: Configuration) -> pin.SE3:
        """World placement of root object ``name``."""
        obj = self.scene.objects[name]
        g = self.grasp.get(name)
        if g is None:
            return self.pose[name]
        if obj.hinge is None:
            return conf.frame_placement(g.frame_id) * g.offset
        angle = self.hinge_angle(name, conf)
        R = rotation_about(obj.hinge.axis, angle)
        c = obj.hinge.point
        return pin.SE3(R @ obj.pose.rotation, c + R @ (obj.pose.translation - c))

    def object_pose(self, name: str, conf: Configuration) -> pin.SE3:
        """World placement of any object (children move with their root)."""
        root = self.scene.root[name]
        return self.root_pose(root, conf) * self.scene.in_root[name]

    def point_jacobian(self, name: str, point: np.ndarray, conf: Configuration) -> np.ndarray:
        """6 × nv Jacobian of a frame at world ``point`` rigidly fixed to object ``name``."""
        root = self.scene.root[name]
        g = self.grasp.get(root)
        nv = self.scene.robot.nv
        if g is None:
            return np.zeros((6, nv))
        obj = self.scene.objects[root]
        if obj.hinge is None:
            Jh = conf.frame_jacobian(g.frame_id)
            d = point - conf.frame_placement(g.frame_id).translation
            return np.vstack([Jh[:3] - skew(d) @ Jh[3:], Jh[3:]])
        _, dtheta, _, _ = self.hinge_geometry(root, conf)
        a = obj.hinge.axis
        return np.vstack(
            [np.outer(cross3(a, point - obj.hinge.point), dtheta), np.outer(a, dtheta)]
        )


class ObjectFrame:
    """A frame of a world object (its origin, or a named sub-frame), as a task Frame.

    Args:
        state: The simulation's scene state (the frame reads it at every call).
        obj: Object name.
        sub: Sub-frame name, or None for the object's own frame.
    """

    def __init__(self, state: SceneState, obj: str, sub: str | None = None) -> None:
        self.state = state
        self.obj = obj
        self.sub = sub
        spec = state.scene.objects[obj]
        self.offset = spec.frames[sub] if sub is not None else pin.SE3.Identity()
        self.name = obj if sub is None else f"{obj}.{sub}"

    def placement(self, conf: Configuration) -> pin.SE3:
        """World placement of the frame."""
        return self.state.object_pose(self.obj, conf) * self.offset

    def jacobian(self, conf: Configuration) -> np.ndarray:
        """6 × nv Jacobian through the holding hand (zero while not held)."""
        return self.state.point_jacobian(self.obj, self.placement(conf).translation, conf)
