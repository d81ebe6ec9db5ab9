"""sotseq export: every file is read back and compared with trajectory.npz."""

from __future__ import annotations

import contextlib
import csv
import io
import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from support import reach_task, talos_mission

from sotseq.cli.main import EXIT_BAD_INPUT, EXIT_OK, main
from sotseq.outputs.recorded import load_run, resample, sample_times

REACH_TARGET = [0.25, 0.35, 0.9]
STORE = get_typestore(Stores.ROS2_HUMBLE)


def mission_dict() -> dict:
    """Two tasks; a can grasped at the reach's regulation and released at its removal."""
    return talos_mission(
        "export-test",
        end=1.5,
        objects=[
            {
                "name": "table",
                "shape": {"box": [0.6, 1.2, 0.05]},
                "pose": {"position": [0.65, 0, 0.6]},
            },
            {
                "name": "can",
                "shape": {"cylinder": [0.03, 0.1]},
                "pose": {"position": [0.3, 0.35, 0.95], "rpy": [0.0, 0.2, 0.0]},
                "attach": {
                    "frame": "gripper_left_base_link",
                    "from": "reach.regulated",
                    "until": "lift.removal",
                },
            },
        ],
        tasks=[
            reach_task(
                REACH_TARGET,
                tolerance=0.05,  # regulated while the hand still moves
                schedule={"entry": 0.0, "removal": 0.8},
            ),
            reach_task(
                [0.3, 0.3, 1.1],
                name="lift",
                gain={"lambda_i": 3.0, "lambda_f": 5.0, "beta": 20.0},
                schedule={"entry": 0.6, "removal": 1.3},
            ),
        ],
    )


