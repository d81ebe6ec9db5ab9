"""Runs resumed from an earlier run: the points before a schedule's first change are kept.

Most of the optimizer's trials change one variable of the iterate: a time, or one task's
gains. Algorithm 1 is causal, so the trial's run is the iterate's, point for point and
to the bit, up to the first point whose inputs differ. What a point n computes depends
on the integration points t[0..n], the activations h(t_0..t_n), which entries and
removals have fired at or before n, the gains of the tasks in the stack at or before n
(eq. (5) is evaluated for the active tasks only), and the state carried from the
points before it: q and q̇ at n − 1 (the Euler step, and the step's line on which a
regulation instant is found), the regulation instants found so far, and the objects'
grasp state. The compiled kernel logs all of these (its ``found`` and ``history``
fields); a run that starts at the first differing point from that state is the whole
run, and the checks of :class:`~sotseq.simulation.compiled.RunChecks` are run on the
points it keeps as on those it simulates.

:class:`Kept` keeps the last few whole runs of a
:class:`~sotseq.simulation.compiled.FastModel` (keyed by their :class:`RunInputs`, compared
by :func:`first_difference`) and gives, for a new schedule, the one that it shares the
longest prefix with. What is computed point by point from a run can be resumed the same
way: the collision bounds (:mod:`sotseq.constraints.collisions`) keep the last runs'
bounds, keyed by their configurations and bodies' poses (:func:`shared_rows`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

#: Whole runs kept per compiled model to resume from (0: every run from the start).
RESUME_BASES = 4
#: At most this many bytes kept per model (the oldest runs go first; a fridge run at its
#: step is 17 MB, at a fifth of it 83 MB).
RESUME_BYTES = 192 * 2**20


@dataclass(frozen=True, eq=False)
class RunInputs:
    """What a run's points depend on besides the mission: its schedule, as arrays.

    Attributes:
        t: Integration points, (N,).
        entry_index: Index in ``t`` of each task's entry, (nt,).
        removal_index: Index in ``t`` of each task's removal, (nt,).
        activation: Activation h of every task at every point, (N, nt).
        gains: λI, λF and β of every task (eq. 5), (3, nt).
    """

    t: np.ndarray
    entry_index: np.ndarray
    removal_index: np.ndarray
    activation: np.ndarray
    gains: np.ndarray


def first_difference(base: RunInputs, run: RunInputs) -> int:
    """The first point whose computation differs between two runs of one mission.

    At most the last point of either run minus one: the base's last point has its q̇
    set to zero, and a resumed run takes the step from the point before its start.
    """
    n = min(base.t.shape[0], run.t.shape[0]) - 1
    if n <= 0:
        return 0
    n = min(n, shared_rows((base.t, base.activation), (run.t, run.activation)))
    for a, b in ((base.entry_index, run.entry_index), (base.removal_index, run.removal_index)):
        differ = a != b
        if np.any(differ):
            n = min(n, int(np.min(a[differ])), int(np.min(b[differ])))
    for k in np.flatnonzero(np.any(base.gains != run.gains, axis=0)):
        on = np.flatnonzero(run.activation[:n, k] > 0.0)
        if on.size:
            n = int(on[0])
    return max(n, 0)


def shared_rows(kept: tuple[np.ndarray, ...], arrays: tuple[np.ndarray, ...]) -> int:
    """How many leading rows (first index) are the same in every pair of arrays, to the bit.

    Bytes are compared: 0.0 and −0.0 differ, a NaN is the same as itself.
    """
    n = min(min(a.shape[0] for a in kept), min(a.shape[0] for a in arrays))
    for a, b in zip(kept, arrays, strict=True):
        if n == 0:
            return 0
        rows = _row_bytes(a[:n]) != _row_bytes(b[:n])
        differ = np.flatnonzero(np.any(rows, axis=1))
        if differ.size:
            n = int(differ[0])
    return n


def _row_bytes(a: np.ndarray) -> np.ndarray:
    """The bits of each row of a, as unsigned integers of its items' size, (rows, items)."""
    rows = np.ascontiguousarray(a).reshape(a.shape[0], -1)
    return rows.view(np.dtype(f"u{a.dtype.itemsize}"))


K = TypeVar("K")
V = TypeVar("V")


class Kept(Generic[K, V]):
    """The last :data:`RESUME_BASES` (key, value) pairs, most recently used first.

    Args:
        shared: How many leading points a kept key and a new one have in common.
        size: Pairs kept (0: none).
    """

    def __init__(
        self, shared: Callable[[K, K], int], size: int = RESUME_BASES, nbytes: int = RESUME_BYTES
    ) -> None:
        self.shared = shared
        self.size = size
        self.nbytes = nbytes
        self._kept: list[tuple[K, V]] = []
        self._bytes: dict[int, int] = {}  # id of a kept pair -> its size

    def best(self, key: K) -> tuple[tuple[K, V] | None, int]:
        """The kept pair whose key shares the most points with ``key``, and how many."""
        found: tuple[K, V] | None = None
        start = 0
        for pair in list(self._kept):  # a copy: another thread may add meanwhile
            n = self.shared(pair[0], key)
            if n > start:
                found, start = pair, n
        if found is not None:  # to the front (by identity: keys hold arrays)
            self._kept[:] = [found, *(p for p in self._kept if p is not found)]
        return found, start

    def add(self, key: K, value: V, nbytes: int = 0) -> None:
        """Keep a pair of ``nbytes`` (the least recently used ones go past the limits).

        The pair is kept as it is: the caller gives arrays that nobody else holds.
        """
        if self.size <= 0 or nbytes > self.nbytes:
            return
        pair = (key, value)
        kept, total = [pair], nbytes
        for old in self._kept:
            size = self._bytes.get(id(old), 0)
            if len(kept) < self.size and total + size <= self.nbytes:
                kept.append(old)
                total += size
        self._bytes = {id(p): self._bytes.get(id(p), nbytes) for p in kept}
        self._kept[:] = kept
