"""The lower bound on tEnd: its value on missions worked by hand, and that no schedule
found (baseline, search, polish, SLSQP, random feasible points) is shorter."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from support import ROOT, TWO_HANDS, _carry_mission, _pose_mission, joint_task, mission

from sotseq.jobs.optimize import optimize_mission
from sotseq.mission.model import load_mission
from sotseq.optimization import FEASIBILITY, Workspace, build_problem, perturb, solve
from sotseq.optimization.bound import _Kinematics, gain_caps, keeps_order, lower_bound
from sotseq.optimization.gradients import ExactGradient
from sotseq.scenes.fridge import fridge_mission_path
from sotseq.simulation.baseline import sequential_baseline

MISSIONS = {
    "two-hands": lambda: load_mission(TWO_HANDS),
    "11-task": lambda: load_mission(ROOT / "bench" / "talos_11_tasks.yaml"),
    "fridge": lambda: load_mission(fridge_mission_path()),
    "poses": _pose_mission,
    "carry": _carry_mission,
    "ur5 chain": lambda: mission([{"before": "a", "after": "b", "type": "end-begin"}]),
}


def _travel(m, joint, target, start=None, slack=0.0):
    """One joint's travel to within 0.01 of target: from q0 at rest, or from within
    ``slack`` of ``start`` (checked against a discrete run below)."""
    k = m.robot.joint_index(joint)
    kin = _Kinematics(m, gain_caps(m))
    at_rest = start is None
    origin = float(m.q0[k]) if at_rest else start
    return kin.joint_time(k, origin, target, slack, 0.01, at_rest=at_rest)


def _fastest_run(e0, eps, v, lam, dt, accel, rng, offset):
    """First instant |q − g| ≤ eps of the fastest run the stack allows (module docstring
    of bound.py), on a grid of Euler steps ≤ dt with random extra points: each step
    moves at min(v, λ e_n, a (t_n + 2 dt)) from rest at t = 0 (``accel``). Otherwise the
    interval starts ``offset`` of dt into a step that began at a larger error e_m, and
    that step's speed is the fastest that e_m allows: min(v, λ e_m), with
    e_m = e0 + offset dt · speed."""
    t, e, first = 0.0, e0, not accel
    while True:
        s = dt * (rng.uniform(0.05, 1.0) if rng.random() < 0.3 else 1.0)
        if first:
            grown = offset * dt * lam
            speed = v if lam * (e0 + offset * dt * v) >= v else lam * e0 / (1.0 - grown)
            s, first = dt * (1.0 - offset), False
        else:
            speed = min(v, lam * e, accel * (t + 2 * dt) if accel else np.inf)
        if e - s * speed <= eps:
            return t + (e - eps) / speed
        t, e = t + s, e - s * speed


@settings(max_examples=200, deadline=None)
@given(
    e0=st.floats(0.02, 1.5),
    eps=st.floats(1e-3, 0.05),
    v=st.floats(0.1, 3.0),
    dt=st.sampled_from([0.001, 0.005, 0.01]),
    accel=st.sampled_from([0.0, 2.0, 10.0, 50.0]),
    offset=st.floats(0.0, 0.999),
    seed=st.integers(0, 2**16),
)
def test_a_joint_travel_is_never_longer_than_the_fastest_discrete_run(
    e0, eps, v, dt, accel, offset, seed
):
    m = mission(velocity=0.3)
    kin = _Kinematics(m, gain_caps(m))
    k = m.robot.joint_index("shoulder_pan_joint")
    kin.v[k], kin.dt = v, dt
    kin.a[k] = accel if accel else np.inf
    kin.caps = (0.1 / dt,) * len(m.tasks)
    bound = kin.joint_time(k, e0, 0.0, 0.0, eps, at_rest=bool(accel))
    if e0 <= eps:
        assert bound == 0.0
        return
    fastest = _fastest_run(e0, eps, v, 0.1 / dt, dt, accel, np.random.default_rng(seed), offset)
    assert bound <= fastest * (1.0 + 1e-9)  # the run sums thousands of steps
    assert bound >= (e0 - eps) / v - 1e-12  # never below the plain velocity bound


def test_an_end_begin_chain_needs_both_travels_at_the_velocity_limits():
    m = mission([{"before": "a", "after": "b", "type": "end-begin"}], velocity=0.3)
    bound = lower_bound(m)
    expected = _travel(m, "shoulder_pan_joint", 0.8) + _travel(m, "elbow_joint", 0.6)
    assert bound.value == pytest.approx(expected, rel=1e-12)
    # each joint task alone on its joint: the gain bound adds the last part's decay
    speeds = _Kinematics(m).v
    plain = sum(
        (abs(m.q0[m.robot.joint_index(j)] - g) - 0.01) / speeds[m.robot.joint_index(j)]
        for j, g in (("shoulder_pan_joint", 0.8), ("elbow_joint", 0.6))
    )
    assert expected > plain + 0.1
    assert bound.uncapped[0] == pytest.approx(plain, rel=1e-12)
    base = sequential_baseline(m, simulator="fast")
    assert bound.for_schedule(m, base) == bound.value
    high = dataclasses.replace(base, lambda_f=np.full(len(m.tasks), 50.0))  # above 0.1/dt
    assert bound.for_schedule(m, high) == bound.uncapped[0]
    assert bound.any_order == pytest.approx(expected, rel=1e-12)  # no regulated relation
    assert bound.path[-1].startswith("tEnd ≥ tF:b")
    # without the relation the two tasks overlap: the longer travel alone
    alone = lower_bound(mission(velocity=0.3))
    longer = max(_travel(m, "shoulder_pan_joint", 0.8), _travel(m, "elbow_joint", 0.6))
    assert alone.value == pytest.approx(longer, rel=1e-12)


def test_regulated_relations_order_there_and_back_on_one_joint():
    tasks = [
        joint_task("there", "shoulder_pan_joint", 0.8),
        joint_task("mid", "elbow_joint", 0.3),
        joint_task("back", "shoulder_pan_joint", 0.0),
    ]
    rel = [
        {"before": "there", "after": "mid", "type": "regulated-begin"},
        {"before": "mid", "after": "back", "type": "regulated-begin"},
    ]
    m = mission(rel, tasks=tasks, velocity=0.3)
    bound = lower_bound(m)
    k = m.robot.joint_index("shoulder_pan_joint")
    v = 0.3 * m.robot.velocity_limits[k]
    there = _travel(m, "shoulder_pan_joint", 0.8)
    # in the paper's order (6b): q0 → within ε of 0.8, then back to within ε of 0
    back = _travel(m, "shoulder_pan_joint", 0.0, start=0.8, slack=0.01)
    assert back > (0.8 - 0.02) / v
    assert bound.value == pytest.approx(there + back, rel=1e-12)
    # in any order 'back' may come first; still, 'mid' enters once the shoulder is at
    # 0.8 (9), and the elbow moves only while 'mid' is in the stack (eq. 4)
    assert m.q0[k] == 0.0
    assert bound.any_order == pytest.approx(there + _travel(m, "elbow_joint", 0.3), rel=1e-12)
    assert bound.any_order < bound.value
    base = sequential_baseline(m, simulator="reference")
    assert keeps_order(m, base) and base.duration >= bound.value
    swapped = base.with_times(base.entry[::-1].copy(), base.removal[::-1].copy(), base.end)
    assert not keeps_order(m, swapped)
    assert bound.for_schedule(m, swapped) == bound.any_order


def test_no_velocity_limits_leave_only_the_orders():
    m = mission([{"before": "a", "after": "b", "type": "end-begin"}], velocity=False)
    assert lower_bound(m).value == 0.0


@pytest.mark.parametrize("name", ["gripper_left_base_link", "rgbd_link", "arm_right_4_link"])
def test_frame_speed_bounds_every_jacobian_at_random_configurations(name, rng):
    m = MISSIONS["11-task"]()
    kin = _Kinematics(m)
    fid = m.robot.frame_id(name)
    linear, angular = kin.frame_speeds(fid)
    model, data = m.robot.model, m.robot.create_data()
    worst_v = worst_w = 0.0
    for _ in range(200):
        q = rng.uniform(m.robot.lower_limits, m.robot.upper_limits)
        qd = kin.v * rng.choice([-1.0, 1.0], size=model.nv)
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
        worst_v = max(worst_v, float(np.linalg.norm(J[:3] @ qd)))
        worst_w = max(worst_w, float(np.linalg.norm(J[3:] @ qd)))
    assert 0 < worst_v <= linear and 0 < worst_w <= angular


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n == "fridge" else n for n in MISSIONS]
)
def test_the_baseline_and_random_feasible_points_are_never_shorter(name):
    m = MISSIONS[name]()
    bound = lower_bound(m)
    assert 0.0 <= bound.any_order <= bound.value
    base = sequential_baseline(m, simulator="fast")
    assert keeps_order(m, base) and base.duration >= bound.value
    problem = build_problem(m, start=base)
    ws = Workspace(problem)
    rng = np.random.default_rng(3)
    feasible = 0
    for k in range(8):  # random starts: slower, or the baseline slowed down, gains moved
        if k % 2:
            x = perturb(problem, rng, slower=True)
        else:
            x = problem.time_scaled(problem.x0, rng.uniform(1.0, 1.5))
            for i, var in enumerate(problem.variable_names):
                if var.startswith(("lambda", "beta")):
                    x[i] *= rng.uniform(0.97, 1.03)
            x[problem.end_index] = np.max(problem.schedule(x).removal)
        ev = ws.evaluate(x)
        if ev.max_violation <= FEASIBILITY:
            feasible += 1
            assert ev.schedule.duration >= bound.for_schedule(m, ev.schedule) - 1e-9
    # the pose mission's baseline breaks a joint limit: no feasible point to test there
    assert feasible > 0 or ws.evaluate(problem.x0).max_violation > FEASIBILITY


@pytest.mark.slow  # four optimizations
def test_search_polish_and_slsqp_are_never_shorter_than_the_bound(tmp_path):
    for name in ("ur5 chain", "two-hands"):
        m = MISSIONS[name]()
        bound = lower_bound(m)
        out = optimize_mission(
            m, tmp_path / name, max_iter=4, workers=1, progress=None, log=lambda _m: None
        )
        s = out.result.schedule
        polish = out.summary["polish"]
        assert polish["tried"] and out.verification["passed"]
        # the polish never costs the search's (verified) result
        assert s.duration <= polish["start"] + 1e-12
        assert polish["kept"] == (s.duration < polish["start"])
        assert s.duration >= bound.for_schedule(m, s)
        assert out.summary["lower_bound"] == bound.for_schedule(m, s)
        assert out.summary["gap"] == pytest.approx(s.duration / out.summary["lower_bound"])
        problem = build_problem(m)
        grad = ExactGradient(workers=1)
        try:
            r = solve(problem, gradient=grad, method="slsqp", max_iter=15)
        finally:
            grad.close()
        assert r.feasible and r.schedule.duration >= bound.for_schedule(m, r.schedule)
