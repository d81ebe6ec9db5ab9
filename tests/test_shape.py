"""Eq. (5)'s best 1-D shape of a joint task: its law against the simulator, its optimum
against sampled gains, and the search's use of it."""

from __future__ import annotations

import numpy as np
import pytest
from support import joint_task, mission, reach_task, talos_mission

from sotseq.mission.model import mission_from_dict
from sotseq.optimization import FEASIBILITY, Workspace, build_problem, solve
from sotseq.optimization.build import BETA_BOUNDS
from sotseq.optimization.shape import best_shape, joint_caps, joint_law, regulation_time
from sotseq.simulation import get_simulator
from sotseq.simulation.baseline import sequential_baseline

BOUNDS = ((0.01, 10.0), BETA_BOUNDS)  # λ ≤ 0.1/dt at dt = 0.01


def _one_joint(transition: float = 0.0, accel: float | None = None):
    task = joint_task("a", "shoulder_pan_joint", 0.8)
    task["transition"] = transition
    constraints = {"joint_limits": True, "velocity_limits": 0.3}
    if accel is not None:
        constraints["acceleration_limits"] = accel
    return mission_from_dict(
        {
            "name": "ur5-one-joint",
            "robot": {"model": "ur5"},
            "dt": 0.01,
            "tasks": [task],
            "constraints": constraints,
        }
    )


@pytest.mark.parametrize("transition", [0.0, 0.2])
def test_the_1d_law_regulates_when_the_simulated_joint_task_does(transition):
    m = _one_joint(transition)
    base = sequential_baseline(m, simulator="fast")
    for gains in [(1.0, 2.0, 5.0), (0.4, 9.0, 60.0), (2.0, 2.0, 1.0)]:
        sched = base.with_times(np.array([0.0]), np.array([20.0]))
        sched = type(sched)(sched.entry, sched.removal, *(np.array([g]) for g in gains), 20.0)
        run = get_simulator("fast")(m, sched, m.dt)
        k = m.robot.joint_index("shoulder_pan_joint")
        t = regulation_time(gains, 0.8, 0.01, np.inf, np.inf, m.dt, transition)
        assert run.regulation[0] == pytest.approx(t, abs=1e-9)
        # its speed is the simulated joint's: under a cap just above it, still regulated
        peak = float(np.max(np.abs(run.qd[:, k])))
        assert regulation_time(gains, 0.8, 0.01, peak * 1.001, np.inf, m.dt, transition) == t
        assert regulation_time(gains, 0.8, 0.01, peak * 0.99, np.inf, m.dt, transition) == np.inf


@pytest.mark.parametrize("transition,accel", [(0.0, np.inf), (0.3, np.inf), (0.3, 10.0)])
def test_no_sampled_gains_within_the_caps_beat_the_best_shape(transition, accel, rng):
    e0, eps, v, dt = 0.85, 0.01, 1.0, 0.005
    bounds = ((0.01, 20.0), BETA_BOUNDS)
    shape = best_shape(e0, eps, v, accel, dt, transition, *bounds)
    assert shape is not None
    best = regulation_time(shape, e0, eps, v, accel, dt, transition)
    assert np.isfinite(best)
    sampled = []
    for _ in range(400):
        li, lf = rng.uniform(0.01, 20.0, size=2)
        beta = 10 ** rng.uniform(-2, 4)
        sampled.append(regulation_time((li, lf, beta), e0, eps, v, accel, dt, transition))
    finite = [t for t in sampled if np.isfinite(t)]
    assert finite and best <= min(finite)
    # within a quarter of the velocity limit's time (the ramp at half speed), never below
    assert (e0 - eps) / v <= best <= 1.25 * ((e0 - eps) / v + transition / 2)


def test_joint_caps_follow_the_error_direction():
    e = np.array([0.3, -0.4])  # ‖e‖ = 0.5
    v, a = joint_caps(e, np.array([1.0, 1.0]), np.array([10.0, 2.0]))
    assert v == pytest.approx(0.5 / 0.4) and a == pytest.approx(min(10 / 0.6, 2 * 0.5 / 0.4))
    assert joint_caps(np.zeros(2), np.ones(2), np.ones(2)) == (np.inf, np.inf)


def test_the_search_brings_a_joint_task_to_its_best_shape():
    m = _one_joint()
    problem = build_problem(m)
    ws = Workspace(problem)
    law = joint_law(m, ws.evaluate(problem.x0).result, 0)
    assert law is not None and law.law[0] == pytest.approx(0.8, abs=1e-4)
    shape = law.best(*BOUNDS)
    assert shape == best_shape(*law.law, *law.caps, *law.timing, *BOUNDS)
    best = law.time(shape)
    r = solve(problem, max_iter=6)
    assert r.feasible
    run = get_simulator("fast")(m, r.schedule, m.dt)
    assert run.regulation[0] - r.schedule.entry[0] <= 1.03 * best
    assert ws.evaluate(problem.x0).max_violation <= FEASIBILITY


def test_no_shape_for_a_frame_task_or_fixed_gains():
    from sotseq.optimization.moves import _shape_trials

    tasks = [joint_task("a", "shoulder_pan_joint", 0.8)]
    tasks[0]["fixed"] = ["lambda_i"]
    m = mission(tasks=tasks, velocity=0.3)
    ws = Workspace(build_problem(m))
    run = ws.evaluate(ws.problem.x0).result
    assert joint_law(m, run, 0) is not None  # a joint task has a law...
    assert _shape_trials(ws, ws.problem.x0, "a") == []  # ...but a fixed gain: no trial
    talos = mission_from_dict(talos_mission("reach", tasks=[reach_task([0.3, -0.3, 1.0])]))
    base = sequential_baseline(talos, simulator="fast")
    assert joint_law(talos, get_simulator("fast")(talos, base, talos.dt), 0) is None
