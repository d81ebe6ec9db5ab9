"""The true world of a run made towards sensed objects (sotseq.execution.truth)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from sotseq.execution.execute import Plan, execute
from sotseq.execution.truth import true_result
from sotseq.scene.perturb import World, apply_world
from sotseq.simulation.compiled import simulate_fast


@pytest.fixture(scope="module")
def door_run(every_task_mission):
    """The every-task mission (a can carried, a door turned by its handle) and its run."""
    mission, sched = every_task_mission
    return mission, sched, simulate_fast(mission, sched)


def _column(mission, name):
    return [o.name for o in mission.objects if o.hinge is not None].index(name)


def test_zero_noise_replays_the_simulators_own_scene(door_run):
    """With a zero error the replay of the door along q(t) is the simulator's scene."""
    mission, _, run = door_run
    world = World(sensed={"door": np.zeros(3)})
    true = true_result(run, mission, world)
    np.testing.assert_allclose(true.object_poses, run.object_poses, atol=1e-9)
    np.testing.assert_allclose(true.hinge_angles, run.hinge_angles, atol=1e-9)
    np.testing.assert_allclose(true.grasp_gap, run.grasp_gap, atol=1e-9)
    assert np.ptp(run.hinge_angles[:, _column(mission, "door")]) > 0.1  # the door did turn


def test_a_wrongly_sensed_door_turns_about_its_true_hinge(door_run):
    """Sensed 1 cm off: the true door starts 1 cm from the sensed one, turns about the
    true hinge as far as the hand turns it, and the hand leaves the true door's circle."""
    mission, sched, _ = door_run
    d = np.array([0.01, 0.0, 0.0])
    world = World(sensed={"door": d})
    sensed = apply_world(mission, world, sensed=True)
    truth = apply_world(mission, world)
    run = simulate_fast(sensed, sched)
    true = true_result(run, truth, world)
    names = [o.name for o in mission.objects]
    door, handle, can = names.index("door"), names.index("handle"), names.index("can")
    col = _column(mission, "door")
    # before any grasp: every door part sits at its true pose, 1 cm from the sensed one
    for k in (door, handle):
        np.testing.assert_allclose(
            true.object_poses[0, k, :3, 3], run.object_poses[0, k, :3, 3] - d, atol=1e-12
        )
    # at every point the true door is its initial pose turned about the true hinge
    hinge = truth.object("door").hinge
    p0 = truth.object("door").pose.translation
    for n in range(0, run.t.size, 25):
        theta = true.hinge_angles[n, col]
        c, s = np.cos(theta), np.sin(theta)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # the axis is +z
        expected = hinge.point + R @ (p0 - hinge.point)
        np.testing.assert_allclose(true.object_poses[n, door, :3, 3], expected, atol=1e-9)
    # the true angle follows the hand: close to the sensed one, not equal
    turned = np.abs(run.hinge_angles[:, col]) > 0.2
    assert turned.any()
    diff = np.abs(true.hinge_angles[turned, col] - run.hinge_angles[turned, col])
    assert 0 < diff.max() < 0.1
    # the gap is the hand's distance to the true door's circle (Pinocchio's kinematics)
    robot = truth.robot
    fid = robot.model.getFrameId(truth.object("door").attach.frame)
    data = robot.model.createData()

    def hand(q):
        pin.framesForwardKinematics(robot.model, data, q)
        return data.oMf[fid].translation.copy()

    held = np.flatnonzero(true.grasp_gap[:, col] > 0)
    assert held.size
    t_grasp = run.regulation[truth.task_index(truth.object("door").attach.start[0])]
    n0 = int(np.searchsorted(run.t, t_grasp))
    s = (t_grasp - run.t[n0 - 1]) / (run.t[n0] - run.t[n0 - 1])
    r0 = hand(run.q[n0 - 1] + s * (run.q[n0] - run.q[n0 - 1])) - hinge.point
    for n in held[::10]:
        r = hand(run.q[n]) - hinge.point
        gap = np.hypot(np.hypot(*r[:2]) - np.hypot(*r0[:2]), r[2] - r0[2])
        assert true.grasp_gap[n, col] == pytest.approx(gap, abs=1e-9)
    # and differs from the sensed model's gap
    assert np.abs(true.grasp_gap[:, col] - run.grasp_gap[:, col]).max() > 1e-3
    # the can is not fixed to the door: untouched
    np.testing.assert_array_equal(true.object_poses[:, can], run.object_poses[:, can])


def test_execution_with_door_noise_judges_the_true_door(every_task_mission):
    """Noise on the door: its grasp (by the relative task to its handle) is checked
    against the true handle, regulated in the sensed world, missed in the true one."""
    mission, sched = every_task_mission
    plan = Plan(mission, sched)

    def door_grasp(d):
        ex = execute(plan, World(sensed={"door": np.array([0.0, d, 0.0])}), "time")
        (grasp,) = [g for g in ex.grasps if g["object"] == "door"]
        return ex, grasp

    _, exact = door_grasp(0.0)
    assert exact["task"] == "reach_handle" and exact["error"] <= exact["tolerance"] + 1e-9
    ex, off = door_grasp(0.02)
    assert off["error"] > off["tolerance"] + 0.005
    assert any(f.cause == "grasp" and "door" in f.detail for f in ex.failures)
