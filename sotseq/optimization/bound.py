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
- **Starting from rest (acceleration limits).** Before the first entry of a task that
  can move joint j, q̇_j = 0; the run's q̈_n = (q̇_n − q̇_m)/(t_n − t_m) over windows
  shorter than 2 dt (:func:`sotseq.constraints.dynamics.acceleration_window`) then
  gives |q̇_j(t)| ≤ min(v_j, a_j (t − t_r + 2 dt)) from that entry t_r: a travel from q0
  takes (v_j/a_j − 2 dt)² a_j / (2 v_j) longer than at full speed.
- **The last part of a joint task (the gain bound).** Where every task that can move
  joint j is a joint task, and none of their targets lies beyond the goal g seen from
  the start, the stack gives q̇_j a convex combination of 0 and the references
  −λ_s e_{s,j} (the continuous inverse weighs subsets; in each, the highest task on j
  sets q̇_j, an equal-priority level averages), so e = |q_j − g| falls by at most
  s·min(v_j, λmax e) over an Euler step of length s ≤ dt, λmax = 0.1/dt the gain bound
  of problem (7) (or a larger gain of the mission). With κ = −ln(1 − λmax dt)/dt
  ((1 − sλ) ≥ e^{−κs} for s ≤ dt by concavity) and c = v_j/κ + v_j dt, the potential
  Φ(e) = e/v_j above c, c/v_j + ln(e/c)/κ below, drops by at most s over any step (a
  step across c included), and by at most dt more over the step the interval starts
  in: the travel takes at least Φ(e_start) − Φ(ε) − dt. A schedule with a larger gain
  gets the bound without this term (:meth:`LowerBound.for_schedule`).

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
        gain_caps: Largest λ of each task that the joint tasks' last part assumes [1/s].
        uncapped: (``value``, ``any_order``) without that assumption, for a schedule
            with a larger gain.
    """

    value: float
    any_order: float
    path: list[str] = field(default_factory=list)
    events: dict[str, float] = field(default_factory=dict)
    gain_caps: tuple[float, ...] = ()
    uncapped: tuple[float, float] | None = None

    def for_schedule(self, mission: Mission, schedule: Schedule) -> float:
        """The bound that applies to ``schedule``: ``value`` if it keeps the order.

        A schedule with a gain above :attr:`gain_caps` gets the bound without the joint
        tasks' last part (:attr:`uncapped`).
        """
        value, any_order = self.value, self.any_order
        if self.uncapped is not None and not within_caps(schedule, self.gain_caps):
            value, any_order = self.uncapped
        return value if keeps_order(mission, schedule) else any_order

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


def within_caps(schedule: Schedule, caps: tuple[float, ...]) -> bool:
    """Whether every task's λI and λF are at most its cap."""
    gains = np.maximum(schedule.lambda_i, schedule.lambda_f)
    return bool(np.all(gains <= np.asarray(caps) * (1.0 + 1e-12)))


def gain_caps(mission: Mission) -> tuple[float, ...]:
    """The largest λ of each task in problem (7): its bound, or the mission's own gain."""
    from sotseq.optimization.build import gain_bound  # build loads simulators

    bound = gain_bound(mission.dt)
    return tuple(max(bound, t.gain.lambda_i, t.gain.lambda_f) for t in mission.tasks)


def lower_bound(mission: Mission) -> LowerBound:
    """The lower bound on tEnd of any schedule of ``mission`` (see the module docstring)."""
    caps = gain_caps(mission)
    capped, uncapped_kin = _Kinematics(mission, caps), _Kinematics(mission)
    ordered, path, events = _propagate(mission, capped, paper_order=True)
    loose, _, _ = _propagate(mission, capped, paper_order=False)
    plain = (
        _propagate(mission, uncapped_kin, paper_order=True)[0],
        _propagate(mission, uncapped_kin, paper_order=False)[0],
    )
    uncapped = None if plain == (ordered, loose) else plain
    return LowerBound(ordered, loose, path, events, caps, uncapped)


# ---------------------------------------------------------------------------------------


