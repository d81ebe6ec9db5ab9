"""Exact gradients of problem (7): the constraint Jacobian by forward sensitivities.

:class:`ExactGradient` is a :class:`~sotseq.optimization.parallel.GradientMethod`. For a
schedule x it
takes the problem's (cached) primal run and propagates ∂q_n/∂x along it with the compiled
tangent kernel (:mod:`sotseq.optimization.tangent`), then assembles the derivative of every
constraint:

- times, eqs. (6a), (6d), (6e), (7e), (8a) and gains (8c): linear in x, through the
  relative delays of eqs. (12)–(13) (the branch of each max that the schedule takes);
- errors at events, eqs. (8b), (9), (10): ∂‖e_i‖/∂q · ∂q/∂x at the event's point;
- joint and velocity limits, hinge ranges, grasp gaps, collisions (11): the derivative of
  the semi-infinite reduction, at its largest point when the constraint holds, else the
  sum of the violated points and of their time weights. Collision distances are
  differentiated at coal's witness points, on the link and, for a held or hinged object,
  on the object.
- acceleration and torque limits (:mod:`sotseq.constraints.dynamics`): q̈ from the kernel's ∂q̇ at
  the two points of its window and their time slopes, τ from Pinocchio's RNEA
  derivatives (and its joint-torque regressor for a held object's grasp offset) at the
  points the reduction needs, chained with ∂q_n/∂x and ∂q̇_n/∂x.

Tasks with a transition (``sotseq.control.transition``) weight the stack by activations h(t_n;
tI, tF): the kernel sums the subsets' derivatives with their weights and adds
q̇_P ∂w_P/∂x, ∂h/∂x = ∂h/∂tI (∂tI/∂x − T_n) + ∂h/∂tF (∂tF/∂x − T_n).

Event instants move with x; grid points do not. Where events with different slopes meet
at one point (a task entering as its predecessor leaves, with a zero delay), moving x
opens sub-steps between them: their velocities are computed and added as switching terms,
so that the derivative is the one-sided one towards later times. Regulation instants
enter no constraint (eqs. (9)–(10) reformulate them), but a grasp at a regulation records
the hand's pose at q(tR): the kernel moves tR by the implicit function theorem.

What is exact is the derivative of the discrete simulation that the optimizer sees,
wherever it has one. Where a time sits exactly on another event or on a grid point
(within ``MERGE_TOLERANCE``), or a max of eq. (12) is tied, the run has only one-sided
derivatives, and the gradient is the one towards later times for the trajectory, the
times, the errors at events and the largest joint-limit and collision values. Three
cases there have no one-sided derivative either, and get the last sub-point's value: a
velocity limit at such a point (each sub-step has its own velocity, so the maximum may
jump), a sum of violations, and a per-task reduction (moving an entry or a removal moves
a point in or out of the task's stack time). A maximum tied between two points or joints
takes the first. With a rank-deficient level, the derivative is that of the inverse at
constant rank (singular values below the threshold are treated as zero).

Every mission is covered: every task type on any frame (robot frames, fixed frames, object
frames, held, hinged or released), objects grasped and released at entries, regulations
and removals, collisions with them, hinge ranges and grasp gaps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sotseq.constraints.evaluate import robot_signals, step_weights
from sotseq.control.stack import RANK_THRESHOLD
from sotseq.control.transition import activation
from sotseq.errors import SotseqError
from sotseq.mission.model import Mission
from sotseq.optimization.evaluation import SampledCollisions, world_dependent
from sotseq.optimization.parallel import ParallelEvaluator
from sotseq.optimization.problem import Problem
from sotseq.optimization.tangent import (
    REQUEST_ANGLE,
    REQUEST_DQ,
    REQUEST_DV,
    REQUEST_ERROR,
    REQUEST_GAP,
    REQUEST_OBJECT,
    REQUEST_VECTOR,
    Grasps,
    PrimalRun,
    Requests,
    Slopes,
    attach_at,
    tangent_kernel,
    velocity_at,
)
from sotseq.optimization.workspace import Workspace
from sotseq.schedule.model import Schedule, predecessors, relative_order
from sotseq.simulation.compiled import (
    fast_model,
    kernel_state,
    new_frame_cache,
    new_workspaces,
)
from sotseq.simulation.encode import (
    EVENT_ENTRY,
    EVENT_REGULATED,
    EVENT_REMOVAL,
)
from sotseq.simulation.result import MERGE_TOLERANCE, SimulationResult, transitions

__all__ = ["ExactGradient", "schedule_slopes", "state_sensitivity"]


#: The point event a grasp or release of each task event belongs to, as ``_switching``
#: names them (a regulation fired at a point is one found at the task's entry).
_EVENT_KIND = {EVENT_ENTRY: "entry", EVENT_REMOVAL: "removal", EVENT_REGULATED: "entry"}


def _moving_roots(mission: Mission) -> set[int]:
    """Objects (indices) that a hand grasps: the roots whose pose depends on q."""
    return {o for o, obj in enumerate(mission.objects) if obj.attach is not None}


def _grasp_offsets(mission: Mission, nv: int) -> tuple[np.ndarray, int]:
    """First z row of each grasped root (−1: none) in y = (q, z), and the number of z rows."""
    zoff = np.full(len(mission.objects), -1, dtype=np.int64)
    roots = sorted(_moving_roots(mission))
    for i, o in enumerate(roots):
        zoff[o] = nv + 6 * i
    return zoff, 6 * len(roots)


def _grasps(mission: Mission, result: SimulationResult) -> np.ndarray:
    """The grasps and releases of a run as the kernel fires them, sorted by point.

    Rows (G × 8): point, mode, s, task, event, object, frame-cache entry, 1 (grasp) or 0
    (release).
    Mode 1: at q_n of the point (at an entry or a removal, or a regulation found at a point);
    mode 0: at q_{n−1} + s q̇_{n−1}, a regulation inside the step before (the simulator's
    Brent root, whose instant moves with x).
    """
    events = fast_model(mission).encoded.tables.events
    t = result.t
    N = t.size
    rows = []
    for ev in events:
        k, kind = int(ev["task"]), int(ev["event"])
        s = 0.0
        if kind == EVENT_REGULATED:
            tR = float(result.regulation[k])
            if not np.isfinite(tR):
                continue
            n_e = int(result.entry_index[k])
            if n_e < N and t[n_e] == tR and (n_e == 0 or not result.active[n_e - 1, k]):
                n, mode = n_e, 1
            else:  # found inside the step before point n (t[n−1] + h may round above t[n])
                n = max(int(np.searchsorted(t, tR - 1e-12 * max(1.0, tR))), 1)
                s = tR - t[n - 1]
                # within REGULATION_SLACK of ε at the point: tR = t[n−1] + h, no root
                mode = 1 if tR == t[n - 1] + (t[n] - t[n - 1]) else 0
        else:
            n = int(result.entry_index[k] if kind == EVENT_ENTRY else result.removal_index[k])
            mode = 1
        if n >= N:
            continue
        rows.append((n, mode, s, k, kind, int(ev["obj"]), int(ev["u"]), float(ev["attach"])))
    rows.sort(key=lambda r: (r[0], r[1]))
    return np.array(rows, dtype=float).reshape(-1, 8)


def schedule_slopes(
    problem: Problem, sched: Schedule
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """∂tI/∂x, ∂tF/∂x (n × n_x), ∂tEnd/∂x (n_x,) and the gain columns (n × 3, −1: fixed).

    Relative timing follows eqs. (12)–(13) through the predecessor that sets each max in
    ``sched``; between tied ones, the derivative towards later times (the largest slope,
    per column).
    """
    mission = problem.mission
    n = len(mission.tasks)
    nx = problem.n_variables
    col = np.full(5 * n + 1, -1, dtype=np.int64)
    col[np.arange(5 * n + 1)[problem.free_indices]] = np.arange(nx)

    def unit(p: int) -> np.ndarray:
        e = np.zeros(nx)
        if col[p] >= 0:
            e[col[p]] = 1.0
        return e

    entry = np.zeros((n, nx))
    removal = np.zeros((n, nx))
    if problem.timing == "relative":
        preds = predecessors(mission)
        for k in relative_order(mission):
            cands = [(sched.entry[j], entry[j]) for j in preds[k][0]]
            cands += [(sched.removal[j], removal[j]) for j in preds[k][1]]
            base = np.zeros(nx)
            if cands:  # towards later times, a max of tied times moves with the fastest
                best = max(c[0] for c in cands)
                tied = [c[1] for c in cands if c[0] >= best - MERGE_TOLERANCE]
                base = np.max(tied, axis=0)
            entry[k] = base + unit(5 * k)
            removal[k] = entry[k] + unit(5 * k + 1)
    else:
        for k in range(n):
            entry[k] = unit(5 * k)
            removal[k] = unit(5 * k + 1)
    gains = np.stack([col[5 * np.arange(n) + 2 + p] for p in range(3)], axis=1)
    return entry, removal, unit(5 * n), np.ascontiguousarray(gains, dtype=np.int64)


class _Requests:
    """Derivative requests of the kernel, gathered per point."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, int, int, float, int]] = []  # point, kind, index, coef, row
        self.vectors: list[np.ndarray] = []
        self.geo: list[np.ndarray] = []

    def add(self, point: int, kind: int, index: int, coef: float, row: int) -> int:
        self.rows.append((point, kind, index, coef, row))
        return len(self.rows) - 1

    def vector(self, point: int, vec: np.ndarray, coef: float, row: int) -> int:
        self.vectors.append(np.asarray(vec, dtype=float))
        return self.add(point, REQUEST_VECTOR, len(self.vectors) - 1, coef, row)

    def part(self, point: int, part: _Part, coef: float, row: int) -> int:
        """One part of a gradient (a vector in y, or one the kernel computes)."""
        kind, index, data = part
        if kind == REQUEST_VECTOR:
            assert data is not None
            return self.vector(point, data, coef, row)
        if kind == REQUEST_OBJECT:
            assert data is not None
            self.geo.append(np.asarray(data, dtype=float))
            index = len(self.geo) - 1
        return self.add(point, kind, index, coef, row)

    def arrays(self, n_points: int, ny: int) -> tuple[np.ndarray, ...]:
        order = sorted(range(len(self.rows)), key=lambda r: self.rows[r][0])
        pts = np.array([self.rows[r][0] for r in order], dtype=np.int64)
        ptr = np.searchsorted(pts, np.arange(n_points + 1)).astype(np.int64)
        kind = np.array([self.rows[r][1] for r in order], dtype=np.int64)
        index = np.array([self.rows[r][2] for r in order], dtype=np.int64)
        coef = np.array([self.rows[r][3] for r in order], dtype=float)
        row = np.array([self.rows[r][4] for r in order], dtype=np.int64)
        vec = np.zeros((len(self.vectors), ny))
        for i, v in enumerate(self.vectors):
            vec[i, : v.size] = v
        geo = np.array(self.geo, dtype=float).reshape(-1, 7)
        return ptr, kind, index, coef, row, vec, geo, np.array(order, dtype=np.int64)


