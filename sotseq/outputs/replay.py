"""Self-contained 3D replay of a motion: one HTML file that opens offline in a browser.

The page is MeshCat's static HTML export (the viewer's JavaScript is inlined, no network
access is needed) with a MeshCat animation, so it has MeshCat's play / pause / reset
buttons and time scrubber (top-right "Open Controls" panel, folder "Animations").

To keep the file small, the robot is drawn with its collision geometry (low-resolution
meshes for the example-robot-data robots), every mesh is stored once, and only the joint
and object placements are animated, as packed float32 arrays, after resampling the motion
to a fixed frame rate.

The page reads two optional parameters from its location hash, e.g.
``replay.html#t=1.5&gui=0``:

* ``t``: pause the animation at this time [s] from the start of the motion;
* ``gui=0``: hide MeshCat's control panel (for screenshots).
"""

from __future__ import annotations

import contextlib
import html
import io
import math
import os
import re
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from sotseq._io import atomic_path
from sotseq.errors import SotseqError

if TYPE_CHECKING:
    from sotseq.robot.model import RobotModel

__all__ = ["ReplayObject", "replay_page", "write_replay"]

#: Colour of the robot's links (RGBA).
ROBOT_COLOR = (0.72, 0.74, 0.78, 1.0)

_ROOT = "sotseq"
_FOV_DEG = 75.0  # MeshCat's default camera: vertical field of view
_VIEW_DIRECTION = np.array([1.0, 0.9, 0.45])  # from the look-at point to the camera


@dataclass(frozen=True)
class ReplayObject:
    """A rigid object drawn in a replay.

    Attributes:
        name: Unique name of the object (shown in MeshCat's scene tree).
        shape: One of ``{"box": [lx, ly, lz]}`` (full side lengths [m]),
            ``{"sphere": r}``, ``{"capsule": [r, length]}`` or
            ``{"cylinder": [r, length]}``; capsules and cylinders have their axis along
            their local z axis (coal's convention) and ``length`` is the length of the
            cylindrical part [m].
        poses: ``(N, 4, 4)`` homogeneous world poses, one per sample of the replayed
            motion (a single ``(4, 4)`` pose is accepted for a fixed object).
        color: RGBA colour, components in [0, 1].
    """

    name: str
    shape: dict[str, Any]
    poses: np.ndarray
    color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)


# -- resampling ------------------------------------------------------------------------
def _sample_times(times: np.ndarray, fps: float) -> np.ndarray:
    """Times of the replay frames: every ``1/fps`` from the start, plus the end time."""
    duration = float(times[-1] - times[0])
    count = math.floor(duration * fps + 1e-9) + 1
    grid = times[0] + np.arange(count) / fps
    if times[-1] - grid[-1] > 1e-9:
        grid = np.append(grid, times[-1])
    return np.asarray(grid, dtype=float)


