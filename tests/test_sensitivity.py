"""Exact gradients (forward sensitivities) against finite differences and Pinocchio."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yaml

from sotseq.errors import SotseqError
from sotseq.fast.sensitivity import frame_hessian_column
from sotseq.mission import load_mission, mission_from_dict
from sotseq.optimize import build_problem, solve
from sotseq.sensitivity import ExactGradient, exact_gradient_support, state_sensitivity

TWO_HANDS = "examples/talos_two_hands.yaml"
FRAMES = {
    "talos": ["gripper_left_base_link", "gripper_right_base_link", "rgbd_link", "torso_2_link"],
    "panda": ["panda_hand_tcp", "panda_leftfinger", "panda_rightfinger", "panda_link4"],
}


def _pose_mission():
    """Talos turning and placing both hands: pose, orientation, relative and gaze tasks."""
    data = yaml.safe_load(open(TWO_HANDS))
    data["name"] = "talos-poses"
    data["tasks"] = [
        {
            "name": "place_left",
            "type": "pose",
            "frame": "gripper_left_base_link",
            "target": {"position": [0.4, 0.3, 0.9], "rpy": [0.3, -0.4, 0.2]},
            "tolerance": 0.01,
            "gain": {"lambda_i": 0.5, "lambda_f": 3.0, "beta": 20.0},
        },
        {
            "name": "turn_right",
            "type": "orientation",
            "frame": "gripper_right_base_link",
            "target": {"rpy": [1.0, 0.2, -0.5]},
            "tolerance": 0.01,
            "gain": {"lambda_i": 0.6, "lambda_f": 2.0, "beta": 10.0},
        },
        data["tasks"][2],  # reach_right
        {
            "name": "over_table",  # a relative task: the left hand above a rotated box
            "type": "pose",
            "frame": "gripper_left_base_link",
            "target": {"frame": "box", "offset": {"position": [0.0, 0.0, 0.25]}},
            "tolerance": 0.01,
            "gain": {"lambda_i": 0.4, "lambda_f": 2.0, "beta": 10.0},
        },
        {
            "name": "watch_box",  # a gaze at an object frame that does not move
            "type": "gaze",
            "frame": "rgbd_link",
            "target": {"frame": "box"},
            "tolerance": 0.02,
            "optional": True,
            "gain": {"lambda_i": 0.5, "lambda_f": 1.0, "beta": 2.0},
        },
    ]
    data["objects"].append(
        {
            "name": "box",
            "shape": {"box": [0.1, 0.1, 0.1]},
            "pose": {"position": [0.45, 0.25, 0.8], "rpy": [0.2, -0.1, 0.6]},
        }
    )
    data["relations"] = [
        {"before": "turn_right", "after": "reach_right", "type": "regulated-begin"}
    ]
    data["constraints"]["collisions"] = data["constraints"]["collisions"][:1]
    return mission_from_dict(data)


def _smooth_point(problem):
    """A schedule of ``problem`` where no two events meet (the effect is smooth)."""
    x = problem.x0.copy()
    for k, name in enumerate(problem.variable_names):
        if name.startswith("dtI") and x[k] > 0:
            x[k] += 0.0137 * (1 + k % 3)
        elif name.startswith("dtF"):
            x[k] -= 0.0071 * (1 + k % 2)
        elif name == "t_end":
            x[k] += 0.05
        else:
            x[k] *= 1 + 0.0037 * k  # gains: no left/right symmetry, no ties
    return x


@pytest.fixture(scope="module")
def two_hands():
    """The two-hands problem (position, joint, gaze tasks) at a smooth point."""
    problem = build_problem(load_mission(TWO_HANDS))
    x = _smooth_point(problem)
    assert problem.evaluate(x).max_violation <= 0
    return problem, x


@pytest.fixture(scope="module")
def poses():
    """Pose and orientation tasks at a smooth point (joint limits violated there)."""
    problem = build_problem(_pose_mission())
    return problem, _smooth_point(problem)


@pytest.mark.parametrize("name", ["talos", "panda"])
def test_frame_jacobian_derivative_matches_pinocchio_differences(name, talos, panda):
    robot = talos if name == "talos" else panda
    model, data = robot.model, robot.model.createData()
    rng = np.random.default_rng(7)
    h = 1e-6
    for _ in range(3):
        q = robot.random_configuration(rng)
        for frame in FRAMES[name]:
            fid = model.getFrameId(frame)

            def jac(qq, fid=fid):
                pin.computeJointJacobians(model, data, qq)
                pin.updateFramePlacements(model, data)
                return pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)

            J = jac(q)
            for j in range(model.nv):
                e = np.zeros(model.nv)
                e[j] = h
                fd = (jac(pin.integrate(model, q, e)) - jac(pin.integrate(model, q, -e))) / (2 * h)
                dJ = np.zeros_like(J)
                frame_hessian_column(np.ascontiguousarray(J), j, dJ)
                np.testing.assert_allclose(dJ, fd, atol=1e-8, err_msg=f"{frame} q[{j}]")


@pytest.mark.parametrize("case", ["two_hands", "poses"])
def test_state_sensitivity_matches_differences_of_the_trajectory(case, request):
    problem, x = request.getfixturevalue(case)
    run = problem.evaluate(x).result
    dt = problem.dt
    grid = np.flatnonzero(np.abs(np.round(run.t / dt) * dt - run.t) < 1e-12)
    points = np.append(grid[:: max(1, grid.size // 6)], run.t.size - 1)
    S = state_sensitivity(problem, x, points)
    h = 1e-6
    for k, name in enumerate(problem.variable_names):
        sides = [s for s in (1, -1) if problem.lower[k] <= x[k] + s * h <= problem.upper[k]]
        qs = []
        for s in sides:
            e = np.zeros_like(x)
            e[k] = s * h
            other = problem.evaluate(x + e).result
            idx = np.append(np.searchsorted(other.t, run.t[points[:-1]] - 1e-12), other.t.size - 1)
            qs.append(other.q[idx])
        if len(sides) == 1:  # at a bound: a forward difference, with a shorter step
            e = np.zeros_like(x)
            e[k] = sides[0] * h / 10
            other = problem.evaluate(x + e).result
            idx = np.append(np.searchsorted(other.t, run.t[points[:-1]] - 1e-12), other.t.size - 1)
            fd = (other.q[idx] - run.q[points]) / (sides[0] * h / 10)
        else:
            fd = (qs[0] - qs[1]) / (2 * h)
        scale = np.abs(fd).max() + 1e-9
        assert np.abs(S[:, :, k] - fd).max() <= 1e-4 * scale + 1e-9, name


@pytest.mark.parametrize("case", ["two_hands", "poses"])
def test_exact_constraint_jacobian_matches_central_differences(case, request):
    problem, x = request.getfixturevalue(case)
    grad = ExactGradient(workers=1)
    J = grad.raw(problem, x)
    assert J.shape == (problem.n_constraints, problem.n_variables)
    np.testing.assert_allclose(grad(problem, x), J / problem.scale[:, None])

    def values(z):
        return np.array([c.value for c in problem.evaluate(z).constraints])

    v0 = values(x)
    row_scale = np.abs(J).max(axis=1, keepdims=True) + 1e-12
    best = np.full(J.shape, np.inf)
    for h in (1e-5, 1e-6):  # several step sizes: below a step the objective is rough
        for k, name in enumerate(problem.variable_names):
            step = h * max(1.0, abs(x[k])) if name.startswith(("lambda", "beta")) else h
            e = np.zeros_like(x)
            e[k] = step
            if x[k] - step < problem.lower[k]:  # at a bound (an entry at t = 0): one-sided
                fd = (values(x + e) - v0) / step
            else:
                fd = (values(x + e) - values(x - e)) / (2 * step)
            err = np.abs(fd - J[:, k]) / np.maximum(np.abs(fd), row_scale[:, 0])
            best[:, k] = np.minimum(best[:, k], err)
    worst = np.unravel_index(np.argmax(best), best.shape)
    assert best.max() <= 1e-4, (
        problem.constraint_names[worst[0]],
        problem.variable_names[worst[1]],
        best.max(),
    )


def test_at_meeting_events_the_derivative_is_the_one_towards_later_times():
    """At the sequential baseline each task enters as the previous one leaves: a kink."""
    problem = build_problem(load_mission(TWO_HANDS))
    x = problem.x0
    run = problem.evaluate(x).result
    k = problem.variable_names.index("dtI:reach_left")
    n = int(run.entry_index[1])
    assert run.removal_index[0] == n  # open_left_gripper leaves as reach_left enters
    points = np.array([n + 20, run.t.size - 1])
    S = state_sensitivity(problem, x, points)[:, :, k]
    h = 1e-6
    e = np.zeros_like(x)
    e[k] = h
    later, earlier = problem.evaluate(x + e).result, problem.evaluate(x - e).result

    def at(other):
        return np.array([other.q[np.searchsorted(other.t, run.t[n + 20] - 1e-12)], other.q[-1]])

    right = (at(later) - run.q[points]) / h
    left = (run.q[points] - at(earlier)) / h
    assert np.abs(right - left).max() > 1e-2  # no derivative here
    np.testing.assert_allclose(S, right, atol=1e-4 * np.abs(right).max())
    grad = ExactGradient(workers=1)
    J = grad.raw(problem, x)
    # open_left_gripper's error at its own removal does not move when reach_left is later
    row = problem.constraint_names.index("termination:open_left_gripper")
    assert J[row, k] == pytest.approx(0.0, abs=1e-12)
    # every whole-run constraint but the velocity limits has the one-sided derivative
    # (per-task reductions jump there: a point enters or leaves the task's stack time)
    v0 = np.array([c.value for c in problem.evaluate(x).constraints])
    keep = np.array(["@" not in n and "velocity" not in n for n in problem.constraint_names])
    row_scale = np.abs(J).max(axis=1) + 1e-12
    for col in range(x.size):
        e = np.zeros_like(x)
        e[col] = 1e-7 * max(1.0, abs(x[col]))
        right = (np.array([c.value for c in problem.evaluate(x + e).constraints]) - v0) / e[col]
        err = np.abs(right - J[:, col]) / np.maximum(np.abs(right), row_scale)
        assert np.all(err[keep] <= 1e-3), (problem.variable_names[col], err[keep].max())


def test_slsqp_with_exact_gradients_beats_the_baseline():
    problem = build_problem(load_mission(TWO_HANDS))
    grad = ExactGradient(workers=1)
    result = solve(problem, gradient=grad, method="slsqp", max_iter=15)
    assert result.feasible
    assert grad.calls >= 1
    assert result.schedule.duration < 0.6 * problem.x0[problem.end_index]


def test_uncovered_missions_are_refused_by_name():
    fridge = load_mission("sotseq/scenes/fridge/mission.yaml")
    missing = exact_gradient_support(fridge)
    assert any("'door'" in m for m in missing) and any("hinge" in m for m in missing)
    problem = build_problem(load_mission(TWO_HANDS))
    assert exact_gradient_support(problem.mission) == []
    with pytest.raises(SotseqError, match="use --gradient fd"):
        ExactGradient.check(fridge)
