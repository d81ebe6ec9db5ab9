"""One evaluation of problem (7): simulate a point, reduce and scale its constraints.

Every value the optimizer sees comes from :func:`stacked_run` (the nominal run, then the
same schedule in every stacked scene) and :func:`simulate_and_scale` (g = value/scale +
margins; a trial whose simulation raises is infeasible by :data:`FAILED_TRIAL`), or, for
a verdict alone, :func:`trial` (each run stopped at the first check it breaks, the
collisions reduced last, only if the rest holds) and, in the workers, :func:`verdict`
(the same, each collision constraint decided against its floor).
Inside the optimization the collision distances are sampled every
:data:`COLLISION_PERIOD` (:class:`SampledCollisions`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.evaluate import (
    CollisionReductions,
    Constraint,
    ConstraintFamily,
    evaluate_constraints,
    reduced_signals,
)
from sotseq.errors import SotseqError
from sotseq.mission.model import Mission
from sotseq.optimization.problem import Problem
from sotseq.schedule.model import Schedule
from sotseq.simulation import get_simulator
from sotseq.simulation.result import MERGE_TOLERANCE, SimulationResult

if TYPE_CHECKING:
    from sotseq.optimization.workspace import Workspace
    from sotseq.simulation.compiled import RunChecks

#: Logger of the failed trials (a trial that raises counts as infeasible).
LOG = logging.getLogger("sotseq.optimization")

#: Largest scaled violation that counts as feasible.
FEASIBILITY = 1e-6
#: Collision distances are sampled this often inside the optimization [s].
COLLISION_PERIOD = 0.04
#: Scaled value of every constraint of a trial whose simulation raised (infeasible).
FAILED_TRIAL = 1e6
#: What a trial may raise without stopping the optimization (it counts as infeasible).
TRIAL_ERRORS = (
    SotseqError,
    ValueError,
    RuntimeError,
    TypeError,
    ArithmeticError,
    np.linalg.LinAlgError,
)
#: Units of the constraints that depend on the schedule alone: the same in every scene,
#: so a scene does not repeat them.
SCHEDULE_UNITS = ("s", "1/s")
#: Relations replaced by the bounds (14)–(15) in the relative parameterization, as in
#: the paper, with tI ≥ 0 and (8a): eq. (12) puts tI after its begin-begin (6a) and
#: end-begin (6d) predecessors whenever dtI ≥ 0.
_RELATIONS_IMPLIED_BY_BOUNDS = ("begin-begin", "end-begin")
_FAMILIES_IMPLIED_BY_BOUNDS = (
    ConstraintFamily.ENTRY_AFTER_START,
    ConstraintFamily.REMOVAL_AFTER_ENTRY,
)


class Interrupted(Exception):
    """Raised inside an evaluation when SIGINT or SIGTERM asked the solver to stop."""


class TimeLimit(Exception):
    """Raised before a search's trial once the solve's time limit has passed."""


#: The message of a solve stopped by its time limit.
TIME_LIMIT_REACHED = "the time limit was reached"


@dataclass
class Evaluation:
    """One simulation of a candidate x.

    Attributes:
        x: The free variables.
        schedule: Its absolute schedule.
        result: The simulation.
        constraints: Every named constraint value (raw units).
        g: The scaled constraint vector of the problem, g ≤ 0 (margin included).
        scene_runs: With scenes: each scene's run and all its constraints under their own
            names (``constraints`` holds the nominal ones, then each scene's
            world-dependent ones, prefixed ``sceneK/``).
    """

    x: np.ndarray
    schedule: Schedule
    result: SimulationResult
    constraints: list[Constraint]
    g: np.ndarray
    scene_runs: list[tuple[SimulationResult, list[Constraint]]] = field(default_factory=list)

    @property
    def objective(self) -> float:
        """The objective, tEnd [s]."""
        return float(self.schedule.end)

    @property
    def max_violation(self) -> float:
        """Largest scaled constraint value (≤ 0 when feasible)."""
        return float(np.max(self.g)) if self.g.size else 0.0


class SampledCollisions:
    """Collision reductions on the grid points k·dt, k a multiple of ``stride`` (and the end).

    Inside the optimization only: distances change slowly, so sampling them every
    :data:`COLLISION_PERIOD` seconds changes c_V by a fraction of a millimetre (measured
    0.6 mm on the fridge mission at 40 ms) for a tenth of the cost. The samples are fixed
    in time, so moving an event (which inserts a point) does not move them (a task's
    stack time still gains or loses a sample when its entry or removal crosses one).
    Every reported value and the dt/5 verification use every point.
    """

    def __init__(self, model: FastCollisionModel, stride: int) -> None:
        self.model = model
        self.stride = stride

    @classmethod
    def of(cls, mission: Mission, dt: float) -> SampledCollisions:
        """The mission's exact model (hulls, bounds, coal shapes), sampled at dt."""
        return cls(FastCollisionModel(mission), max(1, round(COLLISION_PERIOD / dt)))

    def finer(self, refinement: int) -> SampledCollisions:
        """The same sampling period in time at dt / ``refinement``."""
        if refinement == 1:
            return self
        return SampledCollisions(self.model, self.stride * refinement)

    def points(self, result: SimulationResult) -> np.ndarray:
        """Indices of the sampled points of a run."""
        k = np.round(result.t / result.dt)
        on_grid = np.abs(k * result.dt - result.t) <= MERGE_TOLERANCE
        keep = on_grid & (k.astype(np.int64) % self.stride == 0)
        keep[-1] = True
        return np.flatnonzero(keep)

    def task_reductions(
        self,
        result: SimulationResult,
        floors: Mapping[str, Sequence[float | None]] | None = None,
    ) -> dict[str, list[float]]:
        """Reductions of the culling model over the sampled points.

        ``floors``: see :meth:`~sotseq.constraints.collisions.FastCollisionModel.reduced`.
        """
        return dict(self.model.task_reductions(result.select(self.points(result)), floors))