class _Kinematics:
    """Speeds of joints and frames under the velocity limits, facts of each task."""

    def __init__(self, mission: Mission, caps: tuple[float, ...] | None = None) -> None:
        robot = mission.robot
        self.model = robot.model
        self.nv = robot.nv
        cons = mission.constraints
        scale = cons.velocity_scale
        self.v = scale * robot.velocity_limits if scale is not None else np.full(self.nv, np.inf)
        acc = cons.acceleration_limits
        self.a = np.asarray(acc, dtype=float) if acc is not None else np.full(self.nv, np.inf)
        self.dt = float(mission.dt)
        self.data = self.model.createData()
        pin.framesForwardKinematics(self.model, self.data, mission.q0)
        self.q0 = mission.q0
        self.mission = mission
        self.caps = caps
        self.supports = [self.support(t) for t in mission.tasks]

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
            start = self.q0[list(fact.key)]
            each = (
                self.joint_time(j, float(q), float(g), 0.0, fact.eps, at_rest=True)
                for j, q, g in zip(fact.key, start, fact.target, strict=True)
            )
            plain = _joint_travel(start, fact.target, fact.eps, self.v[list(fact.key)])
            return max(plain, *each)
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
            each = (
                self.joint_time(j, float(qa), float(qb), a.eps, b.eps, at_rest=False)
                for j, qa, qb in zip(common, ta, tb, strict=True)
            )
            return max(_joint_travel(ta, tb, a.eps + b.eps, self.v[common]), *each)
        if a.key != b.key:
            return 0.0
        linear, angular = self.frame_speeds(a.key)
        if a.kind == "position":
            return _ratio(float(np.linalg.norm(a.target - b.target)) - a.eps - b.eps, linear)
        angle = float(np.linalg.norm(pin.log3(a.target.T @ b.target)))
        return _ratio(angle - a.eps - b.eps, angular)

    def joint_time(
        self, j: int, start: float, goal: float, slack: float, eps: float, *, at_rest: bool
    ) -> float:
        """Shortest time of joint j from within ``slack`` of ``start`` to ``eps`` of ``goal`` [s].

        From rest first (``at_rest``, the acceleration limits), the gain bound at the end
        where only joint tasks move j (the module docstring).
        """
        v, a, dt = float(self.v[j]), float(self.a[j]), self.dt
        e0 = abs(start - goal) - slack
        if e0 <= eps or not np.isfinite(v):
            return 0.0
        elapsed = 0.0
        if at_rest and np.isfinite(a):
            ramp = max(0.0, v / a - 2.0 * dt)  # until |q̇_j| ≤ a (t − t_r + 2 dt) reaches v
            covered = a * ramp * ramp / 2.0 + 2.0 * a * dt * ramp
            if covered >= e0 - eps:  # the goal is reached while still accelerating
                return -2.0 * dt + float(np.sqrt(4.0 * dt * dt + 2.0 * (e0 - eps) / a))
            elapsed, e0 = ramp, e0 - covered
        rate = self._decay_rate(j, start, goal)
        linear = (e0 - eps) / v
        if rate is None:
            return elapsed + linear
        c = v / rate + v * dt

        def phi(e: float) -> float:
            return e / v if e >= c else c / v + float(np.log(e / c)) / rate

        return elapsed + max(linear, phi(e0) - phi(eps) - dt)

    def _decay_rate(self, j: int, start: float, goal: float) -> float | None:
        """κ = −ln(1 − λmax dt)/dt where only joint tasks move j, none past the goal."""
        if self.caps is None:
            return None
        side = np.sign(start - goal)
        caps = []
        for k, spec in enumerate(self.mission.tasks):
            if j not in self.supports[k]:
                continue
            if spec.type != "joints":
                return None
            joints = [self.mission.robot.joint_index(n) for n in spec.params["joints"]]
            target = float(spec.params["target"][joints.index(j)])
            if side * (target - goal) < 0.0:  # it pulls past the goal
                return None
            caps.append(self.caps[k])
        step = max(caps, default=np.inf) * self.dt
        return float(-np.log(1.0 - step) / self.dt) if step < 1.0 else None


def _ratio(distance: float, speed: float) -> float:
    return max(distance, 0.0) / speed if speed > 0 and np.isfinite(speed) else 0.0


def _joint_travel(qa: np.ndarray, qb: np.ndarray, eps: float, v: np.ndarray) -> float:
    """Time from qa to within eps (2-norm) of qb, each joint at most v_j [s]."""
    d = np.abs(np.asarray(qa) - np.asarray(qb))
    per_joint = max(
        (_ratio(float(dj) - eps, float(vj)) for dj, vj in zip(d, v, strict=True)), default=0.0
    )
    return max(per_joint, _ratio(float(np.linalg.norm(d)) - eps, float(np.linalg.norm(v))))


def _propagate(
    mission: Mission, kin: _Kinematics, *, paper_order: bool
) -> tuple[float, list[str], dict[str, float]]:
    """Longest path of the inequalities of the module docstring, to a fixed point.

    ``kin`` carries the limits (with its ``caps``, the joint tasks' last part).
    """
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
    support = kin.supports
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
                        f"({names[k]} regulated: {_describe(f, from_rest=True)})",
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
                                    f"({names[i]} then {names[k]} regulated: "
                                    f"{_describe(fb, from_rest=False)})",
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


def _describe(f: _Fact, *, from_rest: bool) -> str:
    if f.kind == "joints":
        start = ", from rest at q0 under the acceleration limits" if from_rest else ""
        gain = "the gain bound where joint tasks alone move them"
        return f"joints at their velocity limits{start}, {gain}"
    return f"frame {f.kind} at its largest speed" + (" from q0" if from_rest else "")
