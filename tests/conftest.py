"""Shared fixtures: robots are loaded once per test session; the headless browser."""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import pytest
from support import DASK, dask_cluster, schedule_of, talos_robot

from sotseq.mission.model import Mission, mission_from_dict
from sotseq.outputs.browser import find_chromium
from sotseq.robot.model import RobotModel, load_robot
from sotseq.schedule.model import Schedule


@pytest.fixture(scope="session")
def talos() -> RobotModel:
    """Talos with its legs locked in the half-sitting pose: the 20-DOF upper body."""
    full = load_robot("talos")
    return load_robot("talos", [n for n in full.joint_names if n.startswith("leg")])


@pytest.fixture()
def cluster():
    """A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1 (w0, w1)."""
    if not Path(DASK).exists():
        pytest.skip("the dask command is not installed")
    with dask_cluster(2) as (addr, workers):
        yield addr, workers


@pytest.fixture(scope="session")
def panda() -> RobotModel:
    """Franka Panda arm with its fingers."""
    return load_robot("panda")


@pytest.fixture()
def rng() -> np.random.Generator:
    """A seeded generator: every test is reproducible."""
    return np.random.default_rng(20261213)


@pytest.fixture(scope="session")
def chromium() -> str:
    """The Chromium binary; skips without one, unless ``SOTSEQ_REQUIRE_BROWSER=1``."""
    exe = find_chromium()
    if exe is None:
        message = "Chromium not found (Debian/Ubuntu: apt-get install -y chromium)"
        if os.environ.get("SOTSEQ_REQUIRE_BROWSER") == "1":
            pytest.fail(f"SOTSEQ_REQUIRE_BROWSER=1 but {message}", pytrace=False)
        pytest.skip(message)
    return exe


UR5_SCENE = {
    "name": "ur5-scene",
    "robot": {"model": "ur5", "initial": {"elbow_joint": 0.5}},
    "dt": 0.01,
    "objects": [
        {
            "name": "box",
            "shape": {"box": [0.2, 0.2, 0.2]},
            "pose": {"position": [0.6, 0.0, 0.1], "rpy": [0, 0, 0.3]},
            "color": [0.5, 0.4, 0.3, 1.0],
        }
    ],
    "tasks": [
        {
            "name": "a",
            "type": "joints",
            "joints": ["shoulder_pan_joint"],
            "target": [0.4],
            "gain": {"lambda_i": 1.0, "lambda_f": 2.0, "beta": 5.0},
            "schedule": {"entry": 0.0, "removal": 2.0},
        },
        {
            "name": "reach",
            "type": "position",
            "frame": "tool0",
            "target": {"position": [0.4, 0.2, 0.5]},
            "tolerance": 0.01,
            "schedule": {"entry": 1.0, "removal": 3.0},
        },
        {
            "name": "look",
            "type": "gaze",
            "frame": "tool0",
            "axis": [0, 0, 1],
            "target": {"point": [1.0, 0.0, 0.0]},
            "optional": True,
            "schedule": {"entry": 0.5, "removal": 3.0},
        },
    ],
    "relations": [{"before": "a", "after": "reach", "type": "begin-begin"}],
    "constraints": {"collisions": [{"robot": ["forearm_link"], "object": "box", "margin": 0.01}]},
}


@pytest.fixture()
def ur5_scene_mission() -> dict:
    """A small valid mission of every kind of field (UR5: loads in milliseconds)."""
    return copy.deepcopy(UR5_SCENE)


UR5_TWO_JOINTS = {
    "name": "ur5-joints",
    "robot": {"model": "ur5"},
    "dt": 0.01,
    "tasks": [
        {
            "name": "a",
            "type": "joints",
            "joints": ["shoulder_pan_joint"],
            "target": [0.8],
            "tolerance": 0.01,
            "gain": {"lambda_i": 1.0, "lambda_f": 2.0, "beta": 5.0},
        },
        {
            "name": "b",
            "type": "joints",
            "joints": ["elbow_joint"],
            "target": [0.6],
            "tolerance": 0.01,
            "gain": {"lambda_i": 1.0, "lambda_f": 2.0, "beta": 5.0},
        },
    ],
    "relations": [{"before": "a", "after": "b", "type": "regulated-begin"}],
    "constraints": {"joint_limits": True, "velocity_limits": True},
}


@pytest.fixture()
def ur5_joints_mission() -> dict:
    """Two joint tasks of a UR5, one after the other: optimized in seconds."""
    return copy.deepcopy(UR5_TWO_JOINTS)


