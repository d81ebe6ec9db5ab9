"""The compiled simulator (sotseq.simulation.compiled) against the reference simulator."""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from numba import njit
from support import assert_same_run, schedule_of

from sotseq.control.linalg import hierarchical_solve_fast
from sotseq.control.stack import hierarchical_solve
from sotseq.errors import SotseqError
from sotseq.mission.model import Mission, load_mission, mission_from_dict
from sotseq.robot.kinematics import jlog3, log3
from sotseq.schedule.model import Schedule
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.compiled import FastModel, fast_model, simulate_fast
from sotseq.simulation.reference import simulate
from sotseq.tasks.kernels import jlog3_t, log3_t

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "talos_two_hands.yaml"


@cache
def _two_hands() -> Mission:
    return load_mission(EXAMPLE)


@cache
def _panda() -> tuple[Mission, Schedule]:
    data = {
        "name": "panda-pose",
        "robot": {"model": "panda"},
        "dt": 0.01,
        "tasks": [
            {
                "name": "fingers",
                "type": "joints",
                "joints": ["panda_finger_joint1"],
                "target": [0.03],
                "gain": 2.0,
                "tolerance": 0.002,
            },
            {
                "name": "pose",
                "type": "pose",
                "frame": "panda_hand_tcp",
                "target": {"position": [0.4, 0.1, 0.4], "rpy": [3.0, 0.2, 0.3]},
                "gain": {"lambda_i": 0.5, "lambda_f": 3.0, "beta": 10.0},
                "tolerance": 0.005,
            },
            {"name": "posture", "type": "posture", "gain": 0.3, "tolerance": 0.05},
        ],
    }
    mission = mission_from_dict(data)
    times = {"fingers": (0.0, 1.0), "pose": (0.3, 3.0), "posture": (0.0, 3.0)}
    return mission, schedule_of(mission, times, 3.0)


def test_two_hands_sequential_baseline() -> None:
    mission = _two_hands()
    schedule = sequential_baseline(mission)
    ref = simulate(mission, schedule)
    fast = simulate_fast(mission, schedule)
    assert_same_run(ref, fast)
    assert np.all(np.isfinite(fast.regulation))


def test_two_hands_overlapping_schedule() -> None:
    mission = _two_hands()
    times = {  # off the grid: the steps that hold an entry or removal are split
        "open_left_gripper": (0.0, 1.5037),
        "reach_left": (0.8123, 3.2071),  # enters before the gripper is regulated
        "reach_right": (0.3049, 2.6012),
        "look_ahead": (0.0, 3.4551),
    }
    schedule = schedule_of(mission, times, 3.7)
    ref = simulate(mission, schedule, dt=0.01)
    fast = simulate_fast(mission, schedule, dt=0.01)
    assert_same_run(ref, fast)
    assert np.isfinite(fast.regulation).sum() >= 2
    assert fast.t.size == 371 + 6 and np.diff(fast.t).min() < 0.01  # 6 events off the grid


def test_every_task_type_objects_and_hinge(every_task_mission) -> None:
    mission, schedule = every_task_mission
    ref = simulate(mission, schedule)
    fast = simulate_fast(mission, schedule)
    assert_same_run(ref, fast)
    names = mission.task_names
    reg = dict(zip(names, fast.regulation, strict=True))
    # the events that drive the objects did happen
    for name in ("open_right", "reach_can", "close_right", "lift_can", "reach_handle"):
        assert np.isfinite(reg[name]), name
    assert np.isfinite(reg["turn_door"]) and np.isfinite(reg["look_can"])
    can, _, _, marker = range(4)  # can, door, handle, marker
    # the can moved with the hand, the door turned and stayed turned once released
    can_path = fast.object_poses[:, can, :3, 3]
    assert np.linalg.norm(can_path[-1] - can_path[0]) > 0.05
    turned = fast.hinge_angles[:, 0]
    assert turned.max() > 0.2
    removal = fast.removal_index[names.index("turn_door")]
    assert np.all(turned[removal:] == turned[removal])
    assert np.all(fast.grasp_gap[removal:] == 0.0) and fast.grasp_gap.max() > 0.0
    # the marker was carried between look_ahead's entry and removal only
    entry = fast.entry_index[names.index("look_ahead")]
    moved = np.linalg.norm(np.diff(fast.object_poses[:, marker, :3, 3], axis=0), axis=1)
    assert moved[:entry].max() < 1e-15 and moved[entry:].max() > 1e-5


