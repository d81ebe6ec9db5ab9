"""Supervised execution of a schedule in a world that differs from the plan's.

:class:`Plan` holds what an execution needs from the optimized schedule and its nominal
run; :func:`execute` runs it in a :class:`~sotseq.scene.perturb.World` in one of two modes:

- ``time``: the optimized instants tI, tF are replayed as they are;
- ``events``: the paper's closing proposal, supervision by the tasks' errors. A task
  enters when the events its relations name have happened in this run, plus its
  optimized delay (eqs. 12–13: begin-begin waits for the predecessor's entry, end-begin
  for its removal, regulated-begin for its ‖e‖ ≤ ε). A main task is removed at its
  regulation (its optimized removal error is ≤ ε, constraint (8b)) plus the time the plan
  kept it after its regulation; an optional task when its error first reaches the value
  it had at its optimized removal. Regulated-end and end-end relations delay a removal to
  the predecessor's event. Tasks that the plan keeps to the end of the mission although
  done before the task done last stay until the others are removed (plus the plan's
  final gap). A task that does not get there within ``timeout_factor`` × its nominal
  time to it (+1 s) is removed then, and the run fails with a ``timeout``.

Events mode runs the unchanged compiled kernel as a fixed-point iteration: simulate the
current guess, read the realized instants (regulations, error crossings) from the run,
recompute the dependent entries and removals, and repeat until no instant moves by more
than :data:`FIXED_POINT_TOLERANCE`. Every realized instant depends only on the run before
it (the relations form a DAG and a removal on the task's own past), so a pass whose
guess is right up to some instant reproduces the true run up to there, and the first
wrong instant after it is corrected: the iteration ends after at most one pass per event
(8 passes on the fridge's scenes; ``passes`` is reported); it stops with a
``no_fixed_point`` failure after :attr:`Plan.max_passes`.

The controller keeps joint velocities within bounds as a real one does: after each
solve, q̇ is scaled uniformly by max_i |q̇_i| / v_i when that exceeds 1 (its direction
kept, so the tasks' hierarchy is kept and they just progress more slowly), with v the
URDF velocity limits × the mission's ``velocity_limits`` scale × the world's actuator
``saturation``.

Controller latency (the world's ``latency`` T): the joints receive the controller's
command (stack, saturation) of T earlier, zero until the first one arrives; on each Euler
step the mean of that delayed signal, so that with T = d·dt on the plain grid the step
from point n applies the command of point n − d. The controller and the supervisor read
the state of their own instant; the whole loop's delay is lumped at the actuators, so
events (regulations, grasps) are those of the true state.

Outcome: success when every main task is regulated, every grasp is made with the hand
within its reaching task's tolerance of the true object, no robot geometry touches an
object (coal distance < 0), no joint, velocity, hinge-range or grasp-gap limit is
broken, and no torque exceeds the URDF effort (RNEA, the held objects' loads included);
otherwise the first failure, with its time and cause. The mission's
``acceleration_limits`` and ``torque_limits`` (a fraction of the effort) are the plan's
dynamics budget, as its collision margin is a planning margin: a run that exceeds them
is reported (``over_budget``, with the first time and the amount) but does not fail.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.evaluate import (
    FEASIBILITY_TOLERANCE,
    ConstraintFamily,
    dynamics_signals,
    robot_signals,
)
from sotseq.errors import SotseqError
from sotseq.execution.truth import true_result
from sotseq.mission.model import Mission
from sotseq.scene.perturb import World, apply_world, fixed_to
from sotseq.schedule.model import Schedule, dependency_order
from sotseq.simulation.compiled import FastModel
from sotseq.simulation.result import SimulationResult

__all__ = ["MODES", "Execution", "Failure", "Plan", "execute", "execute_both"]

MODES = ("events", "time")
#: Events mode stops when no instant moved by more than this between passes [s].
FIXED_POINT_TOLERANCE = 1e-6
#: A removal point within this fraction of the value counts as its crossing (the error
#: between points is interpolated linearly; at an inserted point it is computed).
CROSSING_SLACK = 1e-3


def _finite(x: float) -> float | None:
    """``x``, or None for NaN (strict JSON has no NaN)."""
    return None if math.isnan(x) else float(x)


@dataclass(frozen=True)
class Failure:
    """Why a run failed.

    Attributes:
        cause: ``not_regulated``, ``grasp``, ``collision``, ``joint_limits``,
            ``velocity_limits``, ``effort_limits``, ``hinge_range``, ``grasp_gap``,
            ``timeout``, ``no_fixed_point`` or ``simulation``; for a budget exceeded
            (not a failure), ``acceleration_limits`` or ``torque_limits``.
        time: When it happened [s].
        detail: What happened, in words.
    """

    cause: str
    time: float
    detail: str

    def to_dict(self) -> dict[str, Any]:
        """As in report.json."""
        return {"cause": self.cause, "time": _finite(self.time), "detail": self.detail}


@dataclass(frozen=True)
class Execution:
    """One supervised run.

    Attributes:
        mode: ``time`` or ``events``.
        result: The simulated run (the schedule as executed is ``result.schedule``).
        failures: Every failure found, earliest first (one per cause and subject).
        grasps: Per grasp: object, time, error of the hand to the true object, tolerance.
        passes: Simulations run (events mode: fixed-point passes).
        world: The world it ran in.
        over_budget: The mission's acceleration and torque limits exceeded (the plan's
            dynamics budget: reported, not failures), first time of each.
    """

    mode: str
    result: SimulationResult | None
    failures: tuple[Failure, ...]
    grasps: tuple[Mapping[str, Any], ...] = ()
    passes: int = 1
    world: World = field(default_factory=World)
    over_budget: tuple[Failure, ...] = ()

    @property
    def success(self) -> bool:
        """Whether no failure was found."""
        return not self.failures

    @property
    def failure(self) -> Failure | None:
        """The first failure, or None."""
        return self.failures[0] if self.failures else None

    @property
    def duration(self) -> float:
        """Length of the executed run [s] (NaN when the simulation failed)."""
        return self.result.duration if self.result is not None else math.nan

    def to_dict(self) -> dict[str, Any]:
        """The ``execution`` record of report.json."""
        return {
            "mode": self.mode,
            "success": self.success,
            "duration": _finite(self.duration),
            "passes": self.passes,
            "failure": self.failure.to_dict() if self.failure else None,
            "failures": [f.to_dict() for f in self.failures],
            "grasps": [dict(g) for g in self.grasps],
            "over_budget": [f.to_dict() for f in self.over_budget],
            "world": self.world.to_dict(),
        }


class Plan:
    """An optimized schedule with what an execution reads from its nominal run.

    Args:
        mission: The planned mission.
        schedule: Its optimized schedule.
        timeout_factor: A task times out after this × its nominal time to its removal
            value, plus 1 s.
        max_passes: Cap of the events-mode fixed-point iteration.
        saturate: Whether the controller keeps the velocity limits (False: the plain
            simulation, whose velocities may break them, for comparison).
    """

    def __init__(
        self,
        mission: Mission,
        schedule: Schedule,
        *,
        timeout_factor: float = 2.0,
        max_passes: int | None = None,
        saturate: bool = True,
    ) -> None:
        if timeout_factor < 1:
            raise SotseqError("timeout_factor must be >= 1")
        self.mission = mission
        self.schedule = schedule
        self.saturate = bool(saturate)
        n = len(mission.tasks)
        self.max_passes = int(max_passes) if max_passes is not None else 2 * n + 2
        self.timeout_factor = float(timeout_factor)
        self.collisions = FastCollisionModel(mission) if mission.constraints.collisions else None
        idx = {name: k for k, name in enumerate(mission.task_names)}
        # entry: (predecessor, event) pairs of eqs. (12)-(13) plus regulated-begin
        self.entry_preds: list[list[tuple[int, str]]] = [[] for _ in range(n)]
        self.removal_preds: list[list[tuple[int, str]]] = [[] for _ in range(n)]
        for r in mission.relations:
            i, j = idx[r.before], idx[r.after]
            ev, which = r.events
            (self.entry_preds if which == "entry" else self.removal_preds)[j].append((i, ev))
        self.nominal = self.run(mission, schedule, World())
        nom = self.nominal
        t = nom.t
        self.delay = np.zeros(n)
        self.threshold = np.zeros(n)
        self.hold = np.zeros(n)
        self.reach = np.zeros(n)  # nominal time from entry to the first crossing
        self.main = np.array([not spec.optional for spec in mission.tasks])
        for k in range(n):
            start = self._start(k, schedule.entry, schedule.removal, nom.regulation)
            self.delay[k] = max(0.0, float(schedule.entry[k] - start))
            if self.main[k]:  # removed at its regulation, plus the plan's hold after it
                self.threshold[k] = mission.tasks[k].tolerance
                cross: float | None = float(nom.regulation[k])
                if not np.isfinite(nom.regulation[k]):
                    cross = None
            else:
                self.threshold[k] = float(nom.errors[int(nom.removal_index[k]), k])
                cross = _crossing(nom, k, self.threshold[k], float(t[-1]) + 1.0)
            cross = float(schedule.removal[k]) if cross is None else min(cross, schedule.removal[k])
            self.hold[k] = float(schedule.removal[k] - cross)
            self.reach[k] = float(cross - schedule.entry[k])
        last = schedule.duration
        # kept to the end: removed at the end although done (regulated) before another
        # task is done; the task done last ends the mission by its own rule
        done = schedule.entry + self.reach
        to_end = (schedule.removal >= last - 1e-9) & (done < np.max(done) - 1e-9)
        self.to_end = to_end if not np.all(to_end) else np.zeros(n, dtype=bool)
        others = schedule.removal[~self.to_end]
        self.end_gap = float(last - (np.max(others) if others.size else last))

    # -- one simulation ---------------------------------------------------------------------
    def velocity_limits(self, world: World) -> np.ndarray:
        """Bounds v of the controller's uniform scaling of q̇ (see the module docstring)."""
        scale = self.mission.constraints.velocity_scale or 1.0
        return self.mission.robot.velocity_limits * scale * (world.saturation or 1.0)

    def run(
        self, mission: Mission | FastModel, schedule: Schedule, world: World
    ) -> SimulationResult:
        """The compiled simulation of ``schedule`` in ``mission`` with saturated q̇.

        The world's controller latency delays the applied q̇ (see the module docstring).
        """
        model = mission if isinstance(mission, FastModel) else FastModel(mission)
        limits = self.velocity_limits(world) if self.saturate else None
        return model.simulate(schedule, velocity_limits=limits, latency=world.latency or 0.0)

    def _start(
        self, k: int, entry: np.ndarray, removal: np.ndarray, regulation: np.ndarray
    ) -> float:
        times = {"entry": entry, "removal": removal, "regulated": regulation}
        vals = [float(times[ev][i]) for i, ev in self.entry_preds[k]]
        return max(vals, default=0.0)

    # -- events mode ------------------------------------------------------------------------
    def timeout(self, k: int, entry: float) -> float:
        """When task ``k`` that entered at ``entry`` is removed at the latest [s]."""
        return entry + self.timeout_factor * self.reach[k] + 1.0

    def update(self, result: SimulationResult) -> tuple[Schedule, list[int]]:
        """The schedule the realized events of ``result`` call for, and the timed-out tasks."""
        sched = result.schedule
        n = len(self.mission.tasks)
        order = _order(self.entry_preds, self.removal_preds, n)
        entry = np.array(sched.entry, dtype=float)
        removal = np.array(sched.removal, dtype=float)
        reg = np.array(result.regulation, dtype=float)
        reg[~np.isfinite(reg)] = math.inf
        timed_out: list[int] = []
        for k in order:
            entry[k] = self._start(k, entry, removal, reg) + self.delay[k]
            if not np.isfinite(entry[k]):
                entry[k] = math.inf
                removal[k] = math.inf
                continue
            if self.to_end[k]:
                continue
            limit = self.timeout(k, entry[k])
            same_entry = abs(entry[k] - sched.entry[k]) <= FIXED_POINT_TOLERANCE
            cross = None
            if same_entry and self.main[k]:
                reg_k = float(result.regulation[k])
                if np.isfinite(reg_k) and reg_k <= min(limit, sched.removal[k]) + 1e-12:
                    cross = reg_k
            elif same_entry:
                cross = _crossing(result, k, self.threshold[k], limit)
            if cross is None:
                # not reached while in the stack: keep it until it is (or times out)
                done = limit
                if same_entry and sched.removal[k] >= limit - FIXED_POINT_TOLERANCE:
                    timed_out.append(k)
            else:
                done = min(cross + self.hold[k], limit)
            times = {"entry": entry, "removal": removal, "regulated": reg}
            after = [float(times[ev][i]) for i, ev in self.removal_preds[k]]
            removal[k] = max([done, *after])
        finite = removal[np.isfinite(removal) & ~self.to_end]
        end = (float(np.max(finite)) if finite.size else 0.0) + self.end_gap
        removal[self.to_end] = end
        never = ~np.isfinite(entry)  # a predecessor's event never happened: one last step
        entry[never] = end
        removal[never] = end + self.mission.dt
        return sched.with_times(entry, removal, float(np.max(removal))), timed_out


