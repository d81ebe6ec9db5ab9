"""Helpers shared by several test modules (no test module imports another)."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import yaml

from sotseq.mission.model import Mission, mission_from_dict
from sotseq.optimization import (
    Workspace,
    build_problem,
)
from sotseq.schedule.model import Schedule
from sotseq.simulation.result import SimulationResult

#: The repository, and the example mission (by absolute path, never relative to the cwd).
ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
TWO_HANDS = EXAMPLES / "talos_two_hands.yaml"
LEGS = [f"leg_{side}_{i}_joint" for side in ("left", "right") for i in range(1, 7)]
GRIP_TARGET, REACH_TARGET = -0.5, [0.2, 0.5, 0.85]
#: Both elbows bent: the initial posture of most Talos test missions [rad].
ELBOWS = {"arm_left_4_joint": -0.6, "arm_right_4_joint": -0.6}


# -- the Talos missions of the tests, built from shared parts ------------------------------
def talos_robot(initial: dict[str, float] | None = ELBOWS) -> dict:
    """Talos with its legs locked (the 20-DOF upper body), from ``initial`` (None: none)."""
    robot: dict = {"model": "talos", "locked_joints": list(LEGS)}
    if initial is not None:
        robot["initial"] = dict(initial)
    return robot


def talos_mission(name: str, **fields) -> dict:
    """A Talos mission: ``name``, :func:`talos_robot`, dt = 0.01 s, then ``fields``.

    A ``robot`` or ``dt`` among ``fields`` replaces the default, in place.
    """
    return {"name": name, "robot": talos_robot(), "dt": 0.01, **fields}


def grip_task(**fields) -> dict:
    """The "grip" task: the left gripper to GRIP_TARGET (ε = 0.01), plus ``fields``."""
    return {
        "name": "grip",
        "type": "joints",
        "joints": ["gripper_left_joint"],
        "target": [GRIP_TARGET],
        "tolerance": 0.01,
        **fields,
    }


def reach_task(target: list[float] | dict, **fields) -> dict:
    """The "reach" task: the left gripper to ``target`` (ε = 5 mm), plus ``fields``.

    ``target``: a position [m], or a target mapping as a mission file writes it.
    """
    return {
        "name": "reach",
        "type": "position",
        "frame": "gripper_left_base_link",
        "target": dict(target) if isinstance(target, dict) else {"position": list(target)},
        "tolerance": 0.005,
        "gain": {"lambda_i": 2.5, "lambda_f": 4.0, "beta": 20.0},
        **fields,
    }


#: The files every run folder holds (simulate, baseline, optimize, demo, execute).
RUN_FILES = frozenset(
    {"schedule.json", "trajectory.npz", "report.json", "gantt.png", "errors.png", "dynamics.png"}
    | {"report.html"}
)
TOL = 1e-8


def schedule_of(mission: Mission, times: dict[str, tuple[float, float]], end: float) -> Schedule:
    """A schedule with the mission's gains and the given (entry, removal) per task."""
    return Schedule(
        np.array([times[t.name][0] for t in mission.tasks], dtype=float),
        np.array([times[t.name][1] for t in mission.tasks], dtype=float),
        np.array([t.gain.lambda_i for t in mission.tasks]),
        np.array([t.gain.lambda_f for t in mission.tasks]),
        np.array([t.gain.beta for t in mission.tasks]),
        end,
    )


