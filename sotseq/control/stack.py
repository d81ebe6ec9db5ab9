"""The Stack of Tasks: hierarchical task-priority inverse kinematics, eq. (4).

The maths lives in :func:`hierarchical_solve`, a pure function of the task Jacobians
and references, so that a compiled implementation can be checked against it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sotseq.control.gain import AdaptiveGain
from sotseq.errors import SotseqError, StackError
from sotseq.robot.configuration import Configuration
from sotseq.tasks.base import Task

#: Singular values below this are treated as zero by the exact least-squares inverse.
RANK_THRESHOLD = 1e-6


def pinv(J: np.ndarray, threshold: float = RANK_THRESHOLD) -> np.ndarray:
    """Least-squares (Moore–Penrose) inverse with an absolute rank threshold."""
    if J.size == 0:
        return J.T.copy()
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    inv = np.where(s > threshold, 1.0 / np.where(s > threshold, s, 1.0), 0.0)
    return (Vt.T * inv) @ U.T


def damped_pinv(J: np.ndarray, damping: float) -> np.ndarray:
    """Damped least-squares inverse Jᵀ (J Jᵀ + μ² I)⁻¹."""
    m = J.shape[0]
    return J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(m), np.eye(m))


def hierarchical_solve(
    jacobians: Sequence[np.ndarray],
    references: Sequence[np.ndarray],
    *,
    damping: float = 0.0,
    threshold: float = RANK_THRESHOLD,
) -> np.ndarray:
    """Joint velocity realizing the tasks in priority order, eq. (4).

    q̇_i = q̇_{i−1} + (J_i P_{i−1})⁺ (ė*_i − J_i q̇_{i−1}), q̇_0 = 0, with the projector onto
    the null space of the augmented Jacobian updated recursively,
    P_i = P_{i−1} − (J_i P_{i−1})⁺ (J_i P_{i−1}) (Baerlocher and Boulic).

    Args:
        jacobians: J_i, highest priority first, each (m_i × nv).
        references: ė*_i, each (m_i,).
        damping: μ > 0 uses the damped inverse for the velocity term only. The projector
            always uses the exact inverse: a damped projector lets lower-priority tasks
            leak into higher ones.
        threshold: Rank threshold of the exact inverse.

    Returns:
        q̇ (nv,).
    """
    if len(jacobians) != len(references):
        raise SotseqError("one reference per Jacobian is needed")
    if not jacobians:
        raise SotseqError("at least one task is needed")
    nv = jacobians[0].shape[1]
    qd = np.zeros(nv)
    P = np.eye(nv)
    last = len(jacobians) - 1
    for i, (J, ref) in enumerate(zip(jacobians, references, strict=True)):
        Jt = J @ P
        Jt_pinv = pinv(Jt, threshold)
        inv = damped_pinv(Jt, damping) if damping > 0.0 else Jt_pinv
        qd = qd + inv @ (ref - J @ qd)
        if i < last:
            P = P - Jt_pinv @ Jt
    return qd


def continuous_solve(
    jacobians: Sequence[np.ndarray],
    references: Sequence[np.ndarray],
    activations: Sequence[float],
    *,
    threshold: float = RANK_THRESHOLD,
) -> np.ndarray:
    """Eq. (4) with tasks partly in the stack: the continuous inverse, at task level.

    Mansard, Remazeilles and Chaumette ("Continuity of varying-feature-set control laws",
    IEEE TAC 2009) make the inverse continuous in the activations h ∈ [0, 1] of the
    features by summing the inverses of every subset P of them, weighted by
    Π_{i∈P} h_i Π_{i∉P} (1 − h_i). With whole tasks as the features:

        q̇ = Σ_P Π_{i∈P} h_i Π_{i∉P} (1 − h_i) q̇_P,

    q̇_P eq. (4) with the tasks of P, in their priority order. Only tasks in transition
    (0 < h < 1) span subsets; with every h in {0, 1} this is eq. (4) on the tasks with
    h = 1, and q̇ is continuous in each h. A task of higher priority than every task in
    transition is realized exactly by each q̇_P, hence by q̇.

    Args:
        jacobians: J_i, highest priority first, each (m_i × nv).
        references: ė*_i, each (m_i,).
        activations: h_i ∈ [0, 1] of each task.
        threshold: Rank threshold of the exact inverse.
    """
    if not jacobians:
        raise SotseqError("at least one task is needed")
    h = [float(a) for a in activations]
    if len(h) != len(jacobians):
        raise SotseqError("one activation per Jacobian is needed")
    on = [i for i, a in enumerate(h) if a > 0.0]
    moving = [i for i in on if h[i] < 1.0]
    nv = jacobians[0].shape[1]
    qd = np.zeros(nv)
    for sub in range(1 << len(moving)):
        weight = 1.0
        keep = set(on)
        for b, i in enumerate(moving):
            if (sub >> b) & 1:
                weight *= h[i]
            else:
                weight *= 1.0 - h[i]
                keep.discard(i)
        ids = sorted(keep)
        if weight == 0.0 or not ids:
            continue
        v = hierarchical_solve(
            [jacobians[i] for i in ids], [references[i] for i in ids], threshold=threshold
        )
        qd = v if not moving else qd + weight * v
    return qd


@dataclass
class StackEntry:
    """A task in the stack with its gain."""

    task: Task
    gain: AdaptiveGain


class Stack:
    """An ordered stack of tasks, highest priority first, with adaptive gains.

    Each task's reference is ė* = −λ(‖e‖) e (eqs. 3 and 5); :meth:`solve` realizes them
    hierarchically (eq. 4). Tasks can be added at a priority, removed and swapped.

    Args:
        damping: Damping of the velocity term (0: exact least-squares inverse).
        threshold: Rank threshold of the exact inverse.
    """

    def __init__(self, damping: float = 0.0, threshold: float = RANK_THRESHOLD) -> None:
        if damping < 0.0 or threshold <= 0.0:
            raise SotseqError("damping must be >= 0 and threshold > 0")
        self.damping = damping
        self.threshold = threshold
        self.entries: list[StackEntry] = []

    # -- edition -----------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        """Task names, highest priority first."""
        return [e.task.name for e in self.entries]

    def __len__(self) -> int:
        return len(self.entries)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def _index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise StackError(
                f"task '{name}' is not in the stack; in the stack: {', '.join(self.names)}"
            ) from None

    def add(self, task: Task, gain: AdaptiveGain, priority: int | None = None) -> None:
        """Insert ``task`` at ``priority`` (0 = highest; default: lowest)."""
        if task.name in self.names:
            raise StackError(f"task '{task.name}' is already in the stack")
        n = len(self.entries)
        pos = n if priority is None else priority
        if not 0 <= pos <= n:
            raise StackError(f"priority {priority} out of range 0..{n}")
        self.entries.insert(pos, StackEntry(task, gain))

    def remove(self, name: str) -> Task:
        """Remove the task ``name`` and return it."""
        return self.entries.pop(self._index(name)).task

    def swap(self, first: str, second: str) -> None:
        """Swap the priorities of two tasks."""
        i, j = self._index(first), self._index(second)
        self.entries[i], self.entries[j] = self.entries[j], self.entries[i]

    # -- control -----------------------------------------------------------------------
    def references(
        self, conf: Configuration
    ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """Errors, Jacobians and references ė* = −λ(‖e‖) e of every task (eq. 3, 5)."""
        errors, jacobians, refs = [], [], []
        for entry in self.entries:
            e, J = entry.task.compute(conf)
            errors.append(e)
            jacobians.append(J)
            refs.append(-entry.gain(float(np.linalg.norm(e))) * e)
        return errors, jacobians, refs

    def solve(self, conf: Configuration) -> np.ndarray:
        """Joint velocity q̇ realizing the stack at ``conf`` (zero if the stack is empty)."""
        if not self.entries:
            return np.zeros(conf.robot.nv)
        _, jacobians, refs = self.references(conf)
        return hierarchical_solve(jacobians, refs, damping=self.damping, threshold=self.threshold)
