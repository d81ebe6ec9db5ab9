"""A lower bound on tEnd for any mission, computed before optimizing.

No schedule that keeps the mission's constraints can end before :func:`lower_bound`'s
value. The argument (docs/architecture.md, "A lower bound on tEnd"):

- **Events and facts.** The instants are t = 0, each task's entry tI and removal tF, and
  tEnd. At some of them a task's error is known to be within its tolerance: at tF_k for
  a main task (8b), at tI_j for each regulated-begin predecessor i (9), at tF_j for each
  regulated-end predecessor (10). A task regulated (‖e_k‖ ≤ ε_k) puts a *fact* on q: its
  joints within ε of their target (joint tasks), its robot frame within ε of a fixed
  world position, or of a fixed world orientation (position, orientation, pose tasks).
- **Orders.** tI ≥ 0, tI ≤ tF ≤ tEnd (8a), (7e), and the relations (6a), (6d), (6e).
  The paper's (6b) and (6c), tR_i ≤ tI_j and tR_i ≤ tF_j, also order tI_i before tI_j
  (tF_j): :attr:`LowerBound.value` uses them. The optimizer enforces their weaker
  reformulation (9)–(10), which does not order the entries;
  :attr:`LowerBound.any_order` holds without them, and :meth:`LowerBound.for_schedule`
  returns the bound that applies to a given schedule.
- **Velocity limits (11).** Euler steps q_{n+1} = q_n + h q̇_n with |q̇_j| ≤ v_j: joint j
  moves at most v_j per second; a robot frame's origin at most Σ_j v_j L_j (L_j the
  length of the kinematic chain from joint j to the frame, a bound on its distance to
  the joint's axis), its orientation at most Σ_j v_j rad/s. So two facts on the same
  joints or frame, at ordered instants a ≤ b, need t_b − t_a ≥ (distance between the
  targets − both tolerances) / speed.
- **Who moves what.** In eq. (4) q̇ lies in the span of the active tasks' Jacobian rows
  (each level's pseudo-inverse maps into the row space of J_i P_{i−1}, and a column of
  zeros in every Jacobian stays zero through the projectors), so a joint moves only
  while a task whose Jacobian can involve it is in the stack. A fact that q0 does not
  meet is reached at the earliest at the first entry of such a task plus the travel
  from q0.

The bound is the longest path of these inequalities, propagated to a fixed point
(every update takes a maximum of valid lower bounds, so every value stays one). Facts
on held objects, hinges, gazes and moving targets are not used (they still order
events). Without velocity limits only the orders remain (a bound of 0 s, typically).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pinocchio as pin

from sotseq.mission.model import Mission, TaskSpec
from sotseq.schedule.model import Schedule
from sotseq.tasks.base import rpy_pose

#: Relations whose paper form (6b), (6c) orders the predecessor's entry first.
_REGULATED = ("regulated-begin", "regulated-end")
#: A schedule keeps the paper's order when entries differ by less than this [s].
_ORDER_TOLERANCE = 1e-9


@dataclass(frozen=True)
class _Fact:
    """‖e‖ ≤ ε of a task, as a set of configurations: joints or a frame near a target."""

    kind: str  # "joints", "position", "rotation"
    key: Any  # joint indices (tuple) or frame id
    target: np.ndarray
    eps: float
    joints: frozenset[int]  # joints the fact depends on


@dataclass
class LowerBound:
    """Lower bounds on tEnd, and the chain of inequalities that sets them.

    Attributes:
        value: Bound for schedules that keep the paper's relations (6b)–(6c) in order
            (a regulated predecessor enters no later than its successor) [s].
        any_order: Bound for every schedule within the constraints [s].
        path: The inequalities of the longest path to tEnd (for ``value``), earliest
            first.
        events: Bound on each event (``tI:task``, ``tF:task``) [s].
    """

    value: float
    any_order: float
    path: list[str] = field(default_factory=list)
    events: dict[str, float] = field(default_factory=dict)

    def for_schedule(self, mission: Mission, schedule: Schedule) -> float:
        """The bound that applies to ``schedule``: ``value`` if it keeps the order."""
        return self.value if keeps_order(mission, schedule) else self.any_order

    def record(self, mission: Mission, schedule: Schedule) -> dict[str, Any]:
        """``lower_bound`` and ``gap`` (tEnd / bound) for report.json, with the details."""
        bound = self.for_schedule(mission, schedule)
        return {
            "lower_bound": bound,
            "gap": schedule.duration / bound if bound > 0 else None,
            "lower_bound_detail": {
                "keeps_paper_order": keeps_order(mission, schedule),
                "paper_order": self.value,
                "any_order": self.any_order,
                "path": self.path,
            },
        }


def keeps_order(mission: Mission, schedule: Schedule) -> bool:
    """Whether each regulated-begin/-end predecessor enters no later than its successor."""
    idx = {n: k for k, n in enumerate(mission.task_names)}
    return all(
        schedule.entry[idx[r.before]] <= schedule.entry[idx[r.after]] + _ORDER_TOLERANCE
        for r in mission.relations
        if r.type in _REGULATED
    )


def lower_bound(mission: Mission) -> LowerBound:
    """The lower bound on tEnd of any schedule of ``mission`` (see the module docstring)."""
    ordered, path, events = _propagate(mission, paper_order=True)
    loose, _, _ = _propagate(mission, paper_order=False)
    return LowerBound(ordered, loose, path, events)


# ---------------------------------------------------------------------------------------


class _Kinematics:
    """Speeds of joints and frames under the velocity limits, facts of each task."""

    def __init__(self, mission: Mission) -> None:
        robot = mission.robot
        self.model = robot.model
        self.nv = robot.nv
        scale = mission.constraints.velocity_scale
        self.v = scale * robot.velocity_limits if scale is not None else np.full(self.nv, np.inf)
        self.data = self.model.createData()
        pin.framesForwardKinematics(self.model, self.data, mission.q0)
        self.q0 = mission.q0
        self.mission = mission

    def chain(self, frame_id: int) -> list[int]:
        """Joint ids from the frame's parent joint up to the root (root excluded)."""
        out, j = [], int(self.model.frames[frame_id].parentJoint)
        while j > 0:
            out.append(j)
            j = int(self.model.parents[j])
        return out

    def joints_of(self, frame_id: int) -> frozenset[int]:
        """Velocity indices of the joints that move a robot frame."""
        return frozenset(int(self.model.joints[j].idx_v) for j in self.chain(frame_id))

    def frame_speeds(self, frame_id: int) -> tuple[float, float]:
        """Largest linear [m/s] and angular [rad/s] speed of a frame's origin."""
        joints = self.chain(frame_id)
        length = float(np.linalg.norm(self.model.frames[frame_id].placement.translation))
        linear = angular = 0.0
        for j in joints:  # from the frame's joint up to the root
            v = float(self.v[self.model.joints[j].idx_v])
            if "P" in self.model.joints[j].shortname().replace("Planar", ""):
                return np.inf, np.inf  # a prismatic joint changes the chain's length
            linear += v * length
            angular += v
            length += float(np.linalg.norm(self.model.jointPlacements[j].translation))
        return linear, angular

    def frame_id(self, name: str) -> int | None:
        """Id of a robot frame, None for objects and unknown names."""
        if name.partition(".")[0] in {o.name for o in self.mission.objects}:
            return None
        return int(self.model.getFrameId(name)) if self.model.existFrame(name) else None

    def facts(self, spec: TaskSpec) -> list[_Fact]:
        """What ‖e‖ ≤ ε of this task tells about q (nothing for held or moving targets)."""
        p, eps = spec.params, float(spec.tolerance)
        if spec.type == "joints":
            idx = tuple(self.mission.robot.joint_index(j) for j in p["joints"])
            goal = np.asarray(p["target"], dtype=float)
            return [_Fact("joints", idx, goal, eps, frozenset(idx))]
        if spec.type not in ("position", "orientation", "pose"):
            return []
        target: dict[str, Any] = p.get("target") or {}
        fid = self.frame_id(str(p.get("frame", "")))
        if fid is None or "frame" in target:
            return []
        pose = rpy_pose(target.get("position", [0, 0, 0]), target.get("rpy", [0, 0, 0]))
        deps = self.joints_of(fid)
        out = []
        if spec.type in ("position", "pose"):
            out.append(_Fact("position", fid, pose.translation.copy(), eps, deps))
        if spec.type in ("orientation", "pose"):
            out.append(_Fact("rotation", fid, pose.rotation.copy(), eps, deps))
        return out

    def support(self, spec: TaskSpec) -> frozenset[int]:
        """Joints whose Jacobian column can be nonzero in this task (all when unsure)."""
        everything = frozenset(range(self.nv))
        p = spec.params
        if spec.type == "joints":
            return frozenset(self.mission.robot.joint_index(j) for j in p["joints"])
        if spec.type == "hinge":
            return self._object_support(str(p["object"]))
        names = [p.get("frame"), p.get("reference")]
        target = p.get("target")
        if isinstance(target, dict):
            names.append(target.get("frame"))
        out: frozenset[int] = frozenset()
        for name in filter(None, names):
            obj = str(name).partition(".")[0]
            if obj in {o.name for o in self.mission.objects}:
                out |= self._object_support(obj)
                continue
            fid = self.frame_id(str(name))
            if fid is None:
                return everything
            out |= self.joints_of(fid)
        return out if spec.type != "posture" else everything

    def _object_support(self, name: str) -> frozenset[int]:
        """Joints of every robot frame that may hold this object or one it is fixed to."""
        out: frozenset[int] = frozenset()
        seen = set()
        while name and name not in seen:
            seen.add(name)
            obj = self.mission.object(name)
            if obj.attach is not None:
                fid = self.frame_id(obj.attach.frame)
                if fid is None:
                    return frozenset(range(self.nv))
                out |= self.joints_of(fid)
            name = obj.parent or ""
        return out

    def from_start(self, fact: _Fact) -> float:
        """Shortest time from q0 to a configuration that meets the fact [s]."""
        if fact.kind == "joints":
            return _joint_travel(
                self.q0[list(fact.key)], fact.target, fact.eps, self.v[list(fact.key)]
            )
        placement = self.data.oMf[fact.key]
        linear, angular = self.frame_speeds(fact.key)
        if fact.kind == "position":
            return _ratio(
                float(np.linalg.norm(placement.translation - fact.target)) - fact.eps, linear
            )
        angle = float(np.linalg.norm(pin.log3(placement.rotation.T @ fact.target)))
        return _ratio(angle - fact.eps, angular)

    def between(self, a: _Fact, b: _Fact) -> float:
        """Shortest time between two configurations that meet the facts [s]."""
        if a.kind != b.kind:
            return 0.0
        if a.kind == "joints":
            common = [j for j in a.key if j in b.key]
            if not common:
                return 0.0
            ta = np.array([a.target[a.key.index(j)] for j in common])
            tb = np.array([b.target[b.key.index(j)] for j in common])
            return _joint_travel(ta, tb, a.eps + b.eps, self.v[common])
        if a.key != b.key:
            return 0.0
        linear, angular = self.frame_speeds(a.key)
        if a.kind == "position":
            return _ratio(float(np.linalg.norm(a.target - b.target)) - a.eps - b.eps, linear)
        angle = float(np.linalg.norm(pin.log3(a.target.T @ b.target)))
        return _ratio(angle - a.eps - b.eps, angular)


