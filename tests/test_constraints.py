"""Constraints of problem (7) from a simulation: sequencing signs, semi-infinite reduction."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from support import REACH_TARGET, grip_task, reach_task, talos_mission

from sotseq.constraints.evaluate import (
    FEASIBILITY_TOLERANCE,
    CollisionModel,
    Constraint,
    evaluate_constraints,
    reduce_semi_infinite,
    robot_signals,
    step_weights,
)
from sotseq.mission.model import mission_from_dict
from sotseq.schedule.model import Schedule
from sotseq.simulation.reference import simulate


def mission_dict(relations=(), **extra) -> dict:
    """grip (a joint task, first priority) and reach (a position task)."""
    fields = {
        "tasks": [grip_task(gain=4.0), reach_task(REACH_TARGET)],
        "relations": list(relations),
    }
    return talos_mission("cons", **(fields | extra))


def schedule(grip, reach, end=None) -> Schedule:
    entry = np.array([grip[0], reach[0]], float)
    removal = np.array([grip[1], reach[1]], float)
    return Schedule(
        entry,
        removal,
        np.array([4.0, 2.5]),
        np.array([4.0, 4.0]),
        np.array([1.0, 20.0]),
        float(end if end is not None else removal.max()),
    )


def by_name(constraints: list[Constraint]) -> dict[str, Constraint]:
    return {c.name: c for c in constraints}


# -- sequencing: the five relations of eq. (6), with (9)-(10) for regulation --------------

# (type, satisfying (grip, reach) intervals, violating ones)
RELATIONS = [
    ("begin-begin", ((0.0, 2.0), (0.3, 2.0)), ((0.3, 2.0), (0.0, 2.0))),
    ("end-begin", ((0.0, 1.2), (1.3, 2.5)), ((0.0, 1.2), (0.5, 2.5))),
    ("end-end", ((0.0, 1.2), (0.5, 2.0)), ((0.0, 2.2), (0.5, 2.0))),
    ("regulated-begin", ((0.0, 2.5), (1.3, 2.5)), ((0.0, 2.5), (0.5, 2.5))),
    ("regulated-end", ((0.0, 2.5), (0.0, 1.5)), ((0.0, 2.5), (0.0, 0.6))),
]


@pytest.mark.parametrize(("rtype", "good", "bad"), RELATIONS, ids=[r[0] for r in RELATIONS])
def test_relation_value_is_negative_when_it_holds_and_positive_when_violated(rtype, good, bad):
    m = mission_from_dict(mission_dict([{"before": "grip", "after": "reach", "type": rtype}]))
    label = f"relation:grip {rtype} reach"
    found = {}
    for kind, (g, r) in (("good", good), ("bad", bad)):
        result = simulate(m, schedule(g, r))
        c = by_name(evaluate_constraints(m, result))[label]
        assert c.kind == "sequencing"
        found[kind] = c
        # the value against what it stands for
        if rtype == "begin-begin":  # (6a)
            assert c.value == pytest.approx(g[0] - r[0]) and c.unit == "s"
        elif rtype == "end-begin":  # (6d)
            assert c.value == pytest.approx(g[1] - r[0]) and c.unit == "s"
        elif rtype == "end-end":  # (6e)
            assert c.value == pytest.approx(g[1] - r[1]) and c.unit == "s"
        else:  # (9), (10): ‖e_grip‖ - ε when reach enters / is removed
            n = result.entry_index[1] if rtype == "regulated-begin" else result.removal_index[1]
            assert c.value == pytest.approx(result.errors[n, 0] - 0.01, abs=1e-15)
            assert c.unit == "error"
            event = r[0] if rtype == "regulated-begin" else r[1]
            # the same verdict as tR <= t of eq. (6b) / (6c)
            assert (c.value <= 0) == (result.regulation[0] <= event)
    assert found["good"].value < 0 and found["good"].holds
    assert found["bad"].value > 0 and not found["bad"].holds


def test_termination_holds_only_for_a_main_task_regulated_before_removal():
    """(8b): ‖e(tF)‖ <= ε for main tasks; optional tasks have no termination constraint."""
    data = mission_dict()
    data["tasks"][1]["optional"] = True
    m = mission_from_dict(data)
    early = by_name(evaluate_constraints(m, simulate(m, schedule((0.0, 0.5), (0.0, 0.5)))))
    assert early["termination:grip"].value > 0 and not early["termination:grip"].holds
    assert "termination:reach" not in early
    late = by_name(evaluate_constraints(m, simulate(m, schedule((0.0, 1.5), (0.0, 1.5)))))
    assert late["termination:grip"].value < 0 and late["termination:grip"].holds


def test_time_coherence_and_gain_constraints_are_read_from_the_schedule():
    """(8a) 0 <= tI < tF <= tEnd and (8c) λI <= λF as linear values."""
    m = mission_from_dict(mission_dict())
    s = schedule((0.25, 1.0), (0.5, 1.5), end=2.0)
    values = by_name(evaluate_constraints(m, simulate(m, s)))
    assert values["entry_after_start:reach"].value == -0.5
    assert values["removal_after_entry:grip"].value == pytest.approx(-0.75)
    assert values["removal_before_end:reach"].value == pytest.approx(-0.5)
    assert values["gains:reach"].value == pytest.approx(2.5 - 4.0)
    assert values["gains:grip"].value == 0.0 and values["gains:grip"].holds


# -- semi-infinite constraints: c_V ---------------------------------------------------------


def test_reduce_returns_the_largest_value_when_always_satisfied():
    c = np.array([-0.3, -0.1, -0.2, -0.05])
    w = np.array([0.1, 0.1, 0.1, 0.0])
    assert reduce_semi_infinite(c, w) == -0.05


def test_reduce_returns_the_time_weighted_sum_of_violations_when_violated():
    c = np.array([-0.1, 0.2, 0.5, -0.3, 0.1])
    w = np.array([0.01, 0.02, 0.01, 0.01, 0.005])
    assert reduce_semi_infinite(c, w) == pytest.approx(0.2 * 0.02 + 0.5 * 0.01 + 0.1 * 0.005)


def test_reduce_weights_each_violation_by_its_step_length():
    """Splitting a step (an inserted event) leaves c_V unchanged; doubling δt doubles it."""
    c = np.array([-1.0, 0.4, -1.0])
    w = np.array([0.01, 0.01, 0.01])
    base = reduce_semi_infinite(c, w)
    split = reduce_semi_infinite(
        np.array([-1.0, 0.4, 0.4, -1.0]), np.array([0.01, 0.003, 0.007, 0.01])
    )
    assert split == pytest.approx(base)
    assert reduce_semi_infinite(c, 2 * w) == pytest.approx(2 * base)


def test_reduce_is_continuous_where_the_constraint_starts_to_be_violated():
    w = np.full(4, 0.01)
    for tiny in (1e-3, 1e-6, 1e-9):
        below = reduce_semi_infinite(np.array([-1.0, -tiny, -1.0, -1.0]), w)
        above = reduce_semi_infinite(np.array([-1.0, tiny, -1.0, -1.0]), w)
        assert below == -tiny and above == pytest.approx(0.01 * tiny)
        assert abs(above - below) <= 2 * tiny


def test_a_violation_at_the_final_point_alone_is_reported():
    c = np.array([-1.0, -0.5, 0.3])
    t = np.array([0.0, 0.01, 0.02])
    dt = np.diff(t)
    w = 0.5 * (np.append(dt, 0.0) + np.insert(dt, 0, 0.0))  # what step_weights gives
    value = reduce_semi_infinite(c, w)
    assert value == pytest.approx(0.3 * 0.005)
    assert not Constraint("joint_limits", value, "robot", "rad").holds


def test_reduce_of_an_empty_signal_is_zero():
    assert reduce_semi_infinite(np.zeros(0), np.zeros(0)) == 0.0


def test_step_weights_follow_the_trapezoidal_rule():
    m = mission_from_dict(mission_dict())
    result = simulate(m, schedule((0.0, 0.333), (0.1, 0.5)))
    w = step_weights(result)
    dt = np.diff(result.t)
    assert w.sum() == pytest.approx(result.duration)
    assert w[0] == pytest.approx(dt[0] / 2) and w[-1] == pytest.approx(dt[-1] / 2)
    np.testing.assert_allclose(w[1:-1], (dt[:-1] + dt[1:]) / 2)


def test_constraint_holds_within_the_feasibility_tolerance():
    assert Constraint("x", FEASIBILITY_TOLERANCE / 2, "robot", "m").holds
    assert not Constraint("x", 2 * FEASIBILITY_TOLERANCE, "robot", "m").holds


# -- robot constraints, eq. (11): whole run and per task ------------------------------------


@pytest.fixture(scope="module")
def sequential_run():
    """grip alone on [0, 1] (too fast for the gripper), then reach alone on [1, 2]."""
    m = mission_from_dict(mission_dict())
    result = simulate(m, schedule((0.0, 1.0), (1.0, 2.0)))
    return m, result, by_name(evaluate_constraints(m, result))


def test_velocity_limit_is_reduced_over_the_run_and_over_each_task_stack_time(sequential_run):
    m, result, values = sequential_run
    ratio = np.max(np.abs(result.qd) / m.robot.velocity_limits, axis=1) - 1.0
    w = step_weights(result)
    assert values["velocity_limits"].value == pytest.approx(reduce_semi_infinite(ratio, w))
    assert values["velocity_limits"].value > 0  # 4 rad/s^-1 * 0.5 rad > 1 rad/s
    grip = values["velocity_limits@grip"]
    reach = values["velocity_limits@reach"]
    assert grip.task == "grip" and grip.value > 0  # the gripper task is to blame
    assert reach.task == "reach" and reach.value < 0  # not the reach
    mask = result.active[:, 1]
    assert reach.value == pytest.approx(reduce_semi_infinite(ratio[mask], w[mask]))


def test_violations_are_listed_by_name(sequential_run):
    _, _, values = sequential_run
    violated = {n for n, c in values.items() if not c.holds}
    assert violated == {"velocity_limits", "velocity_limits@grip"}


def test_velocity_scale_tightens_the_limits():
    m = mission_from_dict(mission_dict(constraints={"velocity_limits": 0.5}))
    result = simulate(m, schedule((0.0, 0.3), (0.3, 0.6)))
    sig, unit = robot_signals(m, result)["velocity_limits"]
    expected = np.max(np.abs(result.qd) / (0.5 * m.robot.velocity_limits), axis=1) - 1.0
    np.testing.assert_allclose(sig, expected)
    assert unit == "ratio"


def test_joint_limits_are_violated_by_a_target_beyond_them():
    data = mission_dict(constraints={"velocity_limits": False})
    data["tasks"][0]["target"] = [-1.3]  # gripper lower limit: -1.047 rad
    m = mission_from_dict(data)
    result = simulate(m, schedule((0.0, 1.5), (0.5, 1.5)))
    values = by_name(evaluate_constraints(m, result))
    assert "velocity_limits" not in values
    j = m.robot.joint_index("gripper_left_joint")
    excess = np.maximum(m.robot.lower_limits[j] - result.q[:, j], 0.0)
    assert values["joint_limits"].value > 0
    # only the gripper leaves its range: c_V is its time-weighted excess
    assert values["joint_limits"].value == pytest.approx(np.sum(step_weights(result) * excess))


def test_collision_signal_is_margin_minus_a_conservative_distance():
    """Convex hulls make the distance a lower bound of the mesh distance: c >= margin - d."""
    hand = [0.094, 0.413, 0.875]  # arm_left_7_link origin at the initial posture
    data = mission_dict(
        objects=[
            {"name": "near", "shape": {"sphere": 0.03}, "pose": {"position": hand}},
            {"name": "far", "shape": {"sphere": 0.05}, "pose": {"position": [2.0, 0.0, 1.0]}},
        ],
        constraints={
            "collisions": [
                {"robot": ["arm_left_7_link"], "object": "near", "margin": 0.01},
                {"robot": ["arm_left_7_link"], "object": "far", "margin": 0.01},
            ]
        },
    )
    m = mission_from_dict(data)
    result = simulate(m, schedule((0.0, 0.2), (0.19, 0.2)))  # the arm hardly moves
    model = CollisionModel(m)
    sig = model.signals(result)
    near, far = sig["collision:near|arm_left_7_link"], sig["collision:far|arm_left_7_link"]
    assert np.all(near > 0.01)  # the sphere overlaps the link
    assert np.all(far < -1.0)
    # against coal on the original mesh, from the recorded configuration alone
    geom = m.robot.collision_model
    data_pin = m.robot.create_data()
    centre = np.array([2.0, 0.0, 1.0])
    vertices = {}
    for n in (0, result.t.size - 1):
        pin.forwardKinematics(m.robot.model, data_pin, result.q[n])
        best = np.inf
        world_vertices = []
        for gid in m.robot.link_geometries("arm_left_7_link"):
            g = geom.geometryObjects[gid]
            oMg = data_pin.oMi[g.parentJoint] * g.placement
            local = np.asarray(g.geometry.vertices())
            world_vertices.append(local @ oMg.rotation.T + oMg.translation)
            req, res = coal.DistanceRequest(), coal.DistanceResult()
            d = coal.distance(
                g.geometry,
                coal.Transform3s(oMg.rotation, oMg.translation),
                coal.Sphere(0.05),
                coal.Transform3s(np.eye(3), np.array([2.0, 0.0, 1.0])),
                req,
                res,
            )
            best = min(best, d)
        vertices[n] = np.concatenate(world_vertices)
        assert far[n] >= 0.01 - best - 1e-9
        # the hull's distance, from the mesh vertices alone: the point of their convex
        # hull nearest the sphere's centre (a small QP), minus the radius
        assert far[n] == pytest.approx(0.01 - hull_distance(vertices[n], centre, 0.05), abs=1e-6)


def _closest_on_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The point of triangle abc nearest p (Ericson, Real-Time Collision Detection, 5.1.5)."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = ab @ ap, ac @ ap
    if d1 <= 0 and d2 <= 0:
        return a
    bp = p - b
    d3, d4 = ab @ bp, ac @ bp
    if d3 >= 0 and d4 <= d3:
        return b
    vc = d1 * d4 - d3 * d2
    if vc <= 0 and d1 >= 0 and d3 <= 0:
        return a + d1 / (d1 - d3) * ab
    cp = p - c
    d5, d6 = ab @ cp, ac @ cp
    if d6 >= 0 and d5 <= d6:
        return c
    vb = d5 * d2 - d1 * d6
    if vb <= 0 and d2 >= 0 and d6 <= 0:
        return a + d2 / (d2 - d6) * ac
    va = d3 * d6 - d5 * d4
    if va <= 0 and d4 - d3 >= 0 and d5 - d6 >= 0:
        return b + (d4 - d3) / ((d4 - d3) + (d5 - d6)) * (c - b)
    denom = 1.0 / (va + vb + vc)
    return a + ab * vb * denom + ac * vc * denom


def hull_distance(vertices: np.ndarray, centre: np.ndarray, radius: float) -> float:
    """Distance from a sphere (outside) to the convex hull of points: the nearest point of
    the hull's triangles (SciPy's Qhull) to the centre, minus the radius."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(vertices)
    best = min(
        float(np.linalg.norm(centre - _closest_on_triangle(centre, *vertices[tri])))
        for tri in hull.simplices
    )
    return best - radius
