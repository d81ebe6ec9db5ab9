"""The Stack of Tasks realizes each task without disturbing those above it, eq. (4)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from sotseq.control.gain import AdaptiveGain
from sotseq.control.stack import Stack, hierarchical_solve, pinv
from sotseq.errors import StackError
from sotseq.robot.configuration import Configuration
from sotseq.tasks import JointTask, PoseTask, PositionTask, PostureTask, RobotFrame


@pytest.mark.parametrize("dims", [(2, 3), (3, 2, 4), (6, 6, 5)])
def test_feasible_tasks_are_realized_exactly_on_random_jacobians(dims, rng):
    nv = 20
    Js = [rng.normal(size=(m, nv)) for m in dims]
    refs = [rng.normal(size=m) for m in dims]
    qd = hierarchical_solve(Js, refs)
    for J, ref in zip(Js, refs, strict=True):
        np.testing.assert_allclose(J @ qd, ref, atol=1e-9)


def test_a_lower_priority_task_never_changes_what_a_higher_one_gets(rng):
    nv = 7
    J1, r1 = rng.normal(size=(4, nv)), rng.normal(size=4)
    J2, r2 = rng.normal(size=(5, nv)), rng.normal(size=5)  # conflicts: 4 + 5 > 7
    qd1 = hierarchical_solve([J1], [r1])
    qd12 = hierarchical_solve([J1, J2], [r1, r2])
    np.testing.assert_allclose(J1 @ qd12, r1, atol=1e-9)
    np.testing.assert_allclose(J1 @ qd12, J1 @ qd1, atol=1e-9)
    # the second task gets the least-squares best within the null space of the first
    N = np.eye(nv) - pinv(J1) @ J1
    z = np.linalg.lstsq(J2 @ N, r2 - J2 @ qd1, rcond=None)[0]
    best = np.linalg.norm(J2 @ (qd1 + N @ z) - r2)
    assert np.linalg.norm(J2 @ qd12 - r2) <= best + 1e-9


def test_damped_velocity_term_keeps_priorities_with_exact_projector(rng):
    nv = 7
    J1, r1 = rng.normal(size=(3, nv)), rng.normal(size=3)
    J2, r2 = rng.normal(size=(6, nv)), rng.normal(size=6)
    qd = hierarchical_solve([J1, J2], [r1, r2], damping=1e-4)
    np.testing.assert_allclose(J1 @ qd, r1, atol=1e-5)


def _talos_stack(talos, q0):
    conf = Configuration(talos, q0)
    left = RobotFrame(talos, "gripper_left_base_link")
    right = RobotFrame(talos, "gripper_right_base_link")
    tl = left.placement(conf)
    tr = right.placement(conf)
    tasks = [
        PoseTask(left, pin.SE3(tl.rotation, tl.translation + [0.1, 0.05, 0.05]), "left"),
        PositionTask(right, tr.translation + [0.05, -0.1, 0.1], "right"),
        JointTask(talos, ["gripper_left_joint"], [-0.5], "grip"),
        PostureTask(talos, talos.q_reference, "posture"),
    ]
    return conf, tasks


def test_talos_stack_realizes_feasible_tasks_and_posture_is_lowest(talos):
    conf, tasks = _talos_stack(talos, talos.q_reference)
    stack = Stack()
    for task in tasks:
        stack.add(task, AdaptiveGain.constant(1.0))
    qd = stack.solve(conf)
    _, jacobians, refs = stack.references(conf)
    for J, ref, name in zip(jacobians[:3], refs[:3], stack.names, strict=False):
        np.testing.assert_allclose(J @ qd, ref, atol=1e-8, err_msg=name)
    # removing the lowest task leaves what the others get unchanged
    stack.remove("posture")
    qd3 = stack.solve(conf)
    for J in jacobians[:3]:
        np.testing.assert_allclose(J @ qd3, J @ qd, atol=1e-8)


def test_add_remove_swap_equal_a_stack_built_afresh(talos):
    conf, tasks = _talos_stack(talos, talos.q_reference)
    g = AdaptiveGain(0.5, 2.0, 3.0)
    edited = Stack()
    for task in tasks:
        edited.add(task, g)
    edited.swap("left", "right")
    removed = edited.remove("grip")
    edited.add(removed, g, priority=0)
    fresh = Stack()
    for i in (2, 1, 0, 3):
        fresh.add(tasks[i], g)
    assert edited.names == fresh.names == ["grip", "right", "left", "posture"]
    np.testing.assert_allclose(edited.solve(conf), fresh.solve(conf), atol=1e-12)
    with pytest.raises(StackError, match="in the stack: grip, right"):
        edited.remove("nope")
    with pytest.raises(StackError, match="already"):
        edited.add(tasks[0], g)


def _integrate(talos, task, gain, dt=1e-3, steps=1500):
    conf = Configuration(talos, talos.q_reference)
    stack = Stack()
    stack.add(task, gain)
    norms = []
    q = conf.q.copy()
    for _ in range(steps):
        norms.append(np.linalg.norm(task.error(conf)))
        q = q + dt * stack.solve(conf)
        conf.update(q)
    return np.array(norms), dt


def test_constant_gain_decreases_the_error_exponentially(talos):
    hand = RobotFrame(talos, "gripper_right_base_link")
    p0 = hand.placement(Configuration(talos, talos.q_reference)).translation
    task = PositionTask(hand, p0 + [0.05, 0.0, 0.05])
    lam = 2.0
    norms, dt = _integrate(talos, task, AdaptiveGain.constant(lam))
    t = dt * np.arange(norms.size)
    np.testing.assert_allclose(norms, norms[0] * np.exp(-lam * t), rtol=2e-2, atol=1e-6)


def test_adaptive_gain_follows_eq5(talos):
    hand = RobotFrame(talos, "gripper_right_base_link")
    p0 = hand.placement(Configuration(talos, talos.q_reference)).translation
    task = PositionTask(hand, p0 + [0.05, 0.0, 0.05])
    gain = AdaptiveGain(0.5, 4.0, 30.0)
    norms, dt = _integrate(talos, task, gain)
    # d‖e‖/dt = −λ(‖e‖)‖e‖: integrate that scalar law and compare
    ref = [norms[0]]
    for _ in range(norms.size - 1):
        ref.append(ref[-1] - dt * gain(ref[-1]) * ref[-1])
    np.testing.assert_allclose(norms, ref, rtol=2e-2, atol=1e-6)
    # faster than the constant gain at infinity, slower than the one at regulation
    const, _ = _integrate(talos, task, AdaptiveGain.constant(0.5), steps=400)
    assert norms[399] < const[399]