#: A part of a gradient: (REQUEST_VECTOR, 0, vector in y), (REQUEST_OBJECT, 0, [object,
#: normal, point]) or (REQUEST_ANGLE / REQUEST_GAP, hinged object, None).
_Part = tuple[int, int, "np.ndarray | None"]


class ExactGradient:
    """∂g/∂x of problem (7) by forward sensitivities of the compiled simulation.

    A :class:`~sotseq.optimization.parallel.GradientMethod`; one primal run (the problem's, cached)
    and one tangent pass per call.

    Args:
        workers: Processes of the search's trials, which share this object's
            :attr:`evaluator` (the Jacobian itself runs in this process).

    Attributes:
        calls: Jacobians computed.
        time: Their total wall time [s].
    """

    def __init__(self, workers: int | None = None) -> None:
        self.evaluator = ParallelEvaluator(workers)
        self.calls = 0
        self.time = 0.0

    @property
    def simulations(self) -> int:
        """Simulations run by the search in the shared worker processes."""
        return self.evaluator.simulations

    def close(self) -> None:
        """Shut the search's worker processes down."""
        self.evaluator.close()

    def __call__(self, ws: Workspace, x: np.ndarray) -> np.ndarray:
        """∂g/∂x at x (scaled constraints, margins constant)."""
        t0 = time.perf_counter()
        raw = self.raw(ws, x)
        self.calls += 1
        self.time += time.perf_counter() - t0
        return raw / ws.problem.scale[:, None]

    def raw(self, ws: Workspace | Problem, x: np.ndarray) -> np.ndarray:
        """∂(constraint values)/∂x at x, unscaled, rows in ``problem.constraint_names``.

        ``ws``: the workspace of a solve, or a problem (inspected in a fresh workspace).
        """
        ws = ws if isinstance(ws, Workspace) else Workspace(ws)
        problem, sampled = ws.problem, ws.collisions
        x = np.clip(np.array(x, dtype=float), problem.lower, problem.upper)
        ev = ws.evaluate(x)
        if not problem.scenes:
            return _jacobian(problem, sampled[0], ev.schedule, ev.result, ev.constraints)
        # stacked scenes (optimize.with_scenes): each scene's rows from its own run
        if not ev.scene_runs:  # a trial that raised: no slope to follow
            return np.zeros((problem.n_constraints, problem.n_variables))
        n0 = problem.nominal_constraints
        blocks = [_jacobian(problem, sampled[0], ev.schedule, ev.result, ev.constraints[:n0])]
        for k, (scene, (run, cons)) in enumerate(zip(problem.scenes, ev.scene_runs, strict=True)):
            keep = [i for i, c in enumerate(cons) if world_dependent(c)]
            blocks.append(_jacobian(scene, sampled[k + 1], ev.schedule, run, cons)[keep])
        return np.vstack(blocks)