def _order(
    entry_preds: list[list[tuple[int, str]]], removal_preds: list[list[tuple[int, str]]], n: int
) -> list[int]:
    """Tasks with every predecessor first (the relations form a DAG)."""
    deps = [{i for i, _ in entry_preds[k] + removal_preds[k] if i != k} for k in range(n)]
    order = dependency_order(deps)
    if order is None:
        raise SotseqError("the relations form a cycle: no execution order exists")
    return order


def _crossing(result: SimulationResult, k: int, threshold: float, limit: float) -> float | None:
    """First instant ≤ ``limit`` at which task ``k``, in the stack, has ‖e‖ ≤ threshold.

    Linear in time between integration points; None if it never happens while active.
    """
    t = result.t
    err = result.errors[:, k]
    act = result.active[:, k]
    ent = int(result.entry_index[k])
    if not act[ent]:
        return None
    if err[ent] <= threshold:
        return float(t[ent])
    # points n with task active on [t_{n-1}, t_n] and ‖e(t_n)‖ ≤ threshold
    ok = np.flatnonzero(act[:-1] & (err[1:] <= threshold) & (t[1:] <= limit + 1e-12)) + 1
    ok = ok[ok > ent]
    rem = int(result.removal_index[k])
    if (
        (ok.size == 0 or ok[0] > rem)
        and 0 < rem < t.size
        and act[rem - 1]
        and err[rem] <= threshold * (1.0 + CROSSING_SLACK)
    ):
        return float(t[rem])  # a removal put at the crossing: the error there is the value
    if ok.size == 0:
        return None
    n = int(ok[0])
    e0, e1 = float(err[n - 1]), float(err[n])
    s = (e0 - threshold) / (e0 - e1) if e0 > e1 else 1.0
    return float(t[n - 1] + min(max(s, 0.0), 1.0) * (t[n] - t[n - 1]))


