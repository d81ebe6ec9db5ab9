"""Hinge task: the holding hand turns a hinged object (a door) to a target angle."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import pinocchio as pin

from sotseq.errors import NotFoundError
from sotseq.robot.configuration import Configuration
from sotseq.tasks.base import BuildContext, Encoding, ParamCheck, Task, TaskType
from sotseq.tasks.layout import TASK_HINGE


class HingedScene(Protocol):
    """What a hinge task reads of the run's scene (:class:`sotseq.scene.model.SceneState`)."""

    #: The grasp record of each held object (frame_id, rel_rotation, rho0, z0).
    grasp: Mapping[str, Any]
    #: The scene's constants: ``scene.objects[name]`` has ``hinge`` and ``pose``.
    scene: Any

    def hinge_geometry(
        self, obj: str, conf: Configuration
    ) -> tuple[float, np.ndarray, float, float]:
        """Angle θ, ∂θ/∂q, radius ρ and height z of the hand about the hinge."""


class HingeTask(Task):
    """e = [θ − θ*, ρ − ρ₀, z − z₀, log₃(R_rel₀ᵀ R_objᵀ R_hand)] (6D).

    θ is the hinge angle set by the hand (see :mod:`sotseq.scene.model`), ρ and z the hand's
    radius and height about the hinge, R_rel₀ the hand's orientation in the object at the
    grasp. The last five rows keep the hand on the handle while the first turns the door.
    Jacobian rows: ∂θ/∂q; (r⊥/ρ)ᵀ Jv; aᵀ Jv; Jlog₃ R_handᵀ (Jω − a ∂θ/∂q).
    While the object is not held, only θ − θ* is non-zero and the Jacobian is zero.

    Args:
        state: Scene state of the run.
        obj: Name of the hinged, attachable object.
        target: Desired hinge angle θ* [rad].
        name: Task name.
    """

    dim = 6

    def __init__(self, state: HingedScene, obj: str, target: float, name: str = "hinge") -> None:
        self.name = name
        self.state = state
        self.obj = obj
        self.target = float(target)

    def compute(self, conf: Configuration) -> tuple[np.ndarray, np.ndarray]:
        """Hinge error and Jacobian."""
        nv = conf.robot.nv
        e = np.zeros(6)
        J = np.zeros((6, nv))
        grasp = self.state.grasp.get(self.obj)
        theta, dtheta, rho, z = self.state.hinge_geometry(self.obj, conf)
        e[0] = theta - self.target
        if grasp is None:
            return e, J
        hinge = self.state.scene.objects[self.obj].hinge
        assert hinge is not None
        a = hinge.axis
        oMh = conf.frame_placement(grasp.frame_id)
        Jh = conf.frame_jacobian(grasp.frame_id)
        r = oMh.translation - hinge.point
        perp = r - (a @ r) * a
        R_obj = pin.exp3(a * theta) @ self.state.scene.objects[self.obj].pose.rotation
        R_err = grasp.rel_rotation.T @ R_obj.T @ oMh.rotation
        e[1] = rho - grasp.rho0
        e[2] = z - grasp.z0
        e[3:] = pin.log3(R_err)
        J[0] = dtheta
        J[1] = (perp / max(rho, 1e-12)) @ Jh[:3]
        J[2] = a @ Jh[:3]
        J[3:] = pin.Jlog3(R_err) @ oMh.rotation.T @ (Jh[3:] - np.outer(a, dtheta))
        return e, J

    def encode(self, rec: Any, enc: Encoding) -> None:
        """Compiled record: the object and the target angle."""
        rec["type"], rec["dim"] = TASK_HINGE, 6
        rec["obj"] = enc.object(self.obj)
        rec["angle"] = self.target


def check_hinge(c: ParamCheck, where: str, params: Mapping[str, Any]) -> None:
    """``object``: an object with both a hinge and an attach; ``target``: an angle [rad]."""
    obj = str(params.get("object"))
    if obj not in c.objects:
        c.add(f"{where}.object", str(NotFoundError("object", str(obj), c.objects)))
    elif c.objects[obj].get("hinge") is None or c.objects[obj].get("attach") is None:
        c.add(f"{where}.object", f"object '{obj}' needs both a hinge and an attach")
    c.number(f"{where}.target", params.get("target"))


def build_hinge(ctx: BuildContext, params: Mapping[str, Any], name: str) -> HingeTask:
    """The hinge task of a mission task's parameters."""
    return HingeTask(ctx.state, params["object"], float(params["target"]), name)


TYPES = (
    TaskType(
        "hinge",
        frozenset({"object", "target"}),
        frozenset({"object", "target"}),
        check_hinge,
        build_hinge,
    ),
)