def _jacobian(
    problem: Problem,
    sampled: SampledCollisions,
    sched: Schedule,
    result: SimulationResult,
    cons: list[Any],
) -> np.ndarray:
    """∂(constraint values)/∂x of one run, rows in the order of ``cons``.

    ``sampled``: the collision samples of the run's world (as its values were reduced).
    """
    S_entry, S_removal, S_end, gain_cols = schedule_slopes(problem, sched)
    rows = {c.name: i for i, c in enumerate(cons)}
    J = np.zeros((len(cons), problem.n_variables))
    _sequencing_rows(problem.mission, rows, S_entry, S_removal, S_end, gain_cols, J)
    sw = _switching(problem, sched, result, S_entry, S_removal, S_end)
    req = _Requests()
    err_requests = _error_requests(problem.mission, result, rows, req)
    terms = _Terms()
    _limit_requests(problem.mission, result, sw, rows, req, J, terms)
    _dynamics_requests(problem.mission, result, sw, rows, req, J)
    _collision_requests(problem, sampled, result, sw, rows, req, J, terms)
    out, req_g, position = _run(problem, sched, result, gain_cols, sw, req, len(cons))
    J += out
    for rq, row, key in err_requests:  # each error at its own event's sub-point
        for c, fix in sw.stage.get(key, {}).items():
            J[row, c] += float(req_g[position[rq], : fix.size] @ fix)
    # the largest value of a signal of q, at a point where events meet: it is the same at
    # every sub-point there, so towards later times it grows as the fastest of them
    nv = result.q.shape[1]

    def gradient(ids: list[tuple[int, float]]) -> np.ndarray:
        return sum(sign * req_g[position[rq], :nv] for rq, sign in ids)  # type: ignore[return-value]

    for row, n, ids in terms.maxima:
        for c, fixes in sw.subpoints.get(n, {}).items():
            vec = gradient(ids)
            J[row, c] += max(float(vec @ fix) for fix in fixes)
    # a violation summed there: the left half-step weighs the first sub-point
    for row, n, ids, w_left in terms.sums:
        for c, fixes in sw.subpoints.get(n, {}).items():
            J[row, c] += w_left * float(gradient(ids) @ fixes[0])
    return J


@dataclass
class _Terms:
    """Reduction terms at points where events meet, completed after the tangent pass.

    Attributes:
        maxima: ``(row, point, parts)`` of the largest value of a holding constraint.
        sums: ``(row, point, parts, left half-step weight)`` of a summed violation.

    ``parts`` are ``(request, sign)``: the signal's gradient is Σ sign · (the request's
    gradient), read from the kernel's ``req_g`` once it has run.
    """

    maxima: list[tuple[int, int, list[tuple[int, float]]]] = field(default_factory=list)
    sums: list[tuple[int, int, list[tuple[int, float]], float]] = field(default_factory=list)

    def add(
        self,
        req: _Requests,
        J: np.ndarray,
        row: int,
        n: int,
        parts: list[tuple[_Part, float]],
        violated: bool,
        terms: tuple[float, float, np.ndarray, float],
    ) -> None:
        """Point n of the reduction of a signal c(y) with gradient Σ sign · part into ``row``.

        ``terms`` = (the point's weight w, c, ∂w/∂x, the left half-step of w). When the
        constraint holds, n is its largest value and only the gradient counts; else n is
        one of the violated points.
        """
        weight, c, dweight, left = terms
        coef = weight if violated else 1.0
        ids = [(req.part(n, part, coef * sign, row), sign) for part, sign in parts]
        if not violated:
            self.maxima.append((row, n, ids))
            return
        J[row] += c * dweight
        if left > 0.0:
            self.sums.append((row, n, ids, left))


