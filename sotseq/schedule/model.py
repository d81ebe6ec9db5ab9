"""Schedules: each task's entry and removal times and its gains.

Two parameterizations, as in the paper: absolute times (tI, tF), and the relative
delays (dtI, dtF) of eqs. (12)–(13):

    tI_i = max(max_{(j,i)∈S_II} tI_j, max_{(j,i)∈S_FI} tF_j) + dtI_i,   tF_i = tI_i + dtF_i.
"""

from __future__ import annotations

import json
import os
from collections.abc import Collection, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sotseq._io import read_text_limited
from sotseq.control.gain import AdaptiveGain
from sotseq.errors import ScheduleError, SotseqError
from sotseq.limits import MAX_DEPTH, MAX_MAGNITUDE, check_points, finite
from sotseq.mission.model import Mission


@dataclass(frozen=True)
class Schedule:
    """Absolute schedule of a mission's tasks, in the mission's task order.

    Attributes:
        entry: tI per task [s].
        removal: tF per task [s].
        lambda_i: λI per task [1/s].
        lambda_f: λF per task [1/s].
        beta: β per task.
        end: tEnd [s]; the run lasts max(tEnd, max tF).
    """

    entry: np.ndarray
    removal: np.ndarray
    lambda_i: np.ndarray
    lambda_f: np.ndarray
    beta: np.ndarray
    end: float

    @property
    def duration(self) -> float:
        """Length of the run, max(tEnd, max tF) [s]."""
        return float(max(self.end, float(np.max(self.removal))))

    def gain(self, i: int) -> AdaptiveGain:
        """Gain of task ``i`` (validated, eq. 5)."""
        return AdaptiveGain(float(self.lambda_i[i]), float(self.lambda_f[i]), float(self.beta[i]))

    def with_times(
        self, entry: np.ndarray, removal: np.ndarray, end: float | None = None
    ) -> Schedule:
        """The same gains with other times."""
        return replace(
            self,
            entry=np.asarray(entry, float),
            removal=np.asarray(removal, float),
            end=float(np.max(removal)) if end is None else float(end),
        )


def mission_gains(mission: Mission) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """λI, λF and β of every task, as the mission file gives them (eq. 5)."""
    return (
        np.array([t.gain.lambda_i for t in mission.tasks]),
        np.array([t.gain.lambda_f for t in mission.tasks]),
        np.array([t.gain.beta for t in mission.tasks]),
    )


def mission_schedule(mission: Mission) -> Schedule:
    """The schedule written in the mission file (``schedule:`` of every task).

    Raises:
        ScheduleError: A task has no schedule; the message names them.
    """
    missing = [t.name for t in mission.tasks if t.entry is None or t.removal is None]
    if missing:
        raise ScheduleError(
            f"tasks without a schedule: {', '.join(missing)}; give each one "
            "'schedule: {entry, removal}', pass --schedule, or run 'sotseq baseline'"
        )
    entry = np.array([t.entry for t in mission.tasks], dtype=float)
    removal = np.array([t.removal for t in mission.tasks], dtype=float)
    li, lf, beta = mission_gains(mission)
    end = mission.end if mission.end is not None else float(np.max(removal))
    return Schedule(entry, removal, li, lf, beta, float(end))


def predecessors(mission: Mission) -> list[tuple[list[int], list[int]]]:
    """Per task, the indices of its S_II and S_FI predecessors (eq. 12)."""
    idx = {n: k for k, n in enumerate(mission.task_names)}
    out: list[tuple[list[int], list[int]]] = [([], []) for _ in mission.tasks]
    for r in mission.relations:
        if r.type == "begin-begin":
            out[idx[r.after]][0].append(idx[r.before])
        elif r.type == "end-begin":
            out[idx[r.after]][1].append(idx[r.before])
    return out


def topological_order(mission: Mission) -> list[int]:
    """Task indices in an order consistent with every relation (ties: priority order).

    A relation i → j puts i before j, whatever its type.
    """
    n = len(mission.tasks)
    idx = {name: k for k, name in enumerate(mission.task_names)}
    succ: list[set[int]] = [set() for _ in range(n)]
    indeg = [0] * n
    for r in mission.relations:
        a, b = idx[r.before], idx[r.after]
        if b not in succ[a]:
            succ[a].add(b)
            indeg[b] += 1
    ready = [k for k in range(n) if indeg[k] == 0]
    order: list[int] = []
    while ready:
        ready.sort()
        k = ready.pop(0)
        order.append(k)
        for s in sorted(succ[k]):
            indeg[s] -= 1
            if indeg[s] == 0:
                ready.append(s)
    if len(order) != n:
        raise ScheduleError("the relations form a cycle: no sequential order exists")
    return order


