"""FastCollisionModel: the same c_V as the brute-force CollisionModel, with few coal calls."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from sotseq.constraints.collisions import (
    COAL_ABSOLUTE_ERROR,
    COAL_RELATIVE_ERROR,
    FastCollisionModel,
)
from sotseq.constraints.evaluate import CollisionModel, reduce_semi_infinite, step_weights
from sotseq.errors import SotseqError
from sotseq.mission.model import Mission, mission_from_dict
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.reference import simulate
from sotseq.simulation.result import SimulationResult

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
TOL = 1e-12

LEFT = ["arm_left_5_link", "arm_left_6_link", "arm_left_7_link", "gripper_left_base_link"]
RIGHT = ["arm_right_5_link", "arm_right_6_link", "arm_right_7_link", "gripper_right_base_link"]


def _raw() -> dict:
    return yaml.safe_load((EXAMPLES / "talos_two_hands.yaml").read_text())


def _mission(raw: dict) -> Mission:
    return mission_from_dict(raw, base_dir=EXAMPLES)


def _masks(result: SimulationResult) -> list[np.ndarray | None]:
    return [None] + [result.active[:, k] for k in range(result.active.shape[1])]


def _brute(mission: Mission, result: SimulationResult, masks) -> dict[str, list[float]]:
    signals = CollisionModel(mission).signals(result)
    w = step_weights(result)
    out = {}
    for label, c in signals.items():
        out[label] = [
            reduce_semi_infinite(c, w) if m is None else reduce_semi_infinite(c[m], w[m])
            for m in masks
        ]
    return out


def _assert_equal(fast: dict[str, list[float]], brute: dict[str, list[float]]) -> None:
    assert list(fast) == list(brute)
    for label in brute:
        np.testing.assert_allclose(fast[label], brute[label], rtol=0, atol=TOL, err_msg=label)


@pytest.fixture(scope="module")
def two_hands() -> tuple[Mission, SimulationResult]:
    mission = _mission(_raw())
    return mission, simulate(mission, sequential_baseline(mission))


@pytest.fixture(scope="module")
def raised_table() -> tuple[Mission, SimulationResult]:
    """The table moved up and towards the robot: both hands go through it for a while."""
    raw = copy.deepcopy(_raw())
    raw["objects"][0]["pose"]["position"] = [0.6, 0.0, 0.78]
    mission = _mission(raw)
    return mission, simulate(mission, sequential_baseline(mission))


@pytest.fixture(scope="module")
def shapes() -> Mission:
    """Every object primitive, near both hands, each checked against both arms."""
    raw = copy.deepcopy(_raw())
    raw["objects"] += [
        {"name": "ball", "shape": {"sphere": 0.05}, "pose": {"position": [0.3, 0.35, 0.8]}},
        {
            "name": "bar",
            "shape": {"capsule": [0.04, 0.3]},
            "pose": {"position": [0.3, -0.35, 0.75], "rpy": [0.3, 1.2, 0.0]},
        },
        {
            "name": "can",
            "shape": {"cylinder": [0.05, 0.2]},
            "pose": {"position": [0.25, 0.0, 0.9], "rpy": [0.0, 0.4, 0.7]},
        },
    ]
    raw["constraints"]["collisions"] = [
        {"robot": LEFT, "object": ["table", "ball", "can"], "margin": 0.02},
        {"robot": RIGHT, "object": ["table", "bar", "can"], "margin": 0.0},
        {"robot": LEFT + RIGHT, "object": "bar", "margin": 0.05},
    ]
    return _mission(raw)


def _random_poses(mission: Mission, rng: np.random.Generator, n: int) -> np.ndarray:
    """Object poses scattered around the hands, randomly turned."""
    poses = np.zeros((n, len(mission.objects), 4, 4))
    poses[..., 3, 3] = 1.0
    for i in range(n):
        for k in range(len(mission.objects)):
            poses[i, k, :3, :3] = pin.exp3(rng.normal(size=3))
            poses[i, k, :3, 3] = rng.uniform([0.0, -0.6, 0.5], [0.8, 0.6, 1.3])
    return poses


# -- the example, as simulated ------------------------------------------------------------


def test_two_hands_matches_brute_force(two_hands) -> None:
    mission, result = two_hands
    masks = _masks(result)
    fast = FastCollisionModel(mission)
    values = fast.reduced(result, masks)
    _assert_equal(values, _brute(mission, result, masks))
    assert all(v <= 0.0 for vals in values.values() for v in vals)  # the baseline is safe
    assert fast.task_reductions(result) == values
    stats = fast.stats
    assert stats.points == result.t.size and stats.pairs == 8
    assert stats.exact_calls < 0.01 * stats.points * stats.pairs  # 50 of 17,080 when written


def test_raised_table_matches_brute_force(raised_table) -> None:
    mission, result = raised_table
    masks = _masks(result)
    fast = FastCollisionModel(mission)
    values = fast.reduced(result, masks)
    brute = _brute(mission, result, masks)
    _assert_equal(values, brute)
    flat = [v for vals in brute.values() for v in vals]
    assert max(flat) > 0.01  # violated over an interval...
    assert min(flat) < 0.0  # ... and not by every task
    assert fast.stats.exact_calls < 0.2 * fast.stats.points * fast.stats.pairs


def test_masks(two_hands) -> None:
    mission, result = two_hands
    fast = FastCollisionModel(mission)
    rng = np.random.default_rng(3)
    n = result.t.size
    masks: list[np.ndarray | None] = [
        np.zeros(n, dtype=bool),  # empty: 0, as reduce_semi_infinite
        rng.random(n) < 0.05,  # scattered points
        np.arange(n) == n - 1,  # a single point
        None,
    ]
    _assert_equal(fast.reduced(result, masks), _brute(mission, result, masks))
    assert all(vals[0] == 0.0 for vals in fast.reduced(result, masks).values())
    with pytest.raises(SotseqError):
        fast.reduced(result, [np.ones(n - 1, dtype=bool)])
    with pytest.raises(SotseqError):
        fast.reduced(result, [np.ones(n)])


@pytest.mark.parametrize("case", ["two_hands", "raised_table"])
def test_floors_decide_without_the_exact_value(case, request) -> None:
    """With floors, a c_V is −inf exactly where the exact one is at most its floor, and
    exact (to the bit) elsewhere; with room below the floors, fewer coal queries. The
    bounds are tightened only up to what the floors need (``_enough``), with the same
    results as the tightest bounds."""
    mission, result = request.getfixturevalue(case)
    masks = _masks(result)
    fast, tight = FastCollisionModel(mission), FastCollisionModel(mission)
    tight._enough = lambda floors: np.inf  # type: ignore[method-assign]
    exact = fast.reduced(result, masks)
    calls = {None: fast.stats.exact_calls}
    for shift in (-0.05, -1e-4, 0.0, 1e-4, 0.05):
        floors = {label: [min(0.0, v + shift) for v in vals] for label, vals in exact.items()}
        decided = fast.reduced(result, masks, floors)
        calls[shift] = fast.stats.exact_calls
        assert np.isfinite(fast._enough(floors))
        assert tight.reduced(result, masks, floors) == decided
        for label, vals in exact.items():
            for v, d, f in zip(vals, decided[label], floors[label], strict=True):
                assert (d == -np.inf) == (v <= f), (label, shift)
                assert d == -np.inf or d == v, (label, shift)
    if case == "two_hands":  # safe: every c_V ≤ 0, each floor up to 5 cm above it
        assert calls[0.05] < calls[None], calls


def test_signals_at(two_hands) -> None:
    mission, result = two_hands
    fast = FastCollisionModel(mission)
    brute = CollisionModel(mission).signals(result)
    points = np.array([0, 5, 700, 1500, result.t.size - 1])
    at = fast.signals_at(result, points)
    for label, c in brute.items():
        np.testing.assert_array_equal(at[label], c[points])


def test_upper_bounds(two_hands) -> None:
    mission, result = two_hands
    ub = FastCollisionModel(mission).upper_bounds(result)
    for label, c in CollisionModel(mission).signals(result).items():
        assert np.all(c <= ub[label])


# -- the bounds, at random configurations ----------------------------------------------------


def test_lower_bound_below_distance(shapes, rng) -> None:
    """lb ≤ coal's distance for every primitive, apart, touching or deep inside."""
    fast = FastCollisionModel(shapes)
    robot = shapes.robot
    n = 150
    q = np.array([robot.random_configuration(rng) for _ in range(n)])
    poses = _random_poses(shapes, rng, n)
    lb = fast.lower_bounds(q, poses)
    d = np.array(
        [[fast.distance(q[i], poses[i], p) for p in range(fast.n_pairs)] for i in range(n)]
    )
    assert np.all(np.isfinite(lb))
    assert np.all(lb <= d), float(np.max(lb - d))
    assert np.any(d < 0.0) and np.any(d > 0.05)  # both cases are sampled
    # useful, not just valid: within a few centimetres where it matters
    near = d < 0.1
    assert np.median(d[near] - lb[near]) < 0.03


