"""The time-optimal schedule: problem (7) of the paper, built then solved.

:func:`build_problem` gives an inspectable :class:`Problem` (variables with bounds and
names, constraints with names and scales) without solving it; :func:`solve` solves it,
by default with a feasible-path coordinate search (:func:`_search`: every time moved as
early as the constraints allow, every task's gains raised while they hold), or with an
SQP method (SciPy's SLSQP, the nearest equivalent of the paper's MATLAB SQP, or
trust-constr).

Variables per task: timing (relative delays dtI, dtF of eqs. (12)–(13) by default, or
absolute tI, tF) and gains λI, λF, β; plus tEnd. The objective is tEnd itself, given
implicitly by the constraints tF_i ≤ tEnd (7e), not as a non-smooth max. Constraints:
sequencing (6), (8)–(10), robot (11) aggregated and per task; (14)–(15) are bounds.
Every constraint is scaled by its magnitude at x0 ("Technical aspects").

The SQP methods do not know how gradients are obtained: a :class:`GradientMethod`
returns the constraint Jacobian. Finite differences (forward or central, in parallel
processes) are the paper's method. The search needs none; its trials run in the same
worker processes (:class:`ParallelEvaluator`).

Robust schedules (:func:`with_scenes`): the constraints of the same problem in K other
worlds are stacked under the nominal ones; every evaluation simulates them all.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from scipy.optimize import BFGS, Bounds, NonlinearConstraint, OptimizeResult, minimize

from sotseq.constraints.evaluate import Constraint, evaluate_constraints
from sotseq.errors import SotseqError
from sotseq.interrupts import die_with_parent
from sotseq.mission.model import GAIN_PARAMETERS, Mission
from sotseq.schedule.model import Schedule, from_relative, to_relative
from sotseq.simulation import get_simulator
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.result import MERGE_TOLERANCE, SimulationResult

_LOG = logging.getLogger(__name__)

TIMINGS = ("relative", "absolute")
METHODS = ("search", "slsqp", "trust-constr")
#: Constraints replaced by bounds (14)–(15) in the relative parameterization, as in the
#: paper: tI ≥ 0 and (8a) by name prefix, (6a) begin-begin and (6d) end-begin relations
#: by type (eq. (12) puts tI after those predecessors whenever dtI ≥ 0).
_IMPLIED_BY_BOUNDS = ("entry_after_start:", "removal_after_entry:")
_RELATIONS_IMPLIED_BY_BOUNDS = ("begin-begin", "end-begin")


def _implied_by_bounds(name: str) -> bool:
    """Whether constraint ``name`` always holds under relative timing (bounds 14–15)."""
    if name.startswith(_IMPLIED_BY_BOUNDS):
        return True
    parts = name.split(" ")
    return (
        name.startswith("relation:")
        and len(parts) == 3
        and (parts[1] in _RELATIONS_IMPLIED_BY_BOUNDS)
    )


#: Smallest dtF, the strict inequality (15) as a bound [s].
MIN_DURATION = 1e-2
#: Bounds of the gains [1/s] and of β.
GAIN_BOUNDS = (1e-2, 100.0)
BETA_BOUNDS = (1e-2, 1e4)
#: Largest λ·dt allowed: beyond it the Euler error, not the controller, sets the timing
#: (an optimizer would exploit it, and the dt/5 verification would fail).
MAX_GAIN_STEP = 0.1
#: Times and delays are bounded by this factor times the start's duration.
TIME_BOUND_FACTOR = 2.0
#: Collision distances are sampled this often inside the optimization [s].
COLLISION_PERIOD = 0.04
#: Extra distance kept on sampled collision constraints [m].
SAMPLING_ALLOWANCE = 0.0015
#: Iterates less violated than this are pulled back to feasibility by bisection.
RESTORE_BELOW = 1.0
#: Largest scaled violation that counts as feasible.
FEASIBILITY = 1e-6
#: Natural magnitude of each constraint unit, the floor of the scaling ("s": in dt).
_UNIT_FLOORS = {"s": 1.0, "rad": 1e-2, "ratio": 1e-2, "m": 1e-2, "1/s": 1e-1}


class Interrupted(Exception):
    """Raised inside an evaluation when SIGINT or SIGTERM asked the solver to stop."""


@dataclass
class Evaluation:
    """One simulation of a candidate x.

    Attributes:
        x: The free variables.
        schedule: Its absolute schedule.
        result: The simulation.
        constraints: Every named constraint value (raw units).
        g: The scaled constraint vector of the problem, g ≤ 0 (margin included).
        scene_runs: With scenes (:func:`with_scenes`): each scene's run and all its
            constraints under their own names (``constraints`` holds the nominal ones,
            then each scene's world-dependent ones, prefixed ``sceneK/``).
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


@dataclass
class Problem:
    """Problem (7) for one mission, ready to solve or inspect.

    Attributes:
        mission: The mission.
        timing: ``relative`` (eqs. 12–13) or ``absolute``.
        variable_names: Names of the free variables, e.g. ``dtI:reach_left``.
        lower: Lower bounds of the free variables.
        upper: Upper bounds.
        x0: Starting point (the sequential baseline unless given).
        constraint_names: Names of the constraints g ≤ 0, in vector order.
        scale: Magnitude of each constraint at x0 (floored), used to normalize.
        simulator: Simulator name (``fast`` or ``reference``).
        margin: Safety margin on the scaled constraints that depend on the Euler step
            (errors at events, velocities, collisions): g/scale ≤ −margin.
        dt: Euler step [s].
        scenes: Problems of the perturbed scenes whose constraints are stacked under the
            nominal ones (:func:`with_scenes`; empty: the nominal problem alone).
        nominal_constraints: How many of ``constraint_names`` are the nominal mission's.
    """

    mission: Mission
    timing: str
    variable_names: list[str]
    lower: np.ndarray
    upper: np.ndarray
    x0: np.ndarray
    constraint_names: list[str]
    scale: np.ndarray
    simulator: str
    margin: float
    dt: float
    margins: np.ndarray = field(repr=False)
    start_parameters: np.ndarray = field(repr=False)
    free_indices: np.ndarray = field(repr=False)
    base_margins: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    evaluations: int = 0
    simulation_time: float = 0.0
    best: Evaluation | None = field(default=None, repr=False)
    stop_requested: bool = False
    collisions: Any = field(default=None, repr=False)
    scenes: list[Problem] = field(default_factory=list, repr=False)
    nominal_constraints: int = 0
    _cache: dict[bytes, Evaluation] = field(default_factory=dict, repr=False)

    @property
    def n_variables(self) -> int:
        """Number of free variables."""
        return len(self.variable_names)

    @property
    def n_constraints(self) -> int:
        """Number of constraints g ≤ 0 (bounds not counted)."""
        return len(self.constraint_names)

    @property
    def end_index(self) -> int:
        """Index of tEnd in x."""
        return self.variable_names.index("t_end")

    def full(self, x: np.ndarray) -> np.ndarray:
        """All 5n + 1 parameters, fixed ones at their x0 values."""
        full = self.start_parameters.copy()
        full[self.free_indices] = x
        return full

    def schedule(self, x: np.ndarray) -> Schedule:
        """The absolute schedule of x."""
        p = self.full(np.asarray(x, dtype=float))
        n = len(self.mission.tasks)
        cols = p[:-1].reshape(n, 5)
        if self.timing == "relative":
            return from_relative(
                self.mission,
                cols[:, 0],
                cols[:, 1],
                cols[:, 2],
                cols[:, 3],
                cols[:, 4],
                float(p[-1]),
            )
        return Schedule(
            cols[:, 0].copy(),
            cols[:, 1].copy(),
            cols[:, 2].copy(),
            cols[:, 3].copy(),
            cols[:, 4].copy(),
            float(p[-1]),
        )

    def evaluate(self, x: np.ndarray) -> Evaluation:
        """Simulate x and evaluate every constraint (cached on x)."""
        # a copy (SLSQP reuses its arrays in place), on the bounds (trust-constr's
        # iterates may cross them slightly)
        x = np.clip(np.array(x, dtype=float), self.lower, self.upper)
        key = x.tobytes()
        if key in self._cache:
            return self._cache[key]
        if self.stop_requested:
            raise Interrupted
        ev = _simulate_and_scale(self, x)
        self.evaluations += 1
        if len(self._cache) > 256:
            self._cache.clear()
        self._cache[key] = ev
        if ev.max_violation <= FEASIBILITY and (
            self.best is None or ev.objective < self.best.objective
        ):
            self.best = ev
        return ev

    def set_margins(self, margins: np.ndarray) -> None:
        """Replace the per-constraint margins; forgets cached evaluations and the best."""
        self.margins = np.asarray(margins, dtype=float)
        self._cache.clear()
        self.best = None

    def tighten(
        self,
        fine: np.ndarray,
        coarse: np.ndarray,
        failed: np.ndarray,
        at_risk: np.ndarray | None = None,
    ) -> np.ndarray:
        """Margins grown where a finer step breaks a constraint (not applied).

        Args:
            fine: value/scale of each constraint (no margin) at a finer step.
            coarse: The same at the problem's step.
            failed: Which constraints the finer step breaks.
            at_risk: Which others to grow by what the finer step moved them (default:
                none), e.g. active constraints that it moved towards their bound.

        Returns:
            The new margins: on each failed constraint, twice what the finer step moved
            it, plus the problem's margin; on each one at risk, what it moved.
        """
        moved = np.maximum(fine - coarse, 0.0)
        grow = np.where(failed, 2.0 * moved + self.margin, 0.0)
        if at_risk is not None:
            grow = np.where(at_risk & ~failed, moved, grow)
        return self.margins + grow

    def fine_values(self, x: np.ndarray, factor: int = 5) -> np.ndarray:
        """value/scale of every constraint (no margin) for x simulated at dt / ``factor``.

        The problem's simulator, collisions sampled as inside the optimization (every
        :data:`COLLISION_PERIOD`): a cheap preview of the dt/5 verification, which is run
        with the reference simulator on every point. Counted as one evaluation.
        """
        t0 = time.perf_counter()
        _, cons, _ = _stacked_run(self, self.schedule(x), self.dt / factor, factor)
        values = self.values(cons)
        self.simulation_time += time.perf_counter() - t0
        self.evaluations += 1
        return values

    def holds_finer(self, x: np.ndarray) -> bool:
        """Whether x holds at dt/5 with the problem's first margins (the preview).

        A preview whose simulation raises does not hold (the cause is logged).
        """
        try:
            fine = self.fine_values(x)
        except TRIAL_ERRORS as exc:
            _log_failed_trial("the dt/5 preview of a trial", exc)
            return False
        return not np.any(fine + self.base_margins > FEASIBILITY)

    def values(self, constraints: list[Constraint]) -> np.ndarray:
        """value/scale of each of the problem's constraints (no margin), by name."""
        by_name = {c.name: c.value for c in constraints}
        return np.array([by_name[n] for n in self.constraint_names]) / self.scale

    def scaled(self, constraints: list[Constraint]) -> np.ndarray:
        """The problem's scaled g (margins included) from named constraint values."""
        return self.values(constraints) + self.margins

    def time_scaled(self, x: np.ndarray, factor: float) -> np.ndarray:
        """Return x with every time and delay multiplied by ``factor`` (gains unchanged).

        Slowing a schedule down leaves every task more time to converge: a point that
        violates (8b), (9) or (10) slightly becomes feasible.
        """
        out = np.array(x, dtype=float)
        for k, name in enumerate(self.variable_names):
            if not name.startswith(("lambda", "beta")):
                out[k] *= factor
        return np.clip(out, self.lower, self.upper)

    def describe(self) -> str:
        """A readable listing of variables (with bounds) and constraints."""
        lines = [
            f"problem for mission '{self.mission.name}' ({self.timing} timing): "
            f"{self.n_variables} variables, {self.n_constraints} constraints"
        ]
        for name, lo, hi, x in zip(
            self.variable_names, self.lower, self.upper, self.x0, strict=True
        ):
            lines.append(f"  var {name:32s} [{lo:g}, {hi:g}]  x0 = {x:.4g}")
        for name, s in zip(self.constraint_names, self.scale, strict=True):
            lines.append(f"  con {name:60s} scale {s:.3g}")
        return "\n".join(lines)


def _raw_values(
    problem: Problem, result: SimulationResult, refinement: int = 1
) -> list[Constraint]:
    """The problem's constraints of a run at dt / ``refinement`` (collisions sampled)."""
    if problem.collisions is None:  # built once per problem: hulls, bounds, coal shapes
        from sotseq.constraints.collisions import FastCollisionModel

        stride = max(1, round(COLLISION_PERIOD / problem.dt))
        problem.collisions = _SampledCollisions(FastCollisionModel(problem.mission), stride)
    collisions = problem.collisions
    if refinement != 1:  # the same period in time
        collisions = _SampledCollisions(collisions.model, collisions.stride * refinement)
    cons = evaluate_constraints(problem.mission, result, collisions)
    return [c for c in cons if not (problem.timing == "relative" and _implied_by_bounds(c.name))]


class _SampledCollisions:
    """Collision reductions on the grid points k·dt, k a multiple of ``stride`` (and the end).

    Inside the optimization only: distances change slowly, so sampling them every
    :data:`COLLISION_PERIOD` seconds changes c_V by a fraction of a millimetre (measured
    0.6 mm on the fridge mission at 40 ms) for a tenth of the cost. The samples are fixed
    in time, so moving an event (which inserts a point) does not move them (a task's
    stack time still gains or loses a sample when its entry or removal crosses one).
    Every reported value and the dt/5 verification use every point.
    """

    def __init__(self, model: Any, stride: int) -> None:
        self.model = model
        self.stride = stride

    def points(self, result: SimulationResult) -> np.ndarray:
        """Indices of the sampled points of a run."""
        k = np.round(result.t / result.dt)
        on_grid = np.abs(k * result.dt - result.t) <= MERGE_TOLERANCE
        keep = on_grid & (k.astype(np.int64) % self.stride == 0)
        keep[-1] = True
        return np.flatnonzero(keep)

    def task_reductions(self, result: SimulationResult) -> dict[str, list[float]]:
        """Reductions of the culling model over the sampled points."""
        return dict(self.model.task_reductions(result.select(self.points(result))))


def _step_sensitive(c: Constraint) -> bool:
    """Whether a constraint's value moves with the Euler step (it gets the margin)."""
    return c.unit == "error" or c.name.startswith(
        ("velocity_limits", "acceleration_limits", "torque_limits", "collision:", "grasp_gap:")
    )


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


def _failed_run(mission: Mission, sched: Schedule, dt: float) -> SimulationResult:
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


def _log_failed_trial(what: str, exc: BaseException) -> None:
    first = (str(exc).strip().splitlines() or [""])[0]
    _LOG.warning("%s failed and counts as infeasible: %s: %s", what, type(exc).__name__, first)


def _simulate_and_scale(problem: Problem, x: np.ndarray) -> Evaluation:
    """Simulate x and scale its constraints; a trial that raises is infeasible.

    The cause is logged (logger ``sotseq.optimization.optimize``) and every constraint gets
    :data:`FAILED_TRIAL`, so that a solver moves away from it; the optimization goes on.
    """
    sched = problem.schedule(x)
    t0 = time.perf_counter()
    try:
        result, cons, scene_runs = _stacked_run(problem, sched, problem.dt)
    except TRIAL_ERRORS as exc:
        problem.simulation_time += time.perf_counter() - t0
        _log_failed_trial("a trial schedule", exc)
        g = np.full(problem.scale.size, FAILED_TRIAL)
        return Evaluation(x, sched, _failed_run(problem.mission, sched, problem.dt), [], g)
    problem.simulation_time += time.perf_counter() - t0
    values = np.array([c.value for c in cons])
    g = values / problem.scale + problem.margins
    return Evaluation(x, sched, result, cons, g, scene_runs)


#: Units of the constraints that depend on the schedule alone: the same in every scene,
#: so a scene does not repeat them.
SCHEDULE_UNITS = ("s", "1/s")


def scene_prefix(k: int) -> str:
    """Prefix of the constraint names of scene ``k`` (0-based) in a stacked problem."""
    return f"scene{k + 1}/"


def world_dependent(c: Constraint) -> bool:
    """Whether a constraint's value depends on the world (it is stacked per scene)."""
    return c.unit not in SCHEDULE_UNITS


def _stacked_run(
    problem: Problem, sched: Schedule, dt: float, refinement: int = 1
) -> tuple[SimulationResult, list[Constraint], list[tuple[SimulationResult, list[Constraint]]]]:
    """The nominal run and its constraints, then each scene's (same schedule, stacked).

    Returns:
        The nominal run; the constraints in the order of ``problem.constraint_names``
        (the nominal ones, then each scene's world-dependent ones, prefixed); each
        scene's run with all its constraints under their own names.
    """
    simulate = get_simulator(problem.simulator)
    result = simulate(problem.mission, sched, dt)
    cons = _raw_values(problem, result, refinement)
    runs = []
    for k, scene in enumerate(problem.scenes):
        run = simulate(scene.mission, sched, dt)
        own = _raw_values(scene, run, refinement)
        runs.append((run, own))
        prefix = scene_prefix(k)
        cons += [replace(c, name=prefix + c.name) for c in own if world_dependent(c)]
    return result, cons, runs


def with_scenes(problem: Problem, missions: Sequence[Mission]) -> Problem:
    """Problem (7) imposed in each of ``missions`` as well: the scenario approach.

    Each mission is the nominal one in another world (:func:`sotseq.scene.perturb.apply_world`),
    with the same tasks, relations and schedule variables. A point x is simulated in the
    nominal mission and in every scene (the same schedule replayed by its instants, as
    ``sotseq execute --mode time`` does), and the world-dependent constraints of each
    scene (errors, limits, collisions, grasp gaps; not the linear ones on times and
    gains, which are the same everywhere) are stacked under the nominal ones, prefixed
    ``sceneK/``, each scaled by its own magnitude at x0 and with the margin rule of
    :func:`build_problem`. The search, the polish and the dt/5 checks then work on the
    stacked vector unchanged.

    Returns:
        The problem, modified in place (its cache and best point forgotten).

    Raises:
        SotseqError: A scene whose start schedule cannot be simulated.
    """
    start = problem.schedule(problem.x0)
    scenes = [
        build_problem(
            m,
            timing=problem.timing,
            simulator=problem.simulator,
            start=start,
            margin=problem.margin,
            dt=problem.dt,
            time_scale=1.0,
        )
        for m in missions
    ]
    n0 = problem.nominal_constraints or problem.n_constraints
    names = problem.constraint_names[:n0]
    scale, margins = [problem.scale[:n0]], [problem.base_margins[:n0]]
    for k, scene in enumerate(scenes):
        # the names of a scene's run at x0, filtered as _stacked_run filters them
        run = get_simulator(scene.simulator)(scene.mission, start, scene.dt)
        keep = [
            scene.constraint_names.index(c.name)
            for c in _raw_values(scene, run)
            if world_dependent(c)
        ]
        names = names + [scene_prefix(k) + scene.constraint_names[i] for i in keep]
        scale.append(scene.scale[keep])
        margins.append(scene.base_margins[keep])
    problem.scenes = scenes
    problem.nominal_constraints = n0
    problem.constraint_names = names
    problem.scale = np.concatenate(scale)
    problem.base_margins = np.concatenate(margins)
    problem.set_margins(problem.base_margins.copy())
    return problem


def _parameter_names(mission: Mission, timing: str) -> list[str]:
    a, b = ("dtI", "dtF") if timing == "relative" else ("tI", "tF")
    names = []
    for t in mission.tasks:
        names += [
            f"{a}:{t.name}",
            f"{b}:{t.name}",
            f"lambda_i:{t.name}",
            f"lambda_f:{t.name}",
            f"beta:{t.name}",
        ]
    return [*names, "t_end"]


def build_problem(
    mission: Mission,
    *,
    timing: str = "relative",
    simulator: str = "fast",
    start: Schedule | None = None,
    margin: float = 0.0,
    dt: float | None = None,
    scale_floor: float = 1.0,
    time_scale: float = 1.05,
) -> Problem:
    """Build problem (7) for ``mission`` without solving it.

    Args:
        mission: The mission (its ``fixed:`` fields freeze parameters).
        timing: ``relative`` (default, eqs. 12–15) or ``absolute`` (eq. 8a).
        simulator: ``fast`` or ``reference``.
        start: Starting schedule (default: the sequential baseline).
        margin: Safety margin on the scaled constraints that depend on the Euler step
            (errors at events (8b), (9), (10); velocities; collisions; grasp gap):
            g/scale ≤ −margin. Joint limits, times and gains get none (a joint may start
            at its limit, and linear constraints are exact).
        dt: Euler step [s] (default: the mission's).
        time_scale: Time factor applied to the start: every entry and removal time and
            the end times ``time_scale``. The baseline removes each task exactly at its
            regulation, on the boundary of (8b) and (9); slowing it down puts the start
            strictly inside, as the safety margin needs (1: the start as given).
        scale_floor: Factor on each constraint's natural magnitude (ε for errors, dt for
            times, 1 cm, 0.01 rad...), the smallest scale.

    Raises:
        SotseqError: Unknown timing or simulator, or a start the timing cannot represent.
    """
    if timing not in TIMINGS:
        raise SotseqError(f"unknown timing '{timing}'; valid: {', '.join(TIMINGS)}")
    get_simulator(simulator)
    if margin < 0:
        raise SotseqError(f"margin must be >= 0, got {margin}")
    dt = float(dt if dt is not None else mission.dt)
    sched = start if start is not None else sequential_baseline(mission, dt, simulator=simulator)
    if not time_scale > 0:
        raise SotseqError(f"time_scale must be > 0, got {time_scale}")
    if time_scale != 1.0:
        sched = sched.with_times(
            sched.entry * time_scale, sched.removal * time_scale, sched.end * time_scale
        )
    n = len(mission.tasks)
    if timing == "relative":
        a, b = to_relative(mission, sched)
        if np.any(a < -1e-9):
            bad = [mission.task_names[k] for k in np.flatnonzero(a < -1e-9)]
            raise SotseqError(
                f"the start schedule enters {', '.join(bad)} before their "
                "begin-begin/end-begin predecessors: use --timing absolute"
            )
        a = np.maximum(a, 0.0)
    else:
        a, b = sched.entry, sched.removal
    cols = np.stack([a, b, sched.lambda_i, sched.lambda_f, sched.beta], axis=1)
    start_parameters = np.append(cols.reshape(-1), sched.end)
    names = _parameter_names(mission, timing)
    lo = np.zeros(5 * n + 1)
    hi = np.full(5 * n + 1, np.inf)
    horizon = TIME_BOUND_FACTOR * sched.duration
    hi[:-1:5] = hi[1:-1:5] = hi[-1] = horizon  # times and delays
    for k in range(n):
        lo[5 * k + 1] = MIN_DURATION if timing == "relative" else 0.0
        lo[5 * k + 2 : 5 * k + 4] = GAIN_BOUNDS[0]
        hi[5 * k + 2 : 5 * k + 4] = min(GAIN_BOUNDS[1], MAX_GAIN_STEP / dt)
        lo[5 * k + 4], hi[5 * k + 4] = BETA_BOUNDS
    fixed = set()
    for k, t in enumerate(mission.tasks):
        for param in t.fixed:
            slot = {"entry": 0, "removal": 1, **{g: 2 + i for i, g in enumerate(GAIN_PARAMETERS)}}[
                param
            ]
            fixed.add(5 * k + slot)
    free = np.array([i for i in range(5 * n + 1) if i not in fixed], dtype=int)
    start_parameters = np.clip(start_parameters, lo, hi)
    problem = Problem(
        mission=mission,
        timing=timing,
        variable_names=[names[i] for i in free],
        lower=lo[free],
        upper=hi[free],
        x0=start_parameters[free].copy(),
        constraint_names=[],
        scale=np.ones(0),
        simulator=simulator,
        margin=float(margin),
        margins=np.zeros(0),
        dt=dt,
        start_parameters=start_parameters,
        free_indices=free,
    )
    result = get_simulator(simulator)(mission, problem.schedule(problem.x0), dt)
    cons = _raw_values(problem, result)
    problem.constraint_names = [c.name for c in cons]
    floors = [
        c.natural_scale
        if c.natural_scale is not None
        else _UNIT_FLOORS.get(c.unit, 1.0) * (dt if c.unit == "s" else 1.0)
        for c in cons
    ]
    problem.scale = np.maximum(np.abs([c.value for c in cons]), scale_floor * np.array(floors))
    problem.margins = np.array([margin if _step_sensitive(c) else 0.0 for c in cons])
    # collisions are sampled every COLLISION_PERIOD inside the optimization: keep a
    # distance allowance for what happens between samples
    allowance = [SAMPLING_ALLOWANCE if c.name.startswith("collision:") else 0.0 for c in cons]
    problem.margins += np.array(allowance) / problem.scale
    problem.base_margins = problem.margins.copy()
    return problem


# ---------------------------------------------------------------------------------------
# Gradients
# ---------------------------------------------------------------------------------------


class GradientMethod(Protocol):
    """Returns the Jacobian of the scaled constraints g(x), shape (m, n)."""

    def __call__(self, problem: Problem, x: np.ndarray) -> np.ndarray:
        """∂g/∂x at x."""
        ...


_WORKER_PROBLEM: Problem | None = None


def _worker_eval(xs: list[np.ndarray]) -> list[np.ndarray]:
    assert _WORKER_PROBLEM is not None
    return [_simulate_and_scale(_WORKER_PROBLEM, x).g for x in xs]


def fd_steps(problem: Problem, x: np.ndarray) -> np.ndarray:
    """Finite-difference step per variable, signed.

    Times and delays: minus one Euler step (below a step the constraints are rough).
    The constraints have kinks where an event meets another (a task removed as its
    successor enters: its error stops decreasing), and the objective pushes every time
    earlier, so the one-sided difference looks to that side. Gains: +1e-3 relative.
    Steps that would leave the bounds are flipped.
    """
    steps = np.empty(x.size)
    for k, name in enumerate(problem.variable_names):
        if name.startswith(("lambda", "beta")):
            steps[k] = 1e-3 * max(abs(x[k]), 1.0)
        else:
            steps[k] = -problem.dt
    out_of_bounds = (x + steps > problem.upper) | (x + steps < problem.lower)
    return np.where(out_of_bounds, -steps, steps)


class ParallelEvaluator:
    """Simulates many candidate x at once, spread over forked worker processes.

    The workers inherit the problem when they are forked; they are forked again when the
    problem or its margins change.

    Args:
        workers: Processes (default: every core). 1 runs in this process.
    """

    def __init__(self, workers: int | None = None) -> None:
        self.workers = workers or os.cpu_count() or 1
        self._pool: ProcessPoolExecutor | None = None
        self._pool_key: tuple[int, bytes] | None = None
        self.simulations = 0

    def g(self, problem: Problem, xs: list[np.ndarray]) -> list[np.ndarray]:
        """The scaled constraint vector g of each x."""
        self.simulations += len(xs)
        if self.workers <= 1 or len(xs) < 2:
            return [_simulate_and_scale(problem, x).g for x in xs]
        global _WORKER_PROBLEM
        key = (id(problem), problem.margins.tobytes())
        if self._pool is None or self._pool_key != key:
            self.close()
            _WORKER_PROBLEM = problem  # inherited by the forked workers
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=multiprocessing.get_context("fork"),
                initializer=_ignore_sigint,
            )
            self._pool_key = key
        chunks = [xs[i :: self.workers] for i in range(self.workers)]
        parts = list(self._pool.map(_worker_eval, chunks))
        out: list[np.ndarray] = [np.empty(0)] * len(xs)
        for i, part in enumerate(parts):
            for j, g in enumerate(part):
                out[i + j * self.workers] = g
        return out

    def close(self) -> None:
        """Shut the worker processes down."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


class FiniteDifferences:
    """Forward or central differences, the columns spread over worker processes.

    Args:
        scheme: ``forward`` (n simulations) or ``central`` (2n).
        workers: Processes (default: every core). 1 runs in this process.
    """

    def __init__(self, scheme: str = "forward", workers: int | None = None) -> None:
        if scheme not in ("forward", "central"):
            raise SotseqError(f"unknown difference scheme '{scheme}'; valid: forward, central")
        self.scheme = scheme
        self.evaluator = ParallelEvaluator(workers)

    @property
    def workers(self) -> int:
        """Worker processes."""
        return self.evaluator.workers

    @property
    def simulations(self) -> int:
        """Simulations run by the differences (and by a search sharing the workers)."""
        return self.evaluator.simulations

    def close(self) -> None:
        """Shut the worker processes down."""
        self.evaluator.close()

    def __call__(self, problem: Problem, x: np.ndarray) -> np.ndarray:
        """∂g/∂x by differences (steps from :func:`fd_steps`)."""
        x = np.asarray(x, dtype=float)
        h = fd_steps(problem, x)
        if self.scheme == "forward":
            g0 = problem.evaluate(x).g
            xs = [x + h[k] * _unit(x.size, k) for k in range(x.size)]
            gs = self.evaluator.g(problem, xs)
            return np.stack([(g - g0) / h[k] for k, g in enumerate(gs)], axis=1)
        xs = [x + s * h[k] * _unit(x.size, k) for k in range(x.size) for s in (1, -1)]
        gs = self.evaluator.g(problem, xs)
        return np.stack([(gs[2 * k] - gs[2 * k + 1]) / (2 * h[k]) for k in range(x.size)], axis=1)


def _unit(n: int, k: int) -> np.ndarray:
    e = np.zeros(n)
    e[k] = 1.0
    return e


def _ignore_sigint() -> None:
    """Worker initializer: the parent alone handles SIGINT/SIGTERM; a worker dies with it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    die_with_parent()