def dependency_order(deps: Sequence[Collection[int]]) -> list[int] | None:
    """Indices with each one's dependencies ``deps[k]`` first; None if they form a cycle.

    Passes over the indices in order, taking every index whose dependencies are taken.
    """
    done: list[int] = []
    seen: set[int] = set()
    pending = list(range(len(deps)))
    while pending:
        progress = False
        for k in list(pending):
            if all(p in seen for p in deps[k]):
                done.append(k)
                seen.add(k)
                pending.remove(k)
                progress = True
        if not progress:
            return None
    return done


def relative_order(mission: Mission) -> list[int]:
    """The order in which eq. (12) can be evaluated: every task after its predecessors.

    The predecessors of a task are those of its begin-begin and end-begin relations
    (:func:`predecessors`).

    Raises:
        ScheduleError: The relations form a cycle.
    """
    order = dependency_order([entry + removal for entry, removal in predecessors(mission)])
    if order is None:
        raise ScheduleError("begin-begin/end-begin relations form a cycle")
    return order


def from_relative(
    mission: Mission,
    delay_entry: np.ndarray,
    delay_removal: np.ndarray,
    lambda_i: np.ndarray,
    lambda_f: np.ndarray,
    beta: np.ndarray,
    end: float,
) -> Schedule:
    """Absolute schedule from the relative delays, eqs. (12)–(13)."""
    preds = predecessors(mission)
    n = len(mission.tasks)
    entry, removal = np.zeros(n), np.zeros(n)
    for k in relative_order(mission):
        start = max(
            [entry[j] for j in preds[k][0]] + [removal[j] for j in preds[k][1]], default=0.0
        )
        entry[k] = start + delay_entry[k]
        removal[k] = entry[k] + delay_removal[k]
    return Schedule(
        entry,
        removal,
        np.asarray(lambda_i, float),
        np.asarray(lambda_f, float),
        np.asarray(beta, float),
        float(end),
    )


def to_relative(mission: Mission, schedule: Schedule) -> tuple[np.ndarray, np.ndarray]:
    """Relative delays (dtI, dtF) of an absolute schedule, inverse of :func:`from_relative`.

    A task that enters before the latest of its predecessors gets a negative dtI, which
    violates eq. (14); such a schedule is not representable with non-negative delays.
    """
    preds = predecessors(mission)
    d_entry = np.zeros(len(mission.tasks))
    for k in range(len(mission.tasks)):
        start = max(
            [schedule.entry[j] for j in preds[k][0]] + [schedule.removal[j] for j in preds[k][1]],
            default=0.0,
        )
        d_entry[k] = schedule.entry[k] - start
    return d_entry, schedule.removal - schedule.entry


# -- JSON ---------------------------------------------------------------------------------


def schedule_to_dict(
    mission: Mission,
    schedule: Schedule,
    regulation: np.ndarray | None = None,
    dt: float | None = None,
    **extra: Any,
) -> dict[str, Any]:
    """The ``schedule.json`` content (see ``docs/mission-format.md``)."""
    tasks = []
    for k, spec in enumerate(mission.tasks):
        reg = None if regulation is None or not np.isfinite(regulation[k]) else float(regulation[k])
        tasks.append(
            {
                "name": spec.name,
                "entry": float(schedule.entry[k]),
                "removal": float(schedule.removal[k]),
                "regulation": reg,
                "lambda_i": float(schedule.lambda_i[k]),
                "lambda_f": float(schedule.lambda_f[k]),
                "beta": float(schedule.beta[k]),
                "priority": spec.priority,
            }
        )
    out: dict[str, Any] = {
        "mission": mission.name,
        "duration": schedule.duration,
        "end": schedule.end,
        "dt": float(dt if dt else mission.dt),
        "tasks": tasks,
    }
    out.update(extra)
    return out