# -- outcome -------------------------------------------------------------------------------


def _grasps(
    plan: Plan, mission: Mission, result: SimulationResult
) -> tuple[list[dict[str, Any]], list[Failure]]:
    """Each grasp's hand error to the true object, and the grasps out of tolerance."""
    from sotseq.simulation.reference import SimulationWorkspace

    sched = result.schedule
    sim: SimulationWorkspace | None = None
    out: list[dict[str, Any]] = []
    failures: list[Failure] = []
    for obj in mission.objects:
        if obj.attach is None:
            continue
        task, event = obj.attach.start
        tg = result.event_time(mission.task_index(task), event)
        if not np.isfinite(tg) or tg > result.duration:
            continue
        # the reaching task: the last to enter before the grasp with this hand, towards
        # the object or a part fixed to it (a door's handle)
        parts = fixed_to(mission, [obj.name])
        reach = [
            k
            for k, spec in enumerate(mission.tasks)
            if spec.params.get("frame") == obj.attach.frame
            and _target_object(spec.params) in parts
            and sched.entry[k] <= tg
        ]
        if not reach:
            continue
        k = max(reach, key=lambda i: float(sched.entry[i]))
        q = result.q_at(tg)
        if sim is None:
            sim = SimulationWorkspace(mission)
        sim.probe.update(q)
        err = float(np.linalg.norm(sim.tasks[k].error(sim.probe)))
        tol = mission.tasks[k].tolerance
        out.append(
            {
                "object": obj.name,
                "task": mission.tasks[k].name,
                "time": tg,
                "error": err,
                "tolerance": tol,
            }
        )
        if err > tol + 1e-9:
            failures.append(
                Failure(
                    "grasp",
                    tg,
                    f"{obj.attach.frame} grasps {obj.name} {err:.4g} from the true object "
                    f"({mission.tasks[k].name}'s tolerance {tol:g})",
                )
            )
    return out, failures