# ---------------------------------------------------------------------------------------
# Solving
# ---------------------------------------------------------------------------------------


@dataclass
class IterationRecord:
    """One solver iteration, for ``optimization.json`` and progress lines."""

    iteration: int
    objective: float
    max_violation: float
    step: float
    elapsed: float
    simulations: int
    worst: str = ""
    best_feasible: float | None = None


@dataclass
class Result:
    """Outcome of :func:`solve`, in SciPy's ``OptimizeResult`` vocabulary.

    Attributes:
        x: Best feasible point found (else the least infeasible).
        success: A feasible point better than or equal to x0 was found and the solver
            converged.
        status: ``converged``, ``max_iter``, ``interrupted``, ``infeasible`` or ``failed``.
        message: The solver's message.
        nit: Iterations (over all starts).
        nfev: Simulations run (objective/constraint evaluations and differences).
        feasible: Whether x satisfies every constraint.
        schedule: The schedule of x.
        evaluation: The evaluation of x.
        history: Per-iteration records.
        wall_time: Total time [s].
        simulation_time: Time spent simulating in this process [s].
        gradient_time: Time spent in the gradient method [s].
        starts: Final objective of each start (multi-start spread).
    """

    x: np.ndarray
    success: bool
    status: str
    message: str
    nit: int
    nfev: int
    feasible: bool
    schedule: Schedule
    evaluation: Evaluation
    history: list[IterationRecord]
    wall_time: float
    simulation_time: float
    gradient_time: float
    starts: list[dict[str, Any]]


