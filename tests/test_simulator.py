"""The reference simulator (Algorithm 1): Euler steps split at events, interpolated tR."""

from __future__ import annotations

import numpy as np
import pytest
from support import GRIP_TARGET, grip_task, reach_task, talos_mission

from sotseq.errors import SotseqError
from sotseq.mission.model import mission_from_dict
from sotseq.robot.configuration import Configuration
from sotseq.schedule.model import Schedule, mission_schedule
from sotseq.simulation.compiled import simulate_fast
from sotseq.simulation.reference import simulate
from sotseq.simulation.result import MERGE_TOLERANCE, integration_points

DT = 0.01
REACH_TARGET = [0.25, 0.35, 0.9]


def mission_dict(**extra) -> dict:
    fields = {
        "dt": DT,
        "end": 2.0,
        "tasks": [
            grip_task(gain=2.0, schedule={"entry": 0.0, "removal": 2.0}),
            reach_task(REACH_TARGET, schedule={"entry": 0.5, "removal": 2.0}),
        ],
    }
    return talos_mission("sim", **(fields | extra))


@pytest.fixture(scope="module")
def mission():
    return mission_from_dict(mission_dict())


@pytest.fixture(scope="module")
def run(mission):
    return simulate(mission, mission_schedule(mission))


def shifted(schedule: Schedule, task: int, entry=None, removal=None) -> Schedule:
    e, r = schedule.entry.copy(), schedule.removal.copy()
    if entry is not None:
        e[task] = entry
    if removal is not None:
        r[task] = removal
    return schedule.with_times(e, r, schedule.end)


# -- integration points ----------------------------------------------------------------


def test_integration_points_are_the_grid_plus_every_event_instant():
    s = Schedule(
        np.array([0.0, 0.123]), np.array([0.5, 0.777]), np.ones(2), np.ones(2), np.ones(2), 1.0
    )
    t, ie, ir = integration_points(s, 0.1)
    grid = 0.1 * np.arange(11)
    assert np.all(np.diff(t) > 0)
    assert all(np.min(np.abs(t - g)) < 1e-12 for g in grid)
    np.testing.assert_allclose(t[ie], s.entry)
    np.testing.assert_allclose(t[ir], s.removal)
    assert t.size == 11 + 2  # 0.123 and 0.777 added; 0 and 0.5 are on the grid
    assert t[-1] == 1.0


def test_an_event_within_the_merge_tolerance_of_a_grid_point_reuses_it():
    s = Schedule(
        np.array([0.3 + MERGE_TOLERANCE / 10]),
        np.array([0.8]),
        np.ones(1),
        np.ones(1),
        np.ones(1),
        1.0,
    )
    t, ie, _ = integration_points(s, 0.1)
    assert t.size == 11 and abs(t[ie[0]] - 0.3) < MERGE_TOLERANCE


def test_the_run_lasts_max_of_tend_and_the_last_removal(mission, run):
    assert run.duration == pytest.approx(2.0)
    s = mission_schedule(mission)
    longer = simulate(mission, s.with_times(s.entry, s.removal, end=2.237))
    assert longer.t[-1] == pytest.approx(2.237)  # not a multiple of dt: added as a point
    later = simulate(mission, shifted(s, 1, removal=2.3))
    assert later.t[-1] == pytest.approx(2.3)


# -- what is recorded ------------------------------------------------------------------


def test_q_follows_explicit_euler_on_the_split_grid(run):
    h = np.diff(run.t)[:, None]
    np.testing.assert_allclose(run.q[1:], run.q[:-1] + h * run.qd[:-1], atol=1e-14)
    assert np.all(run.qd[-1] == 0)


def test_a_task_is_in_the_stack_exactly_on_its_entry_removal_interval(mission, run):
    s = mission_schedule(mission)
    for k in range(len(mission.tasks)):
        inside = (run.t >= s.entry[k] - 1e-12) & (run.t < s.removal[k] - 1e-12)
        np.testing.assert_array_equal(run.active[:, k], inside)


