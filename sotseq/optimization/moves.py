"""The moves of the feasible-path search, and the bisections that pull a point back.

:func:`compress` moves every time as early as the constraints allow, :func:`speed_up`
makes every task's gains larger while they hold; :func:`restore` and
:func:`fine_restore` bisect towards a feasible point. Every trial is one simulation; the
trials of one decision run together, one per worker.
"""

from __future__ import annotations

import numpy as np

from sotseq.optimization.evaluation import FEASIBILITY, Interrupted
from sotseq.optimization.parallel import ParallelEvaluator
from sotseq.optimization.problem import GAIN_KINDS, TIME_KINDS, VariableKind
from sotseq.optimization.workspace import Workspace

#: Search: factors tried on a task's gains, largest first.
SEARCH_SPEEDUPS = (2.0, 1.5, 1.25, 1.1)
#: Search: resolution of the earliest feasible time [s].
SEARCH_RESOLUTION = 0.01
#: Search: halvings of the interval between a time's bound and its value.
SEARCH_HALVINGS = 5
#: Search: the gain moves of each task, in the order tried. Eq. (5) in the coordinates
#: (λI, s = λF − λI, w = s/β): λ(e) = s·exp(−‖e‖/w) + λI, one-to-one with (λI, λF, β)
#: for λF > λI, so every shape of eq. (5) within the bounds is reached by moving them.
#: ``scale`` multiplies λI, λF, β together (the law times f, w unchanged); ``far`` λI
#: (the gain far from the goal); ``near`` s at fixed w (the gain close to it); ``wide``
#: w (how far the high gain reaches); ``sharp`` s × f and w / f (more gain close to the
#: goal, less in between: the trade a velocity limit needs). The first four make λ(e)
#: larger at every ‖e‖.
GAIN_MOVES = ("scale", "far", "near", "wide", "sharp")


def with_value(x: np.ndarray, i: int, value: float) -> np.ndarray:
    """A copy of x with x[i] = value."""
    out = x.copy()
    out[i] = value
    return out


def feasible(ws: Workspace, evaluator: ParallelEvaluator, xs: list[np.ndarray]) -> list[bool]:
    """Whether each x satisfies every constraint (simulated together when there are workers)."""
    if ws.stop_requested:
        raise Interrupted
    if evaluator.workers > 1 and len(xs) > 1:
        gs = evaluator.g(ws, xs)
    else:
        gs = [ws.evaluate(x).g for x in xs]
    return [not g.size or float(np.max(g)) <= FEASIBILITY for g in gs]


def compress(ws: Workspace, evaluator: ParallelEvaluator, x: np.ndarray) -> np.ndarray:
    """Each time/delay to its earliest feasible value, then tEnd to the last removal."""
    problem = ws.problem
    sched = problem.schedule(x)
    index = {name: k for k, name in enumerate(problem.mission.task_names)}
    order = []
    for i, v in enumerate(problem.variables):
        if v.kind in TIME_KINDS:
            assert v.task is not None
            times = sched.entry if v.kind is VariableKind.ENTRY else sched.removal
            order.append((times[index[v.task]], i))
    for _, i in sorted(order):
        x = earliest(ws, evaluator, x, i, problem.lower[i])
    end = problem.end_index
    last = float(np.max(problem.schedule(x).removal))
    return earliest(ws, evaluator, x, end, max(problem.lower[end], last))


def earliest(
    ws: Workspace, evaluator: ParallelEvaluator, x: np.ndarray, i: int, lo: float
) -> np.ndarray:
    """Return x with x[i] lowered towards ``lo`` as far as feasibility allows.

    The first trials are ``lo`` and x[i] less 1/2**:data:`SEARCH_HALVINGS` of the
    interval: a time that cannot go down that far is left where it is (a time already
    against its constraint costs two simulations, one round). Otherwise a search of the
    interval narrows it :data:`SEARCH_HALVINGS` times by half (k workers: k points a
    round, each dividing it by k + 1). The next iteration searches again from there.
    """
    best = float(x[i])
    if best - lo < SEARCH_RESOLUTION:
        return x
    k = max(1, evaluator.workers)
    goal = max(SEARCH_RESOLUTION, (best - lo) / 2**SEARCH_HALVINGS)
    near = best - goal
    first = [lo, near] if k > 1 else [lo]  # one worker: near only if lo fails
    ok = feasible(ws, evaluator, [with_value(x, i, v) for v in first])
    if ok[0]:
        return with_value(x, i, lo)
    if len(ok) == 1:
        ok += feasible(ws, evaluator, [with_value(x, i, near)])
    if not ok[1]:
        return x
    best = near
    while True:
        points = [lo + (best - lo) * j / (k + 1) for j in range(1, k + 1)]
        ok = feasible(ws, evaluator, [with_value(x, i, v) for v in points])
        good = next((j for j, o in enumerate(ok) if o), None)
        if good is None:
            lo = points[-1]
        else:
            best = points[good]
            if good > 0:
                lo = points[good - 1]
        if best - lo <= goal:
            return with_value(x, i, best)


