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

from dataclasses import dataclass
from typing import Any

import coal
import numpy as np
import pinocchio as pin

from sotseq.mission.model import Mission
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
    """

    name: str
    value: float
    kind: str
    unit: str
    task: str | None = None
    natural_scale: float | None = None

    @property
    def holds(self) -> bool:
        """Whether g ≤ 0 (within the feasibility tolerance)."""
        return self.value <= FEASIBILITY_TOLERANCE


class CollisionModel:
    """Coal distance queries between robot links (convex hulls) and mission objects."""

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
        hulls: dict[int, coal.CollisionGeometry] = {}
        for spec in mission.constraints.collisions:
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
                    pose = result.object_poses[n, k]
                    T2 = coal.Transform3s(pose[:3, :3], pose[:3, 3])
                    self.result.clear()
                    d = coal.distance(
                        shape, T1, self.object_shapes[k], T2, self.request, self.result
                    )
                    worst = max(worst, margin - d)
                out[label][n] = worst
        return out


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
    mission: Mission, result: SimulationResult
) -> dict[str, tuple[np.ndarray, str]]:
    """c(t) = max_j |q̈_j| / q̈max_j − 1 and max_j |τ_j| / τmax_j − 1 (those switched on)."""
    cons = mission.constraints
    out: dict[str, tuple[np.ndarray, str]] = {}
    if cons.acceleration_limits is None and cons.torque_limits is None:
        return out
    from sotseq.constraints.dynamics import RobotDynamics, accelerations

    qdd = accelerations(result)
    if cons.acceleration_limits is not None:
        amax = np.asarray(cons.acceleration_limits)
        out["acceleration_limits"] = (np.max(np.abs(qdd) / amax, axis=1) - 1.0, "ratio")
    if cons.torque_limits is not None:
        tmax = np.asarray(cons.torque_limits)
        tau = RobotDynamics(mission).torques(result, qdd)
        out["torque_limits"] = (np.max(np.abs(tau) / tmax, axis=1) - 1.0, "ratio")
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


def evaluate_constraints(
    mission: Mission, result: SimulationResult, collisions: Any = None
) -> list[Constraint]:
    """Every constraint of problem (7) for a simulated schedule, as named values g ≤ 0.

    Args:
        mission: The mission.
        result: A simulation of one of its schedules.
        collisions: A prepared :class:`CollisionModel` (sampled at every point), or a
            model with ``task_reductions(result)`` such as
            :class:`sotseq.constraints.collisions.FastCollisionModel`, which gives the same
            values from a few exact distance queries. Default: a fresh CollisionModel.
    """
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
                )
            )
    for k, spec in enumerate(mission.tasks):
        out.append(
            Constraint(f"entry_after_start:{spec.name}", -float(sched.entry[k]), "sequencing", "s")
        )  # (8a) 0 ≤ tI
        out.append(
            Constraint(
                f"removal_after_entry:{spec.name}",
                float(sched.entry[k] - sched.removal[k]),
                "sequencing",
                "s",
            )
        )
        out.append(
            Constraint(
                f"removal_before_end:{spec.name}",
                float(sched.removal[k] - sched.end),  # (7e) tF ≤ tEnd
                "sequencing",
                "s",
            )
        )
        out.append(
            Constraint(
                f"gains:{spec.name}",
                float(sched.lambda_i[k] - sched.lambda_f[k]),
                "sequencing",
                "1/s",
            )
        )  # (8c)

    # -- robot, whole run and per task ----------------------------------------------------
    weights = step_weights(result)
    reduced = getattr(collisions, "task_reductions", None)  # a culling model reduces itself
    signals = robot_signals(
        mission,
        result,
        None if reduced else collisions,
        with_collisions=reduced is None,
    )
    masks = [result.active[:, k] for k in range(len(mission.tasks))]
    values: dict[str, tuple[list[float], str]] = {
        label: (
            [reduce_semi_infinite(c, weights)]
            + [reduce_semi_infinite(c[m], weights[m]) for m in masks],
            unit,
        )
        for label, (c, unit) in signals.items()
    }
    if reduced is not None:
        values.update({label: (list(v), "m") for label, v in reduced(result).items()})
    for label, (v, unit) in values.items():
        out.append(Constraint(label, float(v[0]), "robot", unit))
    for k, spec in enumerate(mission.tasks):
        for label, (v, unit) in values.items():
            out.append(
                Constraint(f"{label}@{spec.name}", float(v[k + 1]), "robot", unit, spec.name)
            )
    return out