def run_cli(*args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("export")
    mission = root / "mission.yaml"
    mission.write_text(yaml.safe_dump(mission_dict(), sort_keys=False))
    code, _, err = run_cli("simulate", mission, "--out", root / "run", "--quiet")
    assert code == EXIT_OK, err
    return root / "run"


@pytest.fixture(scope="module")
def npz(run_dir):
    with np.load(run_dir / "trajectory.npz") as data:
        return {k: data[k] for k in data.files}


def read_bag(path: Path) -> dict[str, list[tuple[int, object, bytes]]]:
    topics: dict[str, list[tuple[int, object, bytes]]] = {}
    with Reader(path) as reader:
        for conn, stamp, raw in reader.messages():
            msg = STORE.deserialize_cdr(raw, conn.msgtype)
            topics.setdefault(conn.topic, []).append((stamp, msg, bytes(raw)))
    return topics


def stamp_s(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def euler_line(npz, ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q and q̇ at ts from the Euler step that holds ts: q_n + (ts − t_n) q̇_n.

    A sample within 1 ns of a point (k / rate on the grid k·dt) takes that point's q̇.
    """
    t, q, qd = npz["t"], npz["q"], npz["qd"]
    n = np.searchsorted(t, ts + 1e-9, side="right") - 1
    i = np.minimum(n, t.size - 2)
    return q[i] + (ts - t[i])[:, None] * qd[i], qd[n]


def test_the_run_records_its_grasp_and_release(run_dir):
    report = json.loads((run_dir / "report.json").read_text())
    sched = json.loads((run_dir / "schedule.json").read_text())
    reach, lift = sched["tasks"]
    assert report["object_events"] == [
        {
            "time": reach["regulation"],
            "event": "grasp",
            "object": "can",
            "frame": "gripper_left_base_link",
            "task": "reach",
            "at": "regulated",
        },
        {
            "time": lift["removal"],
            "event": "release",
            "object": "can",
            "frame": "gripper_left_base_link",
            "task": "lift",
            "at": "removal",
        },
    ]


def test_the_bag_holds_every_point_of_the_run(run_dir, npz, tmp_path):
    code, out, err = run_cli("export", run_dir, "--format", "rosbag2", "--out", tmp_path / "bag")
    assert code == EXIT_OK, err
    assert "/joint_states" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]  # no temporary left
    assert (tmp_path / "bag" / "bag.mcap").is_file()
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())
    assert meta["rosbag2_bagfile_information"]["storage_identifier"] == "mcap"
    topics = read_bag(tmp_path / "bag")
    report = json.loads((run_dir / "report.json").read_text())
    locked = report["robot"]["locked_joints"]
    t, q, qd, nq = npz["t"], npz["q"], npz["qd"], npz["q"].shape[1]

    js = topics["/joint_states"]
    assert len(js) == t.size
    names = list(npz["joint_names"]) + list(locked)
    for k, (stamp, msg, raw) in enumerate(js):
        assert list(msg.name) == names
        assert abs(stamp_s(msg.header.stamp) - t[k]) <= 1e-9 and abs(stamp * 1e-9 - t[k]) <= 1e-9
        np.testing.assert_allclose(msg.position[:nq], q[k], rtol=0, atol=1e-9)
        np.testing.assert_allclose(msg.velocity[:nq], qd[k], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(msg.position[nq:], list(locked.values()))
        np.testing.assert_array_equal(msg.velocity[nq:], 0.0)
        assert len(msg.effort) == 0
        # the patched template is byte for byte rosbags' own serialization
        assert bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")) == raw

    tf = topics["/tf"]
    assert len(tf) == t.size
    objects = list(npz["object_names"])
    for k, (_, msg, raw) in enumerate(tf):
        assert [x.child_frame_id for x in msg.transforms] == objects
        for j, x in enumerate(msg.transforms):
            assert x.header.frame_id == "world"
            assert abs(stamp_s(x.header.stamp) - t[k]) <= 1e-9
            r, p = x.transform.rotation, x.transform.translation
            rot = pin.Quaternion(r.w, r.x, r.y, r.z).toRotationMatrix()
            np.testing.assert_allclose(rot, npz["object_poses"][k, j, :3, :3], atol=1e-9)
            np.testing.assert_allclose([p.x, p.y, p.z], npz["object_poses"][k, j, :3, 3], atol=1e-9)
        assert bytes(STORE.serialize_cdr(msg, "tf2_msgs/msg/TFMessage")) == raw
    can = objects.index("can")
    travel = np.linalg.norm(
        npz["object_poses"][-1, can, :3, 3] - npz["object_poses"][0, can, :3, 3]
    )
    assert travel > 0.05  # the can moves in /tf

    ((_, static, _),) = topics["/tf_static"]
    (x,) = static.transforms
    assert (x.header.frame_id, x.child_frame_id) == ("world", "base_link")
    base = np.array(report["robot"]["base_placement"])
    p = x.transform.translation
    np.testing.assert_allclose([p.x, p.y, p.z], base[:3, 3], atol=1e-12)

    ((_, shapes, _),) = topics["/sotseq/objects"]
    table, cylinder = shapes.markers
    assert (table.header.frame_id, table.type) == ("table", table.CUBE)
    assert [table.scale.x, table.scale.y, table.scale.z] == [0.6, 1.2, 0.05]
    assert (cylinder.header.frame_id, cylinder.type) == ("can", cylinder.CYLINDER)
    assert [cylinder.scale.x, cylinder.scale.y, cylinder.scale.z] == [0.06, 0.06, 0.1]
    assert table.frame_locked and cylinder.frame_locked  # they follow /tf

    events = [(stamp, json.loads(msg.data)) for stamp, msg, _ in topics["/sotseq/events"]]
    sched = json.loads((run_dir / "schedule.json").read_text())
    expected = {("grasp", "reach"), ("release", "lift")}
    for task in sched["tasks"]:
        expected |= {("entry", task["name"]), ("removal", task["name"])}
        expected |= {("regulation", task["name"])} if task["regulation"] is not None else set()
        (entry,) = [e for _, e in events if e["event"] == "entry" and e["task"] == task["name"]]
        assert entry["lambda_i"] == task["lambda_i"] and entry["beta"] == task["beta"]
        assert entry["time"] == task["entry"]
    assert {(e["event"], e["task"]) for _, e in events} == expected
    assert all(abs(stamp * 1e-9 - e["time"]) <= 1e-9 for stamp, e in events)
    assert [s for s, _ in events] == sorted(s for s, _ in events)


def test_the_bag_at_a_rate_samples_the_euler_motion(run_dir, npz, tmp_path):
    rate = 30.0
    code, _, err = run_cli(
        "export", run_dir, "--format", "rosbag2", "--out", tmp_path / "bag", "--rate", rate
    )
    assert code == EXIT_OK, err
    topics = read_bag(tmp_path / "bag")
    t, nq = npz["t"], npz["q"].shape[1]
    ts = np.array([stamp_s(m.header.stamp) for _, m, _ in topics["/joint_states"]])
    assert ts.size == int(np.ceil(t[-1] * rate - 1e-9)) + 1  # k/rate before the end, the end
    np.testing.assert_allclose(ts[:-1], np.arange(ts.size - 1) / rate, atol=1e-9)
    assert ts[-1] == pytest.approx(t[-1], abs=1e-9)
    ts = np.append(np.arange(ts.size - 1) / rate, t[-1])  # the exact instants (stamps: ns)
    q = np.array([m.position[:nq] for _, m, _ in topics["/joint_states"]])
    qd = np.array([m.velocity[:nq] for _, m, _ in topics["/joint_states"]])
    q_line, qd_line = euler_line(npz, ts)
    np.testing.assert_allclose(q, q_line, rtol=0, atol=1e-9)
    np.testing.assert_allclose(qd, qd_line, rtol=0, atol=1e-9)
    # within interpolation error of the nearest stored point: |q(ts) − q_m| ≤ |q̇|max |ts − t_m|
    m = np.abs(t[None, :] - ts[:, None]).argmin(axis=1)
    bound = np.abs(npz["qd"]).max(axis=0) * np.abs(ts - t[m])[:, None] + 1e-12
    assert np.all(np.abs(q - npz["q"][m]) <= bound)
    # object poses: on the segment between the poses of the step's two ends
    poses = npz["object_poses"]
    n = np.minimum(np.searchsorted(t, ts + 1e-9, side="right") - 1, t.size - 2)
    for k, (_, msg, _) in enumerate(topics["/tf"]):
        for j, x in enumerate(msg.transforms):
            p0, p1 = poses[n[k], j], poses[n[k] + 1, j]
            p = np.array([x.transform.translation.x, x.transform.translation.y,
                          x.transform.translation.z])  # fmt: skip
            a = (ts[k] - t[n[k]]) / (t[n[k] + 1] - t[n[k]])
            np.testing.assert_allclose(p, p0[:3, 3] + a * (p1[:3, 3] - p0[:3, 3]), atol=1e-9)
            r = x.transform.rotation
            rot = pin.Quaternion(r.w, r.x, r.y, r.z).toRotationMatrix()
            step = np.linalg.norm(pin.log3(p0[:3, :3].T @ p1[:3, :3]))
            assert np.linalg.norm(pin.log3(p0[:3, :3].T @ rot)) <= step + 1e-9
            assert np.linalg.norm(pin.log3(rot.T @ p1[:3, :3])) <= step + 1e-9


def test_the_trajectory_is_a_joint_trajectory_message_sampled_at_the_rate(run_dir, npz, tmp_path):
    out = tmp_path / "traj.yaml"
    code, _, err = run_cli("export", run_dir, "--format", "trajectory", "--out", out)
    assert code == EXIT_OK, err
    msg = yaml.safe_load(out.read_text())
    types = STORE.types
    fields = lambda name: set(types[name].__dataclass_fields__) - {"__msgtype__"}  # noqa: E731
    assert set(msg) == fields("trajectory_msgs/msg/JointTrajectory")
    assert set(msg["header"]) == fields("std_msgs/msg/Header")
    assert set(msg["points"][0]) == fields("trajectory_msgs/msg/JointTrajectoryPoint")
    assert set(msg["points"][0]["time_from_start"]) == fields("builtin_interfaces/msg/Duration")
    assert msg["joint_names"] == list(npz["joint_names"])
    ts = np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"]
                   for p in msg["points"]])  # fmt: skip
    np.testing.assert_allclose(ts, sample_times(float(npz["t"][-1]), 100.0), atol=1e-9)
    assert np.all(np.diff(ts) > 0)  # a joint trajectory controller needs increasing times
    q_line, qd_line = euler_line(npz, ts)
    np.testing.assert_allclose([p["positions"] for p in msg["points"]], q_line, atol=1e-9)
    np.testing.assert_allclose([p["velocities"] for p in msg["points"]], qd_line, atol=1e-9)
    # the message builds and serializes with ROS 2's own definition
    point_t = types["trajectory_msgs/msg/JointTrajectoryPoint"]
    ros = types["trajectory_msgs/msg/JointTrajectory"](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](**msg["header"]["stamp"]),
            frame_id=msg["header"]["frame_id"],
        ),
        joint_names=msg["joint_names"],
        points=[
            point_t(
                positions=np.array(p["positions"]),
                velocities=np.array(p["velocities"]),
                accelerations=np.array(p["accelerations"], dtype=float),
                effort=np.array(p["effort"], dtype=float),
                time_from_start=types["builtin_interfaces/msg/Duration"](**p["time_from_start"]),
            )
            for p in msg["points"]
        ],
    )
    raw = STORE.serialize_cdr(ros, "trajectory_msgs/msg/JointTrajectory")
    back = STORE.deserialize_cdr(raw, "trajectory_msgs/msg/JointTrajectory")
    np.testing.assert_array_equal(back.points[-1].positions, msg["points"][-1]["positions"])


def test_the_csv_has_a_header_and_every_point(run_dir, npz, tmp_path):
    out = tmp_path / "run.csv"
    code, _, err = run_cli("export", run_dir, "--format", "csv", "--out", out)
    assert code == EXIT_OK, err
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    names = list(npz["joint_names"])
    assert rows[0] == ["time", *(f"{n}.position" for n in names), *(f"{n}.velocity" for n in names)]
    data = np.array(rows[1:], dtype=float)
    expected = np.column_stack([npz["t"], npz["q"], npz["qd"]])
    np.testing.assert_allclose(data, expected, rtol=0, atol=1e-9)


def test_the_library_resampling_is_exact_at_the_stored_points(run_dir, npz):
    run = load_run(run_dir)
    q, qd = resample(run, npz["t"])
    np.testing.assert_allclose(q, npz["q"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(qd, npz["qd"])


def test_a_second_export_replaces_the_bag(run_dir, tmp_path):
    bag = tmp_path / "bag"
    assert run_cli("export", run_dir, "--format", "rosbag2", "--out", bag)[0] == EXIT_OK
    code, _, err = run_cli("export", run_dir, "--format", "rosbag2", "--out", bag, "--rate", 10)
    assert code == EXIT_OK, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag"]
    assert len(read_bag(bag)["/joint_states"]) < 20


def bad_runs(run_dir: Path, root: Path) -> dict[str, Path]:
    corrupt = root / "corrupt"
    corrupt.mkdir()
    for name in ("schedule.json", "report.json"):
        (corrupt / name).write_bytes((run_dir / name).read_bytes())
    (corrupt / "trajectory.npz").write_bytes(b"PK\x03\x04 not a zip")
    no_report = root / "no_report"
    no_report.mkdir()
    for name in ("schedule.json", "trajectory.npz"):
        (no_report / name).write_bytes((run_dir / name).read_bytes())
    bad_json = root / "bad_json"
    bad_json.mkdir()
    for name in ("report.json", "trajectory.npz"):
        (bad_json / name).write_bytes((run_dir / name).read_bytes())
    (bad_json / "schedule.json").write_text("{not json")
    no_times = root / "no_times"
    no_times.mkdir()
    for name in ("report.json", "trajectory.npz"):
        (no_times / name).write_bytes((run_dir / name).read_bytes())
    sched = json.loads((run_dir / "schedule.json").read_text())
    del sched["tasks"][0]["entry"]
    (no_times / "schedule.json").write_text(json.dumps(sched))
    return {"corrupt": corrupt, "no_report": no_report, "bad_json": bad_json, "no_times": no_times}


@pytest.mark.parametrize(
    "case, args, message",
    [
        ("missing", ["--format", "csv"], "does not exist"),
        ("corrupt", ["--format", "csv"], "corrupt"),
        ("no_report", ["--format", "rosbag2"], "report.json is missing"),
        ("bad_json", ["--format", "trajectory"], "malformed JSON"),
        ("no_times", ["--format", "rosbag2"], "malformed task or object events"),
        ("ok", ["--format", "ros1bag"], "valid: rosbag2, trajectory, csv"),
        ("ok", ["--format", "csv", "--rate", "0"], "--rate must be in"),
        ("ok", ["--format", "csv", "--rate", "-5"], "--rate must be in"),
        ("ok", ["--format", "csv", "--rate", "nan"], "--rate must be in"),
        ("ok", ["--format", "csv", "--rate", "inf"], "--rate must be in"),
        ("ok", ["--format", "csv", "--rate", "fast"], "--rate must be a number"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(run_dir, tmp_path, case, args, message):
    runs = bad_runs(run_dir, tmp_path)
    folder = {"missing": tmp_path / "nowhere", "ok": run_dir}.get(case) or runs[case]
    out = tmp_path / "out" / "x.csv"
    code, _, err = run_cli("export", folder, *args, "--out", out)
    assert code == EXIT_BAD_INPUT
    assert err.count("\n") == 1 and message in err and "Traceback" not in err, err
    assert not out.parent.exists() or not any(out.parent.iterdir())


@pytest.mark.parametrize("fmt", ["rosbag2", "trajectory", "csv"])
def test_an_unwritable_out_is_one_line_and_exit_2(run_dir, tmp_path, fmt):
    blocker = tmp_path / "file"
    blocker.write_text("a file, not a folder")
    code, _, err = run_cli("export", run_dir, "--format", fmt, "--out", blocker / "x")
    assert code == EXIT_BAD_INPUT
    assert err.count("\n") == 1 and "cannot write --out" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_a_bag_never_replaces_a_folder_that_is_not_a_bag(run_dir, tmp_path):
    keep = tmp_path / "mine"
    keep.mkdir()
    (keep / "notes.txt").write_text("keep me")
    code, _, err = run_cli("export", run_dir, "--format", "rosbag2", "--out", keep)
    assert code == EXIT_BAD_INPUT and "is not a bag folder" in err
    assert (keep / "notes.txt").read_text() == "keep me"