@contextmanager
def _stop_on_signals(problem: Problem) -> Iterator[None]:
    """SIGINT/SIGTERM set a flag; the next evaluation raises :class:`Interrupted`."""

    def handler(_signum: int, _frame: object) -> None:
        problem.stop_requested = True

    old = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, handler)
    except ValueError:  # not in the main thread: no signal handling
        pass
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def solve(
    problem: Problem,
    *,
    gradient: GradientMethod | None = None,
    max_iter: int = 100,
    starts: int = 1,
    seed: int = 0,
    progress: Callable[[IterationRecord], None] | None = None,
    ftol: float = 1e-5,
    x_start: np.ndarray | None = None,
    method: str = "search",
) -> Result:
    """Solve problem (7), from x0 and ``starts − 1`` perturbed points.

    Args:
        problem: From :func:`build_problem`.
        gradient: Constraint Jacobian method of the SQP methods (default: parallel
            forward differences; the search uses its worker processes).
        max_iter: Iterations per start.
        starts: Number of starts (x0, then random perturbations of its delays and gains).
        seed: Seed of the perturbations.
        progress: Called after each iteration.
        ftol: Precision goal on tEnd [s].
        method: ``search`` (default: the feasible-path coordinate search of
            :func:`_search`, derivative-free), ``slsqp`` (SciPy's SLSQP, the nearest to
            the paper's MATLAB SQP; it keeps every iterate within the bounds) or
            ``trust-constr`` (a trust-region SQP; its iterates may cross the bounds and
            are projected back).
        x_start: First start (default x0); x0 is still evaluated first, so that a
            feasible point is known for restoration.
    """
    if method not in METHODS:
        raise SotseqError(f"unknown method '{method}'; valid: {', '.join(METHODS)}")
    owned = gradient is None
    grad: GradientMethod = gradient if gradient is not None else FiniteDifferences()
    # the search's worker processes: those of the gradient method when it has some
    evaluator: ParallelEvaluator = getattr(grad, "evaluator", None) or ParallelEvaluator(1)
    t_start = time.perf_counter()
    history: list[IterationRecord] = []
    grad_time = [0.0]
    rng = np.random.default_rng(seed)
    status, message, nit = "failed", "", 0
    ends: list[np.ndarray] = []  # the search's result of each start
    start_records: list[dict[str, Any]] = []
    e_end = _unit(problem.n_variables, problem.end_index)
    last = [problem.x0.copy()]  # the previous iterate, for the step length

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        return float(x[problem.end_index]), e_end

    def cons(x: np.ndarray) -> np.ndarray:
        return -problem.evaluate(x).g

    def cons_jac(x: np.ndarray) -> np.ndarray:
        t0 = time.perf_counter()
        J = grad(problem, x)
        grad_time[0] += time.perf_counter() - t0
        return -J

    bounds = [
        (float(lo), float(hi) if np.isfinite(hi) else None)
        for lo, hi in zip(problem.lower, problem.upper, strict=True)
    ]
    try:
        with _stop_on_signals(problem):
            for s in range(max(1, starts)):
                if s == 0:
                    problem.evaluate(problem.x0)
                    x0 = (problem.x0 if x_start is None else np.asarray(x_start)).copy()
                    problem.evaluate(x0)
                else:
                    x0 = _perturb(problem, rng, slower=method == "search")
                last[0] = x0.copy()

                def callback(intermediate_result: Any) -> None:
                    xk = np.array(intermediate_result.x)
                    ev = problem.evaluate(xk)
                    best = problem.best
                    if (
                        best is not None
                        and ev.max_violation > FEASIBILITY
                        and ev.objective < best.objective
                        and ev.max_violation < RESTORE_BELOW
                    ):
                        _restore(problem, best.x, xk)
                    rec = IterationRecord(
                        len(history) + 1,
                        ev.objective,
                        ev.max_violation,
                        float(np.linalg.norm(xk - last[0])),
                        time.perf_counter() - t_start,
                        problem.evaluations + _fd_count(grad),
                        problem.constraint_names[int(np.argmax(ev.g))] if ev.g.size else "",
                        problem.best.objective if problem.best is not None else None,
                    )
                    last[0] = xk.copy()
                    history.append(rec)
                    if progress is not None:
                        progress(rec)

                # the search needs a feasible start: from an infeasible one, SLSQP first
                sqp = method if method != "search" else None
                if sqp is None and problem.evaluate(x0).max_violation > FEASIBILITY:
                    sqp = "slsqp"
                known = problem.best
                if sqp is not None:
                    res = _minimize(
                        problem, sqp, fun, cons, cons_jac, x0, bounds, max_iter, ftol, callback
                    )
                if method == "search":
                    pre = 0
                    if sqp is not None:
                        pre = int(res.nit)
                        found = problem.best if problem.best is not known else None
                        x0 = found.x if found is not None else res.x
                    res = _search(problem, evaluator, x0, max_iter, ftol, callback)
                    res.nit += pre
                    ends.append(res.x)
                if method != "search":
                    _try_time_scaled(problem, res.x)
                    if problem.best is not None:
                        _restore(problem, problem.best.x, res.x)
                nit += int(res.nit)
                message = str(res.message)
                status = (
                    "converged"
                    if res.success
                    else ("max_iter" if max(res.nit, res.get("njev", 0)) >= max_iter else "failed")
                )
                ev = problem.evaluate(res.x)
                start_records.append(
                    {
                        "start": s,
                        "objective": ev.objective,
                        "max_violation": ev.max_violation,
                        "status": status,
                        "message": message,
                        "iterations": int(res.nit),
                    }
                )
    except Interrupted:
        status, message = "interrupted", "stopped by a signal"
    finally:
        if owned and isinstance(grad, FiniteDifferences):
            grad.close()
    # the search's result is the last iterate of a start (previewed at dt/5, unlike
    # problem.best), the best of them that holds the margins as they are now
    stop, problem.stop_requested = problem.stop_requested, False  # a few evaluations more
    held = [e for e in map(problem.evaluate, ends) if e.max_violation <= FEASIBILITY]
    problem.stop_requested = stop
    best = min(held, key=lambda e: e.objective) if held else problem.best
    if best is None:
        best = (
            min(problem._cache.values(), key=lambda e: e.max_violation)
            if problem._cache
            else _simulate_and_scale(problem, problem.x0)
        )
        feasible = False
        if status != "interrupted":
            status = "infeasible"
    else:
        feasible = True
    x0_obj = float(problem.x0[problem.end_index])
    success = feasible and status in ("converged", "max_iter") and best.objective <= x0_obj + 1e-9
    return Result(
        x=best.x,
        success=success,
        status=status,
        message=message,
        nit=nit,
        nfev=problem.evaluations + _fd_count(grad),
        feasible=feasible,
        schedule=best.schedule,
        evaluation=best,
        history=history,
        wall_time=time.perf_counter() - t_start,
        simulation_time=problem.simulation_time,
        gradient_time=grad_time[0],
        starts=start_records,
    )


