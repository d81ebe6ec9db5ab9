"""Verification of a schedule by re-simulation at a finer step.

An optimized schedule sits on its constraints, so it can be an artefact of the Euler
step. :func:`verify` re-simulates it with the reference simulator at dt / factor and
checks that every constraint still holds and every main task still reaches its tolerance
before its removal.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.evaluate import ConstraintFamily, evaluate_constraints
from sotseq.mission.model import Mission
from sotseq.optimization.margins import FINER_FACTOR
from sotseq.schedule.model import Schedule
from sotseq.simulation.reference import simulate
from sotseq.simulation.result import SimulationResult


def completion_time(mission: Mission, result: SimulationResult) -> float:
    """When the last main task is regulated [s] (NaN if one never is)."""
    main = [k for k, t in enumerate(mission.tasks) if not t.optional]
    regs = result.regulation[main] if main else np.array([result.duration])
    return float(np.max(regs)) if np.all(np.isfinite(regs)) else float("nan")


def verify(
    mission: Mission,
    schedule: Schedule,
    dt: float | None = None,
    factor: int = FINER_FACTOR,
    coarse: SimulationResult | None = None,
) -> dict[str, Any]:
    """Re-simulate ``schedule`` with the reference simulator at dt / ``factor``.

    Args:
        mission: The mission.
        schedule: The schedule to check.
        dt: The step it was optimized at (default: the mission's).
        factor: Refinement factor.
        coarse: The run at dt, to report how much the regulation times move.

    Returns:
        A record: ``passed``, the step, violated constraint names, whether the main tasks
        reach their tolerance before removal, durations and their change, and the
        constraint values at the fine step under ``constraints`` (remove it for JSON).
    """
    dt = float(dt if dt is not None else mission.dt)
    fine_dt = dt / factor
    fine = simulate(mission, schedule, fine_dt)
    cons = evaluate_constraints(mission, fine, FastCollisionModel(mission))  # exact, culled
    violated = [c.name for c in cons if not c.holds]
    termination = [c for c in cons if c.family is ConstraintFamily.TERMINATION]
    record: dict[str, Any] = {
        "dt": fine_dt,
        "factor": factor,
        "passed": not violated,
        "violated": violated,
        "worst": max(((c.name, c.value) for c in cons), key=lambda nv: nv[1])[0] if cons else None,
        "main_tasks_regulated_before_removal": all(c.holds for c in termination),
        "duration": schedule.duration,
        "completion_time": completion_time(mission, fine),
        "constraints": cons,
    }
    if coarse is not None:
        coarse_done = completion_time(mission, coarse)
        record["completion_time_at_dt"] = coarse_done
        record["completion_time_change"] = record["completion_time"] - coarse_done
        both = np.isfinite(fine.regulation) & np.isfinite(coarse.regulation)
        record["largest_regulation_shift"] = (
            float(np.max(np.abs(fine.regulation[both] - coarse.regulation[both])))
            if np.any(both)
            else 0.0
        )
    return record
