"""Exact gradients (forward sensitivities) against finite differences and Pinocchio."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from support import (
    FRAMES,
    TWO_HANDS,
    _assert_matches_central_differences,
    _carry_mission,
    _every_task_point,
    _pose_mission,
    _smooth_point,
)

from sotseq.mission.model import load_mission
from sotseq.optimization import Workspace, build_problem, solve
from sotseq.optimization.gradients import ExactGradient, state_sensitivity
from sotseq.optimization.tangent import frame_hessian_column

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations

ROOT = Path(__file__).resolve().parents[1]
FRIDGE = ROOT / "sotseq" / "scenes" / "fridge" / "mission.yaml"


@pytest.fixture(scope="module")
def two_hands():
    """The two-hands problem (position, joint, gaze tasks) at a smooth point."""
    problem = build_problem(load_mission(TWO_HANDS))
    ws = Workspace(problem)
    x = _smooth_point(problem)
    assert ws.evaluate(x).max_violation <= 0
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
    ws = Workspace(problem)
    run = ws.evaluate(x).result
    dt = problem.dt
    grid = np.flatnonzero(np.abs(np.round(run.t / dt) * dt - run.t) < 1e-12)
    points = np.append(grid[:: max(1, grid.size // 6)], run.t.size - 1)
    S = state_sensitivity(ws, x, points)
    h = 1e-6
    for k, name in enumerate(problem.variable_names):
        sides = [s for s in (1, -1) if problem.lower[k] <= x[k] + s * h <= problem.upper[k]]
        qs = []
        for s in sides:
            e = np.zeros_like(x)
            e[k] = s * h
            other = ws.evaluate(x + e).result
            idx = np.append(np.searchsorted(other.t, run.t[points[:-1]] - 1e-12), other.t.size - 1)
            qs.append(other.q[idx])
        if len(sides) == 1:  # at a bound: a forward difference, with a shorter step
            e = np.zeros_like(x)
            e[k] = sides[0] * h / 10
            other = ws.evaluate(x + e).result
            idx = np.append(np.searchsorted(other.t, run.t[points[:-1]] - 1e-12), other.t.size - 1)
            fd = (other.q[idx] - run.q[points]) / (sides[0] * h / 10)
        else:
            fd = (qs[0] - qs[1]) / (2 * h)
        scale = np.abs(fd).max() + 1e-9
        assert np.abs(S[:, :, k] - fd).max() <= 1e-4 * scale + 1e-9, name


@pytest.mark.parametrize("case", ["two_hands", "poses"])
def test_exact_constraint_jacobian_matches_central_differences(case, request):
    problem, x = request.getfixturevalue(case)
    ws = Workspace(problem)
    grad = ExactGradient(workers=1)
    J = grad.raw(ws, x)
    assert J.shape == (problem.n_constraints, problem.n_variables)
    np.testing.assert_allclose(grad(ws, x), J / problem.scale[:, None])
    _assert_matches_central_differences(problem, x, J, (1e-5, 1e-6), floor=1e-12)


def test_at_meeting_events_the_derivative_is_the_one_towards_later_times():
    """At the sequential baseline each task enters as the previous one leaves: a kink."""
    problem = build_problem(load_mission(TWO_HANDS))
    ws = Workspace(problem)
    x = problem.x0
    run = ws.evaluate(x).result
    k = problem.variable_names.index("dtI:reach_left")
    n = int(run.entry_index[1])
    assert run.removal_index[0] == n  # open_left_gripper leaves as reach_left enters
    points = np.array([n + 20, run.t.size - 1])
    S = state_sensitivity(ws, x, points)[:, :, k]
    h = 1e-6
    e = np.zeros_like(x)
    e[k] = h
    later, earlier = ws.evaluate(x + e).result, ws.evaluate(x - e).result

    def at(other):
        return np.array([other.q[np.searchsorted(other.t, run.t[n + 20] - 1e-12)], other.q[-1]])

    right = (at(later) - run.q[points]) / h
    left = (run.q[points] - at(earlier)) / h
    assert np.abs(right - left).max() > 1e-2  # no derivative here
    np.testing.assert_allclose(S, right, atol=1e-4 * np.abs(right).max())
    grad = ExactGradient(workers=1)
    J = grad.raw(ws, x)
    # open_left_gripper's error at its own removal does not move when reach_left is later
    row = problem.constraint_names.index("termination:open_left_gripper")
    assert J[row, k] == pytest.approx(0.0, abs=1e-12)
    # every whole-run constraint but the velocity limits has the one-sided derivative
    # (per-task reductions jump there: a point enters or leaves the task's stack time)
    v0 = np.array([c.value for c in ws.evaluate(x).constraints])
    keep = np.array(["@" not in n and "velocity" not in n for n in problem.constraint_names])
    row_scale = np.abs(J).max(axis=1) + 1e-12
    for col in range(x.size):
        e = np.zeros_like(x)
        e[col] = 1e-7 * max(1.0, abs(x[col]))
        right = (np.array([c.value for c in ws.evaluate(x + e).constraints]) - v0) / e[col]
        err = np.abs(right - J[:, col]) / np.maximum(np.abs(right), row_scale)
        assert np.all(err[keep] <= 1e-3), (problem.variable_names[col], err[keep].max())


def test_slsqp_with_exact_gradients_beats_the_baseline():
    problem = build_problem(load_mission(TWO_HANDS))
    grad = ExactGradient(workers=1)
    result = solve(problem, gradient=grad, method="slsqp", max_iter=15)
    assert result.feasible
    assert grad.calls >= 1
    assert result.schedule.duration < 0.6 * problem.x0[problem.end_index]


@pytest.mark.parametrize("can_grasp", ["close_right.regulated", "reach_can.regulated"])
def test_grasps_while_the_hand_moves_match_central_differences(can_grasp):
    """The grasp offsets depend on q(tR), and tR moves with x (implicit function theorem).

    Without that term this check fails by up to 0.26 (tried), with it every entry agrees.
    The can is grasped as the gripper closes (a joint task) or as the reach that targets
    it converges (a task whose error reads the object being grasped).
    """
    problem = build_problem(_carry_mission(can_grasp))
    ws = Workspace(problem)
    x = problem.x0.copy()
    names = problem.variable_names
    for name, value in {  # overlaps, no event on a grid point or on another event
        "dtI:close_right": 0.6137,  # closes while reach_can still moves the hand
        "dtF:reach_can": 2.6071,
        "dtI:reach_handle": 0.0313,  # grasps the handle at its regulation, moving
        "dtI:turn_door": 1.5213,
        "t_end": 6.0,
    }.items():
        x[names.index(name)] = value
    run = ws.evaluate(x).result
    close, reach = (problem.mission.task_names.index(t) for t in ("close_right", "reach_can"))
    tR = run.regulation[close]
    assert run.t[run.entry_index[reach]] < tR < run.t[run.removal_index[reach]]
    assert np.ptp(run.hinge_angles[:, 0]) > 0.2  # the door turns
    J = ExactGradient(workers=1).raw(ws, x)
    _assert_matches_central_differences(problem, x, J, (1e-6, 1e-5))


def test_releases_and_gazes_at_moving_frames_match_central_differences(every_task_mission):
    """The fast simulator's every-task mission: a door grasped, turned and released (its
    handle then a still target whose pose depends on the run), a marker carried by the
    torso between two events, a gaze at the carried can, grasps at entries, regulations
    and removals."""
    problem, x = _every_task_point(every_task_mission)
    ws = Workspace(problem)
    mission = problem.mission
    run = ws.evaluate(x).result
    door = [o.name for o in mission.objects].index("door")
    turn = mission.task_names.index("turn_door")
    released = run.removal_index[turn]
    assert np.ptp(run.hinge_angles[:, 0]) > 0.1
    assert np.allclose(run.object_poses[released:, door], run.object_poses[released, door])
    J = ExactGradient(workers=1).raw(ws, x)
    # a velocity limit has a kink within 1e-6 of this point (left and right differences
    # agree with J only below it): hence the third step size
    _assert_matches_central_differences(problem, x, J, (1e-6, 1e-5, 1e-7))


def test_a_release_on_a_grid_point_has_the_derivative_towards_later_times(every_task_mission):
    """The door's release at turn_door's removal, moved onto a grid point: a kink. The
    sub-step that opens when the removal is later still holds the door."""
    problem, x = _every_task_point(every_task_mission)
    ws = Workspace(problem)
    turn = problem.mission.task_names.index("turn_door")
    k = problem.variable_names.index("dtF:turn_door")
    run = ws.evaluate(x).result
    t = run.t[run.removal_index[turn]]
    x[k] += round(t / problem.dt) * problem.dt - t
    run = ws.evaluate(x).result
    n = int(run.removal_index[turn])
    assert abs(run.t[n] - round(run.t[n] / problem.dt) * problem.dt) < 1e-12
    J = ExactGradient(workers=1).raw(ws, x)

    def values(z):
        return np.array([c.value for c in ws.evaluate(z).constraints])

    h = 1e-7
    e = np.zeros_like(x)
    e[k] = h
    v0 = values(x)
    right, left = (values(x + e) - v0) / h, (v0 - values(x - e)) / h
    keep = np.array(["@" not in c and "velocity" not in c for c in problem.constraint_names])
    scale = np.abs(J).max(axis=1) + 1e-9
    assert np.max(np.abs(right - left)[keep] / np.maximum(np.abs(right), scale)[keep]) > 1e-2
    err = np.abs(right - J[:, k]) / np.maximum(np.abs(right), scale)
    assert err[keep].max() <= 1e-4
    points = np.array([n + 30, run.t.size - 1])
    S = state_sensitivity(ws, x, points)[:, :, k]
    later = ws.evaluate(x + e).result
    idx = np.array([np.searchsorted(later.t, run.t[n + 30] - 1e-12), later.t.size - 1])
    fd = (later.q[idx] - run.q[points]) / h
    assert np.abs(S - fd).max() <= 1e-5 * np.abs(fd).max()


def test_held_and_hinged_objects_match_central_differences():
    """The fridge: a hinged door turned by hinge tasks through the hand that holds it, a
    can carried by the other hand (pose tasks on its frame), reaching tasks relative to
    the handle and the can (frames that move once grasped), collisions with the moving
    door, its hinge range and grasp gap; grasps at regulation instants."""
    problem = build_problem(load_mission(FRIDGE))
    ws = Workspace(problem)
    x = _smooth_point(problem, gain_change=0.001, later_removals=True)  # dynamics hold
    run = ws.evaluate(x)
    assert run.max_violation <= 0
    assert np.ptp(run.result.hinge_angles[:, 0]) > 1.0  # the door turns
    can = [o.name for o in problem.mission.objects].index("can")
    assert np.ptp(run.result.object_poses[:, can, 2, 3]) > 0.04  # the can is lifted
    J = ExactGradient(workers=1).raw(ws, x)
    _assert_matches_central_differences(problem, x, J, (1e-6, 1e-5))