def _interp_rows(times: np.ndarray, values: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of each column of ``values`` (one row per time) on ``grid``."""
    return np.stack([np.interp(grid, times, values[:, k]) for k in range(values.shape[1])], axis=1)


def _quaternions(rotations: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` rotations to ``(N, 4)`` unit quaternions ``(x, y, z, w)``.

    Signs are chosen so that consecutive quaternions lie in the same hemisphere, which
    makes the component-wise interpolation of :func:`_interp_rows` valid.
    """
    quats = np.array([pin.Quaternion(np.asarray(r, dtype=float)).coeffs() for r in rotations])
    for k in range(1, len(quats)):
        if float(np.dot(quats[k], quats[k - 1])) < 0.0:
            quats[k] = -quats[k]
    return quats


def _resample_poses(
    times: np.ndarray, poses: np.ndarray, grid: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions ``(M, 3)`` and quaternions ``(M, 4)`` of ``poses`` on ``grid``."""
    positions = _interp_rows(times, poses[:, :3, 3], grid)
    quats = _interp_rows(times, _quaternions(poses[:, :3, :3]), grid)
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    return positions, quats


# -- geometry --------------------------------------------------------------------------
def _capsule_mesh(
    radius: float, length: float, segments: int = 24, rings: int = 8
) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of a capsule along z (``length``: cylindrical part)."""
    theta = 2.0 * np.pi * np.arange(segments) / segments
    layers = []
    for phis, offset in (
        (np.linspace(0.0, np.pi / 2, rings + 1), length / 2),
        (np.linspace(np.pi / 2, np.pi, rings + 1), -length / 2),
    ):
        for phi in phis:
            layers.append(
                np.column_stack(
                    [
                        radius * np.sin(phi) * np.cos(theta),
                        radius * np.sin(phi) * np.sin(theta),
                        np.full(segments, radius * np.cos(phi) + offset),
                    ]
                )
            )
    vertices = np.concatenate(layers)
    faces = []
    for j in range(len(layers) - 1):
        for a in range(segments):
            b = (a + 1) % segments
            v00, v01 = j * segments + a, j * segments + b
            v10, v11 = (j + 1) * segments + a, (j + 1) * segments + b
            faces += [(v00, v10, v11), (v00, v11, v01)]
    return vertices, np.asarray(faces)


def _z_axis_to_y() -> np.ndarray:
    """Transform that maps three.js's y-aligned cylinders onto coal's z axis."""
    transform = np.eye(4)
    transform[:3, :3] = pin.utils.rotate("x", np.pi / 2)
    return transform


def _shape_geometry(shape: dict[str, Any], where: str) -> tuple[Any, np.ndarray]:
    """MeshCat geometry of a :class:`ReplayObject` shape, with its intrinsic transform.

    Raises:
        SotseqError: Not a single known shape, or bad dimensions.
    """
    import meshcat.geometry as mg

    if not isinstance(shape, dict) or len(shape) != 1:
        raise SotseqError(
            f"{where}: shape must be a one-key dict such as {{'box': [lx, ly, lz]}}, got {shape!r}"
        )
    ((kind, dims),) = shape.items()
    size = np.atleast_1d(np.asarray(dims, dtype=float))
    expected = {"box": 3, "sphere": 1, "capsule": 2, "cylinder": 2}
    if kind not in expected:
        raise SotseqError(f"{where}: unknown shape '{kind}'; valid: {', '.join(sorted(expected))}")
    if size.shape != (expected[kind],) or not np.all(np.isfinite(size)) or np.any(size < 0):
        raise SotseqError(
            f"{where}: shape '{kind}' needs {expected[kind]} non-negative "
            f"dimension(s), got {dims!r}"
        )
    identity = np.eye(4)
    if kind == "box":
        return mg.Box(size.tolist()), identity
    if kind == "sphere":
        return mg.Sphere(float(size[0])), identity
    if kind == "cylinder":
        return mg.Cylinder(float(size[1]), float(size[0])), _z_axis_to_y()
    vertices, faces = _capsule_mesh(float(size[0]), float(size[1]))
    return mg.TriangularMeshGeometry(vertices.astype(np.float32), faces.astype(np.uint32)), identity


def _coal_geometry(geom: Any, name: str) -> Any | None:
    """MeshCat geometry of a coal collision shape, or None (with a warning) if unknown."""
    import coal
    import meshcat.geometry as mg

    if isinstance(geom, coal.BVHModelBase):
        vertices = np.asarray(geom.vertices(), dtype=np.float32)
        faces = np.array(
            [
                [tri[0], tri[1], tri[2]]
                for tri in (geom.tri_indices(i) for i in range(geom.num_tris))
            ],
            dtype=np.uint32,
        ).reshape(-1, 3)
        return vertices, faces
    if isinstance(geom, coal.Box):
        return mg.Box((2.0 * np.asarray(geom.halfSide)).tolist())
    if isinstance(geom, coal.Sphere):
        return mg.Sphere(float(geom.radius))
    if isinstance(geom, coal.Cylinder):
        return mg.Cylinder(2.0 * float(geom.halfLength), float(geom.radius))
    if isinstance(geom, coal.Capsule):
        return _capsule_mesh(float(geom.radius), 2.0 * float(geom.halfLength))
    warnings.warn(
        f"replay: collision geometry '{name}' of type {type(geom).__name__} is not drawn",
        stacklevel=3,
    )
    return None


def _material(color: Sequence[float]) -> Any:
    import meshcat.geometry as mg

    rgba = np.clip(np.asarray(color, dtype=float), 0.0, 1.0)
    if rgba.shape == (3,):
        rgba = np.append(rgba, 1.0)
    if rgba.shape != (4,):
        raise SotseqError(f"a colour is 3 or 4 numbers in [0, 1], got {color!r}")
    red, green, blue = (round(float(c) * 255) for c in rgba[:3])
    rgb = red << 16 | green << 8 | blue
    return mg.MeshPhongMaterial(color=rgb, opacity=float(rgba[3]), reflectivity=0.3)


def _se3_matrix(placement: pin.SE3) -> np.ndarray:
    return np.asarray(placement.homogeneous, dtype=float)


def _node_name(name: str) -> str:
    """A MeshCat path element: no '/' (which would start a sub-path)."""
    return str(name).replace("/", "_") or "_"


# -- animation -------------------------------------------------------------------------
class _PackedTrack:
    """A MeshCat animation track stored as float32 arrays instead of a list of keys.

    three.js's ``KeyframeTrack`` parser accepts ``times`` / ``values`` arrays in place
    of ``keys``; MeshCat's msgpack decoder turns the packed arrays into typed arrays. This
    takes 4 bytes per number instead of about 12 (plus the per-key dictionaries).
    """

    __slots__ = ("jstype", "name", "times", "values")

    def __init__(self, name: str, jstype: str, times: np.ndarray, values: np.ndarray) -> None:
        self.name = name
        self.jstype = jstype
        self.times = np.ascontiguousarray(times, dtype=np.float32)
        self.values = np.ascontiguousarray(values, dtype=np.float32).reshape(-1)

    def lower(self) -> dict[str, Any]:
        import umsgpack

        return {
            "name": "." + self.name,
            "type": self.jstype,
            "times": umsgpack.Ext(0x17, self.times.tobytes()),
            "values": umsgpack.Ext(0x17, self.values.tobytes()),
        }


def _add_clip(
    animation: Any,
    path: Any,
    frames: np.ndarray,
    positions: np.ndarray,
    quats: np.ndarray,
    fps: float,
) -> None:
    from meshcat.animation import AnimationClip

    animation.clips[path] = AnimationClip(
        tracks={
            "position": _PackedTrack("position", "vector3", frames, positions),
            "quaternion": _PackedTrack("quaternion", "quaternion", frames, quats),
        },
        fps=fps,
    )


# -- HTML ------------------------------------------------------------------------------
_FETCH_COMMAND = re.compile(
    r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]*)"\)\s*'
    r"\.then\(res => res\.arrayBuffer\(\)\)\s*"
    r"\.then\(buffer => viewer\.handle_command_bytearray\(new Uint8Array\(buffer\)\)\);"
)