def _sequencing_rows(
    mission: Mission,
    rows: dict[str, int],
    S_entry: np.ndarray,
    S_removal: np.ndarray,
    S_end: np.ndarray,
    gain_cols: np.ndarray,
    J: np.ndarray,
) -> None:
    """Rows of the constraints on times, (6a), (6d), (6e), (7e), (8a), and gains (8c)."""
    idx = {name: k for k, name in enumerate(mission.task_names)}
    for r in mission.relations:
        i, j = idx[r.before], idx[r.after]
        row = rows.get(f"relation:{r.before} {r.type} {r.after}")
        if row is None:
            continue
        if r.type == "begin-begin":
            J[row] = S_entry[i] - S_entry[j]
        elif r.type == "end-begin":
            J[row] = S_removal[i] - S_entry[j]
        elif r.type == "end-end":
            J[row] = S_removal[i] - S_removal[j]
    for k, name in enumerate(mission.task_names):
        for label, vec in (
            (f"entry_after_start:{name}", -S_entry[k]),
            (f"removal_after_entry:{name}", S_entry[k] - S_removal[k]),
            (f"removal_before_end:{name}", S_removal[k] - S_end),
        ):
            if label in rows:
                J[rows[label]] = vec
        row = rows.get(f"gains:{name}")
        if row is not None:
            for p, sign in ((0, 1.0), (1, -1.0)):
                if gain_cols[k, p] >= 0:
                    J[row, gain_cols[k, p]] = sign


def _error_requests(
    mission: Mission, result: SimulationResult, rows: dict[str, int], req: _Requests
) -> list[tuple[int, int, tuple[int, str, int]]]:
    """Requests of the errors at events, (8b), (9), (10): (request, row, event key)."""
    N = result.t.size
    idx = {name: k for k, name in enumerate(mission.task_names)}
    out: list[tuple[int, int, tuple[int, str, int]]] = []
    for r in mission.relations:
        if r.type not in ("regulated-begin", "regulated-end"):
            continue
        row = rows.get(f"relation:{r.before} {r.type} {r.after}")
        if row is None:
            continue
        i, j = idx[r.before], idx[r.after]
        kind = "entry" if r.type == "regulated-begin" else "removal"
        index = result.entry_index if kind == "entry" else result.removal_index
        n = min(int(index[j]), N - 1)
        out.append((req.add(n, REQUEST_ERROR, i, 1.0, row), row, (n, kind, j)))
    for k, spec in enumerate(mission.tasks):
        row = rows.get(f"termination:{spec.name}")
        if row is None:
            continue
        n = min(int(result.removal_index[k]), N - 1)
        out.append((req.add(n, REQUEST_ERROR, k, 1.0, row), row, (n, "removal", k)))
    return out


def _reduction_sets(mission: Mission, active: np.ndarray) -> list[tuple[str, np.ndarray | None]]:
    """(name suffix, mask) of the whole run and of each task's stack time."""
    return [("", None), *((f"@{n}", active[:, k]) for k, n in enumerate(mission.task_names))]


def _limit_requests(
    mission: Mission,
    result: SimulationResult,
    sw: _Switching,
    rows: dict[str, int],
    req: _Requests,
    J: np.ndarray,
    terms: _Terms,
) -> None:
    """Requests of the joint and velocity limits (11), hinge ranges and grasp gaps."""
    N = result.t.size
    nv = result.q.shape[1]
    weights = step_weights(result)
    dweights = _weight_slopes(sw.first, sw.slopes)
    robot = mission.robot
    values = robot_signals(mission, result, with_collisions=False, with_dynamics=False)
    signals: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, int]] = []
    if "joint_limits" in values:  # the joint and side that set c(t)
        over = np.stack([result.q - robot.upper_limits, robot.lower_limits - result.q])
        which = np.argmax(over, axis=0)  # (N, nv): 0 upper, 1 lower
        j_arg = np.argmax(np.max(over, axis=0), axis=1)
        sign = np.where(which[np.arange(N), j_arg] == 0, 1.0, -1.0)
        signals.append(("joint_limits", values["joint_limits"][0], j_arg, sign, REQUEST_VECTOR))
    if "velocity_limits" in values:
        assert mission.constraints.velocity_scale is not None
        vmax = mission.constraints.velocity_scale * robot.velocity_limits
        j_arg = np.argmax(np.abs(result.qd) / vmax, axis=1)
        sign = np.sign(result.qd[np.arange(N), j_arg]) / vmax[j_arg]
        signals.append(("velocity_limits", values["velocity_limits"][0], j_arg, sign, REQUEST_DV))
    hinged = [o for o, obj in enumerate(mission.objects) if obj.hinge is not None]
    for h, o in enumerate(hinged):  # hinge range and grasp gap: computed by the kernel
        obj = mission.objects[o]
        assert obj.hinge is not None
        index = np.full(N, o, dtype=np.int64)
        label = f"hinge_range:{obj.name}"
        if label in values:
            theta = result.hinge_angles[:, h]
            lo, hi = obj.hinge.range
            side = np.where(theta - hi >= lo - theta, 1.0, -1.0)
            signals.append((label, values[label][0], index, side, REQUEST_ANGLE))
        label = f"grasp_gap:{obj.name}"
        if label in values:
            signals.append((label, values[label][0], index, np.ones(N), REQUEST_GAP))
    for label, c, j_arg, sign, kind in signals:
        for suffix, mask in _reduction_sets(mission, result.active):
            row = rows.get(label + suffix)
            pts = np.arange(N) if mask is None else np.flatnonzero(mask)
            if row is None or pts.size == 0:
                continue
            cm = c[pts]
            violated = not np.all(cm <= 0.0)  # else it holds: the largest value
            chosen = pts[cm > 0.0].tolist() if violated else [int(pts[int(np.argmax(cm))])]
            for n in chosen:
                if kind == REQUEST_DV:  # of q̇, which differs between sub-points
                    coef = float(weights[n] * sign[n]) if violated else float(sign[n])
                    req.add(n, kind, int(j_arg[n]), coef, row)
                    if violated:
                        J[row] += c[n] * dweights[n]
                    continue
                left = 0.5 * (result.t[n] - result.t[n - 1]) if n > 0 else 0.0
                if kind == REQUEST_VECTOR:
                    part: _Part = (kind, 0, np.eye(nv)[j_arg[n]])
                else:
                    part = (kind, int(j_arg[n]), None)
                terms.add(
                    req,
                    J,
                    row,
                    n,
                    [(part, float(sign[n]))],
                    violated,
                    (weights[n], c[n], dweights[n], left),
                )