def implied_by_bounds(c: Constraint) -> bool:
    """Whether a constraint always holds under relative timing (bounds 14–15)."""
    if c.family in _FAMILIES_IMPLIED_BY_BOUNDS:
        return True
    return c.family is ConstraintFamily.RELATION and c.relation in _RELATIONS_IMPLIED_BY_BOUNDS


def raw_values(
    problem: Problem,
    result: SimulationResult,
    collisions: CollisionReductions,
    signals: dict[str, tuple[list[float], str]] | None = None,
) -> list[Constraint]:
    """The problem's constraints of a run (collisions sampled by ``collisions``).

    ``signals``: its reduced robot signals, when known (:func:`evaluate_constraints`).
    """
    cons = evaluate_constraints(problem.mission, result, collisions, signals)
    relative = problem.timing == "relative"
    return [c for c in cons if not (relative and implied_by_bounds(c))]


def scene_prefix(k: int) -> str:
    """Prefix of the constraint names of scene ``k`` (0-based) in a stacked problem."""
    return f"scene{k + 1}/"


def world_prefixes(problem: Problem) -> list[str]:
    """The constraint name prefix of each world: none for the nominal one, then the scenes'."""
    return ["", *(scene_prefix(k) for k in range(len(problem.scenes)))]


def world_dependent(c: Constraint) -> bool:
    """Whether a constraint's value depends on the world (it is stacked per scene)."""
    return c.unit not in SCHEDULE_UNITS


def stacked_run(
    problem: Problem,
    collisions: list[SampledCollisions],
    sched: Schedule,
    dt: float,
    refinement: int = 1,
) -> tuple[SimulationResult, list[Constraint], list[tuple[SimulationResult, list[Constraint]]]]:
    """The nominal run and its constraints, then each scene's (same schedule, stacked).

    Args:
        problem: The problem.
        collisions: The samplers of the nominal world, then of each scene (at the
            problem's step).
        sched: The schedule.
        dt: The step of the runs (dt / ``refinement``).
        refinement: The factor of a finer step (the samplers keep their period).

    Returns:
        The nominal run; the constraints in the order of ``problem.constraint_names``
        (the nominal ones, then each scene's world-dependent ones, prefixed); each
        scene's run with all its constraints under their own names.
    """
    runs = stacked_runs(problem, sched, dt)
    cons, owns = stacked_constraints(problem, runs, [c.finer(refinement) for c in collisions])
    return runs[0], cons, list(zip(runs[1:], owns[1:], strict=True))


