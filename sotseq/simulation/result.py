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
            controller latency of d steps (:func:`latency_steps`), the one commanded at
            point n − d (zero for n < d).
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


def latency_steps(latency: float, dt: float) -> int:
    """Controller latency T [s] as a whole number of integration steps: d = round(T/dt).

    Rounded to the nearest step, halves up (T = 0.0125 s at dt = 5 ms is d = 3). The
    joint velocity applied on the step that starts at point n is the one the controller
    commanded at point n − d (see ``docs/architecture.md``, "Controller latency").

    Raises:
        SotseqError: T negative or not finite.
    """
    value = float(latency)
    if not math.isfinite(value) or value < 0:
        raise SotseqError(f"latency must be a finite number of seconds >= 0, got {latency}")
    return int(math.floor(value / float(dt) + 0.5 + 1e-9))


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