def _minimize(
    problem: Problem,
    method: str,
    fun: Callable[..., Any],
    cons: Callable[[np.ndarray], np.ndarray],
    cons_jac: Callable[..., np.ndarray],
    x0: np.ndarray,
    bounds: list[tuple[float, float | None]],
    max_iter: int,
    ftol: float,
    callback: Callable[..., None],
) -> Any:
    """One SciPy run: SLSQP, or trust-constr with BFGS Hessians of the constraints."""
    if method == "slsqp":
        return minimize(
            fun,
            x0,
            jac=True,
            method="SLSQP",
            bounds=bounds,
            constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
            options={"maxiter": max_iter, "ftol": ftol},
            callback=callback,
        )
    n = problem.n_variables
    nlc = NonlinearConstraint(
        lambda x: -cons(x), -np.inf, 0.0, jac=lambda x: -cons_jac(x), hess=BFGS()
    )
    return minimize(
        fun,
        x0,
        jac=True,
        hess=lambda _x: np.zeros((n, n)),
        method="trust-constr",
        constraints=[nlc],
        bounds=Bounds(problem.lower, problem.upper),
        options={"maxiter": max_iter, "xtol": 1e-6, "gtol": 1e-6},
        callback=callback,
    )


#: Search: factors tried on a task's gains, largest first.
SEARCH_SPEEDUPS = (2.0, 1.5, 1.25, 1.1)
#: Search: how many times the dt/5 preview may grow the margins.
SEARCH_TIGHTENINGS = 4
#: Search: time factors tried to repair an iterate that the grown margins reject.
SEARCH_REPAIR_TIME_SCALES = (1.01, 1.02, 1.05, 1.1)
#: Search: iterations in a row without progress before it stops.
SEARCH_PATIENCE = 2
#: Search: the gains move on the schedule slowed down by this fraction (see _search).
SEARCH_SLACK = 0.05
#: Search: resolution of the earliest feasible time [s].
SEARCH_RESOLUTION = 0.01
#: Search: halvings of the interval between a time's bound and its value.
SEARCH_HALVINGS = 5


