"""Accelerations and torques of a schedule: what a torque-limited robot would have to do.

Run: ``python bench/bench_dynamics.py MISSION SCHEDULE.json [--dt DT]``. Simulates the
schedule with the reference simulator and prints, for q̈ from the Euler steps, the
largest value and the 99th percentile over the points (of the largest joint at each
point), by the rule of :mod:`sotseq.constraints.dynamics` (over at least one step dt) and by the
plain difference of consecutive points (np.diff(qd) / np.diff(t)); and the largest
|τ| / URDF effort by RNEA, with the mission's object masses and without any payload, and
the static part (gravity alone, with the masses: RNEA at q̇ = q̈ = 0 on the run's q),
which no schedule can lower; then the time of the run's torques by the compiled RNEA
against one ``pin.rnea`` per point.

``python bench/bench_dynamics.py MISSION --jacobian`` times, at the problem's start (the
sequential baseline), the exact constraint Jacobian with the mission's acceleration and
torque limits, without them, and without them and with hard switches (before issue 13;
mean of two calls after a warm-up), the forward-difference
Jacobian with them (one process, as the exact one), and the compiled simulation per step
with the mission's transitions and with hard switches (mean of five runs), and prints
the ratios of this run.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np


def main() -> None:
    """Print the dynamics figures of one schedule."""
    from sotseq.constraints.dynamics import RobotDynamics, accelerations
    from sotseq.mission.model import load_mission
    from sotseq.schedule.model import load_schedule
    from sotseq.simulation.reference import simulate

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mission")
    parser.add_argument("schedule", nargs="?")
    parser.add_argument("--dt", type=float, default=None)
    parser.add_argument("--jacobian", action="store_true")
    args = parser.parse_args()
    mission = load_mission(args.mission)
    if args.jacobian:
        _time_jacobians(mission)
        return
    t0 = time.perf_counter()
    run = simulate(mission, load_schedule(mission, args.schedule), args.dt)
    names = mission.robot.joint_names
    print(f"{mission.name}: {run.duration:.3f} s, {run.t.size} points, dt {run.dt:g} s")
    qdd = accelerations(run)
    plain = np.zeros_like(run.qd)
    plain[1:-1] = np.diff(run.qd[:-1], axis=0) / np.diff(run.t[:-1])[:, None]
    for label, a in (("sotseq rule (window >= dt)", qdd), ("consecutive points", plain)):
        peak = np.abs(a).max(axis=1)
        n, j = np.unravel_index(int(np.argmax(np.abs(a))), a.shape)
        print(
            f"  max |q̈| {label:<27} {peak.max():9.1f} rad/s² ({names[j]}, t = {run.t[n]:.3f} s)"
            f", 99th percentile {np.percentile(peak, 99):.1f}"
        )
    effort = mission.robot.effort_limits
    still = dataclasses.replace(run, qd=np.zeros_like(run.qd))
    for label, m, r, a in (
        ("with the objects' masses", mission, run, qdd),
        ("no payload", _massless(mission), run, qdd),
        ("gravity alone (static)", mission, still, np.zeros_like(qdd)),
    ):
        tau = RobotDynamics(m).torques(r, a)
        ratio = np.abs(tau) / effort
        n, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        print(
            f"  max |τ|/effort {label:<25} {ratio.max():7.2f} ({names[j]}, t = {run.t[n]:.3f} s)"
            f", 99th percentile {np.percentile(ratio.max(axis=1), 99):.2f}"
        )
    _time_torques(mission, run, qdd)
    print(f"  wall time {time.perf_counter() - t0:.1f} s")


def _time_torques(mission, run, qdd):  # type: ignore[no-untyped-def]
    """The run's torques: one compiled call per held set against one pin.rnea per point."""
    import pinocchio as pin

    from sotseq.constraints.dynamics import RobotDynamics

    dyn = RobotDynamics(mission)
    dyn.torques(run, qdd)  # compile (or load the cache)
    t0 = time.perf_counter()
    fast = dyn.torques(run, qdd)
    t1 = time.perf_counter()
    slow = np.zeros_like(fast)
    for pts, per_joint in dyn._states(run):
        dyn._apply(per_joint)
        for n in pts:
            slow[n] = pin.rnea(dyn.model, dyn.data, run.q[n], run.qd[n], qdd[n])
    dyn._apply({})
    t2 = time.perf_counter()
    print(
        f"  torques of the run: compiled RNEA {t1 - t0:.3f} s, pin.rnea per point {t2 - t1:.3f} s"
        f" ({(t2 - t1) / (t1 - t0):.1f}x), largest difference {np.abs(fast - slow).max():.1e}"
    )


def _time_jacobians(mission):  # type: ignore[no-untyped-def]
    from dataclasses import replace

    from sotseq.optimization import Workspace, build_problem
    from sotseq.optimization.gradients import ExactGradient
    from sotseq.optimization.parallel import FiniteDifferences

    off = replace(
        mission,
        constraints=replace(mission.constraints, acceleration_limits=None, torque_limits=None),
    )
    walls = {}
    variants = (
        ("before issue 13 (hard switches, no dynamics limits)", off.with_transition(0.0)),
        ("without the dynamics limits", off),
        ("with them", mission),
    )
    for label, m in variants:
        problem = build_problem(m)
        ws = Workspace(problem)
        grad = ExactGradient(workers=1)
        grad.raw(ws, problem.x0)
        t0 = time.perf_counter()
        for _ in range(2):
            grad.raw(ws, problem.x0)
        walls[label] = wall = (time.perf_counter() - t0) / 2
        size = f"{problem.n_constraints} x {problem.n_variables}"
        print(f"  exact Jacobian {label}: {size}, {wall:.2f} s")
    fd = FiniteDifferences("forward", workers=1)
    try:
        t0 = time.perf_counter()
        fd(ws, problem.x0)
        walls["fd"] = time.perf_counter() - t0
    finally:
        fd.close()
    print(
        f"  forward differences with them (1 process): {walls['fd']:.2f} s; exact with / "
        f"without the limits {walls['with them'] / walls['without the dynamics limits']:.2f}x, "
        f"forward differences / exact {walls['fd'] / walls['with them']:.1f}x; exact now / "
        f"before issue 13 {walls['with them'] / walls[variants[0][0]]:.2f}x"
    )
    _time_steps(mission, problem.schedule(problem.x0))


def _time_steps(mission, schedule):  # type: ignore[no-untyped-def]
    """Compiled simulation per step with the mission's transitions and with hard switches."""
    from sotseq.simulation.compiled import simulate_fast

    per_step = {}
    for label, m in (("transitions", mission), ("hard switches", mission.with_transition(0.0))):
        simulate_fast(m, schedule)  # compile or load the cache
        t0 = time.perf_counter()
        for _ in range(5):
            run = simulate_fast(m, schedule)
        per_step[label] = (time.perf_counter() - t0) / 5 / run.t.size
        print(f"  compiled simulation, {label}: {1e6 * per_step[label]:.1f} µs a step")
    ratio = per_step["transitions"] / per_step["hard switches"]
    print(f"  transitions / hard switches per step: {ratio:.2f}x")


def _massless(mission):  # type: ignore[no-untyped-def]
    from dataclasses import replace

    return replace(mission, objects=tuple(replace(o, mass=0.0) for o in mission.objects))


if __name__ == "__main__":
    main()
