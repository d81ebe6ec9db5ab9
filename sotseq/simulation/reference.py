"""The reference simulator, Algorithm 1 of the paper: plain NumPy + Pinocchio.

Explicit Euler at fixed dt. Each entry and removal instant is added as an integration
point inside the step that contains it (the paper's "Simulation" section), so the
trajectory is a continuous function of tI and tF. The run lasts max(tEnd, max tF).

With a controller latency T, the joints receive the controller's command of T earlier
(zero before it arrives): on each step, the mean of that delayed signal
(:func:`_delayed_velocity`; the loop's delay lumped at the actuators,
``docs/architecture.md``, "Controller latency").

A task with a transition duration τ > 0 (``TaskSpec.transition``) enters and leaves the
stack by activation ramps (:mod:`sotseq.control.transition`), and the stack is solved by the
continuous inverse (:func:`sotseq.control.stack.continuous_solve`); τ = 0 is the paper's hard
switch.

Within a step q moves on a line (q̇ is constant), so the regulation time tR, the first
instant with ‖e‖ = ε, is found on that line by root finding: interpolated within the
step, never snapped to the grid.

This simulator is the reference that the fast one is tested against: keep it clear.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from sotseq.control.gain import gain_value
from sotseq.control.stack import continuous_solve
from sotseq.control.transition import activations
from sotseq.errors import RegulationError, SotseqError
from sotseq.mission.model import Mission
from sotseq.robot.configuration import Configuration
from sotseq.scene.model import Scene, SceneState
from sotseq.schedule.model import Schedule
from sotseq.simulation.result import (
    MERGE_TOLERANCE,
    REGULATION_SLACK,
    SimulationResult,
    check_latency,
    integration_points,
    transitions,
)
from sotseq.tasks.base import Task


class SimulationWorkspace:
    """The workspace of one simulation: configuration, scene state and task functions.

    Shared by the reference simulator and the baseline builder; the mission and schedule
    are never modified.
    """

    def __init__(self, mission: Mission) -> None:
        from sotseq.simulation.instantiate import build_tasks  # local: instantiate imports scene

        self.mission = mission
        self.scene = Scene(mission)
        self.state: SceneState = self.scene.new_state()
        self.tasks: list[Task] = build_tasks(mission, self.state)
        self.conf = Configuration(mission.robot, mission.q0)
        self.probe = Configuration(mission.robot, mission.q0)
        # attach events: (task index, event) -> [(object, "attach" | "release")]
        self.object_events: dict[tuple[int, str], list[tuple[str, str]]] = {}
        for obj in mission.objects:
            if obj.attach is None:
                continue
            k = mission.task_index(obj.attach.start[0])
            self.object_events.setdefault((k, obj.attach.start[1]), []).append((obj.name, "attach"))
            if obj.attach.end is not None:
                k = mission.task_index(obj.attach.end[0])
                self.object_events.setdefault((k, obj.attach.end[1]), []).append(
                    (obj.name, "release")
                )

    def fire(self, task: int, event: str, conf: Configuration | None = None) -> bool:
        """Apply the object events of ``task``'s ``event`` at ``conf`` (default: current).

        Returns:
            Whether any object was grasped or released.
        """
        todo = self.object_events.get((task, event), [])
        at = conf if conf is not None else self.conf
        for name, what in todo:
            if what == "attach":
                self.state.attach(name, at)
            else:
                self.state.release(name, at)
        return bool(todo)

    def fire_regulated(
        self, task: int, t_reg: float, t0: float, q0: np.ndarray, qd: np.ndarray
    ) -> bool:
        """Fire ``task``'s ``regulated`` events at q(tR) = q0 + (tR − t0) q̇.

        On the line of the step that starts at (t0, q0): a grasp holds the object where
        the hand was at tR, not at the end of the step.
        """
        if not self.object_events.get((task, "regulated")):
            return False
        self.probe.update(q0 + (t_reg - t0) * qd)
        return self.fire(task, "regulated", self.probe)

    def error_norm_on_line(self, k: int, q0: np.ndarray, qd: np.ndarray, h: float) -> float:
        """‖e_k‖ at q0 + h q̇ (a point inside the current step)."""
        self.probe.update(q0 + h * qd)
        return float(np.linalg.norm(self.tasks[k].error(self.probe)))

    def regulation_instant(
        self, k: int, t0: float, q0: np.ndarray, qd: np.ndarray, h: float, n0: float, n1: float
    ) -> float:
        """The instant in [t0, t0 + h] where ‖e_k‖ = ε (norms n0 > ε ≥ n1 at both ends)."""
        eps = self.mission.tasks[k].tolerance
        if n1 >= eps:  # within REGULATION_SLACK of ε at the end of the step
            return t0 + h

        def f(s: float) -> float:
            return self.error_norm_on_line(k, q0, qd, s) - eps

        try:
            return t0 + float(brentq(f, 0.0, h, xtol=1e-14, rtol=1e-12))
        except (ValueError, RuntimeError) as exc:  # SciPy: no sign change, no convergence
            name = self.mission.tasks[k].name
            raise RegulationError(
                f"task '{name}': {exc} (regulation root finding in the step ending at t = {t0 + h})"
            ) from exc

    def snapshot(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Object poses (n_obj, 4, 4), hinge angles and grasp gaps at the current q."""
        poses = (
            np.stack([self.state.object_pose(n, self.conf).homogeneous for n in self.scene.names])
            if self.scene.names
            else np.zeros((0, 4, 4))
        )
        angles = [self.state.hinge_angle(name, self.conf) for name in self.scene.hinged]
        gaps = [self.state.grasp_gap(name, self.conf) for name in self.scene.hinged]
        return poses, np.array(angles), np.array(gaps)