def assert_same_run(ref: SimulationResult, fast: SimulationResult) -> None:
    """The fast run is the reference run: same grid, q to 1e-8 at every point, etc."""
    np.testing.assert_array_equal(fast.t, ref.t)
    np.testing.assert_array_equal(fast.entry_index, ref.entry_index)
    np.testing.assert_array_equal(fast.removal_index, ref.removal_index)
    np.testing.assert_array_equal(fast.active, ref.active)
    np.testing.assert_allclose(fast.q, ref.q, rtol=0, atol=TOL)
    np.testing.assert_allclose(fast.qd, ref.qd, rtol=0, atol=10 * TOL)
    np.testing.assert_allclose(fast.errors, ref.errors, rtol=0, atol=TOL)
    np.testing.assert_array_equal(np.isnan(fast.regulation), np.isnan(ref.regulation))
    np.testing.assert_allclose(fast.regulation, ref.regulation, rtol=0, atol=TOL)
    assert fast.object_poses.shape == ref.object_poses.shape
    np.testing.assert_allclose(fast.object_poses, ref.object_poses, rtol=0, atol=TOL)
    assert fast.hinge_angles.shape == ref.hinge_angles.shape
    np.testing.assert_allclose(fast.hinge_angles, ref.hinge_angles, rtol=0, atol=TOL)
    np.testing.assert_allclose(fast.grasp_gap, ref.grasp_gap, rtol=0, atol=TOL)
    assert fast.dt == ref.dt
    assert fast.schedule is ref.schedule


def mission_dict(with_schedule: bool = True) -> dict:
    """grip then reach (begin-begin), beside a table the left arm must not touch."""
    tasks = [
        grip_task(
            gain={"lambda_i": 2.0, "lambda_f": 4.0, "beta": 5.0},
            schedule={"entry": 0.0, "removal": 1.4},
        ),
        reach_task(REACH_TARGET, schedule={"entry": 0.3, "removal": 1.6}),
    ]
    if not with_schedule:
        for t in tasks:
            del t["schedule"]
    return talos_mission(
        "cli-test",
        objects=[
            {
                "name": "table",
                "shape": {"box": [0.6, 1.2, 0.05]},
                "pose": {"position": [0.65, 0, 0.6]},
            }
        ],
        tasks=tasks,
        relations=[{"before": "grip", "after": "reach", "type": "begin-begin"}],
        constraints={
            "collisions": [{"robot": ["arm_left_7_link"], "object": "table", "margin": 0.01}]
        },
    )


FRAMES = {
    "talos": ["gripper_left_base_link", "gripper_right_base_link", "rgbd_link", "torso_2_link"],
    "panda": ["panda_hand_tcp", "panda_leftfinger", "panda_rightfinger", "panda_link4"],
}


def _pose_mission():
    """Talos turning and placing both hands: pose, orientation, relative and gaze tasks."""
    data = yaml.safe_load(TWO_HANDS.read_text(encoding="utf-8"))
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
            "name": "hands_apart",  # relative to a robot frame, which moves
            "type": "relative",
            "frame": "gripper_left_base_link",
            "reference": "gripper_right_base_link",
            "target": {"position": [0.0, 0.45, 0.05], "rpy": [0.1, 0.0, -0.2]},
            "tolerance": 0.01,
            "optional": True,
            "gain": {"lambda_i": 0.4, "lambda_f": 1.5, "beta": 10.0},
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


def _smooth_point(problem, gain_change=0.0037, later_removals=False):
    """A schedule of ``problem`` where no two events meet (the effect is smooth).

    The k-th gain is scaled by 1 + ``gain_change`` · k; removals move a few ms earlier, or
    later with ``later_removals`` (for missions whose accelerations or torques sit near
    their limits, so that only small gain changes hold).
    """
    x = problem.x0.copy()
    shift = 1.0 if later_removals else -1.0
    for k, name in enumerate(problem.variable_names):
        if name.startswith("dtI") and x[k] > 0:
            x[k] += 0.0137 * (1 + k % 3)
        elif name.startswith("dtF"):
            x[k] += shift * 0.0071 * (1 + k % 2)
        elif name == "t_end":
            x[k] += 0.55 if later_removals else 0.05
        else:
            x[k] *= 1 + gain_change * k  # gains: no left/right symmetry, no ties
    return x


