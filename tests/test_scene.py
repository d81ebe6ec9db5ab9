"""World objects: carried objects follow the hand, hinged ones turn with it; Jacobians."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from support import talos_mission

from sotseq.constraints.evaluate import evaluate_constraints
from sotseq.mission.model import mission_from_dict
from sotseq.robot.configuration import Configuration
from sotseq.scene.model import ObjectFrame, Scene
from sotseq.schedule.model import mission_schedule
from sotseq.simulation.instantiate import resolve_frame
from sotseq.simulation.reference import simulate
from sotseq.tasks.hinge import HingeTask

LEFT, RIGHT = "gripper_left_base_link", "gripper_right_base_link"
HINGE_POINT = np.array([0.133, -0.138, 0.8])  # 0.3 m from the right hand, axis z
AXIS = np.array([0.0, 0.0, 1.0])


def scene_mission() -> dict:
    return talos_mission(
        "scene",
        objects=[
            {
                "name": "can",
                "shape": {"cylinder": [0.03, 0.12]},
                "pose": {"position": [0.16, 0.45, 0.76], "rpy": [0.1, 0.0, 0.3]},
                "frames": {"grasp": {"position": [0.0, 0.0, 0.04], "rpy": [0.0, 0.2, 0.0]}},
                "attach": {"frame": LEFT, "from": "lift.entry"},
            },
            {
                "name": "door",
                "shape": {"box": [0.02, 0.35, 0.6]},
                "pose": {"position": [0.14, -0.29, 0.8], "rpy": [0.0, 0.0, 0.05]},
                "hinge": {
                    "axis": AXIS.tolist(),
                    "point": HINGE_POINT.tolist(),
                    "range": [-0.2, 1.6],
                },
                "attach": {"frame": RIGHT, "from": "open.entry", "until": "open.removal"},
            },
            {
                "name": "handle",
                "shape": {"capsule": [0.01, 0.1]},
                "pose": {"position": [0.12, -0.43, 0.8]},
                "parent": "door",
                "frames": {"grip": {"position": [-0.02, 0.0, 0.0]}},
            },
            {
                "name": "cup",
                "shape": {"cylinder": [0.04, 0.1]},
                "pose": {"position": [0.25, -0.3, 0.85]},
                "frames": {"rim": {"position": [0.0, 0.0, 0.05]}},
            },
        ],
        tasks=[
            {
                "name": "open",
                "type": "hinge",
                "object": "door",
                "target": 0.3,
                "gain": 2.0,
                "schedule": {"entry": 0.0, "removal": 1.2},
            },
            {
                "name": "lift",
                "type": "position",
                "frame": LEFT,
                "target": {"position": [0.2, 0.45, 0.9]},
                "tolerance": 0.005,
                "gain": 2.0,
                "schedule": {"entry": 0.3, "removal": 2.0},
            },
            {
                "name": "to_cup",
                "type": "position",
                "frame": RIGHT,
                "target": {"frame": "cup.rim"},
                "tolerance": 0.005,
                "gain": 2.0,
                "schedule": {"entry": 1.2, "removal": 2.0},
            },
        ],
    )


@pytest.fixture(scope="module")
def mission():
    return mission_from_dict(scene_mission())


@pytest.fixture(scope="module")
def run(mission):
    return simulate(mission, mission_schedule(mission))


def hand(mission, q, frame):
    conf = Configuration(mission.robot, q)
    return conf.frame_placement(mission.robot.frame_id(frame)).copy()


def pose_index(mission, name):
    return [o.name for o in mission.objects].index(name)


# -- carried and hinged objects over a run --------------------------------------------------


def test_a_carried_object_is_still_before_its_grasp_and_then_follows_the_hand(mission, run):
    """T_can(t) = T_hand(t) · T_offset, with T_offset = T_hand(t_grasp)⁻¹ · T_can(0)."""
    k = pose_index(mission, "can")
    grasp = run.entry_index[mission.task_index("lift")]
    pose0 = mission.object("can").pose
    for n in range(grasp + 1):
        np.testing.assert_allclose(run.object_poses[n, k], pose0.homogeneous, atol=1e-14)
    offset = hand(mission, run.q[grasp], LEFT).inverse() * pose0
    for n in range(grasp, run.t.size, 17):
        expected = hand(mission, run.q[n], LEFT) * offset
        np.testing.assert_allclose(run.object_poses[n, k], expected.homogeneous, atol=1e-12)
    moved = np.linalg.norm(run.object_poses[-1, k, :3, 3] - pose0.translation)
    assert moved > 0.05  # the hand did carry it


def independent_hinge_angle(p_hand, p_grasp):
    """Angle about AXIS from the grasp radius to the current radius (atan2)."""
    u0 = p_grasp - HINGE_POINT
    u0 = u0 - (AXIS @ u0) * AXIS
    r = p_hand - HINGE_POINT
    r = r - (AXIS @ r) * AXIS
    return math.atan2(float(np.cross(u0, r) @ AXIS), float(u0 @ r))


def test_a_held_hinged_object_turns_so_that_its_grasp_point_follows_the_hand(mission, run):
    door, handle = pose_index(mission, "door"), pose_index(mission, "handle")
    removal = run.removal_index[mission.task_index("open")]
    p_grasp = hand(mission, run.q[0], RIGHT).translation
    spec = mission.object("door")
    for n in range(0, removal + 1, 11):
        theta = independent_hinge_angle(hand(mission, run.q[n], RIGHT).translation, p_grasp)
        assert run.hinge_angles[n, 0] == pytest.approx(theta, abs=1e-12)
        R = pin.exp3(AXIS * theta)
        expected = pin.SE3(
            R @ spec.pose.rotation, HINGE_POINT + R @ (spec.pose.translation - HINGE_POINT)
        )
        np.testing.assert_allclose(run.object_poses[n, door], expected.homogeneous, atol=1e-12)
        # the handle is rigidly fixed to the door (poses are given in the world at t = 0)
        rigid = expected * spec.pose.inverse() * mission.object("handle").pose
        np.testing.assert_allclose(run.object_poses[n, handle], rigid.homogeneous, atol=1e-12)
    assert 0.2 < run.hinge_angles[removal, 0] < 0.31  # the hinge task turns it to 0.3 rad


def test_a_released_object_stays_where_it_was_let_go(mission, run):
    door = pose_index(mission, "door")
    removal = run.removal_index[mission.task_index("open")]
    after = slice(removal, None)
    np.testing.assert_allclose(run.hinge_angles[after, 0], run.hinge_angles[removal, 0], atol=1e-14)
    np.testing.assert_allclose(
        run.object_poses[after, door],
        np.broadcast_to(run.object_poses[removal, door], run.object_poses[after, door].shape),
        atol=1e-14,
    )
    # while the hand goes on to the cup
    moved = (
        hand(mission, run.q[-1], RIGHT).translation
        - hand(mission, run.q[removal], RIGHT).translation
    )
    assert np.linalg.norm(moved) > 0.02


def test_grasp_gap_is_recorded_while_held_and_zero_after_release(mission, run):
    removal = run.removal_index[mission.task_index("open")]
    assert np.all(run.grasp_gap[: removal + 1, 0] < 0.01)  # the hinge task keeps ρ, z
    assert np.all(run.grasp_gap[removal + 1 :, 0] == 0.0)
    names = {c.name for c in evaluate_constraints(mission, run)}
    assert {"hinge_range:door", "grasp_gap:door", "grasp_gap:door@open"} <= names


def test_a_target_on_an_object_frame_is_tracked(mission, run):
    """to_cup's target {frame: cup.rim}: ‖e‖ is the hand's distance to the rim."""
    k = mission.task_index("to_cup")
    rim = mission.object("cup").pose * mission.object("cup").frames["rim"]
    for n in (0, run.t.size // 2, run.t.size - 1):
        d = np.linalg.norm(hand(mission, run.q[n], RIGHT).translation - rim.translation)
        assert run.errors[n, k] == pytest.approx(d, abs=1e-12)
    assert run.errors[-1, k] < 0.5 * run.errors[run.entry_index[k], k]


# -- Jacobians against central finite differences ------------------------------------------


@pytest.fixture(scope="module")
def held_state(mission):
    """Both the can and the door grasped at q0."""
    state = Scene(mission).new_state()
    conf = Configuration(mission.robot, mission.q0)
    state.attach("can", conf)
    state.attach("door", conf)
    return state


def numerical_frame_jacobian(frame, conf, q, h=1e-6):
    nv = q.size
    J = np.zeros((6, nv))
    for i in range(nv):
        dq = np.zeros(nv)
        dq[i] = h
        conf.update(q + dq)
        plus = frame.placement(conf).copy()
        conf.update(q - dq)
        minus = frame.placement(conf).copy()
        J[:3, i] = (plus.translation - minus.translation) / (2 * h)
        J[3:, i] = pin.log3(plus.rotation @ minus.rotation.T) / (2 * h)  # world axes
    conf.update(q)
    return J


@pytest.mark.parametrize("name", ["can", "can.grasp", "door", "handle", "handle.grip"])
def test_object_frame_jacobians_match_central_finite_differences(mission, held_state, rng, name):
    frame = resolve_frame(mission, held_state, name)
    assert isinstance(frame, ObjectFrame)
    q = mission.q0 + rng.uniform(-0.05, 0.05, mission.robot.nq)
    conf = Configuration(mission.robot, q)
    J = frame.jacobian(conf)
    assert np.linalg.norm(J) > 0.1  # held: it moves with the arm
    np.testing.assert_allclose(J, numerical_frame_jacobian(frame, conf, q), atol=1e-6)


def test_an_object_that_is_not_held_has_a_fixed_placement_and_zero_jacobian(
    mission, held_state, rng
):
    frame = ObjectFrame(held_state, "cup", "rim")
    q = mission.q0 + rng.uniform(-0.1, 0.1, mission.robot.nq)
    conf = Configuration(mission.robot, q)
    assert np.all(frame.jacobian(conf) == 0)
    expected = mission.object("cup").pose * mission.object("cup").frames["rim"]
    np.testing.assert_allclose(frame.placement(conf).homogeneous, expected.homogeneous)


def test_hinge_task_jacobian_matches_central_finite_differences(mission, held_state, rng):
    task = HingeTask(held_state, "door", 1.4, "open")
    q = mission.q0 + rng.uniform(-0.05, 0.05, mission.robot.nq)
    conf = Configuration(mission.robot, q)
    e, J = task.compute(conf)
    h = 1e-6
    Jn = np.zeros_like(J)
    for i in range(q.size):
        dq = np.zeros(q.size)
        dq[i] = h
        conf.update(q + dq)
        ep = task.error(conf)
        conf.update(q - dq)
        em = task.error(conf)
        Jn[:, i] = (ep - em) / (2 * h)
    np.testing.assert_allclose(J, Jn, atol=1e-6)
    assert e[0] == pytest.approx(
        held_state.hinge_angle("door", Configuration(mission.robot, q)) - 1.4
    )
