"""Building problem (7): :func:`build_problem` for a mission, :func:`with_scenes` for K worlds.

The objective is tEnd itself, given implicitly by the constraints tF_i ≤ tEnd (7e), not as
a non-smooth max. Constraints: sequencing (6), (8)–(10), robot (11) aggregated and per
task; (14)–(15) are bounds. Every constraint is scaled by its magnitude at x0 ("Technical
aspects").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from sotseq.constraints.evaluate import Constraint, ConstraintFamily
from sotseq.errors import SotseqError
from sotseq.mission.model import GAIN_PARAMETERS, Mission
from sotseq.optimization.evaluation import (
    SampledCollisions,
    raw_values,
    scene_prefix,
    world_dependent,
)
from sotseq.optimization.problem import TIMINGS, Problem, parameter_layout, parameters
from sotseq.schedule.model import Schedule
from sotseq.simulation import get_simulator
from sotseq.simulation.baseline import sequential_baseline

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
#: Extra distance kept on sampled collision constraints [m].
SAMPLING_ALLOWANCE = 0.0015
#: Natural magnitude of each constraint unit, the floor of the scaling ("s": in dt).
_UNIT_FLOORS = {"s": 1.0, "rad": 1e-2, "ratio": 1e-2, "m": 1e-2, "1/s": 1e-1}
#: The robot constraints whose value moves with the Euler step (besides task errors).
_STEP_SENSITIVE = (
    ConstraintFamily.VELOCITY_LIMITS,
    ConstraintFamily.ACCELERATION_LIMITS,
    ConstraintFamily.TORQUE_LIMITS,
    ConstraintFamily.COLLISION,
    ConstraintFamily.GRASP_GAP,
)


def _step_sensitive(c: Constraint) -> bool:
    """Whether a constraint's value moves with the Euler step (it gets the margin)."""
    return c.unit == "error" or c.family in _STEP_SENSITIVE


def _start(
    mission: Mission, dt: float, simulator: str, start: Schedule | None, time_scale: float
) -> Schedule:
    """The start schedule (default: the sequential baseline), times × ``time_scale``."""
    if not time_scale > 0:
        raise SotseqError(f"time_scale must be > 0, got {time_scale}")
    sched = start if start is not None else sequential_baseline(mission, dt, simulator=simulator)
    if time_scale != 1.0:
        sched = sched.with_times(
            sched.entry * time_scale, sched.removal * time_scale, sched.end * time_scale
        )
    return sched


def gain_bound(dt: float) -> float:
    """The largest λI, λF of problem (7) at step dt [1/s]: the gain bound and λ·dt ≤ 0.1."""
    return min(GAIN_BOUNDS[1], MAX_GAIN_STEP / dt)


