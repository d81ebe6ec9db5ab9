"""The moves of the feasible-path search, and the bisections that pull a point back.

:func:`compress` moves every time as early as the constraints allow, :func:`speed_up`
makes every task's gains larger while they hold; :func:`restore` and
:func:`fine_restore` bisect towards a feasible point. Every trial is one simulation; the
trials of one decision run together, one per worker.
"""

from __future__ import annotations

import numpy as np

from sotseq.errors import SotseqError
from sotseq.optimization.evaluation import Interrupted, TimeLimit
from sotseq.optimization.parallel import ParallelEvaluator
from sotseq.optimization.problem import GAIN_KINDS, TIME_KINDS, VariableKind
from sotseq.optimization.shape import joint_law
from sotseq.optimization.workspace import Workspace

#: Search: factors tried on a task's gains, largest first.
SEARCH_SPEEDUPS = (2.0, 1.5, 1.25, 1.1)
#: Search: resolution of the earliest feasible time [s].
SEARCH_RESOLUTION = 0.01
#: Search: halvings of the interval between a time's bound and its value.
SEARCH_HALVINGS = 5
#: Search: points of each round of :func:`earliest`, whatever the number of workers, so
#: that the search's path does not depend on it (each round divides the interval by 3).
SEARCH_POINTS = 2
#: Search: the gain moves of each task, in the order tried. Eq. (5) in the coordinates
#: (λI, s = λF − λI, w = s/β): λ(e) = s·exp(−‖e‖/w) + λI, one-to-one with (λI, λF, β)
#: for λF > λI, so every shape of eq. (5) within the bounds is reached by moving them.
#: ``scale`` multiplies λI, λF, β together (the law times f, w unchanged); ``far`` λI
#: (the gain far from the goal); ``near`` s at fixed w (the gain close to it); ``wide``
#: w (how far the high gain reaches); ``sharp`` s × f and w / f (more gain close to the
#: goal, less in between: the trade a velocity limit needs). The first four make λ(e)
#: larger at every ‖e‖.
GAIN_MOVES = ("scale", "far", "near", "wide", "sharp")
#: Finish: the largest gaps between consecutive events that :func:`close_gaps` tries to
#: close in a pass, and the smallest gap it tries [s].
SEARCH_GAPS = 3
SEARCH_GAP_MIN = 0.05
#: Finish: a joint task's gains are tried at eq. (5)'s best 1-D shape
#: (:mod:`sotseq.optimization.shape`), at these fractions of its velocity and
#: acceleration caps (at 100 %, a UR5 mission's result failed its dt/5 verification).
SHAPE_CAPS = (0.99, 0.97)


def with_value(x: np.ndarray, i: int, value: float) -> np.ndarray:
    """A copy of x with x[i] = value."""
    out = x.copy()
    out[i] = value
    return out


def feasible(
    ws: Workspace,
    evaluator: ParallelEvaluator,
    xs: list[np.ndarray],
    spare: list[np.ndarray] | None = None,
) -> list[bool]:
    """Whether each x satisfies every constraint (simulated together when there are workers).

    ``spare``: trials the search will ask about next unless one of xs holds. A round
    with a worker left idle gives it the first of them; their verdicts are kept by the
    evaluator (:meth:`ParallelEvaluator.known`), so that the search's path, and what it
    finds, are those of a search without them.
    """
    if ws.stop_requested:
        raise Interrupted
    if ws.past_deadline():
        raise TimeLimit
    known = [evaluator.known(ws, x) for x in xs]
    todo = [x for x, k in zip(xs, known, strict=True) if k is None]
    ahead = [x for x in spare or [] if evaluator.known(ws, x) is None]
    fill = ahead[: max(0, evaluator.workers - len(todo))] if todo else []
    if evaluator.workers > 1 and len(todo) + len(fill) > 1:
        verdicts = iter(evaluator.holds(ws, todo + fill, keep=len(todo)))
    else:
        verdicts = iter([ws.feasible(x) for x in todo])
    return [next(verdicts) if k is None else k for k in known]


