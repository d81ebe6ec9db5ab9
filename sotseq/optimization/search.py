"""The feasible-path coordinate search, the default solver of problem (7).

A first *compress*, then iterations of *speed* and *compress*, two sweeps over the
variables that keep every constraint satisfied (:mod:`sotseq.optimization.moves`). Each
iterate is previewed at dt/5 (:mod:`sotseq.optimization.margins`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import OptimizeResult

from sotseq.optimization.evaluation import TIME_LIMIT_REACHED, TimeLimit
from sotseq.optimization.margins import after_preview
from sotseq.optimization.moves import (
    SEARCH_RESOLUTION,
    compress,
    fine_restore,
    finish,
    restore,
    speed_up,
)
from sotseq.optimization.parallel import ParallelEvaluator
from sotseq.optimization.workspace import Workspace

#: Search: how many times the dt/5 preview may grow the margins.
SEARCH_TIGHTENINGS = 4
#: Search: time factors tried to repair an iterate that the grown margins reject.
SEARCH_REPAIR_TIME_SCALES = (1.01, 1.02, 1.05, 1.1)
#: Search: iterations in a row without progress before it stops.
SEARCH_PATIENCE = 2
#: Search: the gains move on the schedule slowed down by this fraction (see :func:`search`).
SEARCH_SLACK = 0.05


@dataclass
class _State:
    """Where a search stands."""

    passed: list[np.ndarray]  # iterates that hold at dt/5 (the start is taken as it is)
    nit: int = 0
    tightenings: int = 0
    repaired_last: bool = False
    stale: int = 0  # iterations in a row that did not shorten the best iterate
    memory: dict[tuple[str, str], float] = field(default_factory=dict)  # gain moves
    refreshed: bool = False  # the memory was cleared since the last progress
    finished_from: float = np.inf  # tEnd of the best iterate the finishing moves last ran from
    timed_out: bool = False  # the workspace's deadline passed
    message: str = "iteration limit reached"
    success: bool = False


def search(
    ws: Workspace,
    evaluator: ParallelEvaluator,
    x0: np.ndarray,
    max_iter: int,
    ftol: float,
    callback: Callable[..., None],
    fine_check: bool = True,
    finish_each_best: bool = True,
) -> OptimizeResult:
    """Feasible-path coordinate search: move every time earlier, make every task faster.

    A first *compress*, then iterations of *speed* and *compress*, two sweeps over the
    variables that keep every constraint satisfied (each trial is one simulation; the
    trials of one decision are simulated together, one per worker):

    - *compress* (:func:`~sotseq.optimization.moves.compress`): each time or delay, in
      the order of the instants they set, is moved to its lower bound, or else bisected
      down towards the earliest feasible value; then tEnd to the last removal. This is
      where tasks come to overlap: a task enters as soon as its relations, its
      predecessors' regulation (9)–(10) and the robot constraints (collisions, limits)
      allow;
    - *speed* (:func:`~sotseq.optimization.moves.speed_up`): the free gains λI, λF, β of
      each task move by each of the gain moves (eq. (5) in the coordinates λI, λF − λI
      and its width), by the first factor that stays feasible, on the iterate slowed
      down by :data:`SEARCH_SLACK` (until a velocity limit or a collision binds).

    It needs no gradient: the constraints are maxima and sums over a simulated time, with
    kinks wherever an event crosses a step or a maximum moves, where linearizations
    mislead (docs/architecture.md compares it with SLSQP). Every iterate is feasible, so
    an interrupted search still has a usable schedule. It needs a feasible start; from an
    infeasible one it returns at once.

    With ``fine_check``, each iterate is also simulated at dt/5 (what the verification
    will do): where the finer step breaks a constraint, its margin grows
    (:func:`~sotseq.optimization.margins.after_preview`, at most
    :data:`SEARCH_TIGHTENINGS` times) and the search goes on from x slowed down a little,
    or from the furthest point towards x, that holds the new margins; past that, from the
    furthest point towards x that holds at dt/5. High gains make the Euler regulation
    early by about λ·dt/2 of a task's duration; this keeps the search off schedules that
    only the coarse step allows.

    The finishing moves (:func:`~sotseq.optimization.moves.finish`: eq. (5)'s best 1-D
    shapes, the gaps closed, a compress) run from each new best iterate, once per best,
    after the iteration that reached it; where they shorten it, the search goes on from
    their point, else from its own. With ``finish_each_best`` False (a search from a
    polished point), they run only before it stops. On the fridge, run after each best,
    they took the search to 10.74 s in 33.5 s instead of 12.34 s in 42.7 s, and to its
    stop at 9.395 s in 70.8 s instead of 9.622 s in 130 s; run so in the rounds from a
    polished point too, they took the 11-task benchmark to 5.37 s instead of 3.64 s
    (docs/architecture.md, "Finishing moves").

    Stops when :data:`SEARCH_PATIENCE` iterations in a row (not repairs) shorten the best
    iterate by less than ``ftol`` (at least :data:`SEARCH_RESOLUTION`), one more
    iteration with the gain moves' memory cleared (every move at every factor, as in
    the first iteration) does not either, and the finishing moves from the best iterate
    do not either; or after ``max_iter`` iterations (the finishing moves from a new best
    run there too); or at the first trial after the workspace's deadline
    (``ws.deadline``, a time limit: ``timed_out`` in the result). (The memory
    saves trials but can hide a move that has become feasible: on the two-hands example
    the search stopped at 3.22 s where the gripper's ``wide`` × 2 held.) The result is
    the best iterate that held at dt/5 and holds the margins as they are at the end.
    """
    problem = ws.problem
    x = np.clip(np.array(x0, dtype=float), problem.lower, problem.upper)
    if not ws.feasible(x):
        return OptimizeResult(
            x=x, nit=0, success=False, message="the start is infeasible: nothing to search"
        )
    st = _State(passed=[x])
    try:
        x = compress(ws, evaluator, x)
        while True:
            stop = False
            if fine_check:
                x, verdict = _fine_gate(ws, st, x)
                if verdict == "repaired":
                    continue  # checked again before it counts
                stop = verdict == "stop"
            converged = stop or _accept(ws, st, x, ftol, callback) or st.nit >= max_iter
            if converged or (st.nit > 0 and finish_each_best):
                # the moves of many variables at once, from each new best iterate
                done = _finish_from_best(ws, evaluator, st, x)
                if done is not None:
                    x, st.stale, st.message, st.success = done, 0, _State.message, False
                    continue
            if converged:
                break
            # the gains move on a slightly slower schedule (every time and delay × (1 +
            # SEARCH_SLACK)): at a compressed point, each removal sits on its termination
            # (8b) and each entry on its relation (9), which any change of the trajectory
            # breaks; compress takes the slack back
            slack = problem.time_scaled(x, 1.0 + SEARCH_SLACK)
            if not ws.feasible(slack):
                slack = x
            x = compress(ws, evaluator, speed_up(ws, evaluator, slack, st.memory))
            st.nit += 1
            st.repaired_last = False
    except TimeLimit:  # the best iterate that held at dt/5 stands
        st.message, st.success, st.timed_out = TIME_LIMIT_REACHED, True, True
    return _result(ws, st, x)


def _fine_gate(ws: Workspace, st: _State, x: np.ndarray) -> tuple[np.ndarray, str]:
    """The dt/5 preview of an iterate: ``ok``, ``repaired`` (go on from the new x) or ``stop``."""
    may_tighten = st.tightenings < SEARCH_TIGHTENINGS
    fine_ok, repaired = check_step(ws, x, st.passed, may_tighten=may_tighten)
    if fine_ok:
        return x, "ok"
    if repaired is None:  # margins cannot grow: the furthest point that holds
        repaired = fine_restore(ws, st.passed[-1], x)
        if repaired is st.passed[-1]:
            st.message, st.success = "the dt/5 preview rejects further progress", True
            return repaired, "stop"
    else:
        st.tightenings += 1
        # the earlier iterates that still hold (the start is kept as it is); the
        # finishing moves may run again from the best of them
        st.passed = st.passed[:1] + [p for p in st.passed[1:] if ws.feasible(p)]
        st.finished_from = np.inf
    st.repaired_last = True
    return repaired, "repaired"


def _accept(
    ws: Workspace, st: _State, x: np.ndarray, ftol: float, callback: Callable[..., None]
) -> bool:
    """Record an iterate that holds at dt/5; whether the search has converged."""
    end = ws.problem.end_index
    before = min(float(p[end]) for p in st.passed)
    st.passed.append(x)
    callback(OptimizeResult(x=x.copy()))
    progress = before - float(x[end])
    progressed = progress >= max(ftol, SEARCH_RESOLUTION) or st.repaired_last
    st.stale = 0 if progressed else st.stale + 1
    if progressed:
        st.refreshed = False
    if st.nit > 0 and st.stale >= SEARCH_PATIENCE:
        if st.memory and not st.refreshed:  # first, every gain move at every factor again
            st.memory.clear()
            st.refreshed = True
            st.stale -= 1
            return False
        st.message = f"{SEARCH_PATIENCE} iterations shortened the mission by less than ftol"
        st.success = True
        return True
    return False


def _finish_from_best(
    ws: Workspace, evaluator: ParallelEvaluator, st: _State, x: np.ndarray
) -> np.ndarray | None:
    """The finishing moves from the best iterate, once per best; their point if shorter."""
    end = ws.problem.end_index
    best = _best(ws, st, x)  # an iteration from the slack may end slower
    start = float(best[end])
    if start >= st.finished_from - SEARCH_RESOLUTION:
        return None
    st.finished_from = start
    done = finish(ws, evaluator, best)
    return done if float(done[end]) <= start - SEARCH_RESOLUTION else None


def _best(ws: Workspace, st: _State, x: np.ndarray) -> np.ndarray:
    """The shortest iterate that held at dt/5 and holds the margins as they are (else x)."""
    end = ws.problem.end_index
    held = [p for p in st.passed if ws.feasible(p)]
    return min(held, key=lambda p: float(p[end])) if held else x


def _result(ws: Workspace, st: _State, x: np.ndarray) -> OptimizeResult:
    """The best iterate that held at dt/5 and still holds the margins.

    An iteration from the slack may end slower than it started.
    """
    x = _best(ws, st, x)
    message, success = st.message, st.success
    if not ws.feasible(x):  # the start, under grown margins
        message, success = f"{message}; the last iterate no longer holds the margins", False
    return OptimizeResult(x=x, nit=st.nit, success=success, message=message, timed_out=st.timed_out)


def check_step(
    ws: Workspace, x: np.ndarray, passed: list[np.ndarray], *, may_tighten: bool
) -> tuple[bool, np.ndarray | None]:
    """Preview the dt/5 verification of x; on failure grow the margins it breaks.

    Returns:
        ``(True, None)`` if x holds at dt/5. Else ``(False, repaired)``: with the margins
        grown (when ``may_tighten``), x slowed down by the first factor of
        :data:`SEARCH_REPAIR_TIME_SCALES` that holds them, else the furthest feasible point
        on the segment from the latest earlier iterate that holds them to x; ``None``
        when none does (the margins are then not grown).
    """
    holds, margins = after_preview(ws, x)
    if holds:
        return True, None
    if margins is None or not may_tighten:
        return False, None
    old = ws.margins.copy()
    ws.set_margins(margins)
    for factor in SEARCH_REPAIR_TIME_SCALES:  # slowed down: each task has more time to regulate
        slower = ws.problem.time_scaled(x, factor)
        if ws.feasible(slower):
            return False, slower
    for candidate in reversed(passed):
        if ws.feasible(candidate):
            return False, restore(ws, candidate, x)
    ws.set_margins(old)
    return False, None
