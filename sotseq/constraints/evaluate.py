"""Constraints of problem (7), evaluated from a simulation, as named values g ≤ 0.

Sequencing: relations (6a), (6d), (6e) on times; (6b) and (6c) in their reformulation
(9)–(10), ‖e_i(tI_j)‖ ≤ ε_i and ‖e_i(tF_j)‖ ≤ ε_i; termination (8b), ‖e_i(tF_i)‖ ≤ ε_i for
main tasks; time coherence (8a) and tF ≤ tEnd (7e); gain consistency (8c).

Robot, eq. (11): joint limits, velocity limits, collision distances (coal), plus the
grasp gap and the hinge range of held hinged objects, and the dynamics the paper leaves
out: acceleration limits (q̈ from the Euler steps) and torque limits (RNEA with the held
objects' loads), :mod:`sotseq.constraints.dynamics`. Each is a semi-infinite constraint
c(t) ≤ 0, reduced to one value c_V as in the paper's "Technical aspects": the largest
value of c when it always holds, otherwise the time-weighted sum of its violations. Each
is reduced over the whole run and, per task, over the time that task is in the stack.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import coal
import numpy as np
import pinocchio as pin

from sotseq.errors import SotseqError
from sotseq.mission.model import CollisionSpec, Mission
from sotseq.simulation.result import SimulationResult

#: A constraint holds when its value is at most this (the solver's feasibility tolerance).
FEASIBILITY_TOLERANCE = 1e-9


def reduce_semi_infinite(c: np.ndarray, weights: np.ndarray) -> float:
    """c_V of a sampled constraint signal c(t) ≤ 0.

    Args:
        c: Values at the integration points.
        weights: Time weight δt of each point: the trapezoidal rule of
            :func:`step_weights`, half of each step beside the point.

    Returns:
        max c if c ≤ 0 everywhere, else Σ δt · max(c, 0).
    """
    if c.size == 0:
        return 0.0
    if np.all(c <= 0.0):
        return float(np.max(c))
    return float(np.sum(weights * np.maximum(c, 0.0)))


class ConstraintFamily(enum.Enum):
    """What a constraint of problem (7) bounds; the value is its name's prefix."""

    RELATION = "relation"  #: (6a), (6d), (6e), and (9)–(10) for regulated relations
    TERMINATION = "termination"  #: (8b), a main task regulated at its removal
    ENTRY_AFTER_START = "entry_after_start"  #: (8a), 0 ≤ tI
    REMOVAL_AFTER_ENTRY = "removal_after_entry"  #: (8a), tI ≤ tF
    REMOVAL_BEFORE_END = "removal_before_end"  #: (7e), tF ≤ tEnd
    GAINS = "gains"  #: (8c), λI ≤ λF
    JOINT_LIMITS = "joint_limits"  #: (11)
    VELOCITY_LIMITS = "velocity_limits"  #: (11)
    ACCELERATION_LIMITS = "acceleration_limits"  #: q̈ from the Euler steps
    TORQUE_LIMITS = "torque_limits"  #: RNEA with the held objects' loads
    HINGE_RANGE = "hinge_range"  #: a held hinged object within its range
    GRASP_GAP = "grasp_gap"  #: the hand on a held hinged object's handle
    COLLISION = "collision"  #: (11), distances to the objects

    @classmethod
    def of_label(cls, label: str) -> ConstraintFamily:
        """The family of a robot signal's label (``hinge_range:door`` → HINGE_RANGE).

        The labels are made here and by the collision models, with the family as their
        prefix; this is where a label's family is read, once, as the constraint is made.
        """
        return cls(label.partition(":")[0])


@dataclass(frozen=True)
class Constraint:
    """One named constraint value g ≤ 0.

    Attributes:
        name: e.g. ``relation:open_left_gripper regulated-begin reach_left``.
        value: g; it holds when g ≤ 0.
        kind: ``sequencing`` or ``robot``.
        unit: Unit of the value.
        task: Task whose stack time the value is reduced over (per-task sets), if any.
        natural_scale: A meaningful magnitude of the value (the tolerance ε for error
            constraints), used as the floor of the optimizer's scaling.
        family: What it bounds (set for every constraint of :func:`evaluate_constraints`;
            ``None`` for a free-standing value).
        relation: The relation type of a ``RELATION`` constraint (``begin-begin``...).
    """

    name: str
    value: float
    kind: str
    unit: str
    task: str | None = None
    natural_scale: float | None = None
    family: ConstraintFamily | None = field(default=None, kw_only=True)
    relation: str | None = field(default=None, kw_only=True)

    @property
    def holds(self) -> bool:
        """Whether g ≤ 0 (within the feasibility tolerance)."""
        return self.value <= FEASIBILITY_TOLERANCE


