"""Numba's first compilations on the core a job leaves idle (:func:`start_warm_up`).

On a cold cache (a fresh clone), the compiled kernels take minutes to compile, each the
first time a job reaches it: the simulator's (the baseline's first run), then the
collision bounds' and RNEA's (the baseline's constraints), and the exact gradients'
(its tangent kernel alone about a minute, at the polish). The job runs on one core until
the search starts its workers. A process forked at the start waits for the job to
compile the simulator's kernel, then compiles the others meanwhile, on a short schedule
of the same mission simulated by the reference simulator (the kernels are compiled per
argument types, which a mission fixes), and Numba's cache hands them to the job and its
workers when they get there. It changes no result. On a warm cache it is not started
(:func:`cache_is_warm`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import pickle
import signal
import tempfile
import threading
import time
from typing import Any

import numpy as np

from sotseq.interrupts import die_with_parent
from sotseq.mission.model import Mission

__all__ = ["cache_is_warm", "start_warm_up", "warm_up"]

#: Time each task of the warm-up's schedule is in the stack [steps] (at 4, on the
#: fridge, the gradient itself took 17 s: every task far from its goal; at 20, 0.7 s).
WARM_STEPS = 20
#: λI, λF, β of the warm-up's schedule: each task's own (eq. 5).
GAINS = ("lambda_i", "lambda_f", "beta")
#: How long the warm-up waits for the job to compile the simulator's kernel [s].
SIMULATOR_WAIT = 600.0
#: The warm-ups this process started, until reaped.
_STARTED: list[int] = []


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
            if not _simulator_compiled():
                return 1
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


def _simulator_compiled() -> bool:
    """Wait until the job has compiled the simulator's kernel (False: not within the time).

    Numba's index of a function is read, changed and written back unlocked: two
    processes compiling different signatures of one function at once could each write
    the same data file, or lose the other's entry. The warm-up compiles nothing while
    the job compiles the simulator (whose internal functions the gradients share); after
    it, what both compile has the same signatures (tests/test_warm.py), written alike.
    """
    from sotseq.simulation.compiled import _simulate_kernel

    waited = 0.0
    while not _cached(_simulate_kernel):
        if waited >= SIMULATOR_WAIT:
            return False
        time.sleep(0.5)
        waited += 0.5
    return True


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

    None on one core (none is idle), on a warm cache (:func:`cache_is_warm`) and in a
    process with other threads (a fork copies their locks, held or not). The process
    ignores SIGINT and is killed when this one exits (``PR_SET_PDEATHSIG``, tied to this
    thread): a job never waits for it. It first waits for the job to compile the
    simulator's kernel. While one warms a cache up, another exits at once (a lock file
    beside the cache). The warm-ups that ended are reaped here.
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