def _assert_matches_central_differences(problem, x, J, steps, floor=1e-6, rough_share=0.01):
    """Every entry of J agrees to 1e-4 with the central differences at *every* step size.

    Relative to the entry, or to its row's largest derivative, at least ``floor`` (rows
    whose derivative is zero: round-off of the differences is not an error). At a bound
    (an entry at t = 0) the difference is one-sided. Below a step the constraints are
    rough, so where the differences of two step sizes disagree with each other by more
    than the tolerance they are no reference: such an entry need only agree with one of
    them, and at most ``rough_share`` of the entries may be such.
    """
    ws = Workspace(problem)

    def values(z):
        return np.array([c.value for c in ws.evaluate(z).constraints])

    v0 = values(x)
    row_scale = np.maximum(np.abs(J).max(axis=1), floor)
    fds = np.empty((len(steps), *J.shape))
    for i, h in enumerate(steps):
        for k, name in enumerate(problem.variable_names):
            step = h * max(1.0, abs(x[k])) if name.startswith(("lambda", "beta")) else h
            e = np.zeros_like(x)
            e[k] = step
            if x[k] - step < problem.lower[k]:
                fds[i, :, k] = (values(x + e) - v0) / step
            else:
                fds[i, :, k] = (values(x + e) - values(x - e)) / (2 * step)
    scale = np.maximum(np.abs(fds).max(axis=0), row_scale[:, None])
    err = np.abs(fds - J[None]) / scale  # per step size
    rough = (fds.max(axis=0) - fds.min(axis=0)) / scale > 1e-4  # the steps disagree
    bad = np.where(rough, err.min(axis=0), err.max(axis=0))
    worst = np.unravel_index(np.argmax(bad), bad.shape)
    assert bad.max() <= 1e-4, (
        problem.constraint_names[worst[0]],
        problem.variable_names[worst[1]],
        bad.max(),
    )
    assert rough.mean() <= rough_share, f"{rough.sum()} of {rough.size} entries are rough"


def _carry_mission(can_grasp="close_right.regulated"):
    """Talos grasps a can and a door's handle while its hands still move, then lifts the can
    (a pose task on its frame) and turns the door (a hinge task); the reaching tasks stay
    in the stack after the grasps, relative to frames that now move with the hands.

    ``can_grasp``: the event at which the right hand grasps the can.
    """
    return mission_from_dict(_carry_dict(can_grasp))


def _carry_dict(can_grasp="close_right.regulated"):
    """The mission of :func:`_carry_mission`, as a dictionary."""
    g = {"lambda_i": 0.5, "lambda_f": 3.0, "beta": 20.0}
    data = {
        "name": "carry",
        "robot": talos_robot({**ELBOWS, "gripper_right_joint": -0.6}),
        "dt": 0.01,
        "objects": [
            {
                "name": "can",
                "shape": {"cylinder": [0.03, 0.12]},
                "pose": {"position": [0.3, -0.3, 0.85]},
                "frames": {"grasp": {"position": [0.0, 0.0, 0.02]}},
                "attach": {"frame": "gripper_right_base_link", "from": can_grasp},
            },
            {
                "name": "door",
                "shape": {"box": [0.02, 0.6, 0.8]},
                "pose": {"position": [0.3, 0.5, 0.85]},
                "hinge": {"axis": [0, 0, 1], "point": [0.3, 0.65, 0.85], "range": [-1.0, 1.0]},
                "attach": {"frame": "gripper_left_base_link", "from": "reach_handle.regulated"},
            },
            {
                "name": "handle",
                "shape": {"capsule": [0.01, 0.1]},
                "parent": "door",
                "pose": {"position": [0.2, 0.42, 0.82], "rpy": [0.2, -0.5, 0.16]},
            },
        ],
        "tasks": [
            {
                "name": "reach_can",
                "type": "position",
                "frame": "gripper_right_base_link",
                "target": {"frame": "can.grasp"},
                "gain": g,
                "tolerance": 0.005,
            },
            {
                "name": "close_right",
                "type": "joints",
                "joints": ["gripper_right_joint"],
                "target": [0.0],
                "gain": {"lambda_i": 3.0, "lambda_f": 6.0, "beta": 5.0},
                "tolerance": 0.01,
            },
            {
                "name": "lift_can",
                "type": "pose",
                "frame": "can",
                "target": {"position": [0.3, -0.3, 0.95], "rpy": [0, 0, 0]},
                "gain": g,
                "tolerance": 0.005,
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
                "tolerance": 0.01,
            },
        ],
        "relations": [
            {"before": "reach_can", "after": "close_right", "type": "begin-begin"},
            {"before": "close_right", "after": "lift_can", "type": "regulated-begin"},
            {"before": "reach_handle", "after": "turn_door", "type": "regulated-begin"},
        ],
        "constraints": {
            "joint_limits": True,
            "velocity_limits": True,
            "grasp_gap": 0.02,
            "collisions": [
                {
                    "robot": ["arm_right_5_link", "arm_right_6_link", "arm_right_7_link"],
                    "object": "door",
                    "margin": 0.01,
                }
            ],
        },
    }
    return data