def load_schedule(mission: Mission, path: str | os.PathLike[str]) -> Schedule:
    """Read a ``schedule.json`` written by ``simulate``, ``baseline`` or ``optimize``.

    Raises:
        ScheduleError: Unreadable file, missing field, or tasks that do not match.
    """
    path = Path(path)
    try:
        text = read_text_limited(path)
    except SotseqError as exc:
        raise ScheduleError(str(exc)) from exc
    try:
        data = json.loads(text, parse_constant=_no_constant, object_pairs_hook=_unique_keys)
    except json.JSONDecodeError as exc:
        raise ScheduleError(f"{path}: malformed JSON at line {exc.lineno}: {exc.msg}") from exc
    except (ValueError, RecursionError) as exc:  # NaN/Infinity, a key twice, too deep
        raise ScheduleError(f"{path}: malformed JSON: {exc}") from exc
    if _depth(data) > MAX_DEPTH:
        raise ScheduleError(f"{path}: nested deeper than {MAX_DEPTH} levels (limit)")
    return schedule_from_dict(mission, data, str(path))


def _no_constant(name: str) -> None:
    raise ValueError(f"{name} is not a number; every time and gain must be finite")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise ValueError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _depth(data: Any) -> int:
    """Nesting depth of parsed JSON, iteratively (no recursion limit)."""
    deepest, todo = 0, [(data, 1)]
    while todo:
        item, d = todo.pop()
        if isinstance(item, dict | list):
            deepest = max(deepest, d)
            if d <= MAX_DEPTH:
                todo.extend((v, d + 1) for v in (item.values() if isinstance(item, dict) else item))
    return deepest


def schedule_from_dict(mission: Mission, data: Any, where: str = "schedule") -> Schedule:
    """Validate a parsed ``schedule.json`` against its mission.

    Every time and gain must be a finite number, and the run it describes must fit
    :data:`sotseq.limits.MAX_POINTS` at the mission's step.
    """
    if not isinstance(data, dict) or not isinstance(data.get("tasks"), list):
        raise ScheduleError(f"{where}: must be an object with a 'tasks' list")
    if "mission" in data and data["mission"] != mission.name:
        shown = data["mission"] if isinstance(data["mission"], str) else type(data["mission"])
        raise ScheduleError(
            f"{where}: field 'mission': a schedule of mission '{shown}', not of '{mission.name}'"
        )
    by_name = {}
    for k, t in enumerate(data["tasks"]):
        if not isinstance(t, dict) or not isinstance(t.get("name"), str):
            raise ScheduleError(f"{where}: tasks[{k}] must be an object with a 'name' string")
        if t["name"] in by_name:
            raise ScheduleError(f"{where}: tasks[{k}]: task '{t['name']}' is listed twice")
        by_name[t["name"]] = t
    names = mission.task_names
    unknown = sorted(set(by_name) - set(names))
    missing = [n for n in names if n not in by_name]
    if unknown or missing:
        raise ScheduleError(
            f"{where}: tasks do not match mission '{mission.name}': "
            f"unknown {unknown or '[]'}, missing {missing or '[]'}; "
            f"valid: {', '.join(names)}"
        )
    cols: dict[str, list[float]] = {
        k: [] for k in ("entry", "removal", "lambda_i", "lambda_f", "beta")
    }
    for n in names:
        for key, col in cols.items():
            value = finite(by_name[n].get(key))
            if value is None:
                raise ScheduleError(
                    f"{where}: task '{n}' field '{key}' must be a number, finite and "
                    f"|x| <= {MAX_MAGNITUDE:g}, got {str(by_name[n].get(key))[:40]}"
                )
            col.append(value)
    arr = {k: np.array(v) for k, v in cols.items()}
    raw_end = data.get("end", data.get("duration"))
    end = finite(raw_end) if raw_end is not None else float(np.max(arr["removal"]))
    if end is None:
        raise ScheduleError(
            f"{where}: field 'end' must be a number, finite and |x| <= {MAX_MAGNITUDE:g}, "
            f"got {str(raw_end)[:40]}"
        )
    sched = Schedule(
        arr["entry"], arr["removal"], arr["lambda_i"], arr["lambda_f"], arr["beta"], end
    )
    for k, n in enumerate(names):
        if not sched.removal[k] > sched.entry[k] >= 0:
            raise ScheduleError(f"{where}: task '{n}' needs 0 <= entry < removal, eq. (8a)")
        try:
            sched.gain(k)
        except SotseqError as exc:
            raise ScheduleError(f"{where}: task '{n}': {exc}") from exc
    last = int(np.argmax(sched.removal))
    field = "end" if sched.end >= sched.removal[last] else f"task '{names[last]}' field 'removal'"
    try:
        check_points(sched.duration, mission.dt, f"{where}: {field}")
    except SotseqError as exc:
        raise ScheduleError(str(exc)) from exc
    return sched