_DECODE_JS = """
function sotseqCommand(b64) {
    const raw = atob(b64);
    const bytes = new Uint8Array(raw.length);
    for (let i = 0; i < raw.length; i++) { bytes[i] = raw.charCodeAt(i); }
    viewer.handle_command_bytearray(bytes);
}
"""

_CONTROLS_JS = """
<script>
(function () {
    function params() {
        const out = {};
        for (const item of window.location.hash.replace(/^#/, "").split("&")) {
            const kv = item.split("=");
            if (kv[0]) { out[decodeURIComponent(kv[0])] = decodeURIComponent(kv[1] || ""); }
        }
        return out;
    }
    const embedded = window.parent !== window;
    let loaded = false;
    let pending = null;
    function showGui(show) {
        if (!show) { viewer.gui.domElement.style.display = "none"; return; }
        viewer.gui.domElement.style.display = "";
        viewer.gui.open();
        if (viewer.gui.__folders.Scene) { viewer.gui.__folders.Scene.close(); }
    }
    function seek(value) {
        const animator = viewer.animator;
        const t = Math.max(0, Math.min(animator.duration, Number(value)));
        animator.play();
        animator.pause();
        animator.seek(t);
        animator.display_progress(t);
        viewer.set_dirty();
        return t;
    }
    // a request from the page this replay is embedded in: {sotseq: "seek", t, gui}
    function request(message) {
        if (message.gui !== undefined) { showGui(Boolean(message.gui)); }
        const t = seek(message.t);
        requestAnimationFrame(function () {
            requestAnimationFrame(function () {
                window.parent.postMessage({sotseq: "seeked", t: t}, "*");
            });
        });
    }
    // MeshCat's bundle includes gif.js's worker script, whose ``self.onmessage`` runs in
    // this window: it would GIF-encode every message and post it back to this window
    if (embedded) { window.onmessage = null; }
    window.addEventListener("message", function (event) {
        const message = event.data;
        if (event.source !== window.parent || !message || message.sotseq !== "seek") { return; }
        if (!isFinite(Number(message.t))) { return; }
        if (loaded) { request(message); } else { pending = message; }
    });
    function apply(tries) {
        const animator = viewer.animator;
        if (!animator || animator.actions.length === 0) {
            if (tries > 0) { setTimeout(function () { apply(tries - 1); }, 50); }
            return;
        }
        const p = params();
        showGui(p.gui !== "0");
        if (p.t !== undefined && p.t !== "" && isFinite(Number(p.t))) { seek(p.t); }
        viewer.set_dirty();
        document.body.setAttribute("data-sotseq-ready", "1");
        if (!loaded && embedded) {
            window.parent.postMessage({sotseq: "ready", duration: animator.duration}, "*");
        }
        loaded = true;
        if (pending !== null) { request(pending); pending = null; }
    }
    window.addEventListener("hashchange", function () { apply(0); });
    apply(200);
})();
</script>
"""


