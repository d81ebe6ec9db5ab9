"""Robust schedules: problem (7) imposed on K drawn scenes (the scenario approach).

``sotseq optimize MISSION --scenarios K --perturb SPEC [--seed N]`` draws K worlds once
from the perturbation spec (:mod:`sotseq.scene.perturb`, the scene seeds of
:func:`sotseq.scene.perturb.scene_seeds`, so that ``sotseq robustness --seed N`` replays the
same scenes and any other seed gives fresh ones), turns each into a mission
(:func:`scene_missions`), and stacks each scene's constraints under the nominal ones
(:func:`~sotseq.optimization.build.with_scenes`). The schedule is replayed by its instants in
every
scene, as ``sotseq execute --mode time`` does. The dt/5 verification checks every scene
too (:func:`verify_stacked`).

Scenario approach (Calafiore & Campi 2006): for a *convex* program whose constraints are
imposed on K i.i.d. samples of the uncertainty, the solution violates the constraints
with probability at most ε, with confidence 1 − β, once K ≥ (2/ε)(ln(1/β) + d) (d the
number of decision variables). Problem (7) is not convex, and the search returns a local
solution, so that bound does not apply here; only the empirical check on fresh scenes
(``sotseq robustness`` with another seed) says how robust the result is.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from sotseq.errors import SotseqError
from sotseq.mission.model import Mission
from sotseq.optimization.evaluation import scene_prefix, world_dependent
from sotseq.optimization.margins import FINER_FACTOR
from sotseq.optimization.problem import Problem
from sotseq.optimization.verify import verify
from sotseq.scene.perturb import (
    PerturbationError,
    World,
    apply_world,
    draw_world,
    parse_perturbation,
    scene_seeds,
)
from sotseq.schedule.model import Schedule
from sotseq.simulation.result import SimulationResult

__all__ = [
    "BASELINE_SLOWDOWN",
    "check_options",
    "draw_scenes",
    "kept_scenes",
    "scene_missions",
    "unsatisfied_scenes",
    "verify_stacked",
]


#: Time factor on the sequential baseline that judges the drawn scenes: a scene where a
#: task takes longer than planned breaks the baseline replayed by its instants (its
#: removals sit at the nominal regulations), which slowing down repairs; a scene that
#: even the slowed baseline breaks is discarded (:func:`unsatisfied_scenes`).
BASELINE_SLOWDOWN = 1.5


def check_options(scenarios: int | None, perturb: str | None) -> None:
    """Reject a ``--scenarios``/``--perturb`` pair that cannot be used.

    Raises:
        SotseqError: ``--scenarios`` below 1, or one of the two options without the other.
    """
    if scenarios is not None and scenarios < 1:
        raise SotseqError(f"--scenarios must be >= 1, got {scenarios}")
    if scenarios is not None and perturb is None:
        raise SotseqError("--scenarios needs --perturb SPEC (the perturbation to draw from)")
    if perturb is not None and scenarios is None:
        raise SotseqError("--perturb needs --scenarios K (how many scenes to optimize on)")


def draw_scenes(mission: Mission, spec_text: str, k: int, seed: int = 0) -> list[World]:
    """The ``k`` worlds of a robust optimization, drawn as ``sotseq robustness`` draws them.

    Raises:
        PerturbationError: A bad spec, or one with sensing noise (the optimization's
            scenes are true worlds: a sensed pose that differs from the true one is not
            modelled by problem (7)) or a controller latency (the exact gradients
            differentiate the undelayed run).
    """
    spec = parse_perturbation(spec_text, mission)
    valid = "valid terms: position, axis, initial, saturation"
    noisy = [t.text for t in spec.terms if t.kind == "noise"]
    if noisy:
        raise PerturbationError(
            f"--scenarios does not model sensing noise ({', '.join(noisy)}); {valid}"
        )
    delayed = [t.text for t in spec.terms if t.kind == "latency"]
    if delayed:
        raise PerturbationError(
            f"--scenarios does not model controller latency ({', '.join(delayed)}): the "
            f"exact gradients differentiate the undelayed run; {valid}"
        )
    return [draw_world(spec, mission, s) for s in scene_seeds(seed, k)]


def scene_missions(mission: Mission, worlds: list[World]) -> list[Mission]:
    """Each world as a mission (objects moved, axes tilted, another initial configuration).

    An actuator ``saturation`` F becomes the velocity limit F × the mission's: a run that
    keeps it leaves the controller's saturation of ``execute`` nothing to do, so the
    scene's run is the execution's.

    A scene asks what an execution's outcome asks (:mod:`sotseq.execution.execute`): the
    mission's ``acceleration_limits`` and ``torque_limits`` are the plan's dynamics
    budget, held in the nominal world only; in a scene, torques are bounded by the URDF
    effort and accelerations are free. (With the budget in every scene, the fridge plan,
    which sits on both limits, breaks it in 5 of 5 scenes that it executes successfully.)
    """
    out = []
    for w in worlds:
        m = apply_world(mission, w)
        c = m.constraints
        if w.saturation is not None and c.velocity_scale is not None:
            c = replace(c, velocity_scale=c.velocity_scale * w.saturation)
        effort = None if c.torque_limits is None else tuple(m.robot.effort_limits.tolist())
        c = replace(c, acceleration_limits=None, torque_limits=effort)
        out.append(replace(m, constraints=c))
    return out


def unsatisfied_scenes(problem: Problem, g: np.ndarray) -> dict[int, list[str]]:
    """The scenes (0-based) of a stacked problem that g breaks, with their broken rows.

    Applied to the sequential baseline slowed down by :data:`BASELINE_SLOWDOWN` (each
    task alone in the stack, with time to spare): a scene it cannot hold, such as a can
    moved where reaching it needs a joint beyond its limit, is one that no schedule of the
    mission is likely to hold, and would make the whole robust problem infeasible.
    ``sotseq optimize --scenarios`` discards those scenes (sampling and discarding,
    Campi & Garatti 2011) and says which.
    """
    out: dict[int, list[str]] = {}
    for k in range(len(problem.scenes)):
        prefix = scene_prefix(k)
        rows = [
            name[len(prefix) :]
            for name, value in zip(problem.constraint_names, g, strict=True)
            if value > 0 and name.startswith(prefix)
        ]
        if rows:
            out[k] = rows
    return out


def kept_scenes(worlds: list[World], discarded: tuple[int, ...]) -> list[World]:
    """The drawn ``worlds`` less those at the (0-based) indices ``discarded``."""
    return [w for k, w in enumerate(worlds) if k not in discarded]


def verify_stacked(
    problem: Problem,
    schedule: Schedule,
    coarse: SimulationResult | None = None,
    factor: int = FINER_FACTOR,
) -> dict[str, Any]:
    """:func:`sotseq.optimization.verify.verify` of the nominal mission and of every scene.

    The scenes' violated constraints and fine values are named as in the stacked problem
    (``sceneK/NAME``); ``passed`` only if every scene passes; ``scenes`` lists each one's
    verdict.
    """
    record = verify(problem.mission, schedule, problem.dt, factor, coarse=coarse)
    if not problem.scenes:
        return record
    verdicts = [{"scene": 0, "passed": record["passed"], "violated": list(record["violated"])}]
    for k, scene in enumerate(problem.scenes):
        r = verify(scene.mission, schedule, problem.dt, factor)
        prefix = scene_prefix(k)
        record["violated"] += [prefix + n for n in r["violated"]]
        record["constraints"] += [
            replace(c, name=prefix + c.name) for c in r["constraints"] if world_dependent(c)
        ]
        verdicts.append({"scene": k + 1, "passed": r["passed"], "violated": r["violated"]})
    record["passed"] = not record["violated"]
    record["scenes"] = verdicts
    return record
