"""Shared fixtures: robots are loaded once per test session."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from sotseq.robot import RobotModel, load_robot


@pytest.fixture(scope="session")
def talos() -> RobotModel:
    """Talos with its legs locked in the half-sitting pose: the 20-DOF upper body."""
    full = load_robot("talos")
    return load_robot("talos", [n for n in full.joint_names if n.startswith("leg")])


@pytest.fixture(scope="session")
def panda() -> RobotModel:
    """Franka Panda arm with its fingers."""
    return load_robot("panda")


@pytest.fixture()
def rng() -> np.random.Generator:
    """A seeded generator: every test is reproducible."""
    return np.random.default_rng(20261213)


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