def _finish_html(page: str, title: str) -> str:
    """Turn MeshCat's export into the replay page: synchronous commands, title, controls."""
    page, count = _FETCH_COMMAND.subn(lambda m: f'sotseqCommand("{m.group(1)}");', page)
    marker = "var viewer = new MeshCat.Viewer("
    if count and marker in page:
        page = page.replace(marker, _DECODE_JS + marker, 1)
    page = page.replace("<title>MeshCat</title>", f"<title>{html.escape(title)}</title>", 1)
    if "</body>" in page:
        head, tail = page.rsplit("</body>", 1)
        page = head + _CONTROLS_JS + "</body>" + tail
    else:
        page += _CONTROLS_JS
    return page.strip() + "\n"


def _import_meshcat() -> None:
    """Import MeshCat, silencing the deprecation warning its server module triggers."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*zmq\.eventloop", category=DeprecationWarning)
        import meshcat.animation
        import meshcat.geometry  # noqa: F401


@contextlib.contextmanager
def _meshcat_visualizer() -> Iterator[Any]:
    """A MeshCat visualizer with its own local server, always shut down on exit."""
    import meshcat

    with contextlib.redirect_stdout(io.StringIO()):
        vis = meshcat.Visualizer()
    window = vis.window
    try:
        yield vis
    finally:
        with contextlib.suppress(Exception):
            window.zmq_socket.close(linger=0)
        proc = getattr(window, "server_proc", None)
        if proc is not None:
            with contextlib.suppress(Exception):
                proc.kill()
            with contextlib.suppress(Exception):
                proc.wait(timeout=10)
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    with contextlib.suppress(Exception):
                        stream.close()


def _camera(
    points: np.ndarray, position: Sequence[float] | None, target: Sequence[float] | None
) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and look-at point framing ``points`` (unless given)."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    look = np.asarray(target, dtype=float) if target is not None else (lo + hi) / 2
    if position is not None:
        eye = np.asarray(position, dtype=float)
        if eye.shape != (3,) or look.shape != (3,) or np.linalg.norm(eye - look) < 1e-6:
            raise SotseqError("camera_position and camera_target must be two distinct 3-D points")
        return eye, look
    radius = float(np.max(np.linalg.norm(points - look, axis=1))) + 0.15
    distance = radius / math.sin(math.radians(_FOV_DEG) / 2)
    direction = _VIEW_DIRECTION / np.linalg.norm(_VIEW_DIRECTION)
    return look + distance * direction, look


def _check_inputs(
    robot: RobotModel,
    times: np.ndarray,
    qs: np.ndarray,
    objects: Sequence[ReplayObject],
    fps: float,
) -> None:
    if times.ndim != 1 or times.size < 1:
        raise SotseqError(f"times must be a non-empty 1-D array, got shape {times.shape}")
    if not np.all(np.isfinite(times)) or np.any(np.diff(times) < 0):
        raise SotseqError("times must be finite and non-decreasing")
    if qs.shape != (times.size, robot.nq):
        raise SotseqError(f"qs must have shape ({times.size}, {robot.nq}), got {qs.shape}")
    if not np.all(np.isfinite(qs)):
        raise SotseqError("qs has non-finite values")
    if not (math.isfinite(fps) and fps > 0):
        raise SotseqError(f"fps must be positive, got {fps}")
    names = [obj.name for obj in objects]
    for obj in objects:
        if not obj.name or "/" in obj.name:
            raise SotseqError(f"object name {obj.name!r} must be non-empty, without '/'")
        if names.count(obj.name) > 1:
            raise SotseqError(f"two replay objects are named '{obj.name}'")


def _object_poses(obj: ReplayObject, count: int) -> np.ndarray:
    poses = np.asarray(obj.poses, dtype=float)
    if poses.shape == (4, 4):
        poses = np.broadcast_to(poses, (count, 4, 4))
    if poses.shape != (count, 4, 4) or not np.all(np.isfinite(poses)):
        raise SotseqError(
            f"object '{obj.name}': poses must be finite with shape ({count}, 4, "
            f"4) (one per sample), got {np.asarray(obj.poses).shape}"
        )
    return poses


def write_replay(
    path: str | os.PathLike[str],
    robot: RobotModel,
    times: np.ndarray,
    qs: np.ndarray,
    objects: Sequence[ReplayObject] = (),
    *,
    fps: float = 25.0,
    title: str = "sotseq replay",
    camera_position: Sequence[float] | None = None,
    camera_target: Sequence[float] | None = None,
) -> Path:
    """Write the self-contained HTML replay of :func:`replay_page` to ``path``.

    The page opens offline; append ``#t=<seconds>`` to its URL to open it paused at that
    time, ``&gui=0`` to hide the controls. ``path`` is written atomically; the other
    arguments are those of :func:`replay_page`.

    Returns:
        The path written.

    Raises:
        SotseqError: Inconsistent sizes, non-finite values, an unknown shape or duplicate
            object names.
    """
    page = replay_page(
        robot,
        times,
        qs,
        objects,
        fps=fps,
        title=title,
        camera_position=camera_position,
        camera_target=camera_target,
    )
    dest = Path(path)
    with atomic_path(dest) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return dest


@dataclass
class _SceneNodes:
    """What a replay draws, computed (and checked) before the MeshCat server starts.

    Attributes:
        shapes: (node path, geometry, material, pose in the node) of every shape.
        statics: (node path, fixed pose) of every node that does not move.
        clips: (node path, positions (M, 3), quaternions (M, 4)) of every moving node,
            one row per replay frame.
        points: World points the camera frames (joints, geometries, objects).
    """

    shapes: list[tuple[str, Any, Any, np.ndarray]] = field(default_factory=list)
    statics: list[tuple[str, np.ndarray]] = field(default_factory=list)
    clips: list[tuple[str, np.ndarray, np.ndarray]] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)


def _joint_poses(robot: RobotModel, qs: np.ndarray) -> np.ndarray:
    """World poses (M, njoints, 4, 4) of every joint at each configuration."""
    model = robot.model
    data = robot.create_data()
    joint_poses = np.empty((len(qs), int(model.njoints), 4, 4))
    for k, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        for j in range(int(model.njoints)):
            joint_poses[k, j] = _se3_matrix(data.oMi[j])
    return joint_poses


def _add_robot(nodes: _SceneNodes, robot: RobotModel, qs: np.ndarray) -> None:
    """The robot's collision geometry, one node per joint animated along ``qs``."""
    import meshcat.geometry as mg

    model = robot.model
    joint_poses = _joint_poses(robot, qs)
    robot_material = _material(ROBOT_COLOR)
    used_joints: set[int] = set()
    nodes.points.append(joint_poses[:, :, :3, 3].reshape(-1, 3))  # to frame the scene
    for gobj in robot.collision_model.geometryObjects:
        geometry = _coal_geometry(gobj.geometry, gobj.name)
        if geometry is None:
            continue
        if isinstance(geometry, tuple):
            vertices, faces = geometry
            if np.prod(np.asarray(gobj.meshScale, dtype=float)) < 0:
                faces = faces[:, ::-1]  # mirrored mesh: keep the faces outward
            geometry = mg.TriangularMeshGeometry(
                np.asarray(vertices, dtype=np.float32), np.asarray(faces, dtype=np.uint32)
            )
        transform = _se3_matrix(gobj.placement)
        if isinstance(geometry, mg.Cylinder):
            transform = transform @ _z_axis_to_y()
        joint = int(gobj.parentJoint)
        nodes.points.append((joint_poses[:, joint] @ _se3_matrix(gobj.placement))[:, :3, 3])
        nodes.shapes.append(
            (
                f"robot/{_node_name(model.names[joint])}/{_node_name(gobj.name)}",
                geometry,
                robot_material,
                transform,
            )
        )
        used_joints.add(joint)
    for joint in sorted(used_joints):
        node = f"robot/{_node_name(model.names[joint])}"
        if joint == 0:
            nodes.statics.append((node, joint_poses[0, 0]))
        else:
            nodes.clips.append(
                (node, joint_poses[:, joint, :3, 3], _quaternions(joint_poses[:, joint, :3, :3]))
            )