def test_swept_length_bounds_motion(shapes, rng) -> None:
    """|d(n) − d(m)| ≤ |sweep(n) − sweep(m)| (plus coal's error) over a small motion."""
    fast = FastCollisionModel(shapes)
    robot = shapes.robot
    for _ in range(60):
        q0 = robot.random_configuration(rng)
        q = np.stack([q0, q0 + rng.normal(scale=0.02, size=q0.size)])
        poses = np.repeat(_random_poses(shapes, rng, 1), 2, axis=0)
        if rng.random() < 0.5:  # the objects move too
            poses[1, :, :3, 3] += rng.normal(scale=0.01, size=(len(shapes.objects), 3))
            for k in range(len(shapes.objects)):
                poses[1, k, :3, :3] = pin.exp3(rng.normal(scale=0.05, size=3)) @ poses[1, k, :3, :3]
        _, sweep = fast.bounds(q, poses)
        for p in range(fast.n_pairs):
            d0 = fast.distance(q[0], poses[0], p)
            d1 = fast.distance(q[1], poses[1], p)
            slack = 2 * COAL_ABSOLUTE_ERROR + COAL_RELATIVE_ERROR * (abs(d0) + abs(d1))
            assert abs(d1 - d0) <= sweep[1, p] - sweep[0, p] + slack