class CollisionModel:
    """Coal distance queries between robot links (convex hulls) and mission objects.

    A pair is ``(joint, placement, hull, k)``: a link geometry (its joint and placement
    in it) and the second body ``k``. Bodies ``k < n_objects`` are the mission's objects,
    placed by ``result.object_poses``; the others are robot link geometries of
    self-collision constraints (``link_bodies[k − n_objects]``: joint and placement),
    placed by the forward kinematics like the first body.
    """

    def __init__(self, mission: Mission) -> None:
        robot = mission.robot
        self.mission = mission
        self.model = robot.model
        self.data = robot.create_data()
        geom = robot.collision_model if mission.constraints.collisions else None
        self.specs: list[
            tuple[str, list[tuple[int, pin.SE3, coal.CollisionGeometry, int]], float]
        ] = []
        names = [o.name for o in mission.objects]
        from sotseq.scene.model import coal_shape

        self.object_shapes = [coal_shape(o) for o in mission.objects]
        self.n_objects = len(mission.objects)
        self.link_bodies: list[tuple[int, pin.SE3]] = []
        hulls: dict[int, coal.CollisionGeometry] = {}
        for spec in mission.constraints.collisions:
            if spec.is_self:
                self._add_self(spec, geom, hulls)
                continue
            pairs = []
            for link in spec.links:
                for gid in robot.link_geometries(link):
                    if gid not in hulls:
                        hulls[gid] = _convex(geom.geometryObjects[gid].geometry)  # type: ignore[union-attr]
                    obj = geom.geometryObjects[gid]  # type: ignore[union-attr]
                    for o in spec.objects:
                        pairs.append((obj.parentJoint, obj.placement, hulls[gid], names.index(o)))
            label = f"collision:{_names(spec.objects)}|{_names(spec.links)}"
            if any(label == other for other, _, _ in self.specs):
                label += f"#{len(self.specs)}"
            self.specs.append((label, pairs, spec.margin))
        self.request = coal.DistanceRequest()
        self.result = coal.DistanceResult()

    def signals(self, result: SimulationResult) -> dict[str, np.ndarray]:
        """c(t) = max over pairs of (margin − distance) [m], per collision constraint."""
        out = {label: np.zeros(result.t.size) for label, _, _ in self.specs}
        if not self.specs:
            return out
        for n in range(result.t.size):
            pin.forwardKinematics(self.model, self.data, result.q[n])
            for label, pairs, margin in self.specs:
                worst = -np.inf
                for joint, placement, shape, k in pairs:
                    oMg = self.data.oMi[joint] * placement
                    T1 = coal.Transform3s(oMg.rotation, oMg.translation)
                    T2 = self.body_transform(self.data, result.object_poses[n], k)
                    self.result.clear()
                    d = coal.distance(
                        shape, T1, self.object_shapes[k], T2, self.request, self.result
                    )
                    worst = max(worst, margin - d)
                out[label][n] = worst
        return out

    def _add_self(
        self, spec: CollisionSpec, geom: Any, hulls: dict[int, coal.CollisionGeometry]
    ) -> None:
        """The pairs of a self-collision constraint: links against ``link_bodies``."""
        from sotseq.robot.collision_pairs import self_collision_pairs

        objects = geom.geometryObjects
        bodies: dict[int, int] = {}  # geometry -> body index
        pairs = []
        for ga, gb in self_collision_pairs(self.mission.robot, spec.links, spec.other_links):
            for gid in (ga, gb):
                if gid not in hulls:
                    hulls[gid] = _convex(objects[gid].geometry)
            if gb not in bodies:
                bodies[gb] = self.n_objects + len(self.link_bodies)
                self.link_bodies.append((int(objects[gb].parentJoint), objects[gb].placement))
                self.object_shapes.append(hulls[gb])
            a = objects[ga]
            pairs.append((a.parentJoint, a.placement, hulls[ga], bodies[gb]))
        label = f"collision:{_names(spec.other_links)}|{_names(spec.links)}"
        if any(label == other for other, _, _ in self.specs):
            label += f"#{len(self.specs)}"
        self.specs.append((label, pairs, spec.margin))

    def body_transform(self, data: pin.Data, object_poses: np.ndarray, k: int) -> coal.Transform3s:
        """Placement of the second body k of a pair at one point.

        Args:
            data: Pinocchio data holding the point's forward kinematics (link bodies).
            object_poses: The point's object poses, ``(n_objects, 4, 4)``.
            k: Body index (an object, or a link body from ``n_objects`` on).
        """
        if k < self.n_objects:
            pose = object_poses[k]
            return coal.Transform3s(pose[:3, :3], pose[:3, 3])
        joint, placement = self.link_bodies[k - self.n_objects]
        oMg = data.oMi[joint] * placement
        return coal.Transform3s(oMg.rotation, oMg.translation)