def _search(
    problem: Problem,
    evaluator: ParallelEvaluator,
    x0: np.ndarray,
    max_iter: int,
    ftol: float,
    callback: Callable[..., None],
    fine_check: bool = True,
) -> OptimizeResult:
    """Feasible-path coordinate search: move every time earlier, make every task faster.

    A first *compress*, then iterations of *speed* and *compress*, two sweeps over the
    variables that keep every constraint satisfied (each trial is one simulation; the
    trials of one decision are simulated together, one per worker):

    - *compress*: each time or delay, in the order of the instants they set, is moved
      to its lower bound, or else bisected down towards the earliest feasible value;
      then tEnd to the last removal. This is where tasks come to overlap: a task enters
      as soon as its relations, its predecessors' regulation (9)–(10) and the robot
      constraints (collisions, limits) allow;
    - *speed*: the free gains λI, λF, β of each task move by each of
      :data:`GAIN_MOVES` (eq. (5) in the coordinates λI, λF − λI and its width), by the
      first factor of :data:`SEARCH_SPEEDUPS` that stays feasible, on the iterate slowed
      down by :data:`SEARCH_SLACK` (until a velocity limit or a collision binds).

    It needs no gradient: the constraints are maxima and sums over a simulated time, with
    kinks wherever an event crosses a step or a maximum moves, where linearizations
    mislead (docs/architecture.md compares it with SLSQP). Every iterate is feasible, so
    an interrupted search still has a usable schedule. It needs a feasible start; from an
    infeasible one it returns at once.

    With ``fine_check``, each iterate is also simulated at dt/5 (what the verification
    will do): where the finer step breaks a constraint, its margin grows
    (:meth:`Problem.tighten`, at most :data:`SEARCH_TIGHTENINGS` times) and the search
    goes on from x slowed down a little, or from the furthest point towards x, that holds
    the new margins; past that, from the furthest point towards x that holds at dt/5
    (:func:`_fine_restore`). High gains make the Euler
    regulation early by about λ·dt/2 of a task's duration; this keeps the search off
    schedules that only the coarse step allows.

    Stops when :data:`SEARCH_PATIENCE` iterations in a row (not repairs) shorten the best
    iterate by less than ``ftol`` (at least :data:`SEARCH_RESOLUTION`), or after
    ``max_iter`` iterations. The result is the best iterate that held at dt/5 and holds
    the margins as they are at the end.
    """
    x = np.clip(np.array(x0, dtype=float), problem.lower, problem.upper)
    if problem.evaluate(x).max_violation > FEASIBILITY:
        return OptimizeResult(
            x=x, nit=0, success=False, message="the start is infeasible: nothing to search"
        )
    nit, message, success = 0, "iteration limit reached", False
    passed = [x]  # iterates that hold at dt/5 (the start is taken as it is)
    x = _compress(problem, evaluator, x)
    tightenings, repaired_last = 0, False
    memory: dict[tuple[str, str], float] = {}  # the gain moves' last factors
    stale = 0  # iterations in a row that did not shorten the best iterate
    while True:
        if fine_check:
            fine_ok, repaired = _check_step(
                problem, x, passed, may_tighten=tightenings < SEARCH_TIGHTENINGS
            )
            if not fine_ok:
                if repaired is None:  # margins cannot grow: the furthest point that holds
                    repaired = _fine_restore(problem, passed[-1], x)
                    if repaired is passed[-1]:
                        x = repaired
                        message, success = "the dt/5 preview rejects further progress", True
                        break
                else:
                    tightenings += 1
                    # the earlier iterates that still hold (the start is kept as it is)
                    passed = passed[:1] + [
                        p for p in passed[1:] if problem.evaluate(p).max_violation <= FEASIBILITY
                    ]
                x, repaired_last = repaired, True
                continue  # checked again before it counts
        before = min(float(p[problem.end_index]) for p in passed)
        passed.append(x)
        callback(OptimizeResult(x=x.copy()))
        progress = before - float(x[problem.end_index])
        stale = 0 if progress >= max(ftol, SEARCH_RESOLUTION) or repaired_last else stale + 1
        if nit > 0 and stale >= SEARCH_PATIENCE:
            message = f"{SEARCH_PATIENCE} iterations shortened the mission by less than ftol"
            success = True
            break
        if nit >= max_iter:
            break
        # the gains move on a slightly slower schedule (every time and delay × (1 +
        # SEARCH_SLACK)): at a compressed point, each removal sits on its termination
        # (8b) and each entry on its relation (9), which any change of the trajectory
        # breaks; compress takes the slack back
        slack = problem.time_scaled(x, 1.0 + SEARCH_SLACK)
        if problem.evaluate(slack).max_violation > FEASIBILITY:
            slack = x
        x = _compress(problem, evaluator, _speed_up(problem, evaluator, slack, memory))
        nit += 1
        repaired_last = False
    # the best iterate that held at dt/5 and still holds the margins (an iteration from
    # the slack may end slower than it started)
    held = [p for p in passed if problem.evaluate(p).max_violation <= FEASIBILITY]
    if held:
        x = min(held, key=lambda p: float(p[problem.end_index]))
    if problem.evaluate(x).max_violation > FEASIBILITY:  # the start, under grown margins
        message, success = f"{message}; the last iterate no longer holds the margins", False
    return OptimizeResult(x=x, nit=nit, success=success, message=message)