def _target_object(params: Mapping[str, Any]) -> str | None:
    """The object a task moves its frame to (a target frame's or a relative task's reference)."""
    target = params.get("target")
    frame = target.get("frame") if isinstance(target, Mapping) else params.get("reference")
    return None if frame is None else str(frame).partition(".")[0]


def _first(signal: np.ndarray, t: np.ndarray) -> int | None:
    bad = np.flatnonzero(signal > FEASIBILITY_TOLERANCE)
    return int(bad[0]) if bad.size else None


#: The dynamics signals that are the plan's budget in an execution, not its failures.
BUDGETS = ("acceleration_limits", "torque_limits")


def _limit_failures(
    mission: Mission, result: SimulationResult
) -> tuple[list[Failure], list[Failure]]:
    """The limits broken (failures) and the plan's dynamics budgets exceeded."""
    signals = robot_signals(mission, result, with_collisions=False, with_dynamics=False)
    signals.update(dynamics_signals(mission, result, effort=True))
    broken: list[Failure] = []
    over: list[Failure] = []
    for label, (sig, unit) in signals.items():
        n = _first(sig, result.t)
        if n is not None:
            # effort_limits is an execution's check, not a constraint family
            cause = label if label == "effort_limits" else ConstraintFamily.of_label(label).value
            if label in BUDGETS:  # by how much over the whole run, not at its first point
                detail = f"{label} exceeded from t = {result.t[n]:.3f} s, by up to "
                over.append(Failure(cause, float(result.t[n]), f"{detail}{sig.max():.3g} {unit}"))
            else:
                detail = f"{label} exceeded by {sig[n]:.3g} {unit}"
                broken.append(Failure(cause, float(result.t[n]), detail))
    return broken, over