@dataclass(frozen=True)
class _Records:
    """What a run records at each point (the arrays of :class:`SimulationResult`)."""

    q: np.ndarray
    qd: np.ndarray
    errors: np.ndarray
    active: np.ndarray
    object_poses: np.ndarray
    hinge_angles: np.ndarray
    grasp_gap: np.ndarray

    @classmethod
    def zeros(cls, n_points: int, mission: Mission, scene: Scene) -> _Records:
        """Zeroed records of ``n_points`` points."""
        robot, n_tasks, n_hinged = mission.robot, len(mission.tasks), len(scene.hinged)
        return cls(
            q=np.zeros((n_points, robot.nq)),
            qd=np.zeros((n_points, robot.nv)),
            errors=np.zeros((n_points, n_tasks)),
            active=np.zeros((n_points, n_tasks), dtype=bool),
            object_poses=np.zeros((n_points, len(scene.names), 4, 4)),
            hinge_angles=np.zeros((n_points, n_hinged)),
            grasp_gap=np.zeros((n_points, n_hinged)),
        )


def _regulations_in_step(
    sim: SimulationWorkspace,
    n: int,
    t: np.ndarray,
    records: _Records,
    norms: np.ndarray,
    regulation: np.ndarray,
) -> bool:
    """Regulation inside the step before point n, found on its line (into ``regulation``).

    The grasps it triggers fire once every instant is found, so that each root is of the
    step's own errors.

    Returns:
        Whether any object was grasped or released.
    """
    tasks = sim.mission.tasks
    regulated = []
    for k in range(len(tasks)):
        tol, slack = tasks[k].tolerance, REGULATION_SLACK
        if records.active[n - 1, k] and np.isnan(regulation[k]) and norms[k] <= tol + slack:
            regulation[k] = sim.regulation_instant(
                k,
                t[n - 1],
                records.q[n - 1],
                records.qd[n - 1],
                t[n] - t[n - 1],
                records.errors[n - 1, k],
                norms[k],
            )
            regulated.append(k)
    changed = False
    for k in regulated:
        changed |= sim.fire_regulated(
            k, float(regulation[k]), t[n - 1], records.q[n - 1], records.qd[n - 1]
        )
    return changed


def _fire_point_events(
    sim: SimulationWorkspace,
    n: int,
    t: np.ndarray,
    schedule_index: tuple[np.ndarray, np.ndarray],
    norms: np.ndarray,
    regulation: np.ndarray,
) -> bool:
    """The entries (with a regulation at entry) and removals at point n, in that order.

    Returns:
        Whether any object was grasped or released.
    """
    entry_idx, removal_idx = schedule_index
    changed = False
    for k in map(int, np.flatnonzero(entry_idx == n)):
        changed |= sim.fire(k, "entry")
        if norms[k] <= sim.mission.tasks[k].tolerance + REGULATION_SLACK and np.isnan(
            regulation[k]
        ):
            regulation[k] = t[n]
            changed |= sim.fire(k, "regulated")
    for k in map(int, np.flatnonzero(removal_idx == n)):
        changed |= sim.fire(k, "removal")
    return changed


def _stack_velocity(
    results: list[tuple[np.ndarray, np.ndarray]],
    norms: np.ndarray,
    h: np.ndarray,
    schedule: Schedule,
    nv: int,
) -> np.ndarray:
    """q̇ of eq. (4) by the continuous inverse of the tasks of activation ``h`` > 0.

    The tasks in the stack are the active ones and those still ramping out; ``results``
    holds each task's (e, J), ``norms`` its ‖e‖.
    """
    ids = np.flatnonzero(h > 0.0)
    if not ids.size:
        return np.zeros(nv)
    jac = [results[k][1] for k in ids]
    li, lf, beta = schedule.lambda_i, schedule.lambda_f, schedule.beta
    refs = [-gain_value(li[k], lf[k], beta[k], norms[k]) * results[k][0] for k in ids]
    return continuous_solve(jac, refs, h[ids].tolist())