def test_recorded_error_norms_are_those_of_the_task_functions(mission, run):
    conf = Configuration(mission.robot, mission.q0)
    fid = mission.robot.frame_id("gripper_left_base_link")
    j = mission.robot.joint_index("gripper_left_joint")
    for n in range(0, run.t.size, 37):
        conf.update(run.q[n])
        reach = np.linalg.norm(conf.frame_placement(fid).translation - REACH_TARGET)
        assert run.errors[n, 1] == pytest.approx(reach, abs=1e-12)
        assert run.errors[n, 0] == pytest.approx(abs(run.q[n, j] - GRIP_TARGET), abs=1e-12)


def test_the_robot_does_not_move_while_the_stack_is_empty(mission):
    s = mission_schedule(mission)
    idle = s.with_times(s.entry + 1.0, s.removal + 0.5, end=2.5)
    result = simulate(mission, idle)
    before = result.t < 1.0 - 1e-12
    assert np.all(result.qd[before] == 0)
    np.testing.assert_array_equal(
        result.q[before], np.broadcast_to(mission.q0, result.q[before].shape)
    )


def test_the_mission_dt_can_be_overridden_and_must_be_positive(mission):
    s = mission_schedule(mission)
    coarse = simulate(mission, s, dt=0.02)
    assert coarse.dt == 0.02 and coarse.t.size == 101
    with pytest.raises(SotseqError, match="dt must be > 0"):
        simulate(mission, s, dt=0.0)


def test_a_stop_callback_ends_the_run_at_the_point_it_returns_true(mission):
    result = simulate(mission, mission_schedule(mission), stop=lambda n, reg: n == 9)
    assert result.t.size == 10 and not result.active[-1].any()


# -- step splitting: continuity in tI and tF --------------------------------------------


@pytest.mark.parametrize("event", ["entry", "removal"])
def test_final_q_is_continuous_as_an_event_crosses_a_step_boundary(mission, event):
    """q(T) at tI (or tF) = k dt - d, k dt, k dt + d: the change shrinks linearly with d."""
    s = mission_schedule(mission)
    boundary = 80 * DT if event == "entry" else 150 * DT

    def final_q(time: float) -> np.ndarray:
        sched = shifted(s, 1, **{event: time})
        return simulate(mission, sched).q[-1]

    at = final_q(boundary)
    for side in (-1.0, 1.0):
        deltas = [1e-3, 1e-4, 1e-5, 1e-6]
        gaps = [np.linalg.norm(final_q(boundary + side * d) - at) for d in deltas]
        slopes = np.array(gaps) / deltas
        assert gaps[0] > 0
        # a snapped event would jump by ~slope * dt; here the ratio stays constant
        np.testing.assert_allclose(slopes, slopes[-1], rtol=0.2)
        assert gaps[-1] < 1e-3 * slopes[0] * DT


# -- regulation times ----------------------------------------------------------------------


def test_regulation_time_is_interpolated_within_the_step(mission, run):
    """A joint error is linear within an Euler step: tR has a closed form on the grid."""
    grip = 0
    eps = mission.tasks[grip].tolerance
    n = int(np.argmax(run.errors[:, grip] <= eps))  # first point at or below eps
    e0, e1 = run.errors[n - 1, grip], run.errors[n, grip]
    expected = run.t[n - 1] + (run.t[n] - run.t[n - 1]) * (e0 - eps) / (e0 - e1)
    assert run.regulation[grip] == pytest.approx(expected, abs=1e-12)
    assert abs(run.regulation[grip] / DT - round(run.regulation[grip] / DT)) > 1e-3


@pytest.mark.parametrize("task", [0, 1])
def test_removal_at_the_regulation_time_meets_the_tolerance_exactly(mission, run, task):
    """Re-simulated with tF = tR, the recorded ‖e(tF)‖ is ε within 1e-8."""
    t_reg = run.regulation[task]
    assert np.isfinite(t_reg)
    assert abs(t_reg / DT - round(t_reg / DT)) > 1e-6  # not snapped to the grid
    again = simulate(mission, shifted(mission_schedule(mission), task, removal=t_reg))
    n = again.removal_index[task]
    assert again.t[n] == pytest.approx(t_reg, abs=1e-12)
    assert again.errors[n, task] == pytest.approx(mission.tasks[task].tolerance, abs=1e-8)