def gain_move(move: str, li: float, lf: float, beta: float, f: float) -> tuple[float, ...]:
    """(λI, λF, β) after one move of :data:`GAIN_MOVES` by the factor f > 1."""
    span = lf - li
    if move == "scale":
        return li * f, lf * f, beta * f
    if move == "far":
        return li * f, max(lf, li * f), beta
    if move == "near":
        if span <= 0:  # a constant gain: raise λF, the law becomes adaptive
            return li, lf * f, beta
        return li, li + span * f, beta * f
    if move == "sharp":
        if span <= 0:
            return li, lf * f, beta * f
        return li, li + span * f, beta * f * f
    return li, lf, beta / f  # wide


def _gain_trials(
    ws: Workspace, x: np.ndarray, task: str, move: str, factors: list[float]
) -> list[tuple[float, np.ndarray]]:
    """The trials of one gain move of one task: (factor, x moved), those that move x."""
    problem = ws.problem
    ids = [problem.index(kind, task) for kind in GAIN_KINDS]
    free = [i for i in ids if i >= 0]
    base = 5 * problem.mission.task_names.index(task)
    li, lf, beta = (float(v) for v in problem.full(x)[base + 2 : base + 5])
    trials = []
    for factor in factors:
        new = gain_move(move, li, lf, beta, factor)
        trial = x.copy()
        for i, value in zip(ids, new, strict=True):
            if i >= 0:
                trial[i] = value
        moves_fixed = any(
            i < 0 and abs(v - old) > 0 for i, v, old in zip(ids, new, (li, lf, beta), strict=True)
        )
        trial[free] = np.clip(trial[free], problem.lower[free], problem.upper[free])
        if not moves_fixed and not np.array_equal(trial, x):
            trials.append((factor, trial))
    return trials


def speed_up(
    ws: Workspace,
    evaluator: ParallelEvaluator,
    x: np.ndarray,
    memory: dict[tuple[str, str], float] | None = None,
) -> np.ndarray:
    """Each task's gains moved by each of :data:`GAIN_MOVES` as far as feasibility allows.

    A move tries the factors of :data:`SEARCH_SPEEDUPS`, largest first (one round of
    trials per worker count), and keeps the first that holds. ``memory`` (kept across
    iterations) remembers each move's last accepted factor: a move that failed is skipped
    in the next iteration and then tried at the smallest factor only; one that succeeded
    is tried from its last factor down.
    """
    problem = ws.problem
    k = max(1, evaluator.workers)
    memory = memory if memory is not None else {}
    for task in problem.mission.task_names:
        if all(problem.index(kind, task) < 0 for kind in GAIN_KINDS):
            continue
        for move in GAIN_MOVES:
            last = memory.get((task, move))
            if last == 0.0:  # failed last iteration: skipped in this one
                memory[(task, move)] = -1.0
                continue
            factors = [f for f in SEARCH_SPEEDUPS if last is None or f <= last]
            trials = _gain_trials(ws, x, task, move, factors or [SEARCH_SPEEDUPS[-1]])
            memory[(task, move)] = 0.0  # failed, unless a trial holds
            for start in range(0, len(trials), k):
                chunk = trials[start : start + k]
                ok = feasible(ws, evaluator, [t for _, t in chunk])
                if any(ok):
                    factor, x = chunk[ok.index(True)]
                    memory[(task, move)] = factor
                    break
    return x


def restore(ws: Workspace, good: np.ndarray, target: np.ndarray, steps: int = 8) -> np.ndarray:
    """Bisect on the segment from a feasible point to the solver's last point.

    SQP iterates on non-smooth, simulated constraints often stop slightly infeasible;
    the furthest feasible point of the segment keeps most of their gain. Every point
    tried is recorded as usual, so ``ws.best`` holds the result.

    Returns:
        The furthest feasible point found on the segment.
    """
    problem = ws.problem
    lo, hi = 0.0, 1.0
    if ws.feasible(target):
        return target
    found = good
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        x = np.clip(good + mid * (target - good), problem.lower, problem.upper)
        if ws.feasible(x):
            lo, found = mid, x
        else:
            hi = mid
    return found


def fine_restore(ws: Workspace, good: np.ndarray, bad: np.ndarray, steps: int = 6) -> np.ndarray:
    """The furthest point from ``good`` towards ``bad`` feasible at dt and at dt/5.

    A bisection; ``good`` itself if none of the points tried holds.
    """
    problem = ws.problem
    lo, hi, found = 0.0, 1.0, good
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        x = np.clip(good + mid * (bad - good), problem.lower, problem.upper)
        if ws.feasible(x) and ws.holds_finer(x):
            lo, found = mid, x
        else:
            hi = mid
    return found