def _delayed_velocity(
    t: np.ndarray, n: int, delay: float, commanded: list[np.ndarray]
) -> np.ndarray:
    """The q̇ applied on [t_n, t_{n+1}] with a latency T: the delayed command's mean.

    The mean over [t_n − T, t_{n+1} − T] of the command signal (``commanded[k]`` on
    [t_k, t_{k+1}], zero before t = 0), overlaps under ``MERGE_TOLERANCE`` ignored.
    """
    a, b = t[n] - delay, t[n + 1] - delay
    weights = np.minimum(b, t[1 : n + 2]) - np.maximum(a, t[: n + 1])
    before = min(b, t[0]) - a
    keep = np.flatnonzero(weights > MERGE_TOLERANCE)
    if keep.size == 1 and before <= MERGE_TOLERANCE:
        return commanded[int(keep[0])].copy()
    if keep.size == 0:
        return np.zeros_like(commanded[0])
    u = np.array(commanded)[keep]
    total = weights[keep].sum() + (before if before > MERGE_TOLERANCE else 0.0)
    return (weights[keep] @ u) / total


def simulate(
    mission: Mission,
    schedule: Schedule,
    dt: float | None = None,
    stop: Callable[[int, np.ndarray], bool] | None = None,
    progress: Callable[[float], None] | None = None,
    *,
    velocity_limits: np.ndarray | None = None,
    latency: float = 0.0,
) -> SimulationResult:
    """Run a schedule with the Stack of Tasks and explicit Euler, Algorithm 1.

    Args:
        mission: The mission.
        schedule: Entry/removal times and gains of every task.
        dt: Euler step [s] (default: the mission's).
        stop: Optional early stop, called after each point n with the regulation times
            so far; used by the sequential baseline.
        progress: Optional callback, called after each point with its time t_n [s] (the
            command line's progress bar; the run does not depend on it).
        velocity_limits: Joint velocity bounds v (one per joint, > 0) that the controller
            keeps: q̇ ← q̇ / max(1, max_i |q̇_i| / v_i) after each solve. Default: none.
        latency: Controller latency T [s]: the q̇ applied on [t_n, t_{n+1}] is the mean of
            the commands, held between points and zero before t = 0, over
            [t_n − T, t_{n+1} − T] (:func:`~sotseq.simulation.result.check_latency`).
            Default: none.
    """
    dt = float(dt if dt is not None else mission.dt)
    if dt <= 0:
        raise SotseqError(f"dt must be > 0, got {dt}")
    if (
        np.any(schedule.lambda_i <= 0)
        or np.any(schedule.lambda_f <= 0)
        or np.any(schedule.beta <= 0)
    ):
        raise SotseqError("gains must be > 0 (eq. 5)")
    t, entry_idx, removal_idx = integration_points(schedule, dt)
    N = t.size
    h_log = activations(
        t, entry_idx, removal_idx, schedule.entry, schedule.removal, transitions(mission)
    )
    sim = SimulationWorkspace(mission)
    records = _Records.zeros(N, mission, sim.scene)
    regulation = np.full(len(mission.tasks), np.nan)
    q = mission.q0.copy()
    last = N
    delay = check_latency(latency)
    commanded: list[np.ndarray] = []  # every command, applied T later

    for n in range(N):
        sim.conf.update(q)
        results = [task.compute(sim.conf) for task in sim.tasks]
        norms = np.array([np.linalg.norm(e) for e, _ in results])
        changed = False
        if n > 0:  # regulation inside the previous step, found on its line
            changed |= _regulations_in_step(sim, n, t, records, norms, regulation)
        active = (entry_idx <= n) & (n < removal_idx)
        changed |= _fire_point_events(sim, n, t, (entry_idx, removal_idx), norms, regulation)
        if changed:  # a grasp changes what the tasks see
            results = [task.compute(sim.conf) for task in sim.tasks]
            norms = np.array([np.linalg.norm(e) for e, _ in results])
        qd = _stack_velocity(results, norms, h_log[n], schedule, mission.robot.nv)
        if velocity_limits is not None:  # uniform scaling: the direction is kept
            qd = qd / max(1.0, float(np.max(np.abs(qd) / velocity_limits)))
        if delay > 0:  # what reaches the joints now was commanded T ago
            commanded.append(qd)
            qd = _delayed_velocity(t, n, delay, commanded) if n < N - 1 else qd
        records.q[n], records.qd[n], records.errors[n], records.active[n] = q, qd, norms, active
        records.object_poses[n], records.hinge_angles[n], records.grasp_gap[n] = sim.snapshot()
        if progress is not None:
            progress(float(t[n]))
        if stop is not None and stop(n, regulation):
            last = n + 1
            break
        if n < N - 1:
            q = q + (t[n + 1] - t[n]) * qd

    records.active[last - 1] = False
    records.qd[last - 1] = 0.0  # nothing is applied after the last point
    return SimulationResult(
        t=t,
        q=records.q,
        qd=records.qd,
        errors=records.errors,
        active=records.active,
        regulation=regulation,
        entry_index=entry_idx,
        removal_index=removal_idx,
        object_poses=records.object_poses,
        hinge_angles=records.hinge_angles,
        grasp_gap=records.grasp_gap,
        schedule=schedule,
        dt=dt,
    ).select(slice(0, last))
