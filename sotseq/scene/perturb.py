"""Worlds that differ from the mission's: the perturbation spec, drawn and written worlds.

A :class:`World` is a set of differences from a mission's world: objects moved (with
everything fixed to them, hinge points included), hinge axes tilted, another initial
configuration, noise on the object poses the robot senses, an actuator velocity
saturation, and a controller latency. :func:`apply_world` turns it into a modified
:class:`~sotseq.mission.model.Mission` (the true world, or the sensed one), which the
compiled simulator encodes like any other; the saturation and the latency are the
controller's, applied by :mod:`sotseq.execution.execute`.

The perturbation spec (``--perturb``, documented in ``docs/mission-format.md``) is a comma
separated list of ``KEY=VALUE`` terms, each drawn uniformly in ``[-VALUE, VALUE]``:

- ``OBJ[+OBJ...].position[.AXES]=R`` [m]: the objects (and every object whose ``parent``
  chain leads to one of them) move together by one draw per axis of ``AXES`` (a subset of
  ``xyz``; default ``xy``, the plane of the surface an object stands on);
- ``OBJ.axis=R`` [rad]: a hinged object's axis tilts about the world x and y axes;
- ``initial=R`` [rad]: every joint of the initial configuration, clipped to its limits;
- ``OBJ[+OBJ...].noise=R`` [m]: the sensed position of the objects (x, y and z) differs
  from the true one; tasks target the sensed objects, grasps and collisions are checked
  against the true ones (a hinged object turns about its true hinge:
  :mod:`sotseq.execution.truth`);
- ``saturation=F`` (not drawn): the actuators saturate at F × the URDF velocity limits
  (0 < F ≤ 1);
- ``latency=T`` (not drawn) [s]: the joint velocity applied at each step is the one the
  controller commanded T earlier (T ≥ 0; exact, not rounded to steps: each step applies
  the mean of the delayed command, :mod:`sotseq.execution.execute`).

Draws are made in the order the terms are written, from one ``numpy`` generator seeded by
the scene's seed, so a scene is the same wherever it is drawn.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import yaml

from sotseq.errors import SotseqError
from sotseq.mission.model import Hinge, Mission, ObjectSpec

__all__ = [
    "PerturbationError",
    "PerturbationSpec",
    "Term",
    "World",
    "apply_world",
    "draw_world",
    "fixed_to",
    "load_world",
    "parse_perturbation",
]

_SPEC_HELP = (
    "terms KEY=VALUE separated by commas; KEY one of OBJ[+OBJ].position[.AXES], "
    "OBJ.axis, OBJ[+OBJ].noise, initial, saturation, latency "
    "(e.g. can.position=0.02,fridge_back+door.position=0.01,initial=0.05)"
)
_KINDS = ("position", "axis", "noise")
#: Terms without an object: ``initial`` is drawn, ``saturation`` and ``latency`` are not.
_GLOBAL = ("initial", "saturation", "latency")
_AXES = "xyz"


class PerturbationError(SotseqError):
    """A perturbation spec or world file that cannot be used with the mission."""


@dataclass(frozen=True)
class Term:
    """One term of a perturbation spec.

    Attributes:
        kind: ``position``, ``axis``, ``noise``, ``initial``, ``saturation`` or ``latency``.
        objects: Objects it moves (empty for ``initial``, ``saturation`` and ``latency``).
        axes: World axes drawn (indices into xyz).
        value: The bound R of the uniform draw (F for ``saturation``, T [s] for
            ``latency``).
    """

    kind: str
    objects: tuple[str, ...]
    axes: tuple[int, ...]
    value: float

    @property
    def text(self) -> str:
        """The term as written in a spec."""
        if self.kind in _GLOBAL:
            return f"{self.kind}={self.value:g}"
        axes = "".join(_AXES[a] for a in self.axes)
        suffix = f".{axes}" if self.kind == "position" and axes != "xy" else ""
        return f"{'+'.join(self.objects)}.{self.kind}{suffix}={self.value:g}"


@dataclass(frozen=True)
class PerturbationSpec:
    """A parsed ``--perturb`` spec: the terms in the order they are drawn."""

    terms: tuple[Term, ...]

    @property
    def text(self) -> str:
        """The spec as written (normalized)."""
        return ",".join(t.text for t in self.terms)


@dataclass(frozen=True)
class World:
    """How a world differs from its mission's (every field optional).

    Attributes:
        moves: Object name -> world translation [m] of the object and its children.
        tilts: Hinged object name -> rotation vector (x, y, 0) tilting its axis [rad].
        initial: Offset of the initial configuration [rad], or None.
        sensed: Object name -> error of its sensed position [m].
        saturation: Actuator velocity limits as a fraction of the URDF's, or None.
        latency: Controller latency [s] (the q̇ applied now was commanded this long
            ago), or None.
        size: The largest object displacement [m] (for robustness figures).
    """

    moves: Mapping[str, np.ndarray] = field(default_factory=dict)
    tilts: Mapping[str, np.ndarray] = field(default_factory=dict)
    initial: np.ndarray | None = None
    sensed: Mapping[str, np.ndarray] = field(default_factory=dict)
    saturation: float | None = None
    latency: float | None = None

    @property
    def size(self) -> float:
        """Largest object displacement [m]."""
        return max((float(np.linalg.norm(v)) for v in self.moves.values()), default=0.0)

    def to_dict(self) -> dict[str, Any]:
        """The world as a ``--world`` file holds it."""
        out: dict[str, Any] = {}
        objs: dict[str, dict[str, list[float]]] = {}
        for name, v in self.moves.items():
            objs.setdefault(name, {})["position"] = [float(x) for x in v]
        for name, v in self.tilts.items():
            objs.setdefault(name, {})["axis_tilt"] = [float(x) for x in v[:2]]
        for name, v in self.sensed.items():
            objs.setdefault(name, {})["noise"] = [float(x) for x in v]
        if objs:
            out["objects"] = objs
        if self.initial is not None:
            out["initial"] = [float(x) for x in self.initial]
        if self.saturation is not None:
            out["saturation"] = float(self.saturation)
        if self.latency is not None:
            out["latency"] = float(self.latency)
        return out


# -- the spec ------------------------------------------------------------------------------

_TERM = re.compile(r"^(?P<key>[^=\s]+)\s*=\s*(?P<value>\S+)$")


def parse_perturbation(text: str, mission: Mission) -> PerturbationSpec:
    """Parse a ``--perturb`` spec against a mission.

    Raises:
        PerturbationError: A malformed term, an unknown object, an axis on an object
            without a hinge, or a bound out of range; the
            message names the term and the valid choices.
    """
    names = [o.name for o in mission.objects]
    terms: list[Term] = []
    if not text or not text.strip():
        raise PerturbationError(f"empty perturbation spec; {_SPEC_HELP}")
    for raw in text.split(","):
        raw = raw.strip()
        m = _TERM.match(raw)
        if m is None:
            raise PerturbationError(f"perturbation term '{raw}' is not KEY=VALUE; {_SPEC_HELP}")
        key, value_text = m["key"], m["value"]
        try:
            value = float(value_text)
        except ValueError:
            raise PerturbationError(
                f"perturbation term '{raw}': '{value_text}' is not a number"
            ) from None
        if not np.isfinite(value) or value < 0:
            what = "latency must be a delay in seconds" if key == "latency" else "the bound must be"
            raise PerturbationError(f"perturbation term '{raw}': {what}, finite and >= 0")
        if key in _GLOBAL:
            if key == "saturation" and not 0 < value <= 1:
                raise PerturbationError(
                    f"perturbation term '{raw}': saturation is a fraction of the URDF "
                    "velocity limits, in (0, 1]"
                )
            terms.append(Term(key, (), (), value))
            continue
        parts = key.split(".")
        if len(parts) not in (2, 3) or parts[1] not in _KINDS:
            raise PerturbationError(f"perturbation term '{raw}': unknown key; {_SPEC_HELP}")
        objs = tuple(parts[0].split("+"))
        for o in objs:
            if o not in names:
                raise PerturbationError(
                    f"perturbation term '{raw}': unknown object '{o}'; valid: {', '.join(names)}"
                )
        kind = parts[1]
        axes: tuple[int, ...] = (0, 1) if kind == "position" else (0, 1, 2)
        if len(parts) == 3:
            if kind != "position" or not parts[2] or any(c not in _AXES for c in parts[2]):
                raise PerturbationError(
                    f"perturbation term '{raw}': only position takes axes, a subset of xyz"
                )
            axes = tuple(sorted({_AXES.index(c) for c in parts[2]}))
        if kind == "axis":
            if len(objs) != 1 or mission.object(objs[0]).hinge is None:
                hinged = [o.name for o in mission.objects if o.hinge is not None]
                raise PerturbationError(
                    f"perturbation term '{raw}': axis needs one hinged object; "
                    f"valid: {', '.join(hinged) or 'none'}"
                )
            axes = (0, 1)
        terms.append(Term(kind, objs, axes, value))
    return PerturbationSpec(tuple(terms))


def scene_seeds(seed: int, n: int) -> list[np.random.SeedSequence]:
    """The seed of each of ``n`` scenes (independent streams of one root seed)."""
    return list(np.random.SeedSequence(int(seed)).spawn(int(n)))


def draw_world(
    spec: PerturbationSpec, mission: Mission, seed: int | np.random.SeedSequence
) -> World:
    """One world drawn from a spec (uniform draws, in the order of the terms)."""
    rng = np.random.default_rng(seed)
    moves: dict[str, np.ndarray] = {}
    tilts: dict[str, np.ndarray] = {}
    sensed: dict[str, np.ndarray] = {}
    initial: np.ndarray | None = None
    saturation: float | None = None
    latency: float | None = None
    for term in spec.terms:
        if term.kind == "saturation":
            saturation = term.value
            continue
        if term.kind == "latency":
            latency = term.value
            continue
        if term.kind == "initial":
            off = rng.uniform(-term.value, term.value, mission.q0.size)
            initial = off if initial is None else initial + off
            continue
        v = np.zeros(3)
        v[list(term.axes)] = rng.uniform(-term.value, term.value, len(term.axes))
        target = {"position": moves, "axis": tilts, "noise": sensed}[term.kind]
        for o in term.objects:
            target[o] = target.get(o, np.zeros(3)) + v
    return World(moves, tilts, initial, sensed, saturation, latency)


def load_world(path: str | os.PathLike[str], mission: Mission) -> World:
    """Read a ``--world`` file (format in ``docs/mission-format.md``).

    Raises:
        PerturbationError: Unreadable file, unknown key, object or joint, or a value of
            the wrong shape.
    """
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise PerturbationError(f"{path}: cannot read: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise PerturbationError(f"{path}: malformed YAML: {exc}") from exc
    return world_from_dict(data or {}, mission, str(path))


def world_from_dict(data: Any, mission: Mission, where: str = "world") -> World:
    """Validate a parsed world file against a mission."""
    if not isinstance(data, Mapping):
        raise PerturbationError(f"{where}: must be a mapping")
    unknown = sorted(set(data) - {"objects", "initial", "saturation", "latency"})
    if unknown:
        raise PerturbationError(
            f"{where}: unknown keys {unknown}; valid: objects, initial, saturation, latency"
        )
    names = [o.name for o in mission.objects]
    moves: dict[str, np.ndarray] = {}
    tilts: dict[str, np.ndarray] = {}
    sensed: dict[str, np.ndarray] = {}
    for name, entry in (data.get("objects") or {}).items():
        if name not in names:
            raise PerturbationError(f"{where}: unknown object '{name}'; valid: {', '.join(names)}")
        if not isinstance(entry, Mapping) or set(entry) - {"position", "axis_tilt", "noise"}:
            raise PerturbationError(
                f"{where}: objects.{name} must map position, axis_tilt or noise to vectors"
            )
        for key, size, target in (
            ("position", 3, moves),
            ("axis_tilt", 2, tilts),
            ("noise", 3, sensed),
        ):
            if key in entry:
                vec = _vector(entry[key], size, f"{where}: objects.{name}.{key}")
                target[name] = np.append(vec, 0.0) if size == 2 else vec
        if name in tilts and mission.object(name).hinge is None:
            raise PerturbationError(f"{where}: objects.{name}.axis_tilt: '{name}' has no hinge")
    initial = None
    if data.get("initial") is not None:
        raw = data["initial"]
        initial = np.zeros(mission.q0.size)
        if isinstance(raw, Mapping):
            for joint, v in raw.items():
                if joint not in mission.robot.joint_names:
                    raise PerturbationError(
                        f"{where}: initial: unknown joint '{joint}'; valid: "
                        f"{', '.join(mission.robot.joint_names)}"
                    )
                initial[mission.robot.joint_index(joint)] = float(v)
        else:
            initial = _vector(raw, mission.q0.size, f"{where}: initial")
    saturation = data.get("saturation")
    if saturation is not None:
        if isinstance(saturation, bool) or not isinstance(saturation, int | float):
            raise PerturbationError(f"{where}: saturation must be a number in (0, 1]")
        if not 0 < float(saturation) <= 1:
            raise PerturbationError(f"{where}: saturation must be in (0, 1]")
        saturation = float(saturation)
    latency = data.get("latency")
    if latency is not None:
        if (
            isinstance(latency, bool)
            or not isinstance(latency, int | float)
            or not math.isfinite(latency)
            or latency < 0
        ):
            raise PerturbationError(
                f"{where}: latency must be a finite number of seconds >= 0, got {latency!r}"
            )
        latency = float(latency)
    return World(moves, tilts, initial, sensed, saturation, latency)


def _vector(value: Any, size: int, where: str) -> np.ndarray:
    try:
        vec = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise PerturbationError(f"{where}: must be a list of {size} numbers") from None
    if vec.shape != (size,) or not np.all(np.isfinite(vec)):
        raise PerturbationError(f"{where}: must be a list of {size} numbers")
    return vec


# -- applying a world -----------------------------------------------------------------------


def fixed_to(mission: Mission, roots: Sequence[str]) -> dict[str, str]:
    """Every object -> the root of ``roots`` it is fixed to (itself or via ``parent``)."""
    out: dict[str, str] = {}
    for obj in mission.objects:
        seen: set[str] = set()
        cur: ObjectSpec | None = obj
        while cur is not None and cur.name not in seen:
            if cur.name in roots:
                out[obj.name] = cur.name
                break
            seen.add(cur.name)
            cur = mission.object(cur.parent) if cur.parent else None
    return out


def _tilt(rotvec: np.ndarray) -> np.ndarray:
    return np.asarray(pin.exp3(np.asarray(rotvec, dtype=float)))


def apply_world(mission: Mission, world: World, *, sensed: bool = False) -> Mission:
    """The mission in a perturbed world.

    Args:
        mission: The planned mission (never modified).
        world: Its differences.
        sensed: Give the world as the robot senses it (object poses plus the sensing
            noise) instead of the true one.

    Returns:
        A mission with moved objects (children and hinge points with them), tilted hinge
        axes and another initial configuration (clipped to the joint limits).
    """
    moves = dict(world.moves)
    if sensed:
        for name, v in world.sensed.items():
            moves[name] = moves.get(name, np.zeros(3)) + v
    owner = fixed_to(mission, list(moves))
    tilt_owner = fixed_to(mission, list(world.tilts))
    objects = []
    for obj in mission.objects:
        pose = obj.pose
        hinge = obj.hinge
        root = tilt_owner.get(obj.name)
        if root is not None:  # turn the object about its hinge's point
            h = mission.object(root).hinge
            assert h is not None
            R = _tilt(world.tilts[root])
            pose = pin.SE3(R @ pose.rotation, h.point + R @ (pose.translation - h.point))
            if hinge is not None:
                axis = R @ hinge.axis
                hinge = Hinge(axis / np.linalg.norm(axis), hinge.point.copy(), hinge.range)
        mover = owner.get(obj.name)
        if mover is not None:
            d = np.asarray(moves[mover], dtype=float)
            pose = pin.SE3(pose.rotation, pose.translation + d)
            if hinge is not None:
                hinge = Hinge(hinge.axis.copy(), hinge.point + d, hinge.range)
        objects.append(replace(obj, pose=pose, hinge=hinge))
    q0 = mission.q0
    if world.initial is not None:
        robot = mission.robot
        q0 = np.clip(q0 + world.initial, robot.lower_limits, robot.upper_limits)
    return replace(mission, objects=tuple(objects), q0=np.array(q0, dtype=float))