def _add_objects(
    nodes: _SceneNodes,
    objects: Sequence[ReplayObject],
    times: np.ndarray,
    grid: np.ndarray | None,
) -> None:
    """Each object's shape, its pose resampled on the replay's frames ``grid``.

    ``grid`` is ``None`` for a motion of a single instant: objects at their first pose.
    """
    for obj in objects:
        poses = _object_poses(obj, times.size)
        geometry, intrinsic = _shape_geometry(obj.shape, f"object '{obj.name}'")
        nodes.shapes.append(
            (f"objects/{obj.name}/shape", geometry, _material(obj.color), intrinsic)
        )
        if grid is not None:
            positions, quats = _resample_poses(times, poses, grid)
        else:
            positions, quats = poses[:1, :3, 3], _quaternions(poses[:1, :3, :3])
        nodes.clips.append((f"objects/{obj.name}", positions, quats))
        nodes.points.append(positions)


def _render(
    nodes: _SceneNodes, view: tuple[np.ndarray, np.ndarray], frames: np.ndarray, fps: float
) -> str:
    """MeshCat's static HTML of the scene, seen from ``view`` = (eye, look-at point)."""
    from meshcat.animation import Animation

    eye, look = view
    with _meshcat_visualizer() as vis:
        root = vis[_ROOT]
        for node, geometry, material, transform in nodes.shapes:
            root[node].set_object(geometry, material)
            root[node].set_transform(transform)
        for node, transform in nodes.statics:
            root[node].set_transform(transform)
        # MeshCat's orbit controls always look at the world origin: move the scene (and
        # the grid and the axes) so that the look-at point is there.
        shift = np.eye(4)
        shift[:3, 3] = -look
        for item in (root, vis["/Grid"], vis["/Axes"]):
            item.set_transform(shift)
        offset = eye - look
        # The camera's parent frame is y-up: world (x, y, z) -> local (x, z, -y).
        vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])]
        )
        animation = Animation(default_framerate=fps)
        for node, positions, quats in nodes.clips:
            _add_clip(animation, root[node].path, frames, positions, quats, fps)
        if animation.clips:
            vis.set_animation(animation, play=True, repetitions=1)
        return str(vis.static_html())


