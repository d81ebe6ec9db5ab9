"""Self-collision (11c): robot–robot pairs in both collision models and the exact gradients.

The pairs against the SRDF and the URDF read independently (ElementTree), the compiled
model against the reference one on runs that touch and cross, the distance gradient
n·(J_a(p_a) − J_b(p_b)) and the constraint Jacobian against central differences.
"""

from __future__ import annotations

import copy
import dataclasses
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import yaml
from support import _assert_matches_central_differences, _smooth_point

from sotseq.constraints.collisions import (
    COAL_ABSOLUTE_ERROR,
    COAL_RELATIVE_ERROR,
    FastCollisionModel,
)
from sotseq.constraints.evaluate import CollisionModel, reduce_semi_infinite, step_weights
from sotseq.errors import SotseqError
from sotseq.mission.model import Mission, mission_from_dict
from sotseq.optimization import build_problem
from sotseq.optimization.gradients import ExactGradient
from sotseq.robot.collision_pairs import self_collision_pairs
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.reference import simulate
from sotseq.simulation.result import SimulationResult

pytestmark = pytest.mark.slow  # compiled kernels, Talos

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
TOL = 1e-12

GRIPPER = ["gripper_{s}_base_link", "gripper_{s}_inner_double_link", "gripper_{s}_fingertip_1_link"]


def _arm(side: str) -> list[str]:
    return [f"arm_{side}_{i}_link" for i in range(3, 8)] + [g.format(s=side) for g in GRIPPER]


TORSO = ["torso_1_link", "torso_2_link", "base_link"]


def _mission(margins: tuple[float, float] = (0.02, 0.3)) -> Mission:
    """The two-hands example with its table pairs, the arms against the torso and against
    each other."""
    raw = yaml.safe_load((EXAMPLES / "talos_two_hands.yaml").read_text())
    raw["constraints"]["collisions"] += [
        {"robot": _arm("left") + _arm("right"), "robot_other": TORSO, "margin": margins[0]},
        {"robot": _arm("left"), "robot_other": _arm("right"), "margin": margins[1]},
    ]
    return mission_from_dict(raw, base_dir=EXAMPLES)


@pytest.fixture(scope="module")
def mission() -> Mission:
    return _mission()


@pytest.fixture(scope="module")
def run(mission) -> SimulationResult:
    return simulate(mission, sequential_baseline(mission))


# -- the pairs ---------------------------------------------------------------------------


def _srdf_disabled(path: Path) -> set[frozenset[str]]:
    root = ET.parse(path).getroot()
    return {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}


def _urdf_adjacent(path: Path) -> set[frozenset[str]]:
    root = ET.parse(path).getroot()
    return {
        frozenset((j.find("parent").get("link"), j.find("child").get("link")))  # type: ignore[union-attr]
        for j in root.findall("joint")
    }


def test_pairs_leave_out_srdf_disabled_adjacent_and_rigid_pairs(mission) -> None:
    robot = mission.robot
    assert robot.srdf_path is not None and robot.srdf_path.name == "talos.srdf"
    disabled = _srdf_disabled(robot.srdf_path)
    adjacent = _urdf_adjacent(robot.urdf_path)
    geom = robot.collision_model.geometryObjects
    frame = [robot.model.frames[g.parentFrame].name for g in geom]
    left = _arm("left") + ["arm_left_1_link", "arm_left_2_link"]
    right = _arm("right") + ["arm_right_1_link", "arm_right_2_link"] + TORSO
    pairs = self_collision_pairs(robot, left, right)
    names = {frozenset((frame[a], frame[b])) for a, b in pairs}
    every = {frozenset((a, b)) for a in left for b in right}
    assert names and names.isdisjoint(disabled) and names.isdisjoint(adjacent)
    assert all(geom[a].parentJoint != geom[b].parentJoint for a, b in pairs)
    # every pair the SRDF and the URDF allow is kept (each of these links has one geometry)
    assert names == every - disabled - adjacent
    assert frozenset(("arm_left_1_link", "arm_right_1_link")) in disabled  # "Never"
    assert len(pairs) == len(names)


def test_pairs_within_one_rigid_body_or_adjacent_are_refused(mission) -> None:
    robot = mission.robot
    with pytest.raises(SotseqError, match="no pair to check"):
        self_collision_pairs(robot, ["gripper_left_base_link"], ["arm_left_7_link"])
    with pytest.raises(SotseqError, match="no pair to check"):
        self_collision_pairs(robot, ["arm_left_1_link"], ["torso_2_link"])


