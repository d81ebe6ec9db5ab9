"""A simulated run, and the integration points both simulators share (Algorithm 1).

:class:`SimulationResult` is what :mod:`sotseq.simulation.reference` and
:mod:`sotseq.simulation.compiled` return; the grid of :func:`integration_points` is theirs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sotseq.errors import SotseqError
from sotseq.limits import check_points
from sotseq.mission.model import Mission
from sotseq.schedule.model import Schedule

#: Event times closer than this to a grid point [s] are merged with it.
MERGE_TOLERANCE = 1e-10
#: A task is regulated when ‖e‖ ≤ ε + this (root finding and round-off slack).
REGULATION_SLACK = 1e-9


@dataclass(frozen=True)
class SimulationResult:
    """A simulated run.

    Attributes:
        t: Integration points (the grid plus entry/removal instants) [s], (N,).
        q: Configuration at each point, (N, nq).
        qd: Joint velocity applied on [t_n, t_{n+1}] (last row zero), (N, nv). With a
            controller latency T, the mean of the delayed command over the step
            (:func:`check_latency`).
        errors: Error norm ‖e_i‖ of every task at every point, (N, n_tasks).
        active: Whether task i is active (entered, not removed) on [t_n, t_{n+1}],
            (N, n_tasks). A task ramping out after its removal is no longer active,
            though it still contributes to q̇ (``sotseq.control.transition``).
        regulation: tR per task [s], NaN if never regulated while in the stack.
        entry_index: Index in ``t`` of each task's entry instant.
        removal_index: Index in ``t`` of each task's removal instant.
        object_poses: World pose of every object at every point, (N, n_objects, 4, 4).
        hinge_angles: Angle of every hinged object, (N, n_hinged) [rad].
        grasp_gap: Distance of each hinged object's grasp point from its hand while held,
            else 0, (N, n_hinged) [m].
        schedule: The schedule that was run.
        dt: Euler step [s].
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    errors: np.ndarray
    active: np.ndarray
    regulation: np.ndarray
    entry_index: np.ndarray
    removal_index: np.ndarray
    object_poses: np.ndarray
    hinge_angles: np.ndarray
    grasp_gap: np.ndarray
    schedule: Schedule
    dt: float

    @property
    def duration(self) -> float:
        """Length of the run [s]."""
        return float(self.t[-1])

    def event_time(self, task: int, event: str) -> float:
        """The instant of task ``task``'s ``event`` (entry, regulated, removal) in this run [s].

        NaN for a regulation that never came.
        """
        sched = self.schedule
        times = {"entry": sched.entry, "regulated": self.regulation, "removal": sched.removal}
        return float(times[event][task])

    def q_at(self, instant: float) -> np.ndarray:
        """The configuration at ``instant``, on the Euler step that holds it.

        q_n + (instant − t_n) q̇_n, as the simulators fire an event inside a step.
        """
        n = int(np.clip(np.searchsorted(self.t, instant, side="right") - 1, 0, self.t.size - 1))
        return self.q[n] + (instant - self.t[n]) * self.qd[n]

    def select(self, points: slice | np.ndarray) -> SimulationResult:
        """The same run restricted to some integration points (a prefix, a sample)."""
        return replace(
            self,
            t=self.t[points],
            q=self.q[points],
            qd=self.qd[points],
            errors=self.errors[points],
            active=self.active[points],
            object_poses=self.object_poses[points],
            hinge_angles=self.hinge_angles[points],
            grasp_gap=self.grasp_gap[points],
        )


def check_latency(latency: float) -> float:
    """A controller latency T [s], checked: finite and ≥ 0.

    The rule both simulators apply (``docs/architecture.md``, "Controller latency"): the
    controller's command u is held between its integration points (Euler's zero-order
    hold) and zero before t = 0, and the joints receive u(t − T). On the step [t_n,
    t_{n+1}] the applied q̇ is its mean over [t_n − T, t_{n+1} − T], the weighted mean
    of the commands whose hold intervals overlap that window (overlaps shorter than
    :data:`MERGE_TOLERANCE` ignored), so that q at every point is the exact integral of
    the delayed command. Nothing is rounded: with T = d·dt on the plain grid it is the
    command of point n − d itself.

    Raises:
        SotseqError: T negative or not finite.
    """
    value = float(latency)
    if not math.isfinite(value) or value < 0:
        raise SotseqError(f"latency must be a finite number of seconds >= 0, got {latency}")
    return value


def transitions(mission: Mission) -> np.ndarray:
    """Transition duration τ of every task [s] (0: the paper's hard switch)."""
    return np.array([task.transition for task in mission.tasks], dtype=float)


def integration_points(schedule: Schedule, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid k·dt up to the end, with every entry and removal instant inserted.

    Returns:
        Points t (N,), and the index in t of each task's entry and removal.

    Raises:
        SotseqError: More than :data:`sotseq.limits.MAX_POINTS` points.
    """
    end = schedule.duration
    check_points(end, dt, "simulation")  # before allocating the grid
    k_max = int(np.floor(end / dt + 1e-9))
    grid = dt * np.arange(k_max + 1)
    events = np.concatenate([schedule.entry, schedule.removal, [end]])
    pts = np.concatenate([grid, events])
    pts = np.sort(pts[pts <= end + MERGE_TOLERANCE])
    keep = np.concatenate([[True], np.diff(pts) > MERGE_TOLERANCE])
    t = pts[keep]
    t[-1] = end

    def where(x: np.ndarray) -> np.ndarray:
        return np.clip(np.searchsorted(t, x - MERGE_TOLERANCE), 0, t.size - 1)

    return t, where(schedule.entry), where(schedule.removal)
