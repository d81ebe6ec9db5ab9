"""The sequential baseline: the naive schedule of the paper's introduction.

Tasks run one at a time, in an order consistent with the relations. Each enters when
the previous one is removed, and is removed at its regulation time. This is the schedule
the optimizer must beat, and the feasible starting point of the optimization.

Tasks with a transition (``TaskSpec.transition`` > 0) are simulated with it here too:
each task ramps in while its predecessor, removed at the same instant, ramps out, so
that the optimized schedule and the baseline compare like with like.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sotseq.errors import ScheduleError
from sotseq.mission.model import Mission
from sotseq.schedule.model import Schedule, mission_schedule, topological_order
from sotseq.simulation.reference import simulate

#: Longest time a task may take to reach its tolerance alone in the baseline [s].
MAX_TASK_TIME = 60.0


def sequential_baseline(
    mission: Mission,
    dt: float | None = None,
    max_task_time: float = MAX_TASK_TIME,
    simulator: str = "reference",
    progress: Callable[[int, int, str], None] | None = None,
) -> Schedule:
    """Build the sequential baseline by simulating the tasks one after the other.

    ``simulator`` is ``reference`` or ``fast`` (the same schedule, to round-off).
    ``progress(k, n, name)`` is called as the k-th of n tasks (from 0) starts, and with
    ``(n, n, "")`` at the end.

    Raises:
        ScheduleError: A task never reaches its tolerance alone within ``max_task_time``.
    """
    order = topological_order(mission)
    n = len(mission.tasks)
    li = np.array([t.gain.lambda_i for t in mission.tasks])
    lf = np.array([t.gain.lambda_f for t in mission.tasks])
    beta = np.array([t.gain.beta for t in mission.tasks])
    entry = np.zeros(n)
    removal = np.zeros(n)
    t = 0.0
    done: list[int] = []
    for count, k in enumerate(order):
        if progress is not None:
            progress(count, n, mission.tasks[k].name)
        horizon = t + max_task_time
        ent = np.full(n, horizon)
        rem = np.full(n, horizon + 1.0)
        ent[done], rem[done] = entry[done], removal[done]
        ent[k], rem[k] = t, horizon
        trial = Schedule(ent, rem, li, lf, beta, horizon + 1.0)

        if simulator == "fast":
            from sotseq.simulation.compiled import simulate_fast

            result = simulate_fast(mission, trial, dt, stop_on_regulation=k)
        else:

            def regulated(_n: int, reg: np.ndarray, k: int = k) -> bool:
                return bool(np.isfinite(reg[k]))

            result = simulate(mission, trial, dt, stop=regulated)
        t_reg = result.regulation[k]
        if not np.isfinite(t_reg):
            raise ScheduleError(
                f"task '{mission.tasks[k].name}' does not reach its tolerance "
                f"{mission.tasks[k].tolerance} within {max_task_time} s when run alone "
                f"(its error ends at {result.errors[-1, k]:.3g}); raise its gain or tolerance"
            )
        entry[k], removal[k] = t, max(float(t_reg), t + 1e-6)
        t = removal[k]
        done.append(k)
    if progress is not None:
        progress(n, n, "")
    return Schedule(entry, removal, li, lf, beta, float(t))


def initial_schedule(mission: Mission) -> Schedule:
    """The mission's own schedule if every task has one, else the sequential baseline."""
    if all(t.entry is not None and t.removal is not None for t in mission.tasks):
        return mission_schedule(mission)
    return sequential_baseline(mission)
