"""Joint accelerations and torques of a simulated run (the dynamics the paper leaves out).

The simulation is kinematic: eq. (4) gives q̇, Euler integrates it. What a torque-limited
arm must follow is read from the run afterwards:

- **Accelerations** from the Euler steps' velocities. q̇_n is applied on [t_n, t_{n+1}]
  (the last point has no step: its q̇ is 0 by convention and its q̈ is taken as 0, what
  follows the end is outside the run). At point n,

      q̈_n = (q̇_n − q̇_m) / (t_n − t_m),

  with m the last point at least one Euler step dt before t_n (within
  ``MERGE_TOLERANCE``), and the robot at rest before the start (q̇ = 0 at t_0 − dt). On a
  plain grid m = n − 1. Where an entry or a removal splits a step, the split step is
  too short to divide by: a velocity step at a switch would read as (jump)/(a fraction of
  dt), a value that depends on where the event falls on the grid. Over at least dt
  (between dt and 2 dt), a smooth velocity gives its derivative and a step gives about
  (jump)/dt; at dt/5 the window is dt/5, so a velocity step shows as what it is, an
  acceleration that grows as the step shrinks.
- **Torques** by Pinocchio's RNEA on the reduced model (locked joints fixed, the base
  fixed): τ_n = RNEA(q_n, q̇_n, q̈_n), gravity included. A rigidly held object (``attach``
  without a hinge), with the objects fixed to it (``parent``), adds its mass and inertia
  to the body of the joint that carries the holding frame, at its pose in the hand while
  held. A hinged object (a door) is carried by its hinge, not by the hand.

:class:`RobotDynamics` also gives the derivatives that the exact gradients chain with
∂q_n/∂x and ∂q̇_n/∂x (:mod:`sotseq.optimization.gradients`): Pinocchio's ``computeRNEADerivatives``
for ∂τ/∂(q, q̇, q̈), and the joint-torque regressor for ∂τ/∂ζ, ζ the body twist of the
holding frame that perturbs a grasp offset (the tangent kernel's grasp state).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from sotseq._cache import PerMission
from sotseq.mission.model import Mission, ObjectSpec
from sotseq.robot.rnea import body_inertias, rnea_points
from sotseq.simulation.result import MERGE_TOLERANCE, SimulationResult
from sotseq.simulation.resume import Kept, shared_rows

__all__ = [
    "RobotDynamics",
    "acceleration_window",
    "accelerations",
    "held_masks",
    "robot_dynamics",
    "shape_inertia",
]


def acceleration_window(result: SimulationResult) -> tuple[np.ndarray, np.ndarray]:
    """For each point n, m(n) (−1: the rest before the start) and Δ_n = t_n − t_m [s]."""
    t = result.t
    m = np.searchsorted(t, t - result.dt + MERGE_TOLERANCE, side="right") - 1
    start = t[0] - result.dt
    delta = t - np.where(m >= 0, t[np.maximum(m, 0)], start)
    return m.astype(np.int64), delta


def accelerations(result: SimulationResult) -> np.ndarray:
    """q̈ at every point from the Euler steps, (N, nv) (see the module docstring)."""
    m, delta = acceleration_window(result)
    qd = result.qd
    before = np.where((m >= 0)[:, None], qd[np.maximum(m, 0)], 0.0)
    qdd = (qd - before) / delta[:, None]
    qdd[-1] = 0.0  # no step after the last point
    return qdd


def shape_inertia(obj: ObjectSpec) -> np.ndarray:
    """Rotational inertia about the object's origin [kg m²].

    ``inertia:`` if given, else that of a solid body of its shape and ``mass`` (uniform
    density; capsule and cylinder along local z, as coal builds them).
    """
    if obj.inertia is not None:
        return np.asarray(obj.inertia, dtype=float)
    m, s = obj.mass, obj.size
    if obj.shape == "box":
        x, y, z = s
        return m / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])
    if obj.shape == "sphere":
        return np.eye(3) * 0.4 * m * s[0] ** 2
    r, length = s
    if obj.shape == "cylinder":
        side = m * (3.0 * r * r + length * length) / 12.0
        return np.diag([side, side, 0.5 * m * r * r])
    # capsule: a cylinder of length L and two hemispheres, masses by volume
    v_cyl, v_sph = np.pi * r * r * length, 4.0 / 3.0 * np.pi * r**3
    mc = m * v_cyl / (v_cyl + v_sph)
    ms = m - mc
    side = mc * (length**2 / 12.0 + r * r / 4.0) + ms * (
        0.4 * r * r + length**2 / 4.0 + 3.0 * length * r / 8.0
    )
    return np.diag([side, side, 0.5 * mc * r * r + 0.4 * ms * r * r])


def _root(mission: Mission, name: str) -> str:
    parents = {o.name: o.parent for o in mission.objects}
    while parents.get(name) is not None:
        name = str(parents[name])
    return name


def _event_time(mission: Mission, result: SimulationResult, task: str, event: str) -> float:
    """When (task, event) happens in the run [s] (inf: never)."""
    k = mission.task_index(task)
    if event == "entry":
        return float(result.t[int(result.entry_index[k])])
    if event == "removal":
        return float(result.t[int(result.removal_index[k])])
    tR = float(result.regulation[k])
    return tR if np.isfinite(tR) else np.inf


def held_masks(mission: Mission, result: SimulationResult) -> dict[int, np.ndarray]:
    """Rigidly held root objects (index) and the points at which they are held, (N,).

    Held from the grasp (at or after its instant) until the point of the release.
    """
    out: dict[int, np.ndarray] = {}
    t = result.t
    for o, obj in enumerate(mission.objects):
        a = obj.attach
        if a is None or obj.hinge is not None:
            continue
        start = _event_time(mission, result, *a.start)
        end = np.inf if a.end is None else _event_time(mission, result, *a.end)
        out[o] = (t >= start - MERGE_TOLERANCE) & (t < end - MERGE_TOLERANCE)
    return out


def _dynamic_parameters(M: np.ndarray) -> np.ndarray:
    """Dynamic parameters π of a 6 × 6 spatial inertia matrix M.

    π = (m, m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz), Pinocchio's order, I at the frame's
    origin; linear in M, so also the parameters of its derivative.
    """
    S, inertia = M[3:, :3], M[3:, 3:]
    return np.array(
        [
            M[0, 0],
            S[2, 1],
            S[0, 2],
            S[1, 0],
            inertia[0, 0],
            inertia[0, 1],
            inertia[1, 1],
            inertia[0, 2],
            inertia[1, 2],
            inertia[2, 2],
        ]
    )


@dataclass(frozen=True)
class _Load:
    """A rigidly held root object: its holding frame, joint and massive bodies."""

    root: int
    frame: int
    joint: int
    bodies: tuple[int, ...]


class RobotDynamics:
    """Torques of a mission's runs by RNEA, with the held objects' loads.

    τ_n depends on point n alone (q, q̇, q̈ and the loads held there), so
    :meth:`torques` takes the points a run shares with one of the last runs from it, to
    the bit (a trial resumed from the iterate, :mod:`sotseq.simulation.resume`).

    Args:
        mission: The mission (its reduced robot model, objects and their masses).
    """

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.model = pin.Model(mission.robot.model)  # a copy: loads are added to it
        self.data = self.model.createData()
        self.tree = mission.robot.kinematic_tree  # kinematics only: the loads do not matter
        self.base = [pin.Inertia(i) for i in self.model.inertias]
        self.inertias = [
            pin.Inertia(o.mass, np.zeros(3), shape_inertia(o)) for o in mission.objects
        ]
        self.loads: list[_Load] = []
        for o, obj in enumerate(mission.objects):
            if obj.attach is None or obj.hinge is not None:
                continue
            bodies = tuple(
                b
                for b, other in enumerate(mission.objects)
                if _root(mission, other.name) == obj.name and other.mass > 0.0
            )
            fid = mission.robot.frame_id(obj.attach.frame)
            joint = int(self.model.frames[fid].parentJoint)
            if bodies and joint > 0:
                self.loads.append(_Load(o, fid, joint, bodies))
        self._kept: Kept[tuple[np.ndarray, ...], np.ndarray] = Kept(shared_rows)

    # -- loads ------------------------------------------------------------------------
    def _hand_inertia(self, load: _Load, result: SimulationResult, n: int) -> pin.Inertia:
        """The load's inertia in its holding frame, from the poses at point n."""
        pin.framesForwardKinematics(self.model, self.data, result.q[n])
        oMh = self.data.oMf[load.frame]
        total = pin.Inertia.Zero()
        for b in load.bodies:
            pose = result.object_poses[n, b]
            hMb = oMh.actInv(pin.SE3(pose[:3, :3], pose[:3, 3]))
            total += self.inertias[b].se3Action(hMb)
        return total

    def _states(
        self, result: SimulationResult
    ) -> tuple[np.ndarray, list[tuple[np.ndarray, dict[int, pin.Inertia]]]]:
        """The loads held at each point, and the point sets with the same loads.

        The first is an integer per point (bit i: the i-th load held); each set comes with
        its loads' inertias in joint frames, taken at the first point of each hold (rigid
        while held).
        """
        masks = held_masks(self.mission, result)
        loads = [ld for ld in self.loads if ld.root in masks]
        N = result.t.size
        key = np.zeros(N, dtype=np.int64)
        for i, ld in enumerate(loads):
            key |= masks[ld.root].astype(np.int64) << i
        out = []
        for value in np.unique(key):
            pts = np.flatnonzero(key == value)
            per_joint: dict[int, pin.Inertia] = {}
            for i, ld in enumerate(loads):
                if value >> i & 1:
                    first = int(np.flatnonzero(masks[ld.root])[0])
                    jMh = self.model.frames[ld.frame].placement
                    inertia = self._hand_inertia(ld, result, first).se3Action(jMh)
                    per_joint[ld.joint] = per_joint.get(ld.joint, pin.Inertia.Zero()) + inertia
            out.append((pts, per_joint))
        return key, out

    def _apply(self, per_joint: dict[int, pin.Inertia]) -> None:
        for j in range(self.model.njoints):
            self.model.inertias[j] = self.base[j] + per_joint[j] if j in per_joint else self.base[j]

    # -- torques ----------------------------------------------------------------------
    def torques(self, result: SimulationResult, qdd: np.ndarray | None = None) -> np.ndarray:
        """τ at every point [N m or N], (N, nv): RNEA(q_n, q̇_n, q̈_n) with the loads.

        One compiled call per set of points with the same held objects
        (:func:`sotseq.robot.rnea.rnea_points`, held to ``pin.rnea``). The points before
        the first that differs from one of the last runs (in q, q̇, q̈, the objects' poses
        or the loads held) are that run's: the loads' inertias are taken at the first
        point of their hold, which is then among them.
        """
        qdd = accelerations(result) if qdd is None else qdd
        held, states = self._states(result)
        inputs = (result.q, result.qd, qdd, result.object_poses, held)
        kept, start = self._kept.best(inputs)
        tau = np.zeros_like(result.qd)
        if kept is not None:
            tau[:start] = kept[1][:start]
        gravity = np.asarray(self.model.gravity.linear, dtype=float)
        for pts, per_joint in states:
            pts = pts[pts >= start]
            if pts.size == 0:
                continue
            self._apply(per_joint)
            inertias = body_inertias(list(self.model.inertias))
            tau[pts] = rnea_points(
                self.tree, inertias, gravity, result.q[pts], result.qd[pts], qdd[pts]
            )
        self._apply({})
        copies = tuple(np.array(a, copy=True) for a in (*inputs, tau))
        self._kept.add(copies[:-1], copies[-1], sum(a.nbytes for a in copies))
        return tau

    def derivatives(
        self, result: SimulationResult, points: list[int], qdd: np.ndarray | None = None
    ) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, np.ndarray]]]:
        """Per point: ∂τ/∂q, ∂τ/∂q̇, ∂τ/∂q̈ (the mass matrix), and ∂τ/∂ζ per held root.

        ∂τ/∂ζ is nv × 6, ζ = (v, ω) the holding frame's body twist that perturbs the grasp
        offset, T_obj = T_hand exp(ζ) O.
        """
        qdd = accelerations(result) if qdd is None else qdd
        masks = held_masks(self.mission, result)
        wanted = set(points)
        out: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, dict[int, np.ndarray]]] = {}
        for pts, per_joint in self._states(result)[1]:
            self._apply(per_joint)
            for n in (int(p) for p in pts if int(p) in wanted):
                q, v, a = result.q[n], result.qd[n], qdd[n]
                dq, dv, da = pin.computeRNEADerivatives(self.model, self.data, q, v, a)
                M = np.triu(da) + np.triu(da, 1).T
                dz: dict[int, np.ndarray] = {}
                held = [ld for ld in self.loads if ld.root in masks and masks[ld.root][n]]
                if held:
                    Y = pin.computeJointTorqueRegressor(self.model, self.data, q, v, a)
                for ld in held:
                    dz[ld.root] = self._grasp_derivative(ld, result, n, Y)
                out[n] = (np.array(dq), np.array(dv), M, dz)
        self._apply({})
        return out

    def _grasp_derivative(
        self, load: _Load, result: SimulationResult, n: int, Y: np.ndarray
    ) -> np.ndarray:
        """∂τ/∂ζ of one held load at point n (Y: the joint-torque regressor there).

        τ is linear in the body's dynamic parameters (τ = Y π), and under ζ the load's
        inertia matrix in the hand frame moves by −(ad_ζᵀ M + M ad_ζ).
        """
        first = int(np.flatnonzero(held_masks(self.mission, result)[load.root])[0])
        Mh = self._hand_inertia(load, result, first).matrix()
        jMh = self.model.frames[load.frame].placement
        to_joint = (jMh.dualAction, jMh.inverse().action)
        block = Y[:, 10 * (load.joint - 1) : 10 * load.joint]
        out = np.zeros((Y.shape[0], 6))
        for k in range(6):
            ad = pin.Motion(np.eye(6)[k]).action
            dMh = -(ad.T @ Mh + Mh @ ad)
            out[:, k] = block @ _dynamic_parameters(to_joint[0] @ dMh @ to_joint[1])
        return out


