"""Robot loading by name and URDF, locked joints, limits, frames and geometry."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from sotseq.errors import FrameNotFound, JointNotFound, ModelDataMissing, RobotNotFound
from sotseq.robot.model import example_robot_data_dir, load_robot


@pytest.mark.parametrize(("name", "nq"), [("talos", 32), ("panda", 9), ("ur5", 6)])
def test_robots_load_by_name(name, nq):
    robot = load_robot(name)
    assert robot.nq == robot.nv == nq
    assert robot.urdf_path.is_file()
    assert np.all(robot.lower_limits <= robot.upper_limits)
    assert np.all(robot.velocity_limits > 0)


def test_locked_legs_give_the_20_dof_upper_body(talos):
    assert talos.nq == 20
    assert not any(n.startswith("leg") for n in talos.joint_names)
    assert talos.locked_joints["leg_left_4_joint"] == pytest.approx(0.859395)


def test_locked_joints_at_given_values_match_the_full_model():
    full = load_robot("talos")
    locked = {n: 0.1 for n in full.joint_names if n.startswith("leg")}
    reduced = load_robot("talos", locked)
    q_full = full.q_reference.copy()
    for n, v in locked.items():
        q_full[full.joint_index(n)] = v
    q_red = reduced.q_reference
    d_full, d_red = full.create_data(), reduced.create_data()
    pin.framesForwardKinematics(full.model, d_full, q_full)
    pin.framesForwardKinematics(reduced.model, d_red, q_red)
    for frame in ("gripper_left_base_link", "rgbd_link", "leg_left_6_link"):
        a = d_full.oMf[full.frame_id(frame)]
        b = d_red.oMf[reduced.frame_id(frame)]
        assert np.allclose(a.homogeneous, b.homogeneous, atol=1e-12)


def test_load_from_urdf_path_equals_load_by_name():
    by_name = load_robot("ur5")
    by_path = load_robot(by_name.urdf_path)
    assert by_path.joint_names == by_name.joint_names


def test_collision_geometry_is_attached_to_links(talos):
    geom = talos.collision_model
    assert geom.ngeoms > 20
    ids = talos.link_geometries("arm_left_7_link")
    assert ids and all(
        geom.geometryObjects[i].parentFrame == talos.frame_id("arm_left_7_link") for i in ids
    )


def test_unknown_names_raise_errors_listing_valid_names(talos):
    with pytest.raises(RobotNotFound, match="panda, talos"):
        load_robot("hrp2")
    with pytest.raises(FrameNotFound, match="gripper_left_base_link") as exc:
        talos.frame_id("left_hand")
    assert "gripper_left_base_link" in exc.value.valid
    with pytest.raises(JointNotFound, match="arm_left_1_joint"):
        talos.joint_index("arm_left_8_joint")
    with pytest.raises(JointNotFound):
        load_robot("talos", ["leg_middle_joint"])


def test_missing_example_robot_data_is_reported_clearly(monkeypatch, tmp_path):
    monkeypatch.setattr("sys.path", [str(tmp_path)])
    monkeypatch.setattr("sys.prefix", str(tmp_path))
    monkeypatch.delenv("EXAMPLE_ROBOT_DATA_DIR", raising=False)
    with pytest.raises(ModelDataMissing, match="pip install example-robot-data"):
        example_robot_data_dir()