def _every_task_point(every_task_mission):
    """The fast simulator's every-task mission at a point where no events meet."""
    mission, sched = every_task_mission
    problem = build_problem(mission, start=sched)
    x = problem.x0.copy()
    for k, name in enumerate(problem.variable_names):  # no two events, no grid point, meet
        if name.startswith(("dtI", "dtF")) and x[k] > 0:
            x[k] += 0.0123 * np.sqrt(k + 2)
        elif name == "t_end":
            x[k] += 0.05
        elif not name.startswith(("dtI", "dtF")):
            x[k] *= 1 + 0.0037 * k
    for name, shift in (("dtI:open_right", 0.0173), ("dtI:posture", 0.0213)):
        x[problem.variable_names.index(name)] += shift
    x[problem.variable_names.index("dtI:reach_handle")] += 0.0317
    return problem, x


def joint_task(name: str, joint: str, target: float) -> dict:
    return {
        "name": name,
        "type": "joints",
        "joints": [joint],
        "target": [target],
        "tolerance": 0.01,
        "gain": {"lambda_i": 1.0, "lambda_f": 2.0, "beta": 5.0},
    }


def mission(relations=(), velocity=True, tasks=None, initial=None):
    return mission_from_dict(
        {
            "name": "ur5-joints",
            "robot": {"model": "ur5", **({"initial": initial} if initial else {})},
            "dt": 0.01,
            "tasks": tasks
            or [joint_task("a", "shoulder_pan_joint", 0.8), joint_task("b", "elbow_joint", 0.6)],
            "relations": list(relations),
            "constraints": {"joint_limits": True, "velocity_limits": velocity},
        }
    )


# -- a real Dask cluster on 127.0.0.1 -------------------------------------------------------
#: The ``dask`` command of this environment.
DASK = shutil.which("dask") or str(Path(sys.executable).with_name("dask"))


def free_port() -> int:
    """A TCP port of 127.0.0.1 free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


@contextmanager
def dask_cluster(workers: int = 2) -> Iterator[tuple[str, list[subprocess.Popen]]]:
    """``dask scheduler`` and ``workers`` ``dask worker`` processes (no nanny, named w0,
    w1...) on 127.0.0.1, importing this checkout; shut down on exit.

    Yields:
        The scheduler's address and the worker processes.
    """
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "env": env}
    scheduler = [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"]
    procs = [subprocess.Popen(scheduler, **quiet)]
    from distributed import Client

    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        started = [
            subprocess.Popen(
                [DASK, "worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard"]
                + ["--host", "127.0.0.1", "--name", f"w{i}"],
                **quiet,
            )
            for i in range(workers)
        ]
        procs += started
        with Client(addr, timeout=30) as client:
            client.wait_for_workers(workers, timeout=60)
        yield addr, started
    finally:
        _stop(procs)