def stacked_runs(problem: Problem, sched: Schedule, dt: float) -> list[SimulationResult]:
    """The runs of a schedule in the nominal world, then in each scene."""
    simulate = get_simulator(problem.simulator)
    return [simulate(p.mission, sched, dt) for p in (problem, *problem.scenes)]


def checked_runs(
    problem: Problem, sched: Schedule, margins: np.ndarray
) -> list[SimulationResult] | None:
    """:func:`stacked_runs` at the problem's step, or None once a run breaks a check.

    With the compiled simulator, each run stops at the first termination (8b), regulated
    relation (9)–(10), velocity or acceleration limit that fails under ``margins``
    (:func:`run_checks`); the later worlds are then not simulated. The reference
    simulator runs in full.
    """
    if problem.simulator != "fast":
        return stacked_runs(problem, sched, problem.dt)
    from sotseq.simulation.compiled import fast_model

    runs = []
    for world, prefix in zip((problem, *problem.scenes), world_prefixes(problem), strict=True):
        checks = run_checks(problem, world.mission, prefix, margins)
        run = fast_model(world.mission).simulate_checked(sched, checks)
        if run is None:
            return None
        runs.append(run)
    return runs


def run_checks(problem: Problem, mission: Mission, prefix: str, margins: np.ndarray) -> RunChecks:
    """A world's terminations (8b), regulated relations (9)–(10) and limits, as run checks.

    The rows of ``problem`` named ``prefix + name`` (the nominal world: no prefix), with
    their scale and margin: each error on the point of its event, as
    :func:`~sotseq.constraints.evaluate.evaluate_constraints` reads it, and the velocity
    and acceleration limits at every point (:class:`~sotseq.simulation.compiled.RunChecks`).
    """
    from sotseq.simulation.compiled import RunChecks

    idx = {name: k for k, name in enumerate(mission.task_names)}
    found: list[tuple[str, int, int, int, float]] = []  # name, event, its task, error task, eps
    for r in mission.relations:
        if r.type in ("regulated-begin", "regulated-end"):
            i, j = idx[r.before], idx[r.after]
            event = 0 if r.type == "regulated-begin" else 1
            name = f"relation:{r.before} {r.type} {r.after}"
            found.append((name, event, j, i, mission.tasks[i].tolerance))
    for k, spec in enumerate(mission.tasks):
        if not spec.optional:
            found.append((f"termination:{spec.name}", 1, k, k, spec.tolerance))
    events, tasks, terms = [], [], []
    for name, event, of, task, eps in found:
        row = problem.row(prefix + name)
        if row >= 0:
            events.append((event, of))
            tasks.append(task)
            terms.append((eps, problem.scale[row], margins[row]))
    cons = mission.constraints
    vmax = (
        None if cons.velocity_scale is None else cons.velocity_scale * mission.robot.velocity_limits
    )
    amax = cons.acceleration_limits
    return RunChecks(
        np.array(events, dtype=np.int64).reshape(-1, 2),
        np.array(tasks, dtype=np.int64),
        np.array(terms, dtype=float).reshape(-1, 3),
        *_limit_rows(problem, mission, prefix + "velocity_limits", vmax, margins),
        *_limit_rows(problem, mission, prefix + "acceleration_limits", amax, margins),
        float(problem.dt),
        FEASIBILITY,
    )


def _row_names(mission: Mission, label: str) -> list[str]:
    """A robot constraint's names: over the whole run, then ``label@task`` per task.

    As :func:`~sotseq.constraints.evaluate.named_robot_constraints` names them.
    """
    return [label, *(f"{label}@{t}" for t in mission.task_names)]