def _every_task() -> tuple[Mission, Schedule]:
    """Talos with every task type, a carried can, a hinged door with a handle, a marker.

    - the can is reached through a static object-frame target (``{frame: can.grasp}``),
      grasped at ``close_right``'s regulation, then lifted by a position task on its own
      frame (an attached free object) while the head looks at it (a gaze at a moving frame);
    - the door is grasped at ``reach_handle``'s regulation (a relative task to a child
      object's frame), turned by the hinge task and released at its removal; then an
      orientation task tracks the (now static, turned) handle frame;
    - the marker is carried by the torso between ``look_ahead``'s entry and removal;
    - a posture task (20 rows: the LAPACK branch of the solve) runs throughout.
    """
    g = {"lambda_i": 0.5, "lambda_f": 3.0, "beta": 20.0}
    grip = {"lambda_i": 3.0, "lambda_f": 6.0, "beta": 5.0}
    data = {
        "name": "all-tasks",
        "robot": talos_robot(),
        "dt": 0.01,
        "objects": [
            {
                "name": "can",
                "shape": {"cylinder": [0.03, 0.12]},
                "pose": {"position": [0.25, -0.35, 0.85]},
                "frames": {"grasp": {"position": [0.0, 0.0, 0.02]}},
                "attach": {"frame": "gripper_right_base_link", "from": "close_right.regulated"},
            },
            {
                "name": "door",
                "shape": {"box": [0.02, 0.6, 0.8]},
                "pose": {"position": [0.3, 0.5, 0.85]},
                "hinge": {"axis": [0, 0, 1], "point": [0.3, 0.65, 0.85], "range": [-1.0, 1.0]},
                "attach": {
                    "frame": "gripper_left_base_link",
                    "from": "reach_handle.regulated",
                    "until": "turn_door.removal",
                },
            },
            {
                "name": "handle",
                "shape": {"capsule": [0.01, 0.1]},
                "parent": "door",
                "pose": {"position": [0.2, 0.42, 0.82], "rpy": [0.2, -0.5, 0.16]},
            },
            {
                "name": "marker",
                "shape": {"sphere": [0.02]},
                "pose": {"position": [0.1, 0.0, 1.2]},
                "attach": {
                    "frame": "torso_2_link",
                    "from": "look_ahead.entry",
                    "until": "look_ahead.removal",
                },
            },
        ],
        "tasks": [
            {
                "name": "open_right",
                "type": "joints",
                "joints": ["gripper_right_joint"],
                "target": [-0.5],
                "gain": grip,
            },
            {
                "name": "reach_can",
                "type": "position",
                "frame": "gripper_right_base_link",
                "target": {"frame": "can.grasp"},
                "gain": g,
            },
            {
                "name": "close_right",
                "type": "joints",
                "joints": ["gripper_right_joint"],
                "target": [0.0],
                "gain": grip,
            },
            {
                "name": "lift_can",
                "type": "position",
                "frame": "can",
                "target": {"position": [0.3, -0.3, 0.95]},
                "gain": g,
            },
            {
                "name": "reach_handle",
                "type": "relative",
                "frame": "gripper_left_base_link",
                "reference": "handle",
                "gain": g,
                "tolerance": 0.02,
            },
            {
                "name": "turn_door",
                "type": "hinge",
                "object": "door",
                "target": 0.25,
                "gain": {"lambda_i": 1.0, "lambda_f": 2.0, "beta": 5.0},
            },
            {
                "name": "look_can",
                "type": "gaze",
                "frame": "rgbd_link",
                "axis": [0.6, 0.0, -0.8],
                "target": {"frame": "can"},
                "gain": 1.0,
                "tolerance": 0.02,
            },
            {
                "name": "look_ahead",
                "type": "gaze",
                "frame": "rgbd_link",
                "target": {"point": [1.5, 0.2, 1.3]},
                "gain": 3.0,
                "tolerance": 0.02,
            },
            {
                "name": "orient_left",
                "type": "orientation",
                "frame": "gripper_left_base_link",
                "target": {"frame": "handle"},
                "gain": 3.0,
                "tolerance": 0.02,
            },
            {
                "name": "pose_right",
                "type": "pose",
                "frame": "gripper_right_base_link",
                "target": {"position": [0.3, -0.28, 1.0], "rpy": [0.25, 0.45, 2.95]},
                "gain": g,
                "tolerance": 0.02,
            },
            {
                "name": "posture",
                "type": "posture",
                "target": {"torso_2_joint": 0.05},
                "gain": 0.5,
                "tolerance": 0.02,
            },
        ],
    }
    mission = mission_from_dict(data)
    times = {
        "open_right": (0.0, 1.2),
        "reach_can": (0.2, 2.4),
        "close_right": (1.3, 2.6),
        "lift_can": (2.4, 4.5),
        "reach_handle": (0.0, 2.0),
        "turn_door": (2.0, 4.0),
        "look_can": (0.5, 4.5),
        "look_ahead": (4.6, 6.0),
        "orient_left": (4.2, 6.0),
        "pose_right": (4.5, 6.0),
        "posture": (0.0, 6.0),
    }
    return mission, schedule_of(mission, times, 6.0)


@pytest.fixture(scope="session")
def every_task_mission() -> tuple[Mission, Schedule]:
    """Talos with every task type, held, hinged and released objects, and its schedule."""
    return _every_task()