def _names(names: tuple[str, ...]) -> str:
    """Short label of a set of names: ``a+b`` for two, ``a+3 more`` beyond."""
    return "+".join(names) if len(names) <= 2 else f"{names[0]}+{len(names) - 1} more"


def _convex(geometry: coal.CollisionGeometry) -> coal.CollisionGeometry:
    """The convex hull of a mesh (5 µs a query instead of 44 µs); primitives as they are."""
    if isinstance(geometry, coal.BVHModelBase):
        geometry.buildConvexHull(True, "Qt")
        return geometry.convex
    return geometry


def robot_signals(
    mission: Mission,
    result: SimulationResult,
    collisions: CollisionModel | None = None,
    with_collisions: bool = True,
    with_dynamics: bool = True,
) -> dict[str, tuple[np.ndarray, str]]:
    """Every semi-infinite robot constraint signal c(t) ≤ 0, with its unit.

    ``with_collisions=False`` leaves the collision signals out (a culling model such as
    :class:`sotseq.constraints.collisions.FastCollisionModel` reduces them without sampling),
    ``with_dynamics=False`` the acceleration and torque limits.
    """
    robot = mission.robot
    cons = mission.constraints
    out: dict[str, tuple[np.ndarray, str]] = {}
    if cons.joint_limits:
        lo, hi = robot.lower_limits, robot.upper_limits
        out["joint_limits"] = (np.max(np.maximum(result.q - hi, lo - result.q), axis=1), "rad")
    if cons.velocity_scale is not None:
        vmax = cons.velocity_scale * robot.velocity_limits
        out["velocity_limits"] = (np.max(np.abs(result.qd) / vmax, axis=1) - 1.0, "ratio")
    if with_dynamics:
        out.update(dynamics_signals(mission, result))
    for k, name in enumerate(_hinged(mission)):
        obj = mission.object(name)
        assert obj.hinge is not None
        lo_h, hi_h = obj.hinge.range
        theta = result.hinge_angles[:, k]
        out[f"hinge_range:{name}"] = (np.maximum(theta - hi_h, lo_h - theta), "rad")
        if obj.attach is not None:
            out[f"grasp_gap:{name}"] = (result.grasp_gap[:, k] - cons.grasp_gap, "m")
    if cons.collisions and with_collisions:
        model = collisions or CollisionModel(mission)
        for label, sig in model.signals(result).items():
            out[label] = (sig, "m")
    return out