def _dynamics_requests(
    mission: Mission,
    result: SimulationResult,
    sw: _Switching,
    rows: dict[str, int],
    req: _Requests,
    J: np.ndarray,
) -> None:
    """Requests of the acceleration and torque limits (:mod:`sotseq.constraints.dynamics`).

    q̈_n = (q̇_n − q̇_m)/Δ_n: ∂q̈_n = (∂q̇_n − ∂q̇_m)/Δ_n − q̈_n (T_n − T_m)/Δ_n, from the
    kernel's ∂q̇ at both points and the points' time slopes. τ_n = RNEA(q_n, q̇_n, q̈_n):
    ∂τ = ∂τ/∂q Q_n + ∂τ/∂ζ Z (held objects' grasp states) + ∂τ/∂q̇ ∂q̇_n + M ∂q̈_n, with
    Pinocchio's RNEA derivatives at the points the reduction needs. Like a velocity
    limit, at a point where events meet the value of its last sub-point.
    """
    cons = mission.constraints
    if cons.acceleration_limits is None and cons.torque_limits is None:
        return
    from sotseq.constraints.dynamics import RobotDynamics, acceleration_window, accelerations

    N = result.t.size
    nv = result.q.shape[1]
    weights = step_weights(result)
    dweights = _weight_slopes(sw.first, sw.slopes)
    qdd = accelerations(result)
    m_of, delta = acceleration_window(result)

    def slope_change(n: int) -> np.ndarray:  # (T_n − T_m)/Δ_n
        m = int(m_of[n])
        return (sw.slopes[n] - (sw.slopes[m] if m >= 0 else 0.0)) / delta[n]

    def chosen(label: str, c: np.ndarray) -> list[tuple[int, list[int], bool]]:
        """(row, points, violated) of every reduction set of a signal."""
        out = []
        for suffix, mask in _reduction_sets(mission, result.active):
            row = rows.get(label + suffix)
            pts = np.arange(N) if mask is None else np.flatnonzero(mask)
            if row is None or pts.size == 0:
                continue
            cm = c[pts]
            violated = not np.all(cm <= 0.0)
            sel = pts[cm > 0.0].tolist() if violated else [int(pts[int(np.argmax(cm))])]
            out.append((row, sel, violated))
        return out

    def add_dqdd(n: int, j: int, coef: float, row: int) -> None:
        """Add coef · ∂q̈_n[j]/∂x into ``row`` (the last point's q̈ is 0)."""
        if n == N - 1 or coef == 0.0:
            return
        req.add(n, REQUEST_DV, j, coef / delta[n], row)
        if m_of[n] >= 0:
            req.add(int(m_of[n]), REQUEST_DV, j, -coef / delta[n], row)
        J[row] -= coef * qdd[n, j] * slope_change(n)

    if cons.acceleration_limits is not None:
        amax = np.asarray(cons.acceleration_limits)
        ratio = np.abs(qdd) / amax
        c = np.max(ratio, axis=1) - 1.0
        j_arg = np.argmax(ratio, axis=1)
        for row, pts, violated in chosen("acceleration_limits", c):
            for n in pts:
                j = int(j_arg[n])
                coef = (weights[n] if violated else 1.0) * np.sign(qdd[n, j]) / amax[j]
                add_dqdd(n, j, float(coef), row)
                if violated:
                    J[row] += c[n] * dweights[n]
    if cons.torque_limits is None:
        return
    tmax = np.asarray(cons.torque_limits)
    dyn = RobotDynamics(mission)
    tau = dyn.torques(result, qdd)
    ratio = np.abs(tau) / tmax
    c = np.max(ratio, axis=1) - 1.0
    j_arg = np.argmax(ratio, axis=1)
    sets = chosen("torque_limits", c)
    derivs = dyn.derivatives(result, sorted({n for _, pts, _ in sets for n in pts}), qdd)
    zoff, nz = _grasp_offsets(mission, nv)
    for row, pts, violated in sets:
        for n in pts:
            j = int(j_arg[n])
            coef = float((weights[n] if violated else 1.0) * np.sign(tau[n, j]) / tmax[j])
            dq, dv, M, dz = derivs[n]
            vec = np.zeros(nv + nz)
            vec[:nv] = dq[j]
            for o, d in dz.items():
                vec[zoff[o] : zoff[o] + 6] = d[j]
            req.vector(n, vec, coef, row)
            for i in range(nv):
                if n < N - 1 and dv[j, i] != 0.0:
                    req.add(n, REQUEST_DV, i, coef * dv[j, i], row)
                add_dqdd(n, i, coef * M[j, i], row)
            if violated:
                J[row] += c[n] * dweights[n]


