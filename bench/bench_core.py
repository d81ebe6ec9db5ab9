"""Simulation and gradient speed: reference vs compiled simulator, finite differences.

Run: ``python bench/bench_core.py`` (or ``make bench``). Prints the machine, then, for
the Talos two-hand example, an 11-task mission of about 11,000 Euler steps and the fridge
demo (a hinged door and a carried can), the time
of one simulation with each simulator, of the constraint evaluation, of a full
constraint Jacobian by forward differences (one process and in parallel) and by exact
forward sensitivities, the first-call compile times (cold Numba cache; the kernels are
the same for every mission, measured on the first two) and the cached start-up, and peak
memory. Ratios are measured in this run.
"""

from __future__ import annotations

import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
MISSIONS = {
    "two-hands example": HERE.parent / "examples" / "talos_two_hands.yaml",
    "11-task benchmark": HERE / "talos_11_tasks.yaml",
    "fridge demo": HERE.parent / "sotseq" / "scenes" / "fridge" / "mission.yaml",
}

COLD = """
import time, resource
t0 = time.perf_counter()
from sotseq.mission.model import load_mission
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.compiled import simulate_fast
m = load_mission({path!r})
from sotseq.schedule.model import Schedule
import numpy as np
n = len(m.tasks)
s = Schedule(np.arange(n, dtype=float), np.arange(n, dtype=float) + 1.0, np.ones(n),
             np.ones(n) * 2, np.ones(n), float(n))
t1 = time.perf_counter()
simulate_fast(m, s)
t2 = time.perf_counter()
from sotseq.optimization import build_problem
from sotseq.optimization import Workspace
from sotseq.optimization.gradients import ExactGradient
p = build_problem(m, start=s)
ws = Workspace(p)
ws.evaluate(p.x0)
t3 = time.perf_counter()
ExactGradient(1)(ws, p.x0)
t4 = time.perf_counter()
print(t2 - t1, t4 - t3, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def timed(fn, repeat: int = 1) -> float:
    """Median wall time of ``repeat`` calls [s]."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def compile_times(path: Path) -> tuple[float, float, float, float, float]:
    """First simulation and first exact Jacobian with a cold cache, the same cached, and
    the peak RSS [MiB] of the cached process, each in a fresh process."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        code = COLD.format(path=str(path))
        cold = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        ).stdout.split()
        warm = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        ).stdout.split()
    return float(cold[0]), float(cold[1]), float(warm[0]), float(warm[1]), float(warm[2]) / 1024


def main() -> None:
    from sotseq.constraints.collisions import FastCollisionModel
    from sotseq.constraints.evaluate import CollisionModel, evaluate_constraints
    from sotseq.mission.model import load_mission
    from sotseq.optimization import FiniteDifferences, Workspace, build_problem
    from sotseq.optimization.gradients import ExactGradient
    from sotseq.simulation.baseline import sequential_baseline
    from sotseq.simulation.compiled import simulate_fast
    from sotseq.simulation.reference import simulate

    print(
        f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} cores,"
        f" Python {platform.python_version()}"
    )
    for label, path in MISSIONS.items():
        m = load_mission(path)
        sched = sequential_baseline(m, simulator="fast")
        steps = simulate_fast(m, sched).t.size
        print(
            f"\n== {label}: {len(m.tasks)} tasks, {m.robot.nv} DOF, {steps} integration "
            f"points (sequential baseline, {sched.duration:.1f} s at dt {m.dt})"
        )
        t_ref = timed(lambda: simulate(m, sched))
        t_fast = timed(lambda: simulate_fast(m, sched), repeat=5)
        print(
            f"simulation   reference {t_ref:8.3f} s   fast {t_fast:8.4f} s   "
            f"ratio {t_ref / t_fast:6.1f}x   ({t_fast / steps * 1e6:.1f} us/step fast)"
        )
        run = simulate_fast(m, sched)
        plain_model, fast_model = CollisionModel(m), FastCollisionModel(m)
        t_cref = timed(lambda: evaluate_constraints(m, run, plain_model))
        t_cfast = timed(lambda: evaluate_constraints(m, run, fast_model), repeat=5)
        print(
            f"constraints  sampled   {t_cref:8.3f} s   culled {t_cfast:6.4f} s   "
            f"ratio {t_cref / t_cfast:6.1f}x"
        )
        problem = build_problem(m, simulator="fast", start=sched)
        x = problem.x0
        ws = Workspace(problem)
        t_fd = {}
        for workers in (1, os.cpu_count() or 1):
            fd = FiniteDifferences("forward", workers)
            fd(ws, x)  # start the workers
            t_fd[workers] = timed(lambda fd=fd: fd(ws, x))
            fd.close()
            print(
                f"jacobian     forward differences, {workers} process(es): {t_fd[workers]:7.3f} s "
                f"({problem.n_variables} parameters x {problem.n_constraints} constraints)"
            )
        exact = ExactGradient(1)
        exact(ws, x)  # compile
        t_ex = timed(lambda: exact(ws, x), repeat=5)
        parallel = t_fd[max(t_fd)]
        print(
            f"jacobian     exact (forward sensitivities, 1 process): {t_ex:7.3f} s   "
            f"ratio to parallel differences {parallel / t_ex:6.1f}x"
        )
        if label == "fridge demo":  # the same kernels (array types), compiled above
            continue
        cold, cold_ex, warm, warm_ex, rss = compile_times(path)
        print(
            f"compile      first call with a cold cache: simulation {cold:6.2f} s, exact "
            f"Jacobian {cold_ex:6.2f} s; with the cache {warm:6.3f} s and {warm_ex:6.3f} s; "
            f"peak memory of that process {rss:.0f} MiB"
        )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\npeak memory of this benchmark process: {peak:.0f} MiB")


if __name__ == "__main__":
    main()