def _check_step(
    problem: Problem, x: np.ndarray, passed: list[np.ndarray], *, may_tighten: bool
) -> tuple[bool, np.ndarray | None]:
    """Preview the dt/5 verification of x; on failure grow the margins it breaks.

    Returns:
        ``(True, None)`` if x holds at dt/5. Else ``(False, repaired)``: with the margins
        grown (when ``may_tighten``), x slowed down by the first factor of
        :data:`SEARCH_REPAIR_TIME_SCALES` that holds them, else the furthest feasible point
        on the segment from the latest earlier iterate that holds them to x; ``None``
        when none does (the margins are then not grown).
    """
    coarse = problem.evaluate(x).g - problem.margins
    try:
        fine = problem.fine_values(x)
    except TRIAL_ERRORS as exc:  # x does not hold at dt/5; nothing to learn for the margins
        _log_failed_trial("the dt/5 preview of a trial", exc)
        return False, None
    failed = fine + problem.base_margins > FEASIBILITY
    if not np.any(failed):
        return True, None
    if not may_tighten:
        return False, None
    old = problem.margins.copy()
    problem.set_margins(problem.tighten(fine, coarse, failed))
    for factor in SEARCH_REPAIR_TIME_SCALES:  # slowed down: each task has more time to regulate
        slower = problem.time_scaled(x, factor)
        if problem.evaluate(slower).max_violation <= FEASIBILITY:
            return False, slower
    for candidate in reversed(passed):
        if problem.evaluate(candidate).max_violation <= FEASIBILITY:
            return False, _restore(problem, candidate, x)
    problem.set_margins(old)
    return False, None


