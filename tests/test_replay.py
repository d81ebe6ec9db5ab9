"""The HTML replay: self-contained page, animation content, size, checks, clean-up."""

from __future__ import annotations

import base64
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import umsgpack

from sotseq.errors import SotseqError
from sotseq.outputs.replay import ReplayObject, write_replay
from sotseq.robot.model import RobotModel, load_robot

MAX_BYTES = 4_000_000


@pytest.fixture(scope="module")
def upper() -> RobotModel:
    full = load_robot("talos")
    return load_robot("talos", [n for n in full.joint_names if n.startswith("leg")])


def _pose(x: float, y: float, z: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = [x, y, z]
    return pose


def motion(robot: RobotModel, n: int = 30, duration: float = 1.2):
    times = np.linspace(0.0, duration, n)
    s = times / duration
    qs = np.repeat(robot.q_reference[None], n, axis=0)
    qs[:, robot.joint_index("arm_left_1_joint")] -= 1.2 * s
    qs[:, robot.joint_index("arm_left_4_joint")] -= 1.0 * s
    qs[:, robot.joint_index("torso_1_joint")] += 0.6 * s
    box = np.repeat(_pose(0.7, 0.0, 0.8)[None], n, axis=0)
    can = np.stack([_pose(0.6, 0.4 - 0.3 * si, 1.0) for si in s])
    objects = [
        ReplayObject("table", {"box": [0.4, 0.8, 0.05]}, box, (0.85, 0.55, 0.15, 1.0)),
        ReplayObject("can", {"cylinder": [0.04, 0.15]}, can, (0.9, 0.1, 0.1, 1.0)),
    ]
    return times, qs, objects


def commands(page: str) -> list[dict]:
    blobs = re.findall(r'sotseqCommand\("([A-Za-z0-9+/=]*)"\)', page)
    return [umsgpack.unpackb(base64.b64decode(b)) for b in blobs]


def floats(ext) -> np.ndarray:
    assert isinstance(ext, umsgpack.Ext) and ext.type == 0x17
    return np.frombuffer(ext.data, dtype=np.float32)


def meshcat_servers() -> list[str]:
    """Command lines of MeshCat servers that are children of this process."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            cmdline = (stat.parent / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == os.getpid() and "meshcat.servers.zmqserver" in cmdline:
            found.append(cmdline)
    return found


def test_replay_is_self_contained_and_animated(upper, tmp_path):
    times, qs, objects = motion(upper)
    out = write_replay(tmp_path / "replay.html", upper, times, qs, objects, title="A <b>", fps=25.0)
    assert out == tmp_path / "replay.html"
    assert out.is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["replay.html"]  # no temporary left
    page = out.read_text(encoding="utf-8")
    size = out.stat().st_size
    assert 300_000 < size < MAX_BYTES  # MeshCat's JS is inlined; meshes + tracks are small

    # Self-contained: no external script, stylesheet or fetched resource.
    assert not re.search(r"<script[^>]*\bsrc\s*=", page, re.I)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page, re.I)
    assert "<link" not in page.lower()
    assert 'fetch("data:' not in page  # commands are decoded synchronously
    assert "MeshCat.Viewer" in page and "<title>A &lt;b&gt;</title>" in page

    cmds = commands(page)
    objs = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    table = objs["/meshcat/sotseq/objects/table/shape"]["geometries"][0]
    assert table["type"] == "BoxGeometry"
    assert (table["width"], table["height"], table["depth"]) == (0.4, 0.8, 0.05)
    can = objs["/meshcat/sotseq/objects/can/shape"]["geometries"][0]
    assert can["type"] == "CylinderGeometry" and can["height"] == 0.15
    robot_meshes = [p for p in objs if p.startswith("/meshcat/sotseq/robot/")]
    assert len(robot_meshes) == len(upper.collision_model.geometryObjects)

    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    assert anim["options"]["play"] is True
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    assert "/meshcat/sotseq/robot/arm_left_1_joint" in clips
    assert "/meshcat/sotseq/objects/can" in clips
    n_frames = round(1.2 * 25) + 1
    for clip in clips.values():
        assert clip["fps"] == 25.0
        tracks = {t["name"]: t for t in clip["tracks"]}
        assert set(tracks) == {".position", ".quaternion"}
        frames = floats(tracks[".position"]["times"])
        assert frames.shape == (n_frames,)
        np.testing.assert_allclose(frames[[0, -1]], [0.0, 30.0], atol=1e-4)
        assert floats(tracks[".position"]["values"]).shape == (3 * n_frames,)
        quats = floats(tracks[".quaternion"]["values"]).reshape(-1, 4)
        np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0, atol=1e-5)
    # The can's track follows its poses (linear motion along y).
    can_track = {t["name"]: t for t in clips["/meshcat/sotseq/objects/can"]["tracks"]}
    positions = floats(can_track[".position"]["values"]).reshape(-1, 3)
    np.testing.assert_allclose(positions[0], [0.6, 0.4, 1.0], atol=1e-6)
    np.testing.assert_allclose(positions[-1], [0.6, 0.1, 1.0], atol=1e-6)
    np.testing.assert_allclose(positions[15], [0.6, 0.4 - 0.3 * 15 / 30, 1.0], atol=1e-6)


def test_long_motion_is_resampled_and_small(upper, tmp_path):
    n = 4001
    times = np.linspace(0.0, 40.0, n)
    qs = np.repeat(upper.q_reference[None], n, axis=0)
    qs[:, upper.joint_index("arm_right_4_joint")] -= 0.8 * np.sin(times)
    objects = [
        ReplayObject(f"box{i}", {"box": [0.1, 0.1, 0.1]}, _pose(0.6, 0.2 * i - 0.4, 0.9))
        for i in range(5)
    ]
    out = write_replay(tmp_path / "long.html", upper, times, qs, objects, fps=25.0)
    size = out.stat().st_size
    print(f"40 s Talos replay with 5 boxes: {size / 1e6:.2f} MB")
    assert size < MAX_BYTES
    (anim,) = [c for c in commands(out.read_text()) if c["type"] == "set_animation"]
    track = anim["animations"][0]["clip"]["tracks"][0]
    assert floats(track["times"]).shape == (40 * 25 + 1,)


def test_static_motion_and_other_shapes(upper, tmp_path):
    objects = [
        ReplayObject("ball", {"sphere": 0.05}, _pose(0.5, 0.0, 1.0)),
        ReplayObject("pill", {"capsule": [0.03, 0.1]}, _pose(0.6, 0.2, 1.0)[None]),
    ]
    out = write_replay(
        tmp_path / "one.html", upper, np.array([2.0]), upper.q_reference[None], objects
    )
    cmds = commands(out.read_text())
    objs = {c["path"]: c["object"] for c in cmds if c["type"] == "set_object"}
    assert objs["/meshcat/sotseq/objects/ball/shape"]["geometries"][0]["type"] == "SphereGeometry"
    assert objs["/meshcat/sotseq/objects/pill/shape"]["geometries"][0]["type"] == "BufferGeometry"
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    track = anim["animations"][0]["clip"]["tracks"][0]
    assert floats(track["times"]).shape == (1,)


@pytest.mark.parametrize(
    "change",
    [
        {"qs": np.zeros((3, 5))},
        {"times": np.array([0.0, 2.0, 1.0])},
        {"fps": 0.0},
        {"objects": [ReplayObject("x", {"cone": [0.1, 0.2]}, np.eye(4))]},
        {"objects": [ReplayObject("x", {"box": [0.1, 0.2]}, np.eye(4))]},
        {"objects": [ReplayObject("x", {"sphere": 0.1}, np.zeros((2, 4, 4)))]},
        {"objects": [ReplayObject("x", {"sphere": 0.1}, np.eye(4))] * 2},
        {"camera_position": [0.0, 0.0, 1.0], "camera_target": [0.0, 0.0, 1.0]},
    ],
)
def test_bad_input_raises_and_writes_nothing(upper, tmp_path, change):
    args = {
        "times": np.linspace(0.0, 1.0, 3),
        "qs": np.repeat(upper.q_reference[None], 3, 0),
        "objects": (),
        "fps": 25.0,
    }
    args.update(change)
    with pytest.raises(SotseqError):
        write_replay(tmp_path / "bad.html", upper, **args)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_meshcat_server_is_shut_down(upper, tmp_path):
    times, qs, objects = motion(upper, n=5)
    before = meshcat_servers()
    write_replay(tmp_path / "a.html", upper, times, qs, objects)
    assert meshcat_servers() == before


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_meshcat_server_is_shut_down_on_error(upper, tmp_path, monkeypatch):
    import meshcat

    def broken(self):
        raise RuntimeError("export failed")

    monkeypatch.setattr(meshcat.Visualizer, "static_html", broken)
    times, qs, objects = motion(upper, n=5)
    before = meshcat_servers()
    with pytest.raises(RuntimeError, match="export failed"):
        write_replay(tmp_path / "a.html", upper, times, qs, objects)
    assert meshcat_servers() == before
    assert list(tmp_path.iterdir()) == []
