"""The reference simulator, Algorithm 1 of the paper: plain NumPy + Pinocchio.

Explicit Euler at fixed dt. Each entry and removal instant is added as an integration
point inside the step that contains it (the paper's "Simulation" section), so the
trajectory is a continuous function of tI and tF. The run lasts max(tEnd, max tF).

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

import numpy as np
from scipy.optimize import brentq

from sotseq.control.gain import gain_value
from sotseq.control.stack import continuous_solve
from sotseq.control.transition import activation
from sotseq.errors import RegulationError, SotseqError
from sotseq.mission.model import Mission
from sotseq.robot.configuration import Configuration
from sotseq.scene.model import Scene, SceneState
from sotseq.schedule.model import Schedule
from sotseq.simulation.result import (
    REGULATION_SLACK,
    SimulationResult,
    integration_points,
    transitions,
)
from sotseq.tasks.base import Task


class Run:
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
        angles, gaps = [], []
        for name in self.scene.hinged:
            theta, _, rho, z = self.state.hinge_geometry(name, self.conf)
            angles.append(theta)
            g = self.state.grasp.get(name)
            gaps.append(0.0 if g is None else float(np.hypot(rho - g.rho0, z - g.z0)))
        return poses, np.array(angles), np.array(gaps)


def simulate(
    mission: Mission,
    schedule: Schedule,
    dt: float | None = None,
    stop: Callable[[int, np.ndarray], bool] | None = None,
    progress: Callable[[float], None] | None = None,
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
    """
    dt = float(dt if dt is not None else mission.dt)
    if dt <= 0:
        raise SotseqError(f"dt must be > 0, got {dt}")
    n_tasks = len(mission.tasks)
    sched_li, sched_lf, sched_beta = schedule.lambda_i, schedule.lambda_f, schedule.beta
    if (
        np.any(schedule.lambda_i <= 0)
        or np.any(schedule.lambda_f <= 0)
        or np.any(schedule.beta <= 0)
    ):
        raise SotseqError("gains must be > 0 (eq. 5)")
    t, entry_idx, removal_idx = integration_points(schedule, dt)
    N = t.size
    h_log, _, _ = activation(
        t, entry_idx, removal_idx, schedule.entry, schedule.removal, transitions(mission)
    )
    run = Run(mission)
    robot = mission.robot
    q_log = np.zeros((N, robot.nq))
    qd_log = np.zeros((N, robot.nv))
    err_log = np.zeros((N, n_tasks))
    act_log = np.zeros((N, n_tasks), dtype=bool)
    pose_log = np.zeros((N, len(run.scene.names), 4, 4))
    hinge_log = np.zeros((N, len(run.scene.hinged)))
    gap_log = np.zeros((N, len(run.scene.hinged)))
    regulation = np.full(n_tasks, np.nan)
    q = mission.q0.copy()
    last = N

    for n in range(N):
        run.conf.update(q)
        results = [task.compute(run.conf) for task in run.tasks]
        norms = np.array([np.linalg.norm(e) for e, _ in results])
        changed = False
        # regulation inside the previous step, found on its line; the grasps it triggers
        # fire once every instant is found, so that each root is of the step's own errors
        if n > 0:
            regulated = []
            for k in range(n_tasks):
                tol, slack = mission.tasks[k].tolerance, REGULATION_SLACK
                if act_log[n - 1, k] and np.isnan(regulation[k]) and norms[k] <= tol + slack:
                    regulation[k] = run.regulation_instant(
                        k,
                        t[n - 1],
                        q_log[n - 1],
                        qd_log[n - 1],
                        t[n] - t[n - 1],
                        err_log[n - 1, k],
                        norms[k],
                    )
                    regulated.append(k)
            for k in regulated:
                changed |= run.fire_regulated(
                    k, float(regulation[k]), t[n - 1], q_log[n - 1], qd_log[n - 1]
                )
        active = (entry_idx <= n) & (n < removal_idx)
        for k in map(int, np.flatnonzero(entry_idx == n)):
            changed |= run.fire(k, "entry")
            if norms[k] <= mission.tasks[k].tolerance + REGULATION_SLACK and np.isnan(
                regulation[k]
            ):
                regulation[k] = t[n]
                changed |= run.fire(k, "regulated")
        for k in map(int, np.flatnonzero(removal_idx == n)):
            changed |= run.fire(k, "removal")
        if changed:  # a grasp changes what the tasks see
            results = [task.compute(run.conf) for task in run.tasks]
            norms = np.array([np.linalg.norm(e) for e, _ in results])
        # the tasks in the stack: active, or still ramping out (activation h > 0)
        ids = np.flatnonzero(h_log[n] > 0.0)
        qd = np.zeros(robot.nv)
        if ids.size:
            jac = [results[k][1] for k in ids]
            refs = [
                -gain_value(sched_li[k], sched_lf[k], sched_beta[k], norms[k]) * results[k][0]
                for k in ids
            ]
            qd = continuous_solve(jac, refs, h_log[n, ids])
        q_log[n], qd_log[n], err_log[n], act_log[n] = q, qd, norms, active
        pose_log[n], hinge_log[n], gap_log[n] = run.snapshot()
        if progress is not None:
            progress(float(t[n]))
        if stop is not None and stop(n, regulation):
            last = n + 1
            break
        if n < N - 1:
            q = q + (t[n + 1] - t[n]) * qd

    act_log[last - 1] = False
    qd_log[last - 1] = 0.0  # nothing is applied after the last point
    return SimulationResult(
        t=t,
        q=q_log,
        qd=qd_log,
        errors=err_log,
        active=act_log,
        regulation=regulation,
        entry_index=entry_idx,
        removal_index=removal_idx,
        object_poses=pose_log,
        hinge_angles=hinge_log,
        grasp_gap=gap_log,
        schedule=schedule,
        dt=dt,
    ).select(slice(0, last))
