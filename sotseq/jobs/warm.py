"""The exact gradients' first compilation, done while the search runs (:func:`start_warm_up`).

On a cold Numba cache (a fresh clone), each kernel compiles the first time a job reaches
it: the simulator's at the baseline's first run, the collision bounds' and RNEA's at its
constraints, and the exact gradients' tangent kernel (about a minute) at the polish,
after the search. Once the baseline's constraints are done, the job forks a process that
compiles the tangent kernel (and eq. (5)'s 1-D study) on a short schedule of the same
mission simulated by the reference simulator (kernels are compiled per argument types,
which a mission fixes): Numba's cache then hands it to the polish. Not earlier: Numba
reads, changes and writes a function's cache index without a lock, so two processes
compiling different signatures of one function at once could write the same data file
or lose an entry; the tangent kernel shares internal functions with the simulator and the
collision kernels, with other signatures, and the job compiles nothing new between its
constraints and the polish (tests/test_warm.py). It changes no result. On a warm cache
it is not started (:func:`cache_is_warm`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pickle
import signal
import tempfile
import threading
from typing import Any

import numpy as np

from sotseq.interrupts import die_with_parent
from sotseq.mission.model import Mission

__all__ = ["cache_is_warm", "start_warm_up", "warm_up"]

#: Time each task of the warm-up's schedule is in the stack [steps] (at 4, on the
#: fridge, the gradient itself took 17 s: every task far from its goal; at 20, 0.7 s).
WARM_STEPS = 20
#: The warm-ups this process started, until reaped.
_STARTED: list[int] = []


def warm_up(mission: Mission) -> None:
    """Compile (or load) the kernels a job on ``mission`` uses after its baseline.

    On a short schedule run by the reference simulator: the problem's constraints (the
    collision bounds and distance walk), a verdict, the torques (RNEA, as the report
    computes them), eq. (5)'s 1-D study and one exact Jacobian (the tangent kernel).
    tests/test_warm.py: after it and the job's baseline, a job compiles nothing new.
    """
    from sotseq.constraints.dynamics import robot_dynamics
    from sotseq.optimization.build import build_problem
    from sotseq.optimization.gradients import ExactGradient
    from sotseq.optimization.shape import regulation_time
    from sotseq.optimization.workspace import Workspace
    from sotseq.schedule.model import Schedule, mission_gains

    n, step = len(mission.tasks), WARM_STEPS * mission.dt
    entry = step * np.arange(n, dtype=float)
    sched = Schedule(entry, entry + step, *mission_gains(mission), float(step * (n + 1)))
    problem = build_problem(mission, start=sched, timing="absolute", simulator="reference")
    ws = Workspace(problem)
    ws.feasible(problem.x0)
    robot_dynamics(mission).torques(ws.evaluate(problem.x0).result)
    regulation_time((1.0, 2.0, 10.0), 1.0, 0.01, 1.0, 10.0, mission.dt, 0.0)
    gradient = ExactGradient(workers=1)
    gradient(ws, problem.x0)
    gradient.close()


def _child(mission: Mission, parent: int) -> int:
    """The warm-up process's work and its exit status.

    0 done; 1 the job is gone, another warm-up holds the lock, or the warm-up failed
    (the job compiles what it needs).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the job's to handle
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the job's handler, inherited
    die_with_parent()
    if os.getppid() != parent:  # the job died before prctl: nobody to warm up for
        return 1
    try:
        with open(_lock_path(), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)  # OSError: another warms up
            warm_up(mission)
    except Exception:
        return 1
    return 0


def _cached(kernel: Any) -> bool:
    """Whether Numba's cache holds ``kernel`` compiled from its current source.

    Through Numba's internals (the index that its cache checks against the source's
    stamp); False where they are not there (another Numba, or the JIT disabled).
    """
    try:
        return bool(kernel._cache._cache_file._load_index())
    except (AttributeError, OSError, EOFError, pickle.UnpicklingError):
        return False


def _lock_path() -> str:
    """The warm-up's lock file, beside the cache (in the temporary folder if unknown)."""
    from sotseq.optimization.tangent import tangent_kernel

    try:
        folder = str(tangent_kernel._cache._cache_path)  # type: ignore[attr-defined]
    except AttributeError:
        folder = tempfile.gettempdir()
    return os.path.join(folder, "sotseq-warm-up.lock")


def cache_is_warm() -> bool:
    """Whether Numba's cache holds the exact gradients' tangent kernel (the last compiled).

    A heuristic: the cache of a checkout that has run the gradients once since their
    source last changed. False where it cannot tell.
    """
    from sotseq.optimization.tangent import tangent_kernel

    return _cached(tangent_kernel)


def start_warm_up(mission: Mission) -> int | None:
    """Fork a process that runs :func:`warm_up`, if it can help; its pid, else None.

    To be called once the job's baseline and its constraints are done (see the module).
    None on one core (it would only slow the search down), on a warm cache
    (:func:`cache_is_warm`) and in a process with other threads (a fork copies their
    locks, held or not). The process ignores SIGINT and is killed when this one exits
    (``PR_SET_PDEATHSIG``, tied to this thread): a job never waits for it. While one
    warms a cache up, another exits at once (a lock file beside the cache). The warm-ups
    that ended are reaped here.
    """
    for pid in list(_STARTED):
        with contextlib.suppress(ChildProcessError):
            if os.waitpid(pid, os.WNOHANG)[0] == 0:
                continue
        _STARTED.remove(pid)
    if len(os.sched_getaffinity(0)) < 2 or threading.active_count() > 1 or cache_is_warm():
        return None
    parent = os.getpid()
    pid = os.fork()
    if pid == 0:  # the child: never back into the job's code
        status = 1
        try:
            status = _child(mission, parent)
        finally:
            os._exit(status)
    _STARTED.append(pid)
    return pid