def test_labels_and_pair_counts(mission) -> None:
    ref = CollisionModel(mission)
    labels = [label for label, _, _ in ref.specs]
    assert labels[2].startswith("collision:torso_1_link+2 more|arm_left_3_link+")
    assert labels[3].startswith("collision:arm_right_3_link+")
    fast = FastCollisionModel(mission)
    assert fast.labels == labels
    assert [ids.size for ids in fast.spec_pairs] == [len(p) for _, p, _ in ref.specs]
    assert len(ref.link_bodies) == len(ref.object_shapes) - len(mission.objects) > 0


# -- the compiled model against the reference one -------------------------------------------


def _masks(result: SimulationResult) -> list[np.ndarray | None]:
    return [None] + [result.active[:, k] for k in range(result.active.shape[1])]


def _brute(mission: Mission, result: SimulationResult, masks) -> dict[str, list[float]]:
    w = step_weights(result)
    return {
        label: [
            reduce_semi_infinite(c, w) if m is None else reduce_semi_infinite(c[m], w[m])
            for m in masks
        ]
        for label, c in CollisionModel(mission).signals(result).items()
    }


def _wander(mission: Mission, base: SimulationResult, seed: int, amplitude: float):
    """A smooth random run of every joint about q0, with a pause."""
    rng = np.random.default_rng(seed)
    n = 700
    t = 0.005 * np.arange(n)
    robot = mission.robot
    q = np.repeat(mission.q0[None], n, axis=0)
    span = robot.upper_limits - robot.lower_limits
    for j in range(robot.nq):
        amp = amplitude * min(span[j], 2.0) * rng.random()
        q[:, j] += amp * np.sin(2 * np.pi * rng.uniform(0.1, 0.6) * t + rng.uniform(0, 6.3))
    q[200:300] = q[200]
    q = np.clip(q, robot.lower_limits, robot.upper_limits)
    poses = np.repeat(base.object_poses[:1], n, axis=0)
    active = np.zeros((n, 2), dtype=bool)
    active[:400, 0] = True
    active[250:, 1] = True
    return dataclasses.replace(
        base, t=t, q=q, qd=np.zeros_like(q), active=active, object_poses=poses
    )


def test_the_baseline_matches_the_reference(mission, run) -> None:
    masks = _masks(run)
    fast = FastCollisionModel(mission)
    values = fast.reduced(run, masks)
    brute = _brute(mission, run, masks)
    assert list(values) == list(brute)
    for label in brute:
        np.testing.assert_allclose(values[label], brute[label], rtol=0, atol=TOL, err_msg=label)
    assert fast.stats.exact_calls < 0.05 * fast.stats.points * fast.stats.pairs


@pytest.mark.parametrize(("seed", "amplitude"), [(1, 0.3), (2, 0.5), (3, 0.7)])
def test_random_runs_match_the_reference(run, seed, amplitude) -> None:
    """Arms that swing into the torso and into each other (margins 3 cm and 25 cm)."""
    mission = _mission((0.03, 0.25))
    result = _wander(mission, run, seed, amplitude)
    masks = _masks(result)
    values = FastCollisionModel(mission).reduced(result, masks)
    brute = _brute(mission, result, masks)
    for label in brute:
        np.testing.assert_allclose(values[label], brute[label], rtol=0, atol=TOL, err_msg=label)


def test_random_runs_cover_both_cases(run) -> None:
    mission = _mission((0.03, 0.25))
    flat = []
    for seed, amplitude in [(1, 0.3), (2, 0.5), (3, 0.7)]:
        result = _wander(mission, run, seed, amplitude)
        values = FastCollisionModel(mission).reduced(result, _masks(result))
        flat += [v for label, vals in values.items() if "torso" in label or "arm_r" in label
                 for v in vals]  # fmt: skip
    flat = np.array(flat)
    assert np.sum(flat > 0.0) >= 3 and np.sum(flat < 0.0) >= 3


def test_self_bounds_are_below_the_distances_and_bound_the_motion(mission, rng) -> None:
    fast = FastCollisionModel(mission)
    robot = mission.robot
    poses0 = np.stack([o.pose.homogeneous for o in mission.objects])
    self_pairs = np.concatenate(fast.spec_pairs[2:])
    n = 40
    q = np.array([robot.random_configuration(rng) for _ in range(n)])
    d = np.array([[fast.distance(q[i], poses0, int(p)) for p in self_pairs] for i in range(n)])
    lb = fast.lower_bounds(q, np.repeat(poses0[None], n, axis=0))[:, self_pairs]
    assert np.all(np.isfinite(lb)) and np.all(lb <= d), float(np.max(lb - d))
    assert np.any(d < 0.0) and np.any(d > 0.1)
    for i in range(n):  # a small motion from each
        qq = np.stack([q[i], q[i] + rng.normal(scale=0.02, size=q[i].size)])
        _, sweep = fast.bounds(qq, np.repeat(poses0[None], 2, axis=0))
        d1 = np.array([fast.distance(qq[1], poses0, int(p)) for p in self_pairs])
        slack = 2 * COAL_ABSOLUTE_ERROR + COAL_RELATIVE_ERROR * (np.abs(d[i]) + np.abs(d1))
        assert np.all(np.abs(d1 - d[i]) <= sweep[1, self_pairs] - sweep[0, self_pairs] + slack)