def dynamics_signals(
    mission: Mission, result: SimulationResult, effort: bool = False
) -> dict[str, tuple[np.ndarray, str]]:
    """c(t) = max_j |q̈_j| / q̈max_j − 1 and max_j |τ_j| / τmax_j − 1 (those switched on).

    ``effort`` adds ``effort_limits``, max_j |τ_j| / (URDF effort of j) − 1, with the
    mission's torque limits (the actuators' bound, of which ``torque_limits`` is the
    plan's fraction).
    """
    cons = mission.constraints
    out: dict[str, tuple[np.ndarray, str]] = {}
    if cons.acceleration_limits is None and cons.torque_limits is None:
        return out
    from sotseq.constraints.dynamics import accelerations, robot_dynamics

    qdd = accelerations(result)
    if cons.acceleration_limits is not None:
        amax = np.asarray(cons.acceleration_limits)
        out["acceleration_limits"] = (np.max(np.abs(qdd) / amax, axis=1) - 1.0, "ratio")
    if cons.torque_limits is not None:
        tmax = np.asarray(cons.torque_limits)
        tau = np.abs(robot_dynamics(mission).torques(result, qdd))
        out["torque_limits"] = (np.max(tau / tmax, axis=1) - 1.0, "ratio")
        if effort:
            urdf = mission.robot.effort_limits
            out["effort_limits"] = (np.max(tau / urdf, axis=1) - 1.0, "ratio")
    return out


def _hinged(mission: Mission) -> list[str]:
    return [o.name for o in mission.objects if o.hinge is not None]


def step_weights(result: SimulationResult) -> np.ndarray:
    """Time weight δt of each integration point (trapezoidal rule).

    Each point weighs half of each step beside it, so the weights sum to the duration
    and the final point, where a run may end past a limit, weighs half its step.
    """
    dt = np.diff(result.t)
    return 0.5 * (np.append(dt, 0.0) + np.insert(dt, 0, 0.0))


@runtime_checkable
class CollisionReductions(Protocol):
    """A collision model that reduces its own constraints (a culling model).

    Such as :class:`sotseq.constraints.collisions.FastCollisionModel`, which gives the
    values of :class:`CollisionModel` from a few exact distance queries.
    """

    def task_reductions(self, result: SimulationResult) -> dict[str, list[float]]:
        """c_V of each collision label: over the whole run, then per task's stack time."""
        ...


def evaluate_constraints(
    mission: Mission,
    result: SimulationResult,
    collisions: CollisionModel | CollisionReductions | None = None,
    signals: dict[str, tuple[list[float], str]] | None = None,
) -> list[Constraint]:
    """Every constraint of problem (7) for a simulated schedule, as named values g ≤ 0.

    Args:
        mission: The mission.
        result: A simulation of one of its schedules.
        collisions: A prepared :class:`CollisionModel` (sampled at every point), or a
            :class:`CollisionReductions` model such as
            :class:`sotseq.constraints.collisions.FastCollisionModel`, which gives the
            same values from a few exact distance queries. Default: a fresh
            CollisionModel.
        signals: This run's :func:`reduced_signals` with a :class:`CollisionReductions`
            model, when already known (the optimizer's trials check them before they
            reduce the collisions): they are not computed again.
    """
    return _sequencing_constraints(mission, result) + _robot_constraints(
        mission, result, collisions, signals
    )


