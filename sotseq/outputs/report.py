"""``report.html``: one self-contained, offline page for a run.

The page holds the interactive Gantt chart of the schedule (Fig. 3 of the paper: hover
a bar for its task's tI, tR, tF, eq. (5) gains λI, λF, β and binding constraint), the
task error norms ‖e_i(t)‖ (Fig. 4), the 3D replay of :mod:`sotseq.outputs.replay` (embedded as
an ``<iframe srcdoc>``), one time cursor that moves the robot and a line on both charts,
the constraint table and the run's summary numbers, with a link to the mission file.

The charts are SVG drawn by a small script shipped with the package
(``sotseq/outputs/report_page/``), with no plotting library: plotly.js alone is 4.8 MB, the
size of the whole page's budget next to the replay's meshes and animation.
"""

from __future__ import annotations

import html
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import quote

import numpy as np

from sotseq._io import atomic_path
from sotseq.constraints.evaluate import Constraint
from sotseq.mission.model import Mission
from sotseq.simulation.result import SimulationResult

__all__ = ["MAX_CURVE_POINTS", "binding_constraints", "report_data", "write_report_html"]

#: Most samples of one error curve in the page (the run's points are decimated, keeping
#: every entry and removal point).
MAX_CURVE_POINTS = 1500

# Magnitudes that make constraint values of different units comparable: the task's
# tolerance ε for an error, else one of these (times in steps dt); as in the optimizer's
# scaling (sotseq.optimization.build._UNIT_FLOORS).
_UNIT_SCALE = {"rad": 1e-2, "ratio": 1e-2, "m": 1e-2, "1/s": 1e-1}


@dataclass(frozen=True)
class Binding:
    """The constraint of a task closest to (or furthest beyond) its bound.

    Attributes:
        name: Constraint name (as in report.json).
        value: g (it holds when g ≤ 0).
        unit: Unit of ``value``.
        holds: Whether it holds.
    """

    name: str
    value: float
    unit: str
    holds: bool


def _tasks_of(constraint: Constraint, names: set[str]) -> set[str]:
    """Tasks a constraint is about: its per-task set, or the task names in its label."""
    if constraint.task is not None:
        return {constraint.task}
    label = constraint.name.split(":", 1)[-1]
    return {word for word in label.split() if word in names}


def _scaled(constraint: Constraint, dt: float) -> float:
    if constraint.natural_scale:
        scale = float(constraint.natural_scale)
    elif constraint.unit == "s":
        scale = dt
    else:
        scale = _UNIT_SCALE.get(constraint.unit, 1.0)
    return constraint.value / scale


def binding_constraints(
    mission: Mission, constraints: Sequence[Constraint], dt: float
) -> dict[str, Binding | None]:
    """Per task, its binding constraint: the largest scaled value g / s among its own.

    A task's constraints are its per-task robot reductions (joint and velocity limits,
    collisions over its time in the stack, eq. (11)) and the sequencing ones that name
    it (relations (6), (9)–(10), termination (8b), time coherence (8a), (7e), gains
    (8c)). Values of different units are compared after division by a magnitude s: the
    tolerance ε for errors, dt for times, 1e-2 rad, 1e-2 m, 1e-2 for velocity ratios and
    0.1 /s for gains. A violated constraint is therefore always the binding one.
    """
    names = set(mission.task_names)
    best: dict[str, tuple[float, Constraint]] = {}
    for c in constraints:
        if not math.isfinite(c.value):
            continue
        score = _scaled(c, dt)
        for task in _tasks_of(c, names):
            if task not in best or score > best[task][0]:
                best[task] = (score, c)
    out: dict[str, Binding | None] = {}
    for name in mission.task_names:
        if name in best:
            c = best[name][1]
            out[name] = Binding(c.name, float(c.value), c.unit, c.holds)
        else:
            out[name] = None
    return out


