"""The compiled kinematics (sotseq.robot.kinematics) against Pinocchio."""

from __future__ import annotations

from collections.abc import Callable
from functools import cache

import numpy as np
import pinocchio as pin
import pytest
from numba import njit

from sotseq.errors import SotseqError
from sotseq.robot.kinematics import (
    KinematicTree,
    build_tree,
    compute_frame_jacobian,
    compute_frame_placement,
    forward_kinematics,
    frame_jacobian,
    frame_placement,
    jlog3,
    log3,
    placements,
    point_jacobian,
)
from sotseq.robot.model import RobotModel, load_robot

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations

TOL = 1e-10
N_CONFIGS = 20


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


class _Chain:
    """A synthetic chain with every supported joint type and random placements."""

    def __init__(self) -> None:
        rng = np.random.default_rng(7)
        model = pin.Model()
        joints = [
            pin.JointModelRX(),
            pin.JointModelRY(),
            pin.JointModelRZ(),
            pin.JointModelRevoluteUnaligned(_unit(rng)),
            pin.JointModelPX(),
            pin.JointModelPY(),
            pin.JointModelPZ(),
            pin.JointModelPrismaticUnaligned(_unit(rng)),
            pin.JointModelRevoluteUnaligned(np.array([0.0, 0.0, -1.0])),
        ]
        parent = 0
        for k, joint in enumerate(joints):
            placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
            # Branch once so the tree is not a single chain.
            jparent = 2 if k == 6 else parent
            parent = model.addJoint(jparent, joint, placement, f"j{k}")
            joint_frame = model.addJointFrame(parent)
            model.addBodyFrame(
                f"b{k}",
                parent,
                pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3)),
                joint_frame,
            )
        model.addFrame(pin.Frame("world_fixed", 0, 0, pin.SE3.Random(), pin.FrameType.OP_FRAME))
        self.model = model
        self.name = "chain"

    def random_configuration(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(-3.0, 3.0, size=self.model.nq)


@cache
def _robot(name: str) -> RobotModel | _Chain:
    if name == "talos":
        full = load_robot("talos")
        return load_robot("talos", [n for n in full.joint_names if n.startswith("leg")])
    if name == "chain":
        return _Chain()
    return load_robot(name)


ROBOTS = ["talos", "panda", "chain"]

#: Frames that must be among those checked (grippers, hands, heads, tool points).
KEY_FRAMES = {
    "talos": [
        "gripper_left_base_link",
        "gripper_right_base_link",
        "gripper_left_fingertip_3_link",
        "wrist_left_ft_tool_link",
        "wrist_right_ft_tool_link",
        "head_2_link",
        "rgbd_rgb_optical_frame",
        "arm_left_7_link",
        "arm_right_7_link",
        "torso_2_link",
        "imu_link",
        "base_link",
        "universe",
    ],
    "panda": [
        "panda_hand",
        "panda_hand_tcp",
        "panda_leftfinger",
        "panda_rightfinger",
        "panda_link8",
        "panda_link0",
    ],
    "chain": ["b8", "b7", "world_fixed"],
}


def _configs(robot: RobotModel | _Chain, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [robot.random_configuration(rng) for _ in range(N_CONFIGS)]


def _fk(tree: KinematicTree, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    oR = np.empty((tree.njoints, 3, 3))
    op = np.empty((tree.njoints, 3))
    forward_kinematics(
        tree.parents,
        tree.placement_rotation,
        tree.placement_translation,
        tree.axis,
        tree.is_prismatic,
        tree.idx_q,
        q,
        oR,
        op,
    )
    return oR, op


def _frames_to_check(model: pin.Model, name: str) -> list[int]:
    fids = list(range(model.nframes))  # every frame: a superset of any sample
    for fname in KEY_FRAMES[name]:
        assert model.existFrame(fname), fname
    assert len(fids) >= 15 or name == "chain"
    return fids


@pytest.mark.parametrize("name", ROBOTS)
def test_tree_layout(name: str) -> None:
    model = _robot(name).model
    tree = build_tree(model)
    assert tree.njoints == model.njoints and tree.nframes == model.nframes
    assert tree.nq == model.nq and tree.nv == model.nv
    np.testing.assert_array_equal(tree.parents, np.asarray(model.parents))
    np.testing.assert_allclose(np.linalg.norm(tree.axis[1:], axis=1), 1.0, atol=1e-15)
    assert tree.parents.dtype == np.int64 and tree.idx_v.dtype == np.int64
    assert tree.axis.flags.c_contiguous and not tree.axis.flags.writeable
    for j in range(1, model.njoints):
        assert tree.idx_q[j] == model.joints[j].idx_q
        assert tree.idx_v[j] == model.joints[j].idx_v
    if name == "talos":
        assert model.nv == 20


@pytest.mark.parametrize("name", ROBOTS)
def test_joint_and_frame_placements(name: str) -> None:
    robot = _robot(name)
    model = robot.model
    data = model.createData()
    tree = build_tree(model)
    fids = _frames_to_check(model, name)
    for q in _configs(robot, 1):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        oR, op = _fk(tree, q)
        for j in range(model.njoints):
            np.testing.assert_allclose(oR[j], data.oMi[j].rotation, rtol=0, atol=TOL)
            np.testing.assert_allclose(op[j], data.oMi[j].translation, rtol=0, atol=TOL)
        for fid in fids:
            R, p = frame_placement(
                tree.frame_parent, tree.frame_rotation, tree.frame_translation, oR, op, fid
            )
            np.testing.assert_allclose(R, data.oMf[fid].rotation, rtol=0, atol=TOL)
            np.testing.assert_allclose(p, data.oMf[fid].translation, rtol=0, atol=TOL)


@pytest.mark.parametrize("name", ROBOTS)
def test_frame_jacobians(name: str) -> None:
    robot = _robot(name)
    model = robot.model
    data = model.createData()
    tree = build_tree(model)
    fids = _frames_to_check(model, name)
    J = np.full((6, model.nv), np.nan)  # must be fully overwritten
    for q in _configs(robot, 2):
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        oR, op = _fk(tree, q)
        for fid in fids:
            frame_jacobian(
                tree.parents,
                tree.axis,
                tree.is_prismatic,
                tree.idx_v,
                tree.frame_parent,
                tree.frame_translation,
                oR,
                op,
                fid,
                J,
            )
            expected = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(
                J, expected, rtol=0, atol=TOL, err_msg=model.frames[fid].name
            )


@pytest.mark.parametrize("name", ROBOTS)
def test_python_wrappers(name: str) -> None:
    robot = _robot(name)
    model = robot.model
    data = model.createData()
    tree = build_tree(model)
    q = _configs(robot, 3)[0]
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    _oR, op = placements(tree, q)
    np.testing.assert_allclose(op[-1], data.oMi[model.njoints - 1].translation, atol=TOL)
    fid = model.getFrameId(KEY_FRAMES[name][0])
    R, p = compute_frame_placement(tree, q, fid)
    np.testing.assert_allclose(R, data.oMf[fid].rotation, rtol=0, atol=TOL)
    np.testing.assert_allclose(p, data.oMf[fid].translation, rtol=0, atol=TOL)
    np.testing.assert_allclose(
        compute_frame_jacobian(tree, q, fid),
        pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED),
        rtol=0,
        atol=TOL,
    )
    with pytest.raises(SotseqError):
        placements(tree, q[:-1])
    with pytest.raises(SotseqError):
        compute_frame_jacobian(tree, q, model.nframes)


@njit(cache=False)
def _kernel(
    parents: np.ndarray,
    rot: np.ndarray,
    trans: np.ndarray,
    axis: np.ndarray,
    prismatic: np.ndarray,
    idx_q: np.ndarray,
    idx_v: np.ndarray,
    fparent: np.ndarray,
    frot: np.ndarray,
    ftrans: np.ndarray,
    q: np.ndarray,
    fid: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A stand-in for a simulation kernel: FK, a frame Jacobian and its log, all in njit."""
    nj = parents.shape[0]
    oR = np.empty((nj, 3, 3))
    op = np.empty((nj, 3))
    forward_kinematics(parents, rot, trans, axis, prismatic, idx_q, q, oR, op)
    J = np.empty((6, q.shape[0]))
    frame_jacobian(parents, axis, prismatic, idx_v, fparent, ftrans, oR, op, fid, J)
    R, p = frame_placement(fparent, frot, ftrans, oR, op, fid)
    w = log3(R)
    return p, w, jlog3(w) @ np.ascontiguousarray(J[3:, :])


def test_callable_from_njit() -> None:
    robot = _robot("panda")
    model = robot.model
    data = model.createData()
    tree = build_tree(model)
    q = _configs(robot, 4)[0]
    fid = model.getFrameId("panda_hand_tcp")
    p, w, Jw = _kernel(
        tree.parents,
        tree.placement_rotation,
        tree.placement_translation,
        tree.axis,
        tree.is_prismatic,
        tree.idx_q,
        tree.idx_v,
        tree.frame_parent,
        tree.frame_rotation,
        tree.frame_translation,
        q,
        fid,
    )
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    M = data.oMf[fid]
    np.testing.assert_allclose(p, M.translation, rtol=0, atol=TOL)
    np.testing.assert_allclose(w, pin.log3(M.rotation), rtol=0, atol=TOL)
    Jref = (
        pin.Jlog3(M.rotation) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[3:]
    )
    np.testing.assert_allclose(Jw, Jref, rtol=0, atol=1e-9)


def test_point_jacobian_is_frame_jacobian_at_that_point() -> None:
    robot = _robot("chain")
    tree = build_tree(robot.model)
    oR, op = _fk(tree, _configs(robot, 5)[0])
    J = np.empty((6, tree.nv))
    Jp = np.empty((6, tree.nv))
    for fid in range(tree.nframes):
        frame_jacobian(
            tree.parents,
            tree.axis,
            tree.is_prismatic,
            tree.idx_v,
            tree.frame_parent,
            tree.frame_translation,
            oR,
            op,
            fid,
            J,
        )
        _, p = frame_placement(
            tree.frame_parent, tree.frame_rotation, tree.frame_translation, oR, op, fid
        )
        point_jacobian(
            tree.parents,
            tree.axis,
            tree.is_prismatic,
            tree.idx_v,
            oR,
            op,
            tree.frame_parent[fid],
            p,
            Jp,
        )
        np.testing.assert_array_equal(Jp, J)


# -- SO(3) log --------------------------------------------------------------------------


def _rotations(kind: str) -> list[np.ndarray]:
    rng = np.random.default_rng({"random": 10, "tiny": 11, "near_pi": 12}[kind])
    angle: Callable[[], float] = {
        "random": lambda: rng.uniform(0.05, np.pi),
        "tiny": lambda: 10.0 ** rng.uniform(-9.0, -5.0),
        "near_pi": lambda: np.pi - 10.0 ** rng.uniform(-12.0, -6.0),
    }[kind]
    out = [pin.exp3(_unit(rng) * angle()) for _ in range(300)]
    if kind == "random":
        out += [pin.SE3.Random().rotation for _ in range(100)]
    if kind == "tiny":
        out.append(np.eye(3))
    if kind == "near_pi":
        out += [
            np.diag([1.0, -1.0, -1.0]),
            np.diag([-1.0, 1.0, -1.0]),
            np.diag([-1.0, -1.0, 1.0]),
            pin.exp3(np.array([0.0, np.pi, 0.0])),
        ]
    return out


@pytest.mark.parametrize("kind", ["random", "tiny", "near_pi"])
def test_log3_jlog3_match_pinocchio(kind: str) -> None:
    for R in _rotations(kind):
        w = log3(R)
        np.testing.assert_allclose(w, pin.log3(R), rtol=0, atol=TOL)
        np.testing.assert_allclose(jlog3(w), pin.Jlog3(R), rtol=0, atol=TOL)


def _jlog3_longdouble(w: np.ndarray) -> np.ndarray:
    """Pinocchio's Jlog3 formula evaluated in extended precision."""
    wl = w.astype(np.longdouble)
    th = np.sqrt(np.sum(wl * wl))
    r = np.sin(th) / (1 - np.cos(th))
    J = (1 / th**2 - r / (2 * th)) * np.outer(wl, wl) + 0.5 * th * r * np.eye(3)
    J += 0.5 * np.array([[0, -wl[2], wl[1]], [wl[2], 0, -wl[0]], [-wl[1], wl[0], 0]])
    return J.astype(np.float64)


def test_jlog3_between_taylor_and_nominal() -> None:
    # For 1e-4 < theta < 1e-2, pin.Jlog3's 1 - cos(theta) loses ~eps/theta^2 (up to ~1e-8);
    # ours is checked against the same formula in extended precision instead.
    rng = np.random.default_rng(13)
    for _ in range(300):
        R = pin.exp3(_unit(rng) * 10.0 ** rng.uniform(-4.0, -2.0))
        w = log3(R)
        np.testing.assert_allclose(w, pin.log3(R), rtol=0, atol=TOL)
        np.testing.assert_allclose(jlog3(w), _jlog3_longdouble(w), rtol=0, atol=1e-10)
        np.testing.assert_allclose(jlog3(w), pin.Jlog3(R), rtol=0, atol=1e-7)


def test_log3_is_inverse_of_exp3() -> None:
    rng = np.random.default_rng(14)
    for _ in range(100):
        w = _unit(rng) * rng.uniform(0.0, np.pi - 1e-3)
        np.testing.assert_allclose(log3(pin.exp3(w)), w, rtol=0, atol=1e-12)


# -- unsupported joints -----------------------------------------------------------------


def test_free_flyer_is_rejected() -> None:
    with pytest.raises(SotseqError, match="FreeFlyer"):
        build_tree(pin.buildSampleModelHumanoid())
    model = pin.Model()
    jid = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "ok")
    model.addJoint(jid, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "floating")
    with pytest.raises(SotseqError, match="floating"):
        build_tree(model)


def test_non_unit_axis_is_rejected() -> None:
    model = pin.Model()
    model.addJoint(
        0,
        pin.JointModelRevoluteUnaligned(np.array([0.0, 0.0, 2.0])),
        pin.SE3.Identity(),
        "long_axis",
    )
    with pytest.raises(SotseqError, match="long_axis"):
        build_tree(model)


def test_spherical_is_rejected() -> None:
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(SotseqError, match="Spherical"):
        build_tree(model)