def _wander(
    mission: Mission, base: SimulationResult, rng: np.random.Generator, shift: float = 0.0
) -> SimulationResult:
    """A smooth random run near the objects (moved away by ``shift``), with pauses and a
    moving object."""
    n = 900
    t = 0.005 * np.arange(n)
    robot = mission.robot
    q = np.repeat(mission.q0[None], n, axis=0)
    span = robot.upper_limits - robot.lower_limits
    for j in range(robot.nq):
        amp = 0.15 * min(span[j], 2.0) * rng.random()
        freq = rng.uniform(0.1, 0.6)
        q[:, j] += amp * np.sin(2 * np.pi * freq * t + rng.uniform(0, 2 * np.pi))
    q[200:320] = q[200]  # the robot stops: equal states
    q[600:640] = q[600]
    q = np.clip(q, robot.lower_limits, robot.upper_limits)
    poses = np.repeat(
        np.stack([o.pose.homogeneous for o in mission.objects])[None], n, axis=0
    ).copy()
    poses[:, :, 0, 3] += shift
    poses[:, 0, 2, 3] -= shift  # the table down
    moving = np.arange(n) >= 450  # one object is carried along for a while
    poses[moving, 1, 0, 3] += 0.2 * np.sin(t[moving] - t[450])
    poses[moving, 1, :3, :3] = np.stack([pin.exp3(np.array([0.0, 0.0, s])) for s in t[moving]])
    active = np.zeros((n, 3), dtype=bool)
    active[:400, 0] = True
    active[300:700, 1] = True
    active[100:110, 2] = True
    return dataclasses.replace(
        base,
        t=t,
        q=q,
        qd=np.zeros_like(q),
        active=active,
        object_poses=poses,
    )


RUNS = [(1, 0.0), (2, 0.0), (3, 0.0), (1, 0.1), (3, 0.1), (2, 0.15), (3, 0.15)]