def _sequencing_constraints(mission: Mission, result: SimulationResult) -> list[Constraint]:
    """Relations (6), (9)–(10), terminations (8b), times (8a), (7e) and gains (8c)."""
    sched = result.schedule
    names = mission.task_names
    idx = {n: k for k, n in enumerate(names)}
    out: list[Constraint] = []
    err = result.errors

    def error_at(task: int, point: int) -> float:
        return float(err[min(point, err.shape[0] - 1), task])

    # -- sequencing ---------------------------------------------------------------------
    for r in mission.relations:
        i, j = idx[r.before], idx[r.after]
        label = f"relation:{r.before} {r.type} {r.after}"
        eps = mission.tasks[i].tolerance
        if r.type == "begin-begin":
            value, unit = sched.entry[i] - sched.entry[j], "s"  # (6a)
        elif r.type == "end-begin":
            value, unit = sched.removal[i] - sched.entry[j], "s"  # (6d)
        elif r.type == "end-end":
            value, unit = sched.removal[i] - sched.removal[j], "s"  # (6e)
        elif r.type == "regulated-begin":
            value, unit = error_at(i, int(result.entry_index[j])) - eps, "error"  # (9)
        else:
            value, unit = error_at(i, int(result.removal_index[j])) - eps, "error"  # (10)
        out.append(
            Constraint(
                label,
                float(value),
                "sequencing",
                unit,
                natural_scale=eps if unit == "error" else None,
                family=ConstraintFamily.RELATION,
                relation=r.type,
            )
        )
    for k, spec in enumerate(mission.tasks):
        if not spec.optional:
            value = error_at(k, int(result.removal_index[k])) - spec.tolerance  # (8b)
            out.append(
                Constraint(
                    f"termination:{spec.name}",
                    value,
                    "sequencing",
                    "error",
                    natural_scale=spec.tolerance,
                    family=ConstraintFamily.TERMINATION,
                )
            )
    for k, spec in enumerate(mission.tasks):
        out.append(
            Constraint(
                f"entry_after_start:{spec.name}",
                -float(sched.entry[k]),
                "sequencing",
                "s",
                family=ConstraintFamily.ENTRY_AFTER_START,
            )
        )  # (8a) 0 ≤ tI
        out.append(
            Constraint(
                f"removal_after_entry:{spec.name}",
                float(sched.entry[k] - sched.removal[k]),
                "sequencing",
                "s",
                family=ConstraintFamily.REMOVAL_AFTER_ENTRY,
            )
        )
        out.append(
            Constraint(
                f"removal_before_end:{spec.name}",
                float(sched.removal[k] - sched.end),  # (7e) tF ≤ tEnd
                "sequencing",
                "s",
                family=ConstraintFamily.REMOVAL_BEFORE_END,
            )
        )
        out.append(
            Constraint(
                f"gains:{spec.name}",
                float(sched.lambda_i[k] - sched.lambda_f[k]),
                "sequencing",
                "1/s",
                family=ConstraintFamily.GAINS,
            )
        )  # (8c)
    return out


def reduced_signals(
    mission: Mission,
    result: SimulationResult,
    collisions: CollisionModel | CollisionReductions | None,
) -> dict[str, tuple[list[float], str]]:
    """The robot signals (11) reduced over the whole run, then over each task's stack time.

    label -> ([whole run, task 0, task 1, ...], unit); the collision signals are left to
    ``collisions`` where it is a :class:`CollisionReductions` model (it reduces itself).
    """
    weights = step_weights(result)
    reducer = collisions if isinstance(collisions, CollisionReductions) else None
    signals = robot_signals(
        mission,
        result,
        collisions if isinstance(collisions, CollisionModel) else None,
        with_collisions=reducer is None,  # a culling model reduces itself
    )
    masks = [result.active[:, k] for k in range(len(mission.tasks))]
    return {
        label: (
            [reduce_semi_infinite(c, weights)]
            + [reduce_semi_infinite(c[m], weights[m]) for m in masks],
            unit,
        )
        for label, (c, unit) in signals.items()
    }


def _robot_constraints(
    mission: Mission,
    result: SimulationResult,
    collisions: CollisionModel | CollisionReductions | None,
    signals: dict[str, tuple[list[float], str]] | None = None,
) -> list[Constraint]:
    """Robot constraints (11), reduced over the whole run, then per task's stack time."""
    reducer = collisions if isinstance(collisions, CollisionReductions) else None
    if signals is not None and reducer is None:
        raise SotseqError("reduced signals are reused only with a collision reducer")
    values = dict(signals) if signals is not None else reduced_signals(mission, result, collisions)
    if reducer is not None:
        values.update(
            {label: (list(v), "m") for label, v in reducer.task_reductions(result).items()}
        )
    return named_robot_constraints(mission, values)


def named_robot_constraints(
    mission: Mission, values: dict[str, tuple[list[float], str]]
) -> list[Constraint]:
    """The constraints of reduced robot signals: label -> ([whole run, task 0, ...], unit).

    Each label over the whole run, then each ``label@task`` over the task's stack time,
    in the order of :func:`evaluate_constraints`.
    """
    out: list[Constraint] = []
    families = {label: ConstraintFamily.of_label(label) for label in values}
    for label, (v, unit) in values.items():
        out.append(Constraint(label, float(v[0]), "robot", unit, family=families[label]))
    for k, spec in enumerate(mission.tasks):
        for label, (v, unit) in values.items():
            name = f"{label}@{spec.name}"
            c = Constraint(name, float(v[k + 1]), "robot", unit, spec.name, family=families[label])
            out.append(c)
    return out