def first_feasible(
    ws: Workspace,
    evaluator: ParallelEvaluator,
    trials: list[np.ndarray],
    spare: list[np.ndarray] | None = None,
) -> int | None:
    """Index of the first of ``trials`` that holds, tried in rounds of one per worker.

    ``spare``: as in :func:`feasible`, for the last round.
    """
    k = max(1, evaluator.workers)
    for start in range(0, len(trials), k):
        last = start + k >= len(trials)
        ok = feasible(ws, evaluator, trials[start : start + k], spare if last else None)
        if any(ok):
            return start + ok.index(True)
    return None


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


def close_gaps(ws: Workspace, evaluator: ParallelEvaluator, x: np.ndarray) -> np.ndarray:
    """Shift every event after a gap between consecutive events earlier, together.

    :func:`compress` moves one time at a time; two tasks whose runs depend on each other
    (one converges only while the other is in the stack) then hold each other in place,
    however long the robot waits before them. Shifting all the entries, removals and
    tEnd after the gap by the same Δ keeps their relative timing. The
    :data:`SEARCH_GAPS` largest gaps of at least :data:`SEARCH_GAP_MIN` are tried, each
    at its whole length and half of it (a removal across the gap keeps
    ``MIN_DURATION``), and the furthest feasible shift is kept.
    """
    from sotseq.optimization.build import MIN_DURATION

    problem = ws.problem
    for _ in range(SEARCH_GAPS):
        s = problem.schedule(x)
        events = np.unique(np.concatenate([s.entry, s.removal]))
        gaps = np.diff(events)
        order = [i for i in np.argsort(-gaps) if gaps[i] >= SEARCH_GAP_MIN]
        shifted = False
        for i in order[:SEARCH_GAPS]:
            b = float(events[i + 1])
            after = s.entry >= b - 1e-12
            late = s.removal >= b - 1e-12
            room = s.removal[~after & late] - s.entry[~after & late] - MIN_DURATION
            delta = min(float(gaps[i]), float(np.min(room, initial=np.inf)))
            trials = []
            for d in (delta, delta / 2):
                if d < SEARCH_GAP_MIN / 2:
                    continue
                moved = s.with_times(
                    np.where(after, s.entry - d, s.entry),
                    np.where(late, s.removal - d, s.removal),
                    s.end - d,
                )
                try:
                    trials.append(problem.point(moved))
                except SotseqError:  # a delay would be negative, or a fixed time move
                    continue
            good = first_feasible(ws, evaluator, trials)
            if good is not None:
                x, shifted = trials[good], True
                break  # the events moved: find the gaps again
        if not shifted:
            return x
    return x


def earliest(
    ws: Workspace, evaluator: ParallelEvaluator, x: np.ndarray, i: int, lo: float
) -> np.ndarray:
    """Return x with x[i] lowered towards ``lo`` as far as feasibility allows.

    The first trials are ``lo`` and x[i] less 1/2**:data:`SEARCH_HALVINGS` of the
    interval: a time that cannot go down that far is left where it is (a time already
    against its constraint costs two simulations, one round). Otherwise a search of the
    interval narrows it to that goal, :data:`SEARCH_POINTS` points a round, each round
    dividing it by ``SEARCH_POINTS + 1`` and keeping the part between the lowest point
    that holds and the one below it (above the highest point if none holds). The
    points are tried as :func:`first_feasible` tries trials (together
    with two workers or more; one after the other, the first that holds ending the
    round, with one), so that the time found does not depend on the number of workers.
    The next iteration searches again from there.
    """
    best = float(x[i])
    if best - lo < SEARCH_RESOLUTION:
        return x
    goal = max(SEARCH_RESOLUTION, (best - lo) / 2**SEARCH_HALVINGS)
    near = best - goal
    first = first_feasible(ws, evaluator, [with_value(x, i, v) for v in (lo, near)])
    if first == 0:
        return with_value(x, i, lo)
    if first is None:
        return x
    best, n = near, SEARCH_POINTS
    while True:
        points = [lo + (best - lo) * j / (n + 1) for j in range(1, n + 1)]
        good = first_feasible(ws, evaluator, [with_value(x, i, v) for v in points])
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