def effort_limits(mission: Mission) -> np.ndarray:
    """The bound of each joint's torque [N m or N].

    The mission's ``torque_limits`` if set, else the URDF effort (inf where it has none).
    """
    if mission.constraints.torque_limits is not None:
        return np.asarray(mission.constraints.torque_limits, dtype=float)
    return mission.robot.effort_limits


def dynamics_record(
    mission: Mission, result: SimulationResult, qdd: np.ndarray, tau: np.ndarray
) -> dict[str, object]:
    """The largest acceleration and torque ratio of a run (report.json's ``dynamics``).

    ``torque_ratio`` is max |τ_j| / (URDF effort of j); ``torque_limit_ratio`` the same
    against the mission's ``torque_limits`` (None when off); the acceleration likewise.
    """
    names = mission.robot.joint_names
    acc = np.abs(qdd)
    n_a, j_a = np.unravel_index(int(np.argmax(acc)), acc.shape)
    ratio = np.abs(tau) / mission.robot.effort_limits
    n_t, j_t = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    cons = mission.constraints

    def limit_ratio(values: np.ndarray, bound: tuple[float, ...] | None) -> float | None:
        return None if bound is None else float(np.max(values / np.asarray(bound)))

    return {
        "max_acceleration": float(acc[n_a, j_a]),
        "max_acceleration_joint": names[j_a],
        "max_acceleration_time": float(result.t[n_a]),
        "acceleration_p99": float(np.percentile(np.max(acc, axis=1), 99)),
        "acceleration_limit_ratio": limit_ratio(acc, cons.acceleration_limits),
        "torque_ratio": float(ratio[n_t, j_t]),
        "torque_ratio_joint": names[j_t],
        "torque_ratio_time": float(result.t[n_t]),
        "torque_limit_ratio": limit_ratio(np.abs(tau), cons.torque_limits),
        "payload": {o.name: o.mass for o in mission.objects if o.mass > 0},
    }


#: The :class:`RobotDynamics` of a mission, built on first use and kept (its kept runs
#: with it: the optimizer's trials resume from them).
robot_dynamics: PerMission[Mission, RobotDynamics] = PerMission(RobotDynamics)