@dataclass
class _Switching:
    """Where the events of a run meet: slopes and sub-point corrections (:func:`_switching`).

    Attributes:
        slopes: T_n of the last sub-point of each point (N × n_x).
        first: T_n of the first sub-point (equal to ``slopes`` where nothing meets).
        corrections: Switching terms ``(point, column, vector)`` added to Q_n.
        stage: Per event ``(point, kind, task)`` and column, the correction from the last
            sub-point back to the event's own.
        subpoints: Per point and column, that correction for every sub-point, first to last.
        grasps: The grasps and releases of the run (:func:`_grasps`).
        activation: h, ∂h/∂tI, ∂h/∂tF of every task at every point
            (:func:`sotseq.control.transition.activation`).
        entry_slopes, removal_slopes: ∂tI/∂x and ∂tF/∂x (n × n_x).
    """

    slopes: np.ndarray
    first: np.ndarray
    corrections: list[tuple[int, int, np.ndarray]]
    stage: dict[tuple[int, str, int], dict[int, np.ndarray]]
    subpoints: dict[int, dict[int, list[np.ndarray]]]
    grasps: np.ndarray
    activation: tuple[np.ndarray, np.ndarray, np.ndarray]
    entry_slopes: np.ndarray
    removal_slopes: np.ndarray


def _switching(
    problem: Problem,
    sched: Schedule,
    result: SimulationResult,
    S_entry: np.ndarray,
    S_removal: np.ndarray,
    S_end: np.ndarray,
) -> _Switching:
    """Point slopes T_n, switching terms, and the sub-step corrections of each event.

    Each point's sources are its events (with their slopes) and, for a grid point, the
    grid (slope 0). In a column where they differ, moving x by ε > 0 opens sub-steps
    between the groups of equal slope σ_1 < … < σ_K; the point's slope is σ_K (the last
    sub-point, from which the next step leaves) and the state there gains
    Σ_g (σ_{g+1} − σ_g)(q̇^(g) − q̇_{n−1}), q̇^(g) the velocity with the groups ≤ g applied.
    """
    nv = result.q.shape[1]
    nt = result.active.shape[1]
    nx = S_end.size
    N = result.t.size
    t = result.t
    duration = sched.duration
    # every point is a grid point (slope 0) or an event instant; only the latter, and
    # the last point, need work
    sources: dict[int, list[tuple[str, int, np.ndarray]]] = {N - 1: []}
    for k in range(nt):
        for kind, times, index, S in (
            ("entry", sched.entry, result.entry_index, S_entry),
            ("removal", sched.removal, result.removal_index, S_removal),
        ):
            n = int(index[k])
            if abs(times[k] - t[n]) <= MERGE_TOLERANCE and times[k] <= duration:
                sources.setdefault(n, []).append((kind, k, S[k]))
    # tEnd is no point of its own: it sets the last one only when it is the duration
    end_slope = S_end if sched.end >= duration - MERGE_TOLERANCE else None
    slopes = np.zeros((N, nx))
    first = np.zeros((N, nx))
    corrections: list[tuple[int, int, np.ndarray]] = []
    stage: dict[tuple[int, str, int], dict[int, np.ndarray]] = {}
    subpoints: dict[int, dict[int, list[np.ndarray]]] = {}
    grasps = _grasps(problem.mission, result)
    tau = transitions(problem.mission)
    act = activation(t, result.entry_index, result.removal_index, sched.entry, sched.removal, tau)
    work = _VelocityWork(problem, sched, result, grasps, act[0], tau)
    dt = result.dt
    for n, src in sorted(sources.items()):
        anchored = n < N - 1 and abs(round(t[n] / dt) * dt - t[n]) <= MERGE_TOLERANCE
        rows_s = [s[2] for s in src] + ([np.zeros(nx)] if anchored else [])
        if n == N - 1 and end_slope is not None:
            rows_s.append(end_slope)
        if not rows_s:
            continue
        Sm = np.array(rows_s)
        top = Sm.max(axis=0)
        slopes[n] = top
        first[n] = top
        if n == N - 1 and end_slope is not None:
            Sm = Sm[:-1]  # tEnd opens a sub-step only as the last sub-point
            if not len(Sm):
                continue
        first[n] = Sm.min(axis=0)
        split = np.flatnonzero(np.any(Sm != top, axis=0))
        for c in split.tolist():
            levels = np.unique(np.append(Sm[:, c], top[c]))
            v_prev = result.qd[n - 1] if n > 0 else np.zeros(nv)
            group = [int(np.searchsorted(levels, s[2][c])) for s in src]
            moves = []  # (σ_{g+1} − σ_g) q̇^(g), g = 0 .. K−2
            for g in range(levels.size - 1):
                active = _active_after(result, n, src, group, g)
                fired = frozenset(
                    (s[0], s[1]) for s, grp in zip(src, group, strict=True) if grp <= g
                )
                moves.append((levels[g + 1] - levels[g]) * work.velocity(n, active, fired))
            span = levels[-1] - levels[0]
            corrections.append((n, c, np.sum(moves, axis=0) - span * v_prev))
            # from the last sub-point back to each group's
            back = [-np.sum(moves[g:], axis=0) for g in range(levels.size - 1)]
            subpoints.setdefault(n, {})[c] = [*back, np.zeros(nv)]
            for s, g in zip(src, group, strict=True):
                if g < levels.size - 1:
                    stage.setdefault((n, s[0], s[1]), {})[c] = back[g]
    return _Switching(slopes, first, corrections, stage, subpoints, grasps, act, S_entry, S_removal)