def _limit_rows(
    problem: Problem, mission: Mission, label: str, limits: object, margins: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """A limit's per-joint bounds (empty: none), and the (scale, margin) of its rows.

    ``label`` over the whole run, then ``label@task`` per task; NaN where ``problem`` has
    no such row.
    """
    rows = np.full((1 + len(mission.tasks), 2), np.nan)
    if limits is None:
        return np.zeros(0), rows
    for k, name in enumerate(_row_names(mission, label)):
        row = problem.row(name)
        if row >= 0:
            rows[k] = problem.scale[row], margins[row]
    bounds = np.broadcast_to(np.asarray(limits, dtype=float), (mission.robot.nv,))
    return np.array(bounds), rows


def stacked_constraints(
    problem: Problem,
    runs: list[SimulationResult],
    collisions: Sequence[CollisionReductions],
    signals: Sequence[dict[str, tuple[list[float], str]] | None] | None = None,
) -> tuple[list[Constraint], list[list[Constraint]]]:
    """The stacked constraints of the runs of :func:`stacked_runs`, and each world's own.

    ``signals``: each run's reduced robot signals, when known (:func:`raw_values`).
    """
    worlds = (problem, *problem.scenes)
    known = signals if signals is not None else [None] * len(runs)
    owns = [
        raw_values(w, run, c, sig)
        for w, run, c, sig in zip(worlds, runs, collisions, known, strict=True)
    ]
    cons = list(owns[0])
    for k, own in enumerate(owns[1:]):
        prefix = scene_prefix(k)
        cons += [replace(c, name=prefix + c.name) for c in own if world_dependent(c)]
    return cons, owns


class _NoCollisions:
    """A collision reducer that reduces nothing: the first stage of :func:`trial`."""

    def task_reductions(self, result: SimulationResult) -> dict[str, list[float]]:
        """No collision constraint."""
        return {}


def failed_run(mission: Mission, sched: Schedule, dt: float) -> SimulationResult:
    """A one-point stand-in for the run of a trial that raised (nothing moved)."""
    n, nh = len(mission.tasks), sum(o.hinge is not None for o in mission.objects)
    poses = np.array([o.pose.homogeneous for o in mission.objects]).reshape(1, -1, 4, 4)
    return SimulationResult(
        t=np.zeros(1),
        q=mission.q0[None].copy(),
        qd=np.zeros((1, mission.robot.nv)),
        errors=np.full((1, n), np.nan),
        active=np.zeros((1, n), dtype=bool),
        regulation=np.full(n, np.nan),
        entry_index=np.zeros(n, dtype=int),
        removal_index=np.zeros(n, dtype=int),
        object_poses=poses,
        hinge_angles=np.zeros((1, nh)),
        grasp_gap=np.zeros((1, nh)),
        schedule=sched,
        dt=dt,
    )


def log_failed_trial(what: str, exc: BaseException) -> None:
    """Log a trial that raised (it counts as infeasible)."""
    first = (str(exc).strip().splitlines() or [""])[0]
    LOG.warning("%s failed and counts as infeasible: %s: %s", what, type(exc).__name__, first)


def simulate_and_scale(ws: Workspace, x: np.ndarray) -> Evaluation:
    """Simulate x and scale its constraints; a trial that raises is infeasible.

    The cause is logged (logger ``sotseq.optimization``) and every constraint gets
    :data:`FAILED_TRIAL`, so that a solver moves away from it; the optimization goes on.
    """
    ev = _simulate_and_scale(ws, x, verdict=False)
    assert ev is not None
    return ev


def holds(ev: Evaluation | None) -> bool:
    """Whether an evaluation (None: a :func:`trial` cut short) satisfies every constraint."""
    return ev is not None and ev.max_violation <= FEASIBILITY


def trial(ws: Workspace, x: np.ndarray) -> Evaluation | None:
    """:func:`simulate_and_scale`, or None as soon as x is known to be infeasible.

    Each run stops at the first check it breaks (:func:`checked_runs`: terminations,
    regulated relations, velocity and acceleration limits), and the collision
    constraints (about 60 % of a fridge trial) are reduced only when every other
    constraint holds: None when one of those fails, else the same evaluation as
    :func:`simulate_and_scale`. For the search, which needs only whether a trial holds
    (on the fridge, over half of its trials fail before the collisions).
    """
    return _simulate_and_scale(ws, x, verdict=True)


def _simulate_and_scale(
    ws: Workspace,
    x: np.ndarray,
    *,
    verdict: bool,
    collisions: Sequence[CollisionReductions] | None = None,
) -> Evaluation | None:
    problem = ws.problem
    sched = problem.schedule(x)
    t0 = time.perf_counter()
    try:
        if verdict:
            runs = checked_runs(problem, sched, ws.margins)
        else:
            runs = stacked_runs(problem, sched, problem.dt)
        signals = _signals_that_hold(ws, runs) if verdict and runs is not None else None
        if runs is None or (verdict and signals is None):
            ws.simulation_time += time.perf_counter() - t0
            return None
        cons, owns = stacked_constraints(problem, runs, collisions or ws.collisions, signals)
    except TRIAL_ERRORS as exc:
        ws.simulation_time += time.perf_counter() - t0
        log_failed_trial("a trial schedule", exc)
        g = np.full(problem.scale.size, FAILED_TRIAL)
        return Evaluation(x, sched, failed_run(problem.mission, sched, problem.dt), [], g)
    ws.simulation_time += time.perf_counter() - t0
    values = np.array([c.value for c in cons])
    g = values / problem.scale + ws.margins
    return Evaluation(x, sched, runs[0], cons, g, list(zip(runs[1:], owns[1:], strict=True)))


def verdict(ws: Workspace, x: np.ndarray) -> bool:
    """Whether x holds under the workspace's margins: :func:`trial`, collisions decided.

    The stages of :func:`trial`, then each collision constraint only as far as its
    verdict needs: where every sampled c is proven below its row's floor
    (:func:`collision_floors`), the search for its largest value stops (on the fridge,
    the collisions are most of a trial that holds; such a value is −inf in the
    evaluation, which is therefore only a verdict). Nothing is cached: for the trials
    of the parallel search, whose workers return verdicts alone. A trial that raises
    is infeasible (logged).
    """
    problem = ws.problem
    decided = [
        _DecidedCollisions(c, collision_floors(problem, w.mission, c, prefix, ws.margins))
        for w, c, prefix in zip(
            (problem, *problem.scenes), ws.collisions, world_prefixes(problem), strict=True
        )
    ]
    return holds(_simulate_and_scale(ws, x, verdict=True, collisions=decided))


class _DecidedCollisions:
    """A sampler's reductions for a verdict: −inf where c_V is proven below its floor."""

    def __init__(self, sampler: SampledCollisions, floors: dict[str, list[float | None]]):
        self.sampler = sampler
        self.floors = floors

    def task_reductions(self, result: SimulationResult) -> dict[str, list[float]]:
        """The sampler's reductions with the floors."""
        return self.sampler.task_reductions(result, self.floors)


def collision_floors(
    problem: Problem, mission: Mission, sampler: SampledCollisions, prefix: str, margins: np.ndarray
) -> dict[str, list[float | None]]:
    """Per collision label, the floor of c over the whole run, then per task's stack time.

    The floor F ≤ 0 of a row is the largest value found with F/scale + margin ≤
    :data:`FEASIBILITY` in floating point: c ≤ F at every point makes c_V = max c ≤ F,
    so the row holds. None where ``problem`` has no such row (the value is then exact).
    """
    out: dict[str, list[float | None]] = {}
    for label in sampler.model.labels:
        floors: list[float | None] = []
        for name in _row_names(mission, prefix + label):
            row = problem.row(name)
            if row < 0:
                floors.append(None)
                continue
            scale, margin = float(problem.scale[row]), float(margins[row])
            f = min(0.0, (FEASIBILITY - margin) * scale)
            while f / scale + margin > FEASIBILITY:
                f = float(np.nextafter(f, -np.inf))
            floors.append(f)
        out[label] = floors
    return out


def _signals_that_hold(
    ws: Workspace, runs: list[SimulationResult]
) -> list[dict[str, tuple[list[float], str]]] | None:
    """Each run's reduced robot signals, or None if a constraint other than the collisions fails."""
    problem = ws.problem
    worlds = (problem, *problem.scenes)
    none = _NoCollisions()
    signals = [reduced_signals(w.mission, run, none) for w, run in zip(worlds, runs, strict=True)]
    cons, _ = stacked_constraints(problem, runs, [none] * len(runs), signals)
    rows = problem.rows(cons)
    g = np.array([c.value for c in cons]) / problem.scale[rows] + ws.margins[rows]
    if g.size and float(np.max(g)) > FEASIBILITY:
        return None
    return signals