def _curve_indices(result: SimulationResult, limit: int) -> np.ndarray:
    """Points kept on the error curves: evenly spread ones plus every event point."""
    n = int(result.t.size)
    if n <= limit:
        return np.arange(n)
    even = np.round(np.linspace(0, n - 1, limit)).astype(int)
    events = np.concatenate([result.entry_index, result.removal_index]).astype(int)
    events = events[(events >= 0) & (events < n)]
    # a task's error is drawn from its entry to its removal: keep both sides of each event
    return np.unique(np.concatenate([even, events, np.clip(events - 1, 0, n - 1)]))


def _number(value: float, digits: int = 5) -> float | None:
    """A finite float rounded to ``digits`` significant digits, or None."""
    if not math.isfinite(value):
        return None
    return float(f"{value:.{digits}g}")


def _summary_rows(
    result: SimulationResult, report: Mapping[str, Any], constraints: Sequence[Constraint]
) -> list[list[str]]:
    """The run's numbers as (label, text) rows."""
    held = sum(c.holds for c in constraints)
    rows = [
        ["duration", f"{result.duration:.3f} s"],
        ["step dt", f"{result.dt:g} s"],
        ["points", str(result.t.size)],
        ["constraints holding", f"{held} / {len(constraints)}"],
    ]
    violated = [c.name for c in constraints if not c.holds]
    if violated:
        rows.append(["violated", ", ".join(violated)])
    for key in ("schedule_kind", "simulator"):
        if key in report:
            rows.append([key.replace("_", " "), str(report[key])])
    if "simulation_wall_time" in report:
        rows.append(["simulation wall time", f"{report['simulation_wall_time']:.2f} s"])
    opt = report.get("optimization")
    if isinstance(opt, Mapping):
        for key, label, fmt in (
            ("baseline_duration", "baseline duration", "{:.3f} s"),
            ("optimized_duration", "optimized duration", "{:.3f} s"),
            ("ratio", "ratio to the baseline", "{:.3f}"),
            ("parameters", "parameters", "{}"),
            ("constraints", "constraints of problem (7)", "{}"),
            ("iterations", "iterations", "{}"),
            ("simulations", "simulations", "{}"),
            ("method", "method", "{}"),
            ("status", "solver status", "{}"),
            ("optimization_wall_time", "optimization wall time", "{:.1f} s"),
            ("verification_wall_time", "verification wall time", "{:.1f} s"),
        ):
            if key in opt and opt[key] is not None:
                rows.append([label, fmt.format(opt[key])])
        if "verified" in opt:
            rows.append(["verification at dt/5", "passed" if opt["verified"] else "FAILED"])
    return rows


def _mission_link(mission: Mission, out: Path) -> dict[str, str] | None:
    """Relative link from the run folder to the mission file, and its absolute path."""
    if mission.source is None:
        return None
    source = Path(mission.source).resolve()
    try:
        rel = os.path.relpath(source, out.resolve())
    except ValueError:  # another drive (Windows)
        return {"href": source.as_uri(), "path": str(source)}
    return {"href": quote(Path(rel).as_posix()), "path": str(source)}


def report_data(
    mission: Mission,
    result: SimulationResult,
    constraints: Sequence[Constraint],
    report: Mapping[str, Any],
    out: Path,
    title: str = "",
) -> dict[str, Any]:
    """Everything the page draws, as JSON-ready data."""
    sched = result.schedule
    binding = binding_constraints(mission, constraints, result.dt)
    tasks = []
    for k, spec in enumerate(mission.tasks):
        reg = float(result.regulation[k])
        regulated = math.isfinite(reg) and reg <= float(sched.removal[k])
        b = binding[spec.name]
        tasks.append(
            {
                "name": spec.name,
                "type": spec.type,
                "group": spec.group,
                "priority": spec.priority,
                "optional": spec.optional,
                "tolerance": spec.tolerance,
                "tI": float(sched.entry[k]),
                "tR": reg if regulated else None,
                "tF": float(sched.removal[k]),
                "lambda_i": float(sched.lambda_i[k]),
                "lambda_f": float(sched.lambda_f[k]),
                "beta": float(sched.beta[k]),
                "binding": None if b is None else vars(b),
            }
        )
    keep = _curve_indices(result, MAX_CURVE_POINTS)
    errors = [
        [_number(float(result.errors[p, k]), 4) if result.active[p, k] else None for p in keep]
        for k in range(len(mission.tasks))
    ]
    return {
        "title": title or mission.name,
        "mission": mission.name,
        "mission_file": _mission_link(mission, out),
        "duration": float(result.duration),
        "tasks": tasks,
        "relations": [
            {"before": r.before, "after": r.after, "type": r.type} for r in mission.relations
        ],
        "curves": {"t": [_number(float(t), 7) for t in result.t[keep]], "errors": errors},
        "constraints": [
            {
                "name": c.name,
                "kind": c.kind,
                "task": c.task,
                "value": _number(c.value, 6),
                "unit": c.unit,
                "holds": c.holds,
            }
            for c in constraints
        ],
        "summary": _summary_rows(result, report, constraints),
    }