@pytest.mark.parametrize(("seed", "shift"), RUNS)
def test_random_runs_match_brute_force(shapes, two_hands, seed, shift) -> None:
    """Runs that touch, cross and leave every primitive, pause, and move an object."""
    _, base = two_hands
    result = _wander(shapes, base, np.random.default_rng(seed), shift)
    masks = _masks(result)
    fast = FastCollisionModel(shapes)
    values = fast.reduced(result, masks)
    brute = _brute(shapes, result, masks)
    _assert_equal(values, brute)
    assert fast.stats.exact_calls < 0.5 * fast.stats.points * fast.stats.pairs


def test_random_runs_cover_both_cases(shapes, two_hands) -> None:
    _, base = two_hands
    flat = []
    for seed, shift in RUNS:
        result = _wander(shapes, base, np.random.default_rng(seed), shift)
        values = FastCollisionModel(shapes).reduced(result, _masks(result))
        flat += [v for vals in values.values() for v in vals]
    flat = np.array(flat)
    assert np.sum(flat > 0.0) >= 10 and np.sum((flat < 0.0) & (flat > -0.03)) >= 10


def test_moving_object_robot_still(shapes, two_hands) -> None:
    """Only the objects move: the robot's state repeats, the distances do not."""
    _, base = two_hands
    n = 400
    t = 0.01 * np.arange(n)
    q = np.repeat(shapes.q0[None], n, axis=0)
    poses = np.repeat(
        np.stack([o.pose.homogeneous for o in shapes.objects])[None], n, axis=0
    ).copy()
    poses[:, 1, 0, 3] = np.linspace(0.6, -0.1, n)  # the ball goes through the left hand
    poses[:, 1, 2, 3] = 0.8
    poses[:, 2, :3, 3] += np.linspace(0.0, 0.3, n)[:, None]  # the bar drifts away
    active = np.zeros((n, 2), dtype=bool)
    active[:150, 0] = True
    active[250:, 1] = True
    result = dataclasses.replace(
        base, t=t, q=q, qd=np.zeros_like(q), active=active, object_poses=poses
    )
    masks = _masks(result)
    fast = FastCollisionModel(shapes)
    values = fast.reduced(result, masks)
    _assert_equal(values, _brute(shapes, result, masks))
    assert values[fast.labels[0]][0] > 0.0  # the ball hits the hand


def test_repeats_compare_each_pairs_chain_and_pose(shapes, two_hands) -> None:
    """A pair repeats where every joint up its chain and its body's pose are bitwise equal.

    The kernel compares each distinct chain and each pose once per point; here each pair is
    compared on its own. Some joints hold still while others move, so that pairs on
    different chains differ.
    """
    _, base = two_hands
    rng = np.random.default_rng(3)
    result = _wander(shapes, base, rng)
    q = result.q.copy()
    hold = rng.random(q.shape) < 0.8  # each joint holds still at random points
    for n in range(1, q.shape[0]):
        q[n, hold[n]] = q[n - 1, hold[n]]
    fast = FastCollisionModel(shapes)
    poses = fast.body_poses(q, np.ascontiguousarray(result.object_poses))
    chains = fast._chains([int(j) for j, _ in fast.reference.link_bodies])  # per pair
    expected = np.zeros((q.shape[0], fast.n_pairs), dtype=bool)
    for i in range(fast.n_pairs):
        joints = chains[i][chains[i] >= 0]
        k = int(fast._object[i])
        still = np.all(q[1:, joints] == q[:-1, joints], axis=1)
        posed = np.all(poses[1:, k] == poses[:-1, k], axis=(1, 2))
        expected[1:, i] = still & posed
    got = fast.repeats(q, result.object_poses)
    assert np.array_equal(got, expected)
    assert 0 < np.count_nonzero(got) < got.size
    assert len(np.unique(chains, axis=0)) > 1  # several chains
    partly = np.any(got, axis=1) & ~np.all(got, axis=1)
    assert np.count_nonzero(partly) > 100  # points where some pairs repeat and others not