def test_a_task_regulated_when_it_enters_has_tr_equal_to_ti(mission):
    """The reach error is inside a huge tolerance from the start: tR = tI, never earlier."""
    data = mission_dict()
    data["tasks"][1]["tolerance"] = 10.0
    m = mission_from_dict(data)
    result = simulate(m, mission_schedule(m))
    assert result.regulation[1] == pytest.approx(0.5)


def test_a_task_never_regulated_while_in_the_stack_has_nan_regulation(mission):
    s = mission_schedule(mission)
    short = shifted(s, 1, removal=0.6)
    assert np.isnan(simulate(mission, short).regulation[1])


def test_inputs_are_not_modified_by_a_run(mission):
    s = mission_schedule(mission)
    entry, q0 = s.entry.copy(), mission.q0.copy()
    simulate(mission, s)
    np.testing.assert_array_equal(s.entry, entry)
    np.testing.assert_array_equal(mission.q0, q0)


@pytest.mark.parametrize("sim", [simulate, simulate_fast], ids=["reference", "fast"])
def test_an_object_attached_at_a_regulated_event_is_grasped_at_q_of_tr(sim):
    data = mission_dict(end=1.6)
    data["objects"] = [
        {
            "name": "can",
            "shape": {"cylinder": [0.03, 0.1]},
            "pose": {"position": REACH_TARGET},
            "attach": {"frame": "gripper_left_base_link", "from": "reach.regulated"},
        }
    ]
    data["tasks"][1]["tolerance"] = 0.05  # regulated while the hand still moves fast
    data["tasks"][1]["schedule"] = {"entry": 0.0, "removal": 1.6}
    m = mission_from_dict(data)
    result = sim(m, mission_schedule(m))
    t_reg = result.regulation[1]
    n = int(np.searchsorted(result.t, t_reg))  # step [t_{n-1}, t_n] holds tR
    q_reg = result.q[n - 1] + (t_reg - result.t[n - 1]) * result.qd[n - 1]
    conf = Configuration(m.robot, q_reg)
    fid = m.robot.frame_id("gripper_left_base_link")
    offset = conf.frame_placement(fid).inverse() * m.object("can").pose
    conf.update(result.q[-1])
    expected = (conf.frame_placement(fid) * offset).homogeneous
    np.testing.assert_allclose(result.object_poses[-1, 0], expected, atol=1e-9)


@pytest.mark.parametrize("sim", [simulate, simulate_fast])
def test_a_gaze_at_its_own_frame_is_a_sotseq_error_in_both_simulators(sim, ur5_joints_mission):
    from sotseq.errors import InvalidTarget

    data = ur5_joints_mission
    data["tasks"][1] = {
        "name": "look",
        "type": "gaze",
        "frame": "tool0",
        "target": {"frame": "tool0"},
        "tolerance": 0.01,
        "gain": {"lambda_i": 1.0, "lambda_f": 2.0, "beta": 5.0},
    }
    data["relations"] = []
    mission = mission_from_dict(data)
    schedule = Schedule(np.zeros(2), np.ones(2), np.ones(2), np.full(2, 2.0), np.ones(2), 1.0)
    with pytest.raises(InvalidTarget, match="'look': the target is at the frame's origin"):
        sim(mission, schedule)
    assert issubclass(InvalidTarget, SotseqError) and issubclass(InvalidTarget, ValueError)


def test_a_configuration_of_the_wrong_size_is_a_sotseq_error(mission):
    from sotseq.errors import InvalidConfiguration

    with pytest.raises(InvalidConfiguration, match=r"q has shape \(3,\)"):
        Configuration(mission.robot, np.zeros(3))