def _collision_failures(plan: Plan, result: SimulationResult) -> list[Failure]:
    """First contact (coal distance < 0) per collision constraint.

    The compiled lower bounds of every pair's distance rule out most points; coal is
    queried, in time order, only where a bound is negative, and not where the swept
    lengths prove the distance still positive: a pair at distance d at point n stays
    apart while its sweep has grown by less than d (:meth:`FastCollisionModel.bounds`).
    """
    model = plan.collisions
    if model is None or result.t.size == 0:
        return []
    q, poses = result.q, result.object_poses
    lb, sweep = model.bounds(q, poses, enough=0.0)  # only the sign of lb is read

    def distance(n: int, i: int) -> float:
        return model.distance(q[n], poses[n], i)

    out = []
    for label, ids in zip(model.labels, model.spec_pairs, strict=True):
        first = result.t.size  # the earliest contact of any pair of the constraint
        for i in ids.tolist():
            apart_until = -math.inf  # the sweep up to which pair i is proven apart
            for n in np.flatnonzero(lb[:first, i] < 0.0).tolist():
                if sweep[n, i] < apart_until:
                    continue
                d = distance(n, i)
                if d < 0.0:
                    first = n
                    break
                apart_until = sweep[n, i] + d
        if first < result.t.size:
            hit = [
                d for i in ids.tolist() if lb[first, i] < 0.0 and (d := distance(first, i)) < 0.0
            ]
            detail = f"{label}: penetration {-min(hit):.3g} m"
            out.append(Failure("collision", float(result.t[first]), detail))
    return out