def _fine_restore(
    problem: Problem, good: np.ndarray, bad: np.ndarray, steps: int = 6
) -> np.ndarray:
    """The furthest point from ``good`` towards ``bad`` feasible at dt and at dt/5.

    A bisection; ``good`` itself if none of the points tried holds.
    """
    lo, hi, found = 0.0, 1.0, good
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        x = np.clip(good + mid * (bad - good), problem.lower, problem.upper)
        ok = problem.evaluate(x).max_violation <= FEASIBILITY
        if ok and problem.holds_finer(x):
            lo, found = mid, x
        else:
            hi = mid
    return found


def _feasible(problem: Problem, evaluator: ParallelEvaluator, xs: list[np.ndarray]) -> list[bool]:
    """Whether each x satisfies every constraint (simulated together when there are workers)."""
    if problem.stop_requested:
        raise Interrupted
    if evaluator.workers > 1 and len(xs) > 1:
        gs = evaluator.g(problem, xs)
    else:
        gs = [problem.evaluate(x).g for x in xs]
    return [not g.size or float(np.max(g)) <= FEASIBILITY for g in gs]


def _compress(problem: Problem, evaluator: ParallelEvaluator, x: np.ndarray) -> np.ndarray:
    """Each time/delay to its earliest feasible value, then tEnd to the last removal."""
    sched = problem.schedule(x)
    index = {name: k for k, name in enumerate(problem.mission.task_names)}
    order = []
    for i, name in enumerate(problem.variable_names):
        kind, _, task = name.partition(":")
        if kind in ("dtI", "tI"):
            order.append((sched.entry[index[task]], i))
        elif kind in ("dtF", "tF"):
            order.append((sched.removal[index[task]], i))
    for _, i in sorted(order):
        x = _earliest(problem, evaluator, x, i, problem.lower[i])
    end = problem.end_index
    last = float(np.max(problem.schedule(x).removal))
    return _earliest(problem, evaluator, x, end, max(problem.lower[end], last))


def _earliest(
    problem: Problem, evaluator: ParallelEvaluator, x: np.ndarray, i: int, lo: float
) -> np.ndarray:
    """Return x with x[i] lowered towards ``lo`` as far as feasibility allows.

    The first trials are ``lo`` and x[i] less 1/2**:data:`SEARCH_HALVINGS` of the
    interval: a time that cannot go down that far is left where it is (a time already
    against its constraint costs two simulations, one round). Otherwise a search of the
    interval narrows it :data:`SEARCH_HALVINGS` times by half (k workers: k points a
    round, each dividing it by k + 1). The next iteration searches again from there.
    """
    best = float(x[i])
    if best - lo < SEARCH_RESOLUTION:
        return x
    k = max(1, evaluator.workers)
    goal = max(SEARCH_RESOLUTION, (best - lo) / 2**SEARCH_HALVINGS)
    near = best - goal
    first = [lo, near] if k > 1 else [lo]  # one worker: near only if lo fails
    ok = _feasible(problem, evaluator, [_with(x, i, v) for v in first])
    if ok[0]:
        return _with(x, i, lo)
    if len(ok) == 1:
        ok += _feasible(problem, evaluator, [_with(x, i, near)])
    if not ok[1]:
        return x
    best = near
    while True:
        points = [lo + (best - lo) * j / (k + 1) for j in range(1, k + 1)]
        ok = _feasible(problem, evaluator, [_with(x, i, v) for v in points])
        good = next((j for j, o in enumerate(ok) if o), None)
        if good is None:
            lo = points[-1]
        else:
            best = points[good]
            if good > 0:
                lo = points[good - 1]
        if best - lo <= goal:
            return _with(x, i, best)


def _with(x: np.ndarray, i: int, value: float) -> np.ndarray:
    out = x.copy()
    out[i] = value
    return out


#: Search: the gain moves of each task, in the order tried. Eq. (5) in the coordinates
#: (λI, s = λF − λI, w = s/β): λ(e) = s·exp(−‖e‖/w) + λI, one-to-one with (λI, λF, β)
#: for λF > λI, so every shape of eq. (5) within the bounds is reached by moving them.
#: ``scale`` multiplies λI, λF, β together (the law times f, w unchanged); ``far`` λI
#: (the gain far from the goal); ``near`` s at fixed w (the gain close to it); ``wide``
#: w (how far the high gain reaches); ``sharp`` s × f and w / f (more gain close to the
#: goal, less in between: the trade a velocity limit needs). The first four make λ(e)
#: larger at every ‖e‖.
GAIN_MOVES = ("scale", "far", "near", "wide", "sharp")


def _gain_move(move: str, li: float, lf: float, beta: float, f: float) -> tuple[float, ...]:
    """(λI, λF, β) after one move of :data:`GAIN_MOVES` by the factor f > 1."""
    span = lf - li
    if move == "scale":
        return li * f, lf * f, beta * f
    if move == "far":
        return li * f, max(lf, li * f), beta
    if move == "near":
        if span <= 0:  # a constant gain: raise λF, the law becomes adaptive
            return li, lf * f, beta
        return li, li + span * f, beta * f
    if move == "sharp":
        if span <= 0:
            return li, lf * f, beta * f
        return li, li + span * f, beta * f * f
    return li, lf, beta / f  # wide