# -- the exact gradients ----------------------------------------------------------------------


def test_self_distance_gradient_matches_central_differences(mission, rng) -> None:
    """∂(margin − d)/∂q = nᵀ (J_a(p_a) − J_b(p_b)), both bodies moving with q."""
    fast = FastCollisionModel(mission)
    poses0 = np.stack([o.pose.homogeneous for o in mission.objects])
    self_pairs = np.concatenate(fast.spec_pairs[2:])
    q = mission.q0
    d = np.array([fast.distance(q, poses0, int(p)) for p in self_pairs])
    checked = 0
    for p in self_pairs[np.argsort(d)[:12]].tolist():  # the closest, where it matters
        grad, k, _ = fast.distance_gradient(q, poses0, p)
        assert k == -1  # no object part
        h = 1e-6
        fd = np.empty(q.size)
        for j in range(q.size):
            e = np.zeros(q.size)
            e[j] = h
            fd[j] = -(fast.distance(q + e, poses0, p) - fast.distance(q - e, poses0, p)) / (2 * h)
        scale = max(np.abs(fd).max(), 1e-3)
        np.testing.assert_allclose(grad, fd, rtol=0, atol=1e-4 * scale)
        # both chains move it: the link's joints and the other body's joints
        checked += int(np.count_nonzero(np.abs(grad) > 1e-6) > 0)
    assert checked >= 10


def test_constraint_jacobian_with_self_pairs_matches_central_differences() -> None:
    """The two-hands problem with the self pairs binding (margins near their distances)."""
    problem = build_problem(_mission((0.02, 0.5)))
    x = _smooth_point(problem)
    names = problem.constraint_names
    rows = [i for i, n in enumerate(names) if n.startswith(("collision:torso", "collision:arm"))]
    assert rows
    J = ExactGradient(workers=1).raw(problem, x)
    assert np.abs(J[rows]).max() > 1e-3  # the self pairs move with the schedule
    _assert_matches_central_differences(problem, x, J, (1e-5, 1e-6), floor=1e-12)


def test_a_mission_file_with_self_pairs_loads(tmp_path) -> None:
    raw = yaml.safe_load((EXAMPLES / "talos_two_hands.yaml").read_text())
    raw["constraints"]["collisions"].append(
        {"robot": "arm_left_7_link", "robot_other": ["arm_right_7_link"], "margin": 0.05}
    )
    raw2 = copy.deepcopy(raw)
    raw2["constraints"]["collisions"][-1]["robot_other"] = "arm_right_7_link"
    a = mission_from_dict(raw, base_dir=EXAMPLES).constraints.collisions[-1]
    b = mission_from_dict(raw2, base_dir=EXAMPLES).constraints.collisions[-1]
    assert a == b and a.is_self and a.objects == () and a.other_links == ("arm_right_7_link",)


def test_a_urdf_robot_takes_its_srdf_from_the_mission(ur5_scene_mission, tmp_path) -> None:
    """robot.srdf (relative to the mission file) disables pairs, as MoveIt's SRDF does."""
    from sotseq.mission.model import load_mission

    data = ur5_scene_mission
    data["constraints"]["collisions"].append(
        {"robot": ["forearm_link", "wrist_3_link"], "robot_other": ["base_link", "shoulder_link"]}
    )
    path = tmp_path / "m.yaml"
    path.write_text(yaml.safe_dump(data))
    plain = CollisionModel(load_mission(path)).specs[-1][1]
    (tmp_path / "ur5.srdf").write_text(
        '<robot name="ur5"><disable_collisions link1="wrist_3_link" link2="base_link" '
        'reason="Never"/></robot>'
    )
    data["robot"]["srdf"] = "ur5.srdf"
    path.write_text(yaml.safe_dump(data))
    mission = load_mission(path)
    assert mission.robot.srdf_path == tmp_path / "ur5.srdf"
    pairs = CollisionModel(mission).specs[-1][1]
    assert len(pairs) == len(plain) - 1 == 3  # forearm–base, forearm–shoulder, wrist_3–shoulder
    data["robot"]["srdf"] = "missing.srdf"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SotseqError, match=r"robot\.srdf: must be an SRDF file"):
        load_mission(path)