def outcome(
    plan: Plan, mission: Mission, result: SimulationResult, world: World
) -> tuple[list[Failure], list[dict[str, Any]], list[Failure]]:
    """Every failure of a run in the true ``mission`` (earliest first), grasps, budgets.

    The third item lists the dynamics budgets the run exceeded (not failures).
    """
    failures: list[Failure] = []
    sched = result.schedule
    for k, spec in enumerate(mission.tasks):
        if spec.optional:
            continue
        reg = result.regulation[k]
        if not np.isfinite(reg):
            when = float(min(sched.removal[k], result.duration))
            failures.append(Failure("not_regulated", when, f"{spec.name} never regulated"))
    true = true_result(result, mission, world)
    grasps, bad = _grasps(plan, mission, true)
    failures += bad
    broken, over = _limit_failures(mission, true)
    failures += broken
    failures += _collision_failures(plan, true)
    failures.sort(key=lambda f: f.time)
    return failures, grasps, over


def execute(
    plan: Plan, world: World, mode: str = "events", first: SimulationResult | None = None
) -> Execution:
    """Run ``plan`` in ``world``, supervised by time or by events.

    Args:
        plan: The optimized schedule and its nominal run.
        world: The world it runs in.
        mode: ``events`` or ``time``.
        first: The time-mode run in this world, if already simulated: the first pass of
            the events-mode iteration (which starts from the optimized instants).

    Raises:
        SotseqError: An unknown mode.
    """
    if mode not in MODES:
        raise SotseqError(f"unknown execution mode '{mode}'; valid: {', '.join(MODES)}")
    true = apply_world(plan.mission, world)
    sensed = apply_world(plan.mission, world, sensed=True) if world.sensed else true
    sched = plan.schedule
    passes = 0
    extra: list[Failure] = []
    result: SimulationResult | None = None
    try:
        model = FastModel(sensed)  # encoded once for every pass
        result = first if first is not None else plan.run(model, sched, world)
        passes = 1
        if mode == "events":
            converged = False
            timed_out: list[int] = []
            while passes < plan.max_passes:
                new, timed_out = plan.update(result)
                moved = _moved(new, result.schedule)
                if moved <= FIXED_POINT_TOLERANCE:
                    converged = True
                    break
                result = plan.run(model, new, world)
                passes += 1
            if not converged:
                extra.append(
                    Failure(
                        "no_fixed_point",
                        result.duration,
                        f"events still moved after {passes} passes",
                    )
                )
            for k in timed_out:
                extra.append(
                    Failure(
                        "timeout",
                        float(result.schedule.removal[k]),
                        f"{plan.mission.tasks[k].name} did not reach its removal error "
                        f"{plan.threshold[k]:.3g}",
                    )
                )
    except (ValueError, RuntimeError, SotseqError) as exc:
        return Execution(
            mode, result, (Failure("simulation", math.nan, str(exc)),), (), passes, world
        )
    failures, grasps, over = outcome(plan, true, result, world)
    failures = sorted(extra + failures, key=lambda f: f.time)
    return Execution(mode, result, tuple(failures), tuple(grasps), passes, world, tuple(over))


def execute_both(plan: Plan, world: World) -> dict[str, Execution]:
    """Both modes in one world; the time-mode run is the events mode's first pass."""
    t = execute(plan, world, "time")
    return {"events": execute(plan, world, "events", first=t.result), "time": t}


def _moved(a: Schedule, b: Schedule) -> float:
    """Largest change of an instant between two schedules [s]."""
    d = [np.abs(a.entry - b.entry), np.abs(a.removal - b.removal), [abs(a.end - b.end)]]
    vals = np.concatenate(
        [np.nan_to_num(np.asarray(x, float), nan=np.inf, posinf=np.inf) for x in d]
    )
    return float(np.max(vals))