def _ratio(distance: float, speed: float) -> float:
    return max(distance, 0.0) / speed if speed > 0 and np.isfinite(speed) else 0.0


def _joint_travel(qa: np.ndarray, qb: np.ndarray, eps: float, v: np.ndarray) -> float:
    """Time from qa to within eps (2-norm) of qb, each joint at most v_j [s]."""
    d = np.abs(np.asarray(qa) - np.asarray(qb))
    per_joint = max(
        (_ratio(float(dj) - eps, float(vj)) for dj, vj in zip(d, v, strict=True)), default=0.0
    )
    return max(per_joint, _ratio(float(np.linalg.norm(d)) - eps, float(np.linalg.norm(v))))


def _propagate(mission: Mission, *, paper_order: bool) -> tuple[float, list[str], dict[str, float]]:
    """Longest path of the inequalities of the module docstring, to a fixed point."""
    kin = _Kinematics(mission)
    n = len(mission.tasks)
    names = mission.task_names
    idx = {name: k for k, name in enumerate(names)}
    entry, removal, end = (lambda k: 1 + 2 * k), (lambda k: 2 + 2 * k), 2 * n + 1
    labels = ["start"] + [f"{e}:{t}" for t in names for e in ("tI", "tF")] + ["tEnd"]
    size = 2 * n + 2
    order = np.zeros((size, size), dtype=bool)  # order[a, b]: t_a ≤ t_b
    for k in range(n):
        order[0, entry(k)] = order[entry(k), removal(k)] = order[removal(k), end] = True
    known: list[list[int]] = [[] for _ in range(size)]  # tasks regulated at each event
    for k, t in enumerate(mission.tasks):
        if not t.optional:
            known[removal(k)].append(k)
    for r in mission.relations:
        i, j = idx[r.before], idx[r.after]
        if r.type == "begin-begin":
            order[entry(i), entry(j)] = True
        elif r.type == "end-begin":
            order[removal(i), entry(j)] = True
        elif r.type == "end-end":
            order[removal(i), removal(j)] = True
        elif r.type == "regulated-begin":
            known[entry(j)].append(i)
            order[entry(i), entry(j)] |= paper_order
        elif r.type == "regulated-end":
            known[removal(j)].append(i)
            order[entry(i), removal(j)] |= paper_order
    direct = order.copy()
    closure = order.copy()
    for m in range(size):  # transitive closure (Floyd–Warshall)
        closure |= closure[:, m : m + 1] & closure[m : m + 1, :]
    facts = [kin.facts(t) for t in mission.tasks]
    support = [kin.support(t) for t in mission.tasks]
    bound = np.zeros(size)

    def best_of(b: int) -> tuple[float, tuple[int, str]]:
        """The largest of the inequalities into event b, and which one it is."""
        best, reason = 0.0, (-1, "")
        for a in np.flatnonzero(direct[:, b]):
            if a != b and bound[a] > best:
                best, reason = bound[a], (int(a), f"{labels[b]} ≥ {labels[a]}")
        for k in known[b]:
            for f in facts[k]:
                movers = [s for s in range(n) if support[s] & f.joints]
                travel = kin.from_start(f)
                if travel <= 0 or not movers:
                    continue
                first = min(movers, key=lambda s: bound[entry(s)])
                if bound[entry(first)] + travel > best:
                    best = bound[entry(first)] + travel
                    reason = (
                        entry(first),
                        f"{labels[b]} ≥ {labels[entry(first)]} + {travel:.3f} s "
                        f"({names[k]} regulated: {_describe(f)} from q0)",
                    )
        for a in np.flatnonzero(closure[:, b]):
            if a == b or a == 0:
                continue
            for i in known[a]:
                for k in known[b]:
                    for fa in facts[i]:
                        for fb in facts[k]:
                            travel = kin.between(fa, fb)
                            if travel > 0 and bound[a] + travel > best:
                                best = bound[a] + travel
                                reason = (
                                    int(a),
                                    f"{labels[b]} ≥ {labels[a]} + {travel:.3f} s "
                                    f"({names[i]} then {names[k]} regulated: {_describe(fb)})",
                                )
        return best, reason

    for _ in range(100):  # every update is a maximum of valid bounds: they stay valid
        changed = False
        for b in range(1, size):
            value, _ = best_of(b)
            if value > bound[b] + 1e-12:
                bound[b], changed = value, True
        if not changed:
            break
    why = [best_of(b)[1] for b in range(size)]
    path, node, seen = [], end, set()
    while node not in seen:  # a stale link (a first mover's entry rose later) ends it
        seen.add(node)
        prev, text = why[node]
        if prev < 0:
            break
        path.append(f"{text} = {bound[node]:.3f} s")
        node = prev
    events = {labels[b]: float(bound[b]) for b in range(1, size - 1)}
    return float(bound[end]), path[::-1], events


def _describe(f: _Fact) -> str:
    if f.kind == "joints":
        return "joints at their velocity limits"
    return f"frame {f.kind} at its largest speed"