def _speed_up(
    problem: Problem,
    evaluator: ParallelEvaluator,
    x: np.ndarray,
    memory: dict[tuple[str, str], float] | None = None,
) -> np.ndarray:
    """Each task's gains moved by each of :data:`GAIN_MOVES` as far as feasibility allows.

    A move tries the factors of :data:`SEARCH_SPEEDUPS`, largest first (one round of
    trials per worker count), and keeps the first that holds. ``memory`` (kept across
    iterations) remembers each move's last accepted factor: a move that failed is skipped
    in the next iteration and then tried at the smallest factor only; one that succeeded
    is tried from its last factor down.
    """
    names = problem.variable_names
    k = max(1, evaluator.workers)
    memory = memory if memory is not None else {}
    for task in problem.mission.task_names:
        slots = [f"{g}:{task}" for g in GAIN_PARAMETERS]
        ids = [names.index(n) if n in names else -1 for n in slots]
        if all(i < 0 for i in ids):
            continue
        free = [i for i in ids if i >= 0]
        for move in GAIN_MOVES:
            last = memory.get((task, move))
            if last == 0.0:  # failed last iteration: skipped in this one
                memory[(task, move)] = -1.0
                continue
            factors = [f for f in SEARCH_SPEEDUPS if last is None or f <= last]
            factors = factors or [SEARCH_SPEEDUPS[-1]]
            full = problem.full(x)
            base = 5 * problem.mission.task_names.index(task)
            li, lf, beta = (float(v) for v in full[base + 2 : base + 5])
            trials = []
            for factor in factors:
                new = _gain_move(move, li, lf, beta, factor)
                trial = x.copy()
                for i, value in zip(ids, new, strict=True):
                    if i >= 0:
                        trial[i] = value
                moves_fixed = any(
                    i < 0 and abs(v - old) > 0
                    for i, v, old in zip(ids, new, (li, lf, beta), strict=True)
                )
                trial[free] = np.clip(trial[free], problem.lower[free], problem.upper[free])
                if not moves_fixed and not np.array_equal(trial, x):
                    trials.append((factor, trial))
            memory[(task, move)] = 0.0  # failed, unless a trial holds
            for start in range(0, len(trials), k):
                chunk = trials[start : start + k]
                ok = _feasible(problem, evaluator, [t for _, t in chunk])
                if any(ok):
                    factor, x = chunk[ok.index(True)]
                    memory[(task, move)] = factor
                    break
    return x


def _try_time_scaled(problem: Problem, x: np.ndarray) -> None:
    """Try the solver's last point slowed down by a few percent (time scaling).

    Slowing every time down leaves each task more time to converge before the events
    that depend on its regulation, (8b), (9), (10): a final iterate that violates them
    becomes feasible at a small cost in duration. Points tried are recorded as usual.
    """
    if problem.evaluate(x).max_violation <= FEASIBILITY:
        return
    best = problem.best.objective if problem.best is not None else np.inf
    for factor in (1.02, 1.05, 1.1, 1.2):
        trial = problem.time_scaled(x, factor)
        if trial[problem.end_index] >= best:
            return
        if problem.evaluate(trial).max_violation <= FEASIBILITY:
            return


def _restore(
    problem: Problem, feasible: np.ndarray, target: np.ndarray, steps: int = 8
) -> np.ndarray:
    """Bisect on the segment from a feasible point to the solver's last point.

    SQP iterates on non-smooth, simulated constraints often stop slightly infeasible;
    the furthest feasible point of the segment keeps most of their gain. Every point
    tried is recorded as usual, so ``problem.best`` holds the result.

    Returns:
        The furthest feasible point found on the segment.
    """
    lo, hi = 0.0, 1.0
    if problem.evaluate(target).max_violation <= FEASIBILITY:
        return target
    found = feasible
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        x = np.clip(feasible + mid * (target - feasible), problem.lower, problem.upper)
        if problem.evaluate(x).max_violation <= FEASIBILITY:
            lo, found = mid, x
        else:
            hi = mid
    return found


def _fd_count(grad: object) -> int:
    return int(getattr(grad, "simulations", 0))


def _perturb(problem: Problem, rng: np.random.Generator, slower: bool = False) -> np.ndarray:
    """x0 with delays and gains scaled by random factors in [0.7, 1.3].

    ``slower`` (for the search, which needs a feasible start): each task's gains times a
    factor c in [0.6, 1] and its delays times 1/c, tEnd times 1.7: a slower start that
    keeps the baseline's feasibility more often.
    """
    if not slower:
        x = problem.x0 * rng.uniform(0.7, 1.3, size=problem.n_variables)
        x[problem.end_index] = problem.x0[problem.end_index] * 1.3
        return np.clip(x, problem.lower, problem.upper)
    x = problem.x0.copy()
    factors = {task: rng.uniform(0.6, 1.0) for task in problem.mission.task_names}
    for i, name in enumerate(problem.variable_names):
        kind, _, task = name.partition(":")
        if task:
            x[i] *= factors[task] if kind in GAIN_PARAMETERS else 1.0 / factors[task]
    x[problem.end_index] = problem.x0[problem.end_index] * 1.7
    return np.clip(x, problem.lower, problem.upper)


#: Binding constraints: the trial moves, as a fraction of the way to a time's bound and
#: as a factor on the gains.
BINDING_TIME_STEP = 0.05
BINDING_GAIN_FACTOR = 1.1


def binding_constraints(
    problem: Problem, x: np.ndarray, evaluator: ParallelEvaluator | None = None
) -> dict[str, dict[str, str]]:
    """What stops each task's entry, removal and gains from moving further, at x.

    For each task, one trial per move: its entry (delay) and its removal (duration) a
    little earlier (:data:`BINDING_TIME_STEP` of the way to the bound, at least one Euler
    step), its free gains λI, λF, β together ×:data:`BINDING_GAIN_FACTOR`. The answer
    is the bound the variable sits on, else the constraint that the trial breaks most
    (scaled, margins included), else ``free`` (the move holds: the optimizer stopped
    short). The trials of all tasks run together in the evaluator's workers.

    Returns:
        ``{task: {"entry": ..., "removal": ..., "gains": ...}}``.
    """
    evaluator = evaluator or ParallelEvaluator(1)
    names = problem.variable_names
    x = np.asarray(x, dtype=float)
    trials: list[np.ndarray] = []
    slots: list[tuple[str, str]] = []
    out: dict[str, dict[str, str]] = {t: {} for t in problem.mission.task_names}
    for task in problem.mission.task_names:
        for move, kinds in (("entry", ("dtI", "tI")), ("removal", ("dtF", "tF"))):
            i = next((names.index(f"{k}:{task}") for k in kinds if f"{k}:{task}" in names), None)
            if i is None:
                out[task][move] = "fixed"
                continue
            room = x[i] - problem.lower[i]
            if room <= max(SEARCH_RESOLUTION, problem.dt) / 2:
                out[task][move] = f"its bound ({names[i]} ≥ {problem.lower[i]:g})"
                continue
            step = min(room, max(BINDING_TIME_STEP * room, problem.dt))
            trials.append(_with(x, i, x[i] - step))
            slots.append((task, move))
        ids = [names.index(f"{g}:{task}") for g in GAIN_PARAMETERS if f"{g}:{task}" in names]
        trial = x.copy()
        trial[ids] = np.clip(x[ids] * BINDING_GAIN_FACTOR, problem.lower[ids], problem.upper[ids])
        if not ids:
            out[task]["gains"] = "fixed"
        elif np.array_equal(trial, x):
            out[task]["gains"] = "the gain bounds (λ·dt ≤ 0.1, β ≤ 1e4)"
        else:
            trials.append(trial)
            slots.append((task, "gains"))
    gs = evaluator.g(problem, trials) if trials else []
    for (task, move), g in zip(slots, gs, strict=True):
        worst = int(np.argmax(g)) if g.size else -1
        out[task][move] = (
            problem.constraint_names[worst] if worst >= 0 and g[worst] > FEASIBILITY else "free"
        )
    return out
