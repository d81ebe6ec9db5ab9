"""Numba's first compilations on the core a job leaves idle (:func:`start_warm_up`).

On a cold cache (a fresh clone), the compiled kernels take minutes to compile, each the
first time a job reaches it: the simulator's (the baseline's first run), then the
collision bounds' and RNEA's (the baseline's constraints), and the exact gradients'
(its tangent kernel alone about a minute, at the polish). The job runs on one core until
the search starts its workers. A process forked at the start compiles all but the
simulator's meanwhile (the job compiles that one first), on a short schedule of the same
mission simulated by the reference simulator (the kernels are compiled per argument
types, which a mission fixes), and Numba's cache hands them to the job and its workers
when they get there (the cache writes each file whole: a kernel is read compiled or
compiled again, never half-written). It changes no result. On a warm cache it is not
started (:func:`cache_is_warm`).
"""

from __future__ import annotations

import fcntl
import os
import signal
import tempfile

import numpy as np

from sotseq.interrupts import die_with_parent
from sotseq.mission.model import Mission

__all__ = ["cache_is_warm", "start_warm_up", "warm_up"]

#: Time each task of the warm-up's schedule is in the stack [steps] (at 4, on the
#: fridge, the gradient itself took 17 s: every task far from its goal; at 20, 0.7 s).
WARM_STEPS = 20
#: λI, λF, β of the warm-up's schedule: each task's own (eq. 5).
GAINS = ("lambda_i", "lambda_f", "beta")


def warm_up(mission: Mission) -> None:
    """Compile (or load) the kernels a job on ``mission`` uses, but the simulator's.

    The collision bounds and distance walk, RNEA (the report's torques, without torque
    limits too), eq. (5)'s 1-D study and the exact gradients' tangent kernel, on a short
    schedule run by the reference simulator (tests/test_warm.py: after it and the job's
    first fast run, a job compiles nothing new).
    """
    from sotseq.constraints.dynamics import robot_dynamics
    from sotseq.optimization.build import build_problem
    from sotseq.optimization.gradients import ExactGradient
    from sotseq.optimization.shape import regulation_time
    from sotseq.optimization.workspace import Workspace
    from sotseq.schedule.model import Schedule

    n, step = len(mission.tasks), WARM_STEPS * mission.dt
    entry = step * np.arange(n, dtype=float)
    li, lf, beta = (np.array([getattr(t.gain, g) for t in mission.tasks]) for g in GAINS)
    sched = Schedule(entry, entry + step, li, lf, beta, float(step * (n + 1)))
    problem = build_problem(mission, start=sched, timing="absolute", simulator="reference")
    ws = Workspace(problem)
    ws.feasible(problem.x0)
    robot_dynamics(mission).torques(ws.evaluate(problem.x0).result)
    regulation_time((1.0, 2.0, 10.0), 1.0, 0.01, 1.0, 10.0, mission.dt, 0.0)
    gradient = ExactGradient(workers=1)
    gradient(ws, problem.x0)
    gradient.close()


def _child(mission: Mission) -> int:
    """The warm-up process's work and its exit status.

    0 done; 1 another holds the lock, or the warm-up failed (the job compiles what it
    needs).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the job's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the job's handler, inherited
    die_with_parent()
    try:
        with open(_lock_path(), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # OSError: another warms up
            warm_up(mission)
    except Exception:
        return 1
    return 0


def _tangent_index() -> str:
    """The Numba cache's index file of the tangent kernel (AttributeError: unknown)."""
    from sotseq.optimization.tangent import tangent_kernel

    return str(tangent_kernel._cache._cache_file._index_path)  # type: ignore[attr-defined]


def _lock_path() -> str:
    """The warm-up's lock file, beside the cache (in the temporary folder if unknown)."""
    try:
        return os.path.join(os.path.dirname(_tangent_index()), "sotseq-warm-up.lock")
    except AttributeError:
        return os.path.join(tempfile.gettempdir(), "sotseq-warm-up.lock")


def cache_is_warm() -> bool:
    """Whether Numba's cache holds the exact gradients' tangent kernel, compiled last.

    A heuristic (the cache's index file of that kernel, through Numba's internals): the
    cache of a checkout that has run the gradients once. False where it cannot tell.
    """
    try:
        return os.path.exists(_tangent_index())
    except AttributeError:  # another Numba: warm up anyway
        return False


def start_warm_up(mission: Mission) -> int | None:
    """Fork a process that runs :func:`warm_up`, if it can help; its pid, else None.

    None on one core (none is idle) and on a warm cache (:func:`cache_is_warm`). The
    process ignores SIGINT and is killed when this one exits (``PR_SET_PDEATHSIG``): a
    job never waits for it. While one warms a cache up, another exits at once (a lock
    file beside the cache).
    """
    if (os.cpu_count() or 1) < 2 or cache_is_warm():
        return None
    pid = os.fork()
    if pid == 0:  # the child: never back into the job's code
        status = 1
        try:
            status = _child(mission)
        finally:
            os._exit(status)
    return pid
