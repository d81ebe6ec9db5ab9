"""What stops each task from moving further at a solution: its binding constraints."""

from __future__ import annotations

import numpy as np

from sotseq.optimization.evaluation import FEASIBILITY
from sotseq.optimization.moves import SEARCH_RESOLUTION, with_value
from sotseq.optimization.parallel import ParallelEvaluator
from sotseq.optimization.problem import GAIN_KINDS, VariableKind
from sotseq.optimization.workspace import Workspace

#: Binding constraints: the trial moves, as a fraction of the way to a time's bound and
#: as a factor on the gains.
BINDING_TIME_STEP = 0.05
BINDING_GAIN_FACTOR = 1.1
_TIME_MOVES = (("entry", VariableKind.ENTRY), ("removal", VariableKind.REMOVAL))


def binding_constraints(
    ws: Workspace, x: np.ndarray, evaluator: ParallelEvaluator | None = None
) -> dict[str, dict[str, str]]:
    """What stops each task's entry, removal and gains from moving further, at x.

    For each task, one trial per move: its entry (delay) and its removal (duration) a
    little earlier (:data:`BINDING_TIME_STEP` of the way to the bound, at least one Euler
    step), its free gains λI, λF, β together ×:data:`BINDING_GAIN_FACTOR`. The answer
    is the bound the variable sits on, else the constraint that the trial breaks most
    (scaled, with the margins of ``ws``), else ``free`` (the move holds: the optimizer
    stopped short). The trials of all tasks run together in the evaluator's workers.

    Returns:
        ``{task: {"entry": ..., "removal": ..., "gains": ...}}``.
    """
    problem = ws.problem
    evaluator = evaluator or ParallelEvaluator(1)
    x = np.asarray(x, dtype=float)
    trials: list[np.ndarray] = []
    slots: list[tuple[str, str]] = []
    out: dict[str, dict[str, str]] = {t: {} for t in problem.mission.task_names}
    for task in problem.mission.task_names:
        for move, kind in _TIME_MOVES:
            i = problem.index(kind, task)
            if i < 0:
                out[task][move] = "fixed"
                continue
            room = x[i] - problem.lower[i]
            if room <= max(SEARCH_RESOLUTION, problem.dt) / 2:
                out[task][move] = f"its bound ({problem.variables[i].name} ≥ {problem.lower[i]:g})"
                continue
            step = min(room, max(BINDING_TIME_STEP * room, problem.dt))
            trials.append(with_value(x, i, x[i] - step))
            slots.append((task, move))
        ids = [i for i in (problem.index(k, task) for k in GAIN_KINDS) if i >= 0]
        trial = x.copy()
        trial[ids] = np.clip(x[ids] * BINDING_GAIN_FACTOR, problem.lower[ids], problem.upper[ids])
        if not ids:
            out[task]["gains"] = "fixed"
        elif np.array_equal(trial, x):
            out[task]["gains"] = "the gain bounds (λ·dt ≤ 0.1, β ≤ 1e4)"
        else:
            trials.append(trial)
            slots.append((task, "gains"))
    gs = evaluator.g(ws, trials) if trials else []
    for (task, move), g in zip(slots, gs, strict=True):
        worst = int(np.argmax(g)) if g.size else -1
        out[task][move] = (
            problem.constraint_names[worst] if worst >= 0 and g[worst] > FEASIBILITY else "free"
        )
    return out