def _bounds(n: int, timing: str, dt: float, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the 5n + 1 parameters: (14)–(15), the gain bounds, the horizon."""
    lo = np.zeros(5 * n + 1)
    hi = np.full(5 * n + 1, np.inf)
    horizon = TIME_BOUND_FACTOR * duration
    hi[:-1:5] = hi[1:-1:5] = hi[-1] = horizon  # times and delays
    for k in range(n):
        lo[5 * k + 1] = MIN_DURATION if timing == "relative" else 0.0
        lo[5 * k + 2 : 5 * k + 4] = GAIN_BOUNDS[0]
        hi[5 * k + 2 : 5 * k + 4] = gain_bound(dt)
        lo[5 * k + 4], hi[5 * k + 4] = BETA_BOUNDS
    return lo, hi


def _free(mission: Mission) -> np.ndarray:
    """Indices of the parameters that the mission's ``fixed:`` fields leave free."""
    slots = {"entry": 0, "removal": 1, **{g: 2 + i for i, g in enumerate(GAIN_PARAMETERS)}}
    fixed = {5 * k + slots[param] for k, t in enumerate(mission.tasks) for param in t.fixed}
    return np.array([i for i in range(5 * len(mission.tasks) + 1) if i not in fixed], dtype=int)


def _scales(cons: list[Constraint], dt: float, floor: float) -> np.ndarray:
    """Each constraint's magnitude at x0, floored at ``floor`` × its natural magnitude."""
    floors = [
        c.natural_scale
        if c.natural_scale is not None
        else _UNIT_FLOORS.get(c.unit, 1.0) * (dt if c.unit == "s" else 1.0)
        for c in cons
    ]
    return np.maximum(np.abs([c.value for c in cons]), floor * np.array(floors))


def _margins(cons: list[Constraint], margin: float, scale: np.ndarray) -> np.ndarray:
    """The margin of each scaled constraint: ``margin`` where the Euler step moves it.

    Collisions are sampled every COLLISION_PERIOD inside the optimization: they keep a
    distance allowance for what happens between samples.
    """
    margins = np.array([margin if _step_sensitive(c) else 0.0 for c in cons])
    allowance = [
        SAMPLING_ALLOWANCE if c.family is ConstraintFamily.COLLISION else 0.0 for c in cons
    ]
    return margins + np.array(allowance) / scale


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
    sched = _start(mission, dt, simulator, start, time_scale)
    lo, hi = _bounds(len(mission.tasks), timing, dt, sched.duration)
    start_parameters = np.clip(parameters(mission, sched, timing), lo, hi)
    free = _free(mission)
    layout = parameter_layout(mission, timing)
    problem = Problem(
        mission=mission,
        timing=timing,
        variables=tuple(layout[i] for i in free),
        lower=lo[free],
        upper=hi[free],
        x0=start_parameters[free],
        constraint_names=(),
        scale=np.ones(0),
        base_margins=np.zeros(0),
        simulator=simulator,
        margin=float(margin),
        dt=dt,
        start_parameters=start_parameters,
        free_indices=free,
    )
    result = get_simulator(simulator)(mission, problem.schedule(problem.x0), dt)
    cons = raw_values(problem, result, SampledCollisions.of(mission, dt))
    scale = _scales(cons, dt, scale_floor)
    return replace(
        problem,
        constraint_names=tuple(c.name for c in cons),
        scale=scale,
        base_margins=_margins(cons, float(margin), scale),
    )


def with_scenes(problem: Problem, missions: Sequence[Mission]) -> Problem:
    """Problem (7) imposed in each of ``missions`` as well: the scenario approach.

    Each mission is the nominal one in another world
    (:func:`sotseq.scene.perturb.apply_world`), with the same tasks, relations and
    schedule variables. A point x is simulated in the nominal mission and in every scene
    (the same schedule replayed by its instants, as ``sotseq execute --mode time`` does),
    and the world-dependent constraints of each scene (errors, limits, collisions, grasp
    gaps; not the linear ones on times and gains, which are the same everywhere) are
    stacked under the nominal ones, prefixed ``sceneK/``, each scaled by its own
    magnitude at x0 and with the margin rule of :func:`build_problem`. The search, the
    polish and the dt/5 checks then work on the stacked vector unchanged.

    Returns:
        A new problem (``problem`` itself is unchanged).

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
    names = list(problem.constraint_names[:n0])
    scale, margins = [problem.scale[:n0]], [problem.base_margins[:n0]]
    for k, scene in enumerate(scenes):
        # the names of a scene's run at x0, filtered as stacked_run filters them
        run = get_simulator(scene.simulator)(scene.mission, start, scene.dt)
        own = raw_values(scene, run, SampledCollisions.of(scene.mission, scene.dt))
        keep = [scene.constraint_names.index(c.name) for c in own if world_dependent(c)]
        names += [scene_prefix(k) + scene.constraint_names[i] for i in keep]
        scale.append(scene.scale[keep])
        margins.append(scene.base_margins[keep])
    return replace(
        problem,
        scenes=tuple(scenes),
        nominal_constraints=n0,
        constraint_names=tuple(names),
        scale=np.concatenate(scale),
        base_margins=np.concatenate(margins),
    )