def replay_page(
    robot: RobotModel,
    times: np.ndarray,
    qs: np.ndarray,
    objects: Sequence[ReplayObject] = (),
    *,
    fps: float = 25.0,
    title: str = "sotseq replay",
    camera_position: Sequence[float] | None = None,
    camera_target: Sequence[float] | None = None,
) -> str:
    """The HTML text of the replay that :func:`write_replay` writes (same arguments).

    Embedded in another page (e.g. an ``<iframe srcdoc>``), the replay obeys
    ``postMessage`` requests ``{"sotseq": "seek", "t": seconds, "gui": false}`` (pause at
    ``t``, optionally hide the controls) and tells its parent ``{"sotseq": "ready",
    "duration": seconds}`` once loaded and ``{"sotseq": "seeked", "t": seconds}`` once
    a requested time is drawn.

    The motion is resampled to ``fps`` frames per second (joint positions and object
    poses interpolated linearly, rotations by normalised quaternion interpolation); the
    robot is drawn with its collision geometry. The page opens offline; append
    ``#t=<seconds>`` to its URL to open it paused at that time, ``&gui=0`` to hide the
    controls.

    Args:
        robot: The robot whose configurations ``qs`` are.
        times: ``(N,)`` non-decreasing sample times [s].
        qs: ``(N, nq)`` configurations, one per sample.
        objects: Objects to draw, each with one pose per sample.
        fps: Frame rate of the replay [Hz].
        title: Title of the page.
        camera_position: Initial camera position in the world [m]; by default the camera
            looks from the front-left so that the robot and the objects fill the view.
        camera_target: Point the camera looks at and orbits around [m]; defaults to the
            centre of the scene.

    Raises:
        SotseqError: Inconsistent sizes, non-finite values, an unknown shape or duplicate
            object names.
    """
    _import_meshcat()
    times = np.asarray(times, dtype=float)
    qs = np.asarray(qs, dtype=float)
    _check_inputs(robot, times, qs, objects, fps)
    moving = bool(times[-1] > times[0])
    grid = _sample_times(times, fps) if moving else times[:1]
    qs_grid = _interp_rows(times, qs, grid) if moving else qs[:1]
    frames = (grid - grid[0]) * fps  # MeshCat's key times are in frames
    # Everything is computed (and checked) before the MeshCat server is started.
    nodes = _SceneNodes()
    _add_robot(nodes, robot, qs_grid)
    _add_objects(nodes, objects, times, grid if moving else None)
    view = _camera(np.concatenate(nodes.points), camera_position, camera_target)
    return _finish_html(_render(nodes, view, frames, fps), title)