def _shape_trials(ws: Workspace, x: np.ndarray, task: str) -> list[np.ndarray]:
    """A joint task's gains at eq. (5)'s best 1-D shape, one trial per :data:`SHAPE_CAPS`.

    Only for a joint task whose gains are all free, and only the shapes that regulate it
    sooner in 1-D than its gains in x, by a step.
    """
    problem = ws.problem
    k = problem.mission.task_names.index(task)
    ids = [problem.index(kind, task) for kind in GAIN_KINDS]
    law = joint_law(problem.mission, ws.evaluate(x).result, k) if min(ids) >= 0 else None
    if law is None:
        return []
    bounds = [(float(problem.lower[i]), float(problem.upper[i])) for i in (ids[0], ids[2])]
    li, lf, beta = (float(g) for g in x[ids])
    now = law.time((li, lf, beta))
    trials = []
    for fraction in SHAPE_CAPS:
        shape = law.best(bounds[0], bounds[1], fraction)
        if shape is None or law.time(shape, fraction) >= now - law.timing[0]:
            continue
        trial = x.copy()
        trial[ids] = np.clip(shape, problem.lower[ids], problem.upper[ids])
        trials.append(trial)
    return trials


def shape_joint_tasks(ws: Workspace, evaluator: ParallelEvaluator, x: np.ndarray) -> np.ndarray:
    """Each joint task's gains snapped to eq. (5)'s best 1-D shape, where that holds.

    The coordinate moves change eq. (5)'s parameters one at a time and keep a move only
    if every constraint holds, so a shape that needs λI lower and the high-gain region
    wider at once is out of their reach (on the fridge, ``close_left_gripper`` stopped
    at 1.33× its best time).
    """
    for task in ws.problem.mission.task_names:
        trials = _shape_trials(ws, x, task)
        good = first_feasible(ws, evaluator, trials)
        if good is not None:
            x = trials[good]
    return x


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
    memory = memory if memory is not None else {}
    plan = [
        (task, move)
        for task in problem.mission.task_names
        if any(problem.index(kind, task) >= 0 for kind in GAIN_KINDS)
        for move in GAIN_MOVES
    ]
    for j, (task, move) in enumerate(plan):
        last = memory.get((task, move))
        if last == 0.0:  # failed last iteration: skipped in this one
            memory[(task, move)] = -1.0
            continue
        trials = _gain_trials(ws, x, task, move, _factors(last))
        memory[(task, move)] = 0.0  # failed, unless a trial holds
        spare = _next_gain_trials(ws, x, plan[j + 1 :], memory)
        good = first_feasible(ws, evaluator, [t for _, t in trials], spare)
        if good is not None:
            factor, x = trials[good]
            memory[(task, move)] = factor
    return x


def _factors(last: float | None) -> list[float]:
    """The factors a gain move tries, given its memory (:func:`speed_up`)."""
    factors = [f for f in SEARCH_SPEEDUPS if last is None or f <= last]
    return factors or [SEARCH_SPEEDUPS[-1]]


def _next_gain_trials(
    ws: Workspace,
    x: np.ndarray,
    plan: list[tuple[str, str]],
    memory: dict[tuple[str, str], float],
) -> list[np.ndarray]:
    """The trials of the next gain move of ``plan`` that :func:`speed_up` will try on x."""
    for task, move in plan:
        last = memory.get((task, move))
        if last == 0.0:
            continue
        trials = _gain_trials(ws, x, task, move, _factors(last))
        if trials:
            return [t for _, t in trials]
    return []


def finish(ws: Workspace, evaluator: ParallelEvaluator, x: np.ndarray) -> np.ndarray:
    """The search's finishing moves from a best iterate: shapes, gaps, then :func:`compress`.

    :func:`shape_joint_tasks` and :func:`close_gaps` change many variables at once,
    which the coordinate moves cannot. The search runs them from each new best iterate,
    after the iteration that reached it (from a polished point, only before it stops),
    not among the gain moves: placed first there, the shape move took the 11-task
    benchmark from 0.065 to 0.401 of its baseline.
    """
    return compress(ws, evaluator, close_gaps(ws, evaluator, shape_joint_tasks(ws, evaluator, x)))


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
