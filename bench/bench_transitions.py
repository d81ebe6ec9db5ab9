"""Task transitions: joint-velocity steps, accelerations and cost, hard switch vs ramps.

Run: ``python bench/bench_transitions.py [--tau 0.3] [--schedule schedule.json]``. On the
fridge demo's sequential baseline (built with the transitions), and on ``--schedule`` if
given (an optimized run, e.g. the demo's, re-simulated as is), prints for τ = 0 (the
paper's hard switch) and for ``--tau``: the largest joint-velocity step between two
consecutive points, the largest and the 99th-percentile |q̈| = |Δq̇|/dt, the compiled
simulator's time per step and the exact Jacobian's time (CPU time, the least of
``--repeat``) at each schedule.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from sotseq.mission.model import load_mission
from sotseq.optimization import Workspace, build_problem
from sotseq.optimization.gradients import ExactGradient
from sotseq.schedule.model import load_schedule
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.compiled import simulate_fast
from sotseq.simulation.result import SimulationResult

FRIDGE = Path(__file__).resolve().parents[1] / "sotseq" / "scenes" / "fridge" / "mission.yaml"


def smoothness(run: SimulationResult) -> tuple[float, float, float, float]:
    """Largest |Δq̇| between consecutive points (the last point, q̇ = 0, excluded), its
    instant, and the largest and 99th-percentile |q̈| = |Δq̇|/dt (dt the Euler step: the
    sub-steps at event instants would make Δt, hence the ratio, arbitrary)."""
    dqd = np.abs(np.diff(run.qd[:-1], axis=0))
    step = dqd.max(axis=1)
    acc = step / run.dt
    n = int(np.argmax(step))
    return float(step[n]), float(run.t[n + 1]), float(acc.max()), float(np.percentile(acc, 99))


def timed(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    """Shortest CPU time of this process over ``repeat`` calls [s].

    CPU time, not wall time: on a shared machine the wall time mostly measures the load
    (the kernels are single-threaded, and the Jacobian runs in this process).
    """
    out = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        out.append(time.process_time() - t0)
    return min(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tau", type=float, default=0.3, help="transition duration [s]")
    parser.add_argument("--schedule", help="a schedule.json of the fridge mission")
    parser.add_argument("--repeat", type=int, default=5, help="timing repetitions")
    args = parser.parse_args()
    hard = load_mission(FRIDGE).with_transition(0.0)
    print(f"fridge demo, dt = {hard.dt} s")
    for tau in (0.0, args.tau):
        mission = hard.with_transition(tau)
        base = sequential_baseline(mission, simulator="fast")
        schedules = [("baseline", base)]
        if args.schedule:
            schedules.append(("--schedule", load_schedule(mission, args.schedule)))
        for label, sched in schedules:
            run = simulate_fast(mission, sched)
            per_step = timed(lambda m=mission, s=sched: simulate_fast(m, s), args.repeat)
            problem = build_problem(mission, start=sched)
            ws = Workspace(problem)
            grad = ExactGradient(workers=1)
            grad(ws, problem.x0)  # compiled
            jac = timed(lambda p=problem, g=grad: g(p, p.x0), args.repeat)
            grad.close()
            step, when, amax, a99 = smoothness(run)
            print(
                f"tau={tau:.3f} {label} {sched.duration:.3f} s, {run.t.size} points: "
                f"largest qd step {step:.3f} rad/s (t = {when:.3f} s), max |qdd| {amax:.1f}, "
                f"p99 {a99:.2f} rad/s^2; compiled {1e6 * per_step / run.t.size:.2f} us/step; "
                f"exact Jacobian {jac:.3f} s",
                flush=True,
            )


if __name__ == "__main__":
    main()
