"""The rosbag2 of ``sotseq export``: MCAP storage written by ``rosbags``.

Topics: ``/joint_states`` (``sensor_msgs/msg/JointState``), ``/tf`` and ``/tf_static``
(``tf2_msgs/msg/TFMessage``), ``/sotseq/objects`` (``visualization_msgs/msg/MarkerArray``)
and ``/sotseq/events`` (``std_msgs/msg/String``); see :func:`write_rosbag2`. Message
definitions are those of ROS 2 Humble (rosbags' store), unchanged in later distributions
for these types; rosbag2 metadata version 8.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sotseq.outputs.recorded import (
    WORLD_FRAME,
    ExportError,
    RunData,
    events,
    resample_poses,
    samples,
)


def object_markers(store: Any, objects: list[dict[str, Any]], stamp: np.ndarray) -> Any:
    """A ``visualization_msgs/msg/MarkerArray`` of every object's shape.

    Each marker is in the object's own frame with ``frame_locked`` (it follows ``/tf``);
    a capsule is a cylinder and two spheres.
    """
    T = store.types
    M = T["visualization_msgs/msg/Marker"]
    sec, ns = int(stamp["s"][0]), int(stamp["ns"][0])

    def marker(k: int, obj: dict[str, Any], kind: int, scale: list[float], z: float) -> Any:
        r, g, b, a = (float(c) for c in obj.get("color", (0.7, 0.7, 0.75, 1.0)))
        return M(
            header=T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns),
                frame_id=obj["name"],
            ),
            ns="sotseq",
            id=k,
            type=kind,
            action=M.ADD,
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=z),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            scale=T["geometry_msgs/msg/Vector3"](x=scale[0], y=scale[1], z=scale[2]),
            color=T["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=a),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
            frame_locked=True,
            points=[],
            colors=[],
            texture_resource="",
            texture=T["sensor_msgs/msg/CompressedImage"](
                header=T["std_msgs/msg/Header"](
                    stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
                ),
                format="",
                data=np.zeros(0, dtype=np.uint8),
            ),
            uv_coordinates=[],
            text="",
            mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](
                filename="", data=np.zeros(0, dtype=np.uint8)
            ),
            mesh_use_embedded_materials=False,
        )

    markers: list[Any] = []
    for obj in objects:
        size = [float(s) for s in obj["size"]]
        shape = obj["shape"]
        if shape == "box":
            parts = [(M.CUBE, size, 0.0)]
        elif shape == "sphere":
            parts = [(M.SPHERE, [2 * size[0]] * 3, 0.0)]
        else:  # cylinder or capsule: radius, length along z
            d, length = 2 * size[0], size[1]
            parts = [(M.CYLINDER, [d, d, length], 0.0)]
            if shape == "capsule":
                parts += [(M.SPHERE, [d] * 3, z) for z in (-length / 2, length / 2)]
        for kind, scale, z in parts:
            markers.append(marker(len(markers), obj, kind, scale, z))
    return T["visualization_msgs/msg/MarkerArray"](markers=markers)


def urdf_root_link(urdf: str) -> str | None:
    """The URDF's root link (the one no joint has as child), or None if unreadable."""
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError):
        return None
    children = {c.get("link") for c in root.iter("child")}
    links = [link.get("name") for link in root.findall("link")]
    return next((name for name in links if name not in children and name), None)


def _stamp_ns(seconds: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(seconds, dtype=float) * 1e9).astype(np.int64)