def test_panda_pose() -> None:
    mission, schedule = _panda()
    ref = simulate(mission, schedule)
    fast = simulate_fast(mission, schedule)
    assert_same_run(ref, fast)
    assert np.isfinite(fast.regulation[mission.task_index("pose")])


def test_stop_on_regulation_matches_the_reference_stop() -> None:
    mission = _two_hands()
    n = len(mission.tasks)
    k = mission.task_index("reach_left")
    li = np.array([t.gain.lambda_i for t in mission.tasks])
    lf = np.array([t.gain.lambda_f for t in mission.tasks])
    beta = np.array([t.gain.beta for t in mission.tasks])
    entry, removal = np.full(n, 60.0), np.full(n, 61.0)
    entry[k], removal[k] = 0.0, 60.0  # the baseline's trial run of task k alone
    trial = Schedule(entry, removal, li, lf, beta, 61.0)
    ref = simulate(mission, trial, stop=lambda _n, reg: bool(np.isfinite(reg[k])))
    fast = fast_model(mission).simulate(trial, stop_on_regulation=k)
    assert_same_run(ref, fast)
    assert fast.t.size < 1000
    # a Python callback is run by the reference simulator
    again = simulate_fast(mission, trial, stop=lambda _n, reg: bool(np.isfinite(reg[k])))
    assert_same_run(ref, again)


def test_fast_model_is_cached_and_validates() -> None:
    mission = _two_hands()
    model = fast_model(mission)
    assert fast_model(mission) is model
    assert isinstance(model, FastModel)
    schedule = sequential_baseline(mission, dt=0.05)
    with pytest.raises(SotseqError, match="dt must be > 0"):
        model.simulate(schedule, dt=0.0)
    with pytest.raises(SotseqError, match="stop_on_regulation"):
        model.simulate(schedule, stop_on_regulation=len(mission.tasks))
    with pytest.raises(SotseqError, match="either"):
        simulate_fast(mission, schedule, stop=lambda _n, _r: False, stop_on_regulation=0)
    # λI > λF is run (constant gain λI, as the optimizer may try it); λ ≤ 0 is refused
    inverted = Schedule(
        schedule.entry,
        schedule.removal,
        schedule.lambda_f + 1.0,
        schedule.lambda_f,
        schedule.beta,
        schedule.end,
    )
    assert_same_run(simulate(mission, inverted, 0.05), model.simulate(inverted, 0.05))
    bad = Schedule(
        schedule.entry,
        schedule.removal,
        schedule.lambda_i,
        schedule.lambda_f,
        -schedule.beta,
        schedule.end,
    )
    with pytest.raises(SotseqError, match="gains must be > 0"):
        simulate(mission, bad)
    with pytest.raises(SotseqError, match="gains must be > 0"):
        model.simulate(bad)


def test_hierarchical_solve_matches_the_stack(rng: np.random.Generator) -> None:
    for trial in range(60):
        dims = rng.integers(1, 7, size=rng.integers(1, 5)).tolist()
        if trial % 4 == 0:
            dims.append(20)  # the LAPACK branch
        jac = [rng.normal(size=(m, 20)) for m in dims]
        if trial % 3 == 0 and len(jac) > 1:
            jac[1][0] = 2.0 * jac[0][0]  # a conflict: a rank-deficient level
        if trial % 5 == 0:
            jac[0][-1] = 0.0  # a zero row
        refs = [rng.normal(size=m) for m in dims]
        expected = hierarchical_solve(jac, refs)
        np.testing.assert_allclose(
            hierarchical_solve_fast(jac, refs),
            expected,
            rtol=0,
            atol=1e-10 * (1 + abs(expected).max()),
        )


@njit(cache=True)
def _log3_jlog3_t(R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = log3_t((R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2]))
    J = jlog3_t(w)
    return np.array(w), np.array(J).reshape(3, 3)


def test_tuple_log3_is_the_kinematics_log3(rng: np.random.Generator) -> None:
    """The allocation-free log3/Jlog3 of the tasks are those of sotseq.robot.kinematics."""
    axes = [v / np.linalg.norm(v) for v in rng.normal(size=(12, 3))]
    angles = [1e-9, 1e-6, 1e-3, 0.3, 1.0, 2.5, np.pi - 1e-3, np.pi - 1e-7, np.pi]
    for axis in axes:
        for angle in angles:
            R = pin.exp3(axis * angle)
            w, J = _log3_jlog3_t(R)
            np.testing.assert_array_equal(w, log3(R))
            np.testing.assert_array_equal(J, jlog3(log3(R)))
            np.testing.assert_allclose(w, pin.log3(R), rtol=0, atol=1e-10)