def _asset(name: str) -> str:
    return (resources.files("sotseq.outputs") / "report_page" / name).read_text(encoding="utf-8")


def _script_json(data: Any) -> str:
    """JSON that is safe inside a ``<script>`` element."""
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _srcdoc(page: str) -> str:
    """An HTML document as the value of a double-quoted ``srcdoc`` attribute."""
    return page.replace("&", "&amp;").replace('"', "&quot;")


def report_page(data: Mapping[str, Any], replay: str | None) -> str:
    """The HTML of ``report.html`` for :func:`report_data` and a replay page (or None)."""
    title = html.escape(str(data["title"]))
    frame = (
        f'<iframe id="replay" title="3D replay" srcdoc="{_srcdoc(replay)}"></iframe>'
        if replay is not None
        else '<p id="replay-missing">no 3D replay for this run</p>'
    )
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{title}</title>\n<style>\n{_asset('report.css')}</style>\n</head>\n<body>\n"
        f'<header><h1>{title}</h1><p id="mission-link"></p></header>\n'
        '<div id="cursor-bar"><button id="play" type="button">play</button>'
        '<input id="cursor" type="range" min="0" step="any" value="0" '
        'aria-label="time cursor"><output id="cursor-time">0.000 s</output></div>\n'
        '<main>\n<section id="charts">\n'
        '<h2>Schedule (Fig. 3)</h2><div id="gantt" class="chart"></div>\n'
        "<h2>Task errors ‖e<sub>i</sub>(t)‖ (Fig. 4) "
        '<label class="option"><input id="log-scale" type="checkbox"> log scale</label></h2>'
        '<div id="errors" class="chart"></div>\n'
        '</section>\n<section id="side">\n'
        f'<h2>3D replay</h2>\n<div id="replay-box">{frame}</div>\n'
        '<h2>Summary</h2><table id="summary"></table>\n'
        "</section>\n</main>\n"
        '<section id="constraints-section"><h2>Constraints (g ≤ 0 holds) '
        '<label class="option"><input id="per-task" type="checkbox"> per-task rows</label>'
        '</h2><table id="constraints"></table></section>\n'
        '<div id="tooltip" role="tooltip" hidden></div>\n'
        f'<script type="application/json" id="sotseq-data">{_script_json(data)}</script>\n'
        f"<script>\n{_asset('report.js')}</script>\n</body>\n</html>\n"
    )


def write_report_html(
    out: str | os.PathLike[str],
    mission: Mission,
    result: SimulationResult,
    constraints: Sequence[Constraint],
    report: Mapping[str, Any],
    *,
    title: str = "",
    replay: str | None = None,
) -> Path:
    """Write ``out/report.html`` (atomically) and return its path.

    Args:
        out: The run folder (where report.json, schedule.json... are).
        mission: The mission that was run.
        result: The run.
        constraints: Its constraint values (the table of report.json).
        report: The content of report.json: its optimization summary, simulator and
            wall times, when there are some, join the summary table.
        title: Title of the page (default: the mission's name).
        replay: HTML of the 3D replay (:func:`sotseq.outputs.replay.replay_page`) to embed, or
            None for none.
    """
    folder = Path(out)
    data = report_data(mission, result, constraints, report, folder, title)
    dest = folder / "report.html"
    with atomic_path(dest) as tmp:
        tmp.write_text(report_page(data, replay), encoding="utf-8")
    return dest