def _run(
    problem: Problem,
    sched: Schedule,
    result: SimulationResult,
    gain_cols: np.ndarray,
    sw: _Switching,
    req: _Requests,
    n_rows: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tangent kernel on a primal run, with the slopes and switching terms of ``sw``.

    Returns:
        The requested rows, ∂‖e‖/∂q of each error request, and the kernel position of
        each request.
    """
    enc = fast_model(problem.mission).encoded
    N = result.t.size
    nv = result.q.shape[1]
    zoff, nz = _grasp_offsets(problem.mission, nv)
    ptr, kind_a, index_a, coef_a, row_a, vec_a, geo_a, order = req.arrays(N, nv + nz)
    position = np.empty(len(order), dtype=np.int64)
    position[order] = np.arange(len(order))
    corr_sorted = sorted(sw.corrections, key=lambda c: c[0])
    corr_pts = np.array([c[0] for c in corr_sorted], dtype=np.int64)
    corr_ptr = np.searchsorted(corr_pts, np.arange(N + 1)).astype(np.int64)
    corr_col = np.array([c[1] for c in corr_sorted], dtype=np.int64)
    corr_vec = np.array([c[2] for c in corr_sorted], dtype=float).reshape(-1, nv)
    out = np.zeros((n_rows, problem.n_variables))
    req_g = np.zeros((len(order), nv + nz))
    work, _ = new_workspaces(enc, nv)
    primal = PrimalRun(
        np.ascontiguousarray(result.t),
        np.ascontiguousarray(result.q),
        np.ascontiguousarray(result.qd),
        np.ascontiguousarray(sw.activation[0], dtype=float),
        np.ascontiguousarray(sw.activation[1], dtype=float),
        np.ascontiguousarray(sw.activation[2], dtype=float),
        np.ascontiguousarray(sched.lambda_i, dtype=float),
        np.ascontiguousarray(sched.lambda_f, dtype=float),
        np.ascontiguousarray(sched.beta, dtype=float),
        float(RANK_THRESHOLD),
    )
    slopes = Slopes(
        sw.slopes,
        np.ascontiguousarray(sw.entry_slopes, dtype=float),
        np.ascontiguousarray(sw.removal_slopes, dtype=float),
        gain_cols,
        corr_ptr,
        corr_col,
        corr_vec,
    )
    grasps = Grasps(zoff, nz, sw.grasps, _grasp_fixes(sw, nv, problem.n_variables))
    requests = Requests(ptr, kind_a, index_a, coef_a, row_a, vec_a, geo_a, out, req_g)
    status, point = tangent_kernel(kernel_state(enc, work), primal, slopes, grasps, requests)
    if status != 0:
        raise SotseqError(f"the tangent pass failed at point {point} (status {status})")
    return out, req_g, position


def _grasp_fixes(sw: _Switching, nv: int, nx: int) -> np.ndarray:
    """Per grasp at a point (mode 1), the correction back to its own sub-point (G × nv × n_x).

    The kernel holds the state of the point's last sub-point; a grasp fired by an event
    of an earlier group of slopes, or by a regulation found on the previous step (before
    the point's events), sees an earlier one.
    """
    fix = np.zeros((len(sw.grasps), nv, nx))
    for g, (n, mode, s, task, event, *_) in enumerate(sw.grasps.tolist()):
        if mode != 1:
            continue
        n, task, event = int(n), int(task), int(event)
        if event == EVENT_REGULATED and s > 0.0:  # found on the previous step: first sub-point
            for c, fixes in sw.subpoints.get(n, {}).items():
                fix[g, :, c] = fixes[0]
            continue
        for c, vec in sw.stage.get((n, _EVENT_KIND[event], task), {}).items():
            fix[g, :, c] = vec
    return fix


def state_sensitivity(ws: Workspace, x: np.ndarray, points: np.ndarray) -> np.ndarray:
    """∂q_n/∂x at some points of the run of x, (len(points), nv, n_x).

    At a point where events meet, the state of its last sub-point (see :func:`_switching`).
    """
    problem = ws.problem
    ev = ws.evaluate(np.clip(np.array(x, dtype=float), problem.lower, problem.upper))
    sched, result = ev.schedule, ev.result
    S_entry, S_removal, S_end, gain_cols = schedule_slopes(problem, sched)
    sw = _switching(problem, sched, result, S_entry, S_removal, S_end)
    nv = result.q.shape[1]
    req = _Requests()
    pts = np.asarray(points, dtype=np.int64)
    for i, n in enumerate(pts.tolist()):
        for j in range(nv):
            req.add(n, REQUEST_DQ, j, 1.0, i * nv + j)
    out, _, _ = _run(problem, sched, result, gain_cols, sw, req, pts.size * nv)
    return out.reshape(pts.size, nv, problem.n_variables)


def _active_after(
    result: SimulationResult,
    n: int,
    src: list[tuple[str, int, np.ndarray]],
    group: list[int],
    g: int,
) -> np.ndarray:
    """The stack after the events of point n in groups 0..g (the others not yet)."""
    at_n = {(s[0], s[1]): grp for s, grp in zip(src, group, strict=True)}
    nt = result.active.shape[1]
    active = np.zeros(nt, dtype=np.bool_)
    for k in range(nt):
        e, r = int(result.entry_index[k]), int(result.removal_index[k])
        entered = e < n or (e == n and at_n.get(("entry", k), -1) <= g)
        removed = r < n or (r == n and at_n.get(("removal", k), -1) <= g)
        active[k] = entered and not removed
    return active


def _weight_slopes(first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """∂w_n/∂x of the trapezoidal step weights (:func:`sotseq.constraints.evaluate.step_weights`).

    With the sub-points of a point where events meet (slopes ``first`` .. ``last``), the
    weight of all of them: half of each neighbouring step and the whole span between.
    """
    N = last.shape[0]
    out = last - first
    if N < 2:
        return out
    out[1:] += 0.5 * (first[1:] - last[:-1])  # the step on the left
    out[:-1] += 0.5 * (first[1:] - last[:-1])  # the step on the right
    return out


def _collision_requests(
    problem: Problem,
    sampled: SampledCollisions,
    result: SimulationResult,
    sw: _Switching,
    rows: dict[str, int],
    req: _Requests,
    J: np.ndarray,
    terms: _Terms,
) -> None:
    """Requests of the collision constraints, reduced on the problem's sampled points."""
    if not problem.mission.constraints.collisions:
        return
    model = sampled.model
    pts = sampled.points(result)
    sub = result.select(pts)
    sets = _reduction_sets(problem.mission, sub.active)
    weights = step_weights(sub)
    dweights = _weight_slopes(sw.first[pts], sw.slopes[pts])
    reductions = model.reduction_terms(sub, [mask for _, mask in sets])
    moving = _moving_roots(problem.mission)
    roots = fast_model(problem.mission).encoded.objects["root"]
    parts: dict[tuple[int, int], list[tuple[_Part, float]]] = {}
    for label, per_mask in reductions.items():
        for (violated, items), (suffix, _) in zip(per_mask, sets, strict=True):
            row = rows.get(label + suffix)
            if row is None:
                continue
            for i, pair, c in items:
                if (i, pair) not in parts:
                    grad, k, witness = model.distance_gradient(sub.q[i], sub.object_poses[i], pair)
                    parts[i, pair] = [((REQUEST_VECTOR, 0, grad), 1.0)]
                    if k >= 0 and roots[k] in moving:  # the object's witness moves with it
                        geo = np.concatenate([[k], witness])
                        parts[i, pair].append(((REQUEST_OBJECT, 0, geo), -1.0))
                left = 0.5 * (sub.t[i] - sub.t[i - 1]) if i > 0 else 0.0
                terms.add(
                    req,
                    J,
                    row,
                    int(pts[i]),
                    parts[i, pair],
                    violated,
                    (weights[i], c, dweights[i], left),
                )


class _VelocityWork:
    """q̇ at a point of a run with another stack (the sub-steps of a switching point).

    The objects are those of the sub-step: every grasp and release before the point, and
    those of the point's events already applied in it (``fired``).
    """

    def __init__(
        self,
        problem: Problem,
        sched: Schedule,
        result: SimulationResult,
        grasps: np.ndarray,
        h: np.ndarray,
        tau: np.ndarray,
    ) -> None:
        self.model = fast_model(problem.mission)
        enc = self.model.encoded
        self.enc = enc
        self.C = new_frame_cache(enc, self.model.nv)
        self.W, self.V = new_workspaces(enc, self.model.nv)
        self.base = enc.objects.copy()  # after the events before the point being asked
        self.sched = sched
        self.result = result
        self._cache: dict[tuple[int, bytes, frozenset[tuple[str, int]]], np.ndarray] = {}
        self._rows = grasps.tolist()  # replayed in point order
        self.h = h
        self.smooth = tau > 0.0

    def velocity(
        self, n: int, active: np.ndarray, fired: frozenset[tuple[str, int]] = frozenset()
    ) -> np.ndarray:
        """q̇ at point n with the stack ``active`` (cached).

        ``fired``: the events of point n already applied, (kind, task) with kind "entry"
        or "removal"; their grasps and releases hold, the others' do not yet. A task with
        a transition keeps its activation at the point whether its event at n is applied
        or not: 0 at its entry, 1 at its removal (the velocity does not switch there).
        """
        weights = np.where(self.smooth, self.h[n], active.astype(float))
        key = (n, weights.tobytes(), fired)
        if key not in self._cache:
            self._cache[key] = self._velocity(n, weights, fired)
        return self._cache[key]

    def _fire(self, objs: np.ndarray, row: list[float]) -> None:
        enc = self.enc
        q, qd = self.result.q, self.result.qd
        point, mode, task, event = int(row[0]), int(row[1]), int(row[3]), int(row[4])
        qR = q[point] if mode == 1 else q[point - 1] + row[2] * qd[point - 1]
        attach_at(
            enc.tree,
            enc.used_fids,
            self.C,
            enc.tables.events,
            objs,
            task,
            event,
            np.ascontiguousarray(qR),
        )

    def _velocity(
        self, n: int, weights: np.ndarray, fired: frozenset[tuple[str, int]]
    ) -> np.ndarray:
        enc = self.enc
        while self._rows and self._rows[0][0] < n:  # every event before point n
            self._fire(self.base, self._rows.pop(0))
        objs = self.base.copy()
        for row in self._rows:
            if int(row[0]) != n:
                break
            # found on the previous step (before the point's events), or an event of n
            first = int(row[1]) == 0 or (int(row[4]) == EVENT_REGULATED and row[2] > 0.0)
            if first or (_EVENT_KIND[int(row[4])], int(row[3])) in fired:
                self._fire(objs, row)
        st = velocity_at(
            enc.tree,
            enc.used_fids,
            enc.tables,
            objs,
            self.C,
            self.W,
            self.V,
            np.ascontiguousarray(self.result.q[n]),
            np.ascontiguousarray(weights, dtype=float),
            np.ascontiguousarray(self.sched.lambda_i, dtype=float),
            np.ascontiguousarray(self.sched.lambda_f, dtype=float),
            np.ascontiguousarray(self.sched.beta, dtype=float),
            float(RANK_THRESHOLD),
        )
        if st != 0:
            raise SotseqError(f"velocity at point {n} failed (status {st})")
        return self.V.qd.copy()