class _Layout:
    """The CDR bytes of a message whose size does not change (its names are fixed).

    The offsets of its stamps and numeric fields are found by serializing markers once.
    Messages are then built for every sample at once with NumPy; the bytes are identical
    to ``rosbags``' own serialization (tested message by message).
    """

    def __init__(self, store: Any, msgtype: str, msg: Any, markers: dict[str, np.ndarray]):
        raw = bytes(store.serialize_cdr(msg, msgtype, little_endian=True))
        self.template = np.frombuffer(raw, dtype=np.uint8)
        self.offsets: dict[str, int] = {}
        for key, marker in markers.items():
            b = marker.tobytes()
            i = raw.find(b)
            if i < 0 or raw.find(b, i + 1) >= 0:  # cannot happen with the markers below
                raise RuntimeError(f"{msgtype}: field '{key}' not found once in its bytes")
            self.offsets[key] = i

    def build(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """Rows of message bytes, (S, size); ``values[key]`` is (S, ...) of the marker's dtype."""
        n = next(iter(values.values())).shape[0]
        rows = np.tile(self.template, (n, 1))
        for key, v in values.items():
            b = np.ascontiguousarray(v).view(np.uint8).reshape(n, -1)
            off = self.offsets[key]
            rows[:, off : off + b.shape[1]] = b
        return rows


def _time_marker(j: int) -> np.ndarray:
    """An unlikely (sec, nanosec) pair, as the 8 bytes that CDR writes for a Time."""
    return np.array([(0x5A5A5A00 + j, 0x3C3C3C00 + j)], dtype=[("s", "<i4"), ("ns", "<u4")])


def _stamps(ns: np.ndarray) -> np.ndarray:
    out = np.empty(ns.size, dtype=[("s", "<i4"), ("ns", "<u4")])
    out["s"], out["ns"] = ns // 1_000_000_000, ns % 1_000_000_000
    return out


def quaternions(rotations: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) of rotation matrices (S, ..., 3, 3), by Pinocchio.

    One conversion per change along the first axis: an object at rest keeps its own.
    """
    import pinocchio as pin

    flat = rotations.reshape(rotations.shape[0], -1, 3, 3)
    out = np.empty((*flat.shape[:2], 4))
    for j in range(flat.shape[1]):
        r = flat[:, j]
        moved = np.ones(len(r), dtype=bool)
        moved[1:] = np.any(r[1:] != r[:-1], axis=(-1, -2))
        rows = np.flatnonzero(moved)
        coeffs = np.array([pin.Quaternion(r[k]).coeffs() for k in rows]).reshape(-1, 4)
        out[:, j] = coeffs[np.cumsum(moved) - 1]
    return out.reshape(*rotations.shape[:-2], 4)


def _header(store: Any, stamp: np.ndarray, frame: str) -> Any:
    """A ``std_msgs/msg/Header`` at the first ``stamp`` (a ``_stamps`` record)."""
    T = store.types
    sec, ns = int(stamp["s"][0]), int(stamp["ns"][0])
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns), frame_id=frame
    )


def _transform(store: Any, stamp: np.ndarray, child: str, values: np.ndarray) -> Any:
    """A ``geometry_msgs/msg/TransformStamped`` of ``child`` in the world.

    ``values`` is (x, y, z, qx, qy, qz, qw).
    """
    T = store.types
    x, y, z, qx, qy, qz, qw = values.tolist()
    return T["geometry_msgs/msg/TransformStamped"](
        header=_header(store, stamp, WORLD_FRAME),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
            rotation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        ),
    )


def _joint_state_rows(
    store: Any, run: RunData, motion: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> np.ndarray:
    """The CDR bytes of every ``/joint_states`` message, one row per stamp.

    ``motion`` is (stamps [ns], q, qd): the free joints' positions and velocities; the
    locked joints follow at their value, with zero velocity.
    """
    T = store.types
    stamps, q, qd = motion
    nq = q.shape[1]
    pos_marker = np.arange(nq, dtype="<f8") + 7.1e12
    vel_marker = np.arange(nq, dtype="<f8") + 7.2e12
    locked = np.array(list(run.locked_joints.values()), dtype=float)
    layout = _Layout(
        store,
        "sensor_msgs/msg/JointState",
        T["sensor_msgs/msg/JointState"](
            header=_header(store, _time_marker(0), ""),
            name=run.joint_names + list(run.locked_joints),
            position=np.concatenate([pos_marker, locked]),
            velocity=np.concatenate([vel_marker, np.zeros(len(run.locked_joints))]),
            effort=np.zeros(0),
        ),
        {"stamp": _time_marker(0), "q": pos_marker, "qd": vel_marker},
    )
    return layout.build({"stamp": _stamps(stamps), "q": q.astype("<f8"), "qd": qd.astype("<f8")})


def _tf_rows(store: Any, run: RunData, stamps: np.ndarray, poses: np.ndarray) -> np.ndarray | None:
    """The CDR bytes of every ``/tf`` message, one row per stamp; None without objects.

    Each message holds every object's pose in the world.
    """
    n_obj = len(run.object_names)
    if not n_obj:
        return None
    pose7 = np.concatenate([poses[..., :3, 3], quaternions(poses[..., :3, :3])], axis=-1)
    markers = [np.arange(7, dtype="<f8") + 7.3e12 + 8 * j for j in range(n_obj)]
    layout = _Layout(
        store,
        "tf2_msgs/msg/TFMessage",
        store.types["tf2_msgs/msg/TFMessage"](
            transforms=[
                _transform(store, _time_marker(j), name, markers[j])
                for j, name in enumerate(run.object_names)
            ]
        ),
        {f"stamp{j}": _time_marker(j) for j in range(n_obj)}
        | {f"pose{j}": markers[j] for j in range(n_obj)},
    )
    st = _stamps(stamps)
    return layout.build(
        {f"stamp{j}": st for j in range(n_obj)}
        | {f"pose{j}": pose7[:, j].astype("<f8") for j in range(n_obj)}
    )


def _latched() -> Any:
    """The QoS of a latched topic: keep last 1, reliable, transient local."""
    from rosbags.interfaces import (
        Qos,
        QosDurability,
        QosHistory,
        QosLiveliness,
        QosReliability,
        QosTime,
    )

    no_time = QosTime(0, 0)
    return Qos(
        QosHistory.KEEP_LAST,
        1,
        QosReliability.RELIABLE,
        QosDurability.TRANSIENT_LOCAL,
        no_time,
        no_time,
        QosLiveliness.AUTOMATIC,
        no_time,
        False,
    )


#: Topic → message type of the bag, in the order of its connections.
_TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/sotseq/objects": "visualization_msgs/msg/MarkerArray",
    "/sotseq/events": "std_msgs/msg/String",
}
_LATCHED_TOPICS = ("/tf_static", "/sotseq/objects")


@dataclass
class _Bag:
    """The messages of a bag, ready to write, and how many were written on each topic.

    Attributes:
        store: The rosbags type store (ROS 2 Humble).
        run: The run exported.
        stamps: Stamp of each sample [ns from the start].
        joint_states: CDR bytes of each ``/joint_states`` message, one row per sample.
        tf: CDR bytes of each ``/tf`` message, one row per sample; None without objects.
        counts: Messages written per topic.
    """

    store: Any
    run: RunData
    stamps: np.ndarray
    joint_states: np.ndarray
    tf: np.ndarray | None
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_TOPICS, 0))

    def write(self, bag: Path) -> None:
        """Write the bag folder ``bag`` (MCAP storage, rosbag2 metadata version 8)."""
        from rosbags.rosbag2 import StoragePlugin, Writer

        store, stamps = self.store, self.stamps
        latched = _latched()
        with Writer(bag, version=8, storage_plugin=StoragePlugin.MCAP) as w:
            conn = {
                topic: w.add_connection(
                    topic,
                    msgtype,
                    typestore=store,
                    offered_qos_profiles=[latched] if topic in _LATCHED_TOPICS else (),
                )
                for topic, msgtype in _TOPICS.items()
            }

            def put(topic: str, ns: int, data: bytes | memoryview) -> None:
                w.write(conn[topic], int(ns), data)
                self.counts[topic] += 1

            for topic, msg in self._latched_messages():
                put(topic, stamps[0], store.serialize_cdr(msg, msg.__msgtype__))
            for k, ns in enumerate(stamps.tolist()):
                put("/joint_states", ns, self.joint_states[k].tobytes())
                if self.tf is not None:
                    put("/tf", ns, self.tf[k].tobytes())
            for ev in events(self.run):
                msg = store.types["std_msgs/msg/String"](data=json.dumps(ev))
                ns = int(_stamp_ns(np.array([float(ev["time"])]))[0])
                put("/sotseq/events", ns, store.serialize_cdr(msg, msg.__msgtype__))

    def _latched_messages(self) -> list[tuple[str, Any]]:
        """The robot's root link on ``/tf_static`` and the shapes on ``/sotseq/objects``."""
        out: list[tuple[str, Any]] = []
        first = _stamps(self.stamps[:1])
        root = urdf_root_link(self.run.urdf)
        if root is not None:
            base = self.run.base_placement
            pose = np.concatenate([base[:3, 3], quaternions(base[None, :3, :3])[0]])
            static = self.store.types["tf2_msgs/msg/TFMessage"](
                transforms=[_transform(self.store, first, root, pose)]
            )
            out.append(("/tf_static", static))
        shapes = self.run.report.get("objects")
        if shapes:
            out.append(("/sotseq/objects", object_markers(self.store, shapes, first)))
        return out


def write_rosbag2(run: RunData, out: Path, rate: float | None = None) -> dict[str, int]:
    """A rosbag2 folder (MCAP storage) of the run, four topics.

    ``/joint_states`` carries the free joints and the locked ones at their value (so that
    ``robot_state_publisher`` places every link), at every point or at ``rate``;
    ``/tf`` every object's pose in ``world`` at the same instants; ``/tf_static`` the
    robot's root link in ``world`` once (transient local); ``/sotseq/objects`` every
    object's shape once (transient local, :func:`object_markers`); ``/sotseq/events`` one
    JSON line per event (:func:`events`). Stamps are the run's time from 0.

    Returns:
        The number of messages on each topic.
    """
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    ts, q, qd = samples(run, rate)
    poses = run.object_poses if rate is None else resample_poses(run, ts)
    stamps = _stamp_ns(ts)
    bag = _Bag(
        store,
        run,
        stamps,
        _joint_state_rows(store, run, (stamps, q, qd)),
        _tf_rows(store, run, stamps, poses),
    )
    atomic_folder(out, bag.write, marker="metadata.yaml")
    return bag.counts


def atomic_folder(out: Path, write: Callable[[Path], None], marker: str) -> None:
    """Write a folder with ``write(path)`` beside ``out``, then rename it onto ``out``.

    An existing ``out`` is replaced only if it holds ``marker`` (an earlier export);
    on an exception nothing is left behind and ``out`` is untouched.

    Raises:
        ExportError: ``out`` exists and is not such a folder.
    """
    if out.exists() and not (out.is_dir() and (out / marker).is_file()):
        raise ExportError(
            f"--out {out} exists and is not a bag folder: remove it or choose another"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        write(work / out.name)
        old = work / ".replaced"
        if out.exists():
            os.replace(out, old)
        try:
            os.replace(work / out.name, out)
        except OSError:
            if old.exists():
                os.replace(old, out)
            raise
    finally:
        shutil.rmtree(work, ignore_errors=True)
