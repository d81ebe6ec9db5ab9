"""Figures of a task schedule and of its execution (Figs. 3 and 4 of the paper).

:func:`plot_gantt` draws the schedule: one row per task, its achievement period
[tI, tR] in a dark colour and its presence in the Stack of Tasks [tR, tF] in a light
one, with the temporal relations of eq. (6) drawn as arrows between event instants.
:func:`plot_errors` draws the error norm ‖e_i(t)‖ of every task while it is in the
stack, one panel per group of tasks, with its tolerance ε_i. :func:`plot_dynamics` draws the
velocity, acceleration and torque of the most loaded joints against their limits.

Both build a :class:`matplotlib.figure.Figure` directly on the Agg canvas (no pyplot,
so no global state survives a call) and write the file atomically.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch, Patch

from sotseq._io import atomic_path
from sotseq.errors import SotseqError, format_choices

__all__ = ["RELATION_TYPES", "GanttRow", "plot_dynamics", "plot_errors", "plot_gantt"]

#: Temporal relation types of eq. (6): name → (event of ``before``, event of ``after``),
#: events being "I" (entry tI), "R" (regulation tR) and "F" (removal tF). A relation
#: ``(before, after, type)`` states t^{event}_{before} ≤ t^{event}_{after}.
RELATION_TYPES: dict[str, tuple[str, str]] = {
    "begin-begin": ("I", "I"),  # eq. (6a)
    "regulated-begin": ("R", "I"),  # eq. (6b)
    "regulated-end": ("R", "F"),  # eq. (6c)
    "end-begin": ("F", "I"),  # eq. (6d)
    "end-end": ("F", "F"),  # eq. (6e)
}

# Colours of Fig. 3: red/yellow for main tasks, dark blue/cyan for optional ones.
_MAIN_DARK, _MAIN_LIGHT = "#b22222", "#f5d547"
_OPT_DARK, _OPT_LIGHT = "#1f3f8f", "#7fd6ef"
_RELATION_STYLE: dict[str, tuple[str, str]] = {  # type → (colour, short label)
    "begin-begin": ("#c51b7d", "tI → tI"),
    "regulated-begin": ("#1a9850", "tR → tI"),
    "regulated-end": ("#7b3294", "tR → tF"),
    "end-begin": ("#111111", "tF → tI"),
    "end-end": ("#e66101", "tF → tF"),
}
_EVENT_SYMBOL = {"I": "tI", "R": "tR", "F": "tF"}
_BAR_HEIGHT = 0.62
_SLACK = 1e-9  # relative slack on time orderings [-]


@dataclass(frozen=True)
class GanttRow:
    """One task of a schedule, as drawn by :func:`plot_gantt`.

    Attributes:
        name: Task name (unique within a chart).
        entry: Entry time tI in the Stack of Tasks [s].
        regulation: Regulation time tR, when ‖e‖ first reached its tolerance [s];
            ``None`` if the task never reached it while in the stack.
        removal: Removal time tF from the Stack of Tasks [s].
        optional: Whether the task is optional (an attractor that need not be
            regulated) rather than a main task.
        group: Group the task belongs to ("right arm", "grippers", ...), shown on the
            chart's right-hand side; empty for none.
    """

    name: str
    entry: float
    regulation: float | None
    removal: float
    optional: bool = False
    group: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise SotseqError(f"GanttRow name must be a non-empty string, got {self.name!r}")
        times = {"entry": self.entry, "removal": self.removal}
        if self.regulation is not None:
            times["regulation"] = self.regulation
        for label, value in times.items():
            if not isinstance(value, int | float | np.floating | np.integer) or not math.isfinite(
                value
            ):
                raise SotseqError(
                    f"task '{self.name}': {label} time must be a finite number [s], got {value!r}"
                )
        slack = _SLACK * max(1.0, abs(self.entry), abs(self.removal))
        if self.removal < self.entry - slack:
            raise SotseqError(
                f"task '{self.name}': removal time tF={self.removal:g} s is before "
                f"entry time tI={self.entry:g} s"
            )
        if self.regulation is not None and not (
            self.entry - slack <= self.regulation <= self.removal + slack
        ):
            raise SotseqError(
                f"task '{self.name}': regulation time tR={self.regulation:g} s is outside "
                f"[tI, tF] = [{self.entry:g}, {self.removal:g}] s"
            )

    def event(self, kind: str) -> float | None:
        """Time of an event of the task.

        Args:
            kind: "I" (entry), "R" (regulation) or "F" (removal).

        Returns:
            The event's time [s], ``None`` for "R" if the task was never regulated.
        """
        if kind == "I":
            return float(self.entry)
        if kind == "F":
            return float(self.removal)
        if kind == "R":
            return None if self.regulation is None else float(self.regulation)
        raise SotseqError(f"unknown task event '{kind}'; valid: F, I, R")


def _normalize_relation_type(kind: str) -> str:
    key = str(kind).strip().lower().replace("_", "-")
    if key not in RELATION_TYPES:
        raise SotseqError(
            f"unknown relation type '{kind}'; valid: {format_choices(RELATION_TYPES)}"
        )
    return key


def _grid_and_legend(ax: Any) -> None:
    """A time panel's grid, and its legend outside on the right."""
    ax.grid(color="#e0e0e0", linewidth=0.6)
    ax.legend(
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
        frameon=False,
        borderaxespad=0.0,
    )


def _finish_time_panels(
    fig: Figure, axes: Any, tt: np.ndarray, title: str, path: str | os.PathLike[str], dpi: int
) -> Path:
    """Time axis of stacked panels (label on the last, the run's span), title, and save."""
    axes[-1].set_xlabel("time [s]")
    axes[-1].set_xlim(float(tt[0]), float(tt[-1]) if tt[-1] > tt[0] else float(tt[0]) + 1.0)
    if title:
        fig.suptitle(title)
    return _save(fig, path, dpi)


def _save(fig: Figure, path: str | os.PathLike[str], dpi: int) -> Path:
    FigureCanvasAgg(fig)  # attach the Agg canvas; no pyplot involved
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", pad_inches=0.15)
    return Path(path)


def _check_gantt_input(
    rows: Sequence[GanttRow],
    relations: Sequence[tuple[str, str, str]],
    duration: float | None,
    lower_bound: float | None,
) -> tuple[list[GanttRow], list[tuple[str, str, str]]]:
    """The rows and the relations (types normalized) of a chart, checked."""
    rows = list(rows)
    if not rows:
        raise SotseqError("plot_gantt needs at least one task row")
    for row in rows:
        if not isinstance(row, GanttRow):
            raise SotseqError(f"plot_gantt rows must be GanttRow, got {type(row).__name__}")
    index: dict[str, int] = {}
    for i, row in enumerate(rows):
        if row.name in index:
            raise SotseqError(f"duplicate task name '{row.name}' in gantt rows")
        index[row.name] = i
    rels: list[tuple[str, str, str]] = []
    for k, rel in enumerate(relations):
        if len(rel) != 3:
            raise SotseqError(f"relation #{k} must be (before, after, type), got {rel!r}")
        before, after, kind = rel
        for name in (before, after):
            if name not in index:
                raise SotseqError(
                    f"relation #{k} {rel!r}: unknown task '{name}'; valid: {format_choices(index)}"
                )
        rels.append((before, after, _normalize_relation_type(kind)))
    if duration is not None and not math.isfinite(duration):
        raise SotseqError(f"duration must be a finite time [s], got {duration!r}")
    if lower_bound is not None and not math.isfinite(lower_bound):
        raise SotseqError(f"lower_bound must be a finite time [s], got {lower_bound!r}")
    return rows, rels


@dataclass(frozen=True)
class _Chart:
    """The axes of a Gantt chart and what places its marks.

    Attributes:
        ax: The chart's axes (time along x, one row per task, the first at the top).
        rows: The tasks, in display order.
        index: Row of each task name.
        span: Time span of the chart [s] (marks are sized relative to it).
    """

    ax: Any
    rows: list[GanttRow]
    index: dict[str, int]
    span: float


def _draw_bar(chart: _Chart, i: int, row: GanttRow) -> None:
    """Row ``i``: [tI, tR] dark and [tR, tF] light, or one hatched bar if never regulated."""
    ax, span = chart.ax, chart.span
    dark, light = (_OPT_DARK, _OPT_LIGHT) if row.optional else (_MAIN_DARK, _MAIN_LIGHT)
    y0 = i - _BAR_HEIGHT / 2
    if row.regulation is None:
        ax.broken_barh(
            [(row.entry, row.removal - row.entry)],
            (y0, _BAR_HEIGHT),
            facecolors=dark,
            edgecolors="white",
            hatch="///",
            linewidth=0.0,
            zorder=2,
        )
        ax.broken_barh(
            [(row.entry, row.removal - row.entry)],
            (y0, _BAR_HEIGHT),
            facecolors="none",
            edgecolors="black",
            linewidth=0.8,
            zorder=3,
        )
        ax.text(
            row.removal + 0.01 * span,
            i,
            "not regulated",
            va="center",
            ha="left",
            fontsize=8,
            style="italic",
            color=dark,
            zorder=4,
        )
    else:
        ax.broken_barh(
            [
                (row.entry, row.regulation - row.entry),
                (row.regulation, row.removal - row.regulation),
            ],
            (y0, _BAR_HEIGHT),
            facecolors=[dark, light],
            edgecolors="black",
            linewidth=0.8,
            zorder=2,
        )
    if row.removal - row.entry < 0.004 * span:  # keep an instantaneous task visible
        ax.plot([row.entry], [i], marker="D", color=dark, markersize=5, zorder=4)


def _draw_groups(chart: _Chart) -> None:
    """Group separators, alternate shading, and the group labels on a right-hand axis."""
    groups = [r.group for r in chart.rows]
    if not any(groups):
        return
    ax = chart.ax
    blocks: list[tuple[str, int, int]] = []  # (group, first row, last row)
    for i, g in enumerate(groups):
        if blocks and blocks[-1][0] == g:
            blocks[-1] = (g, blocks[-1][1], i)
        else:
            blocks.append((g, i, i))
    for k, (_g, first, last) in enumerate(blocks):
        if k % 2 == 1:
            ax.axhspan(first - 0.5, last + 0.5, color="#f0f0f0", zorder=0)
        if k > 0:
            ax.axhline(first - 0.5, color="#999999", linewidth=0.8, zorder=1)
    gax = ax.twinx()
    gax.set_ylim(len(groups) - 0.5, -0.5)
    gax.set_yticks([(first + last) / 2 for _, first, last in blocks])
    gax.set_yticklabels([g for g, _, _ in blocks], fontsize=9, style="italic", color="#444444")
    gax.tick_params(axis="y", length=0)


def _draw_relation(chart: _Chart, before: str, after: str, kind: str) -> tuple[str, bool]:
    """The arrow of one relation of eq. (6); its line in the list and whether it is unmet.

    The arrow goes from the event instant of ``before`` to that of ``after``, dashed if
    the schedule violates the relation or ``before`` was never regulated (the arrow then
    starts at its removal).
    """
    ev_b, ev_a = RELATION_TYPES[kind]
    yb, ya = chart.index[before], chart.index[after]
    rb, ra = chart.rows[yb], chart.rows[ya]
    t_src = rb.event(ev_b)
    t_dst = float(ra.entry if ev_a == "I" else ra.removal)
    colour, _ = _RELATION_STYLE[kind]
    missing = t_src is None
    if t_src is None:  # no regulation instant: start the arrow at the removal
        t_src = float(rb.removal)
    violated = missing or t_src > t_dst + _SLACK * max(1.0, abs(t_dst))
    half = _BAR_HEIGHT / 2
    if ya > yb:
        start, end, rad = (t_src, yb + half), (t_dst, ya - half), 0.0
    elif ya < yb:
        start, end, rad = (t_src, yb - half), (t_dst, ya + half), 0.0
    else:  # relation of a task with itself: arc above its bar
        start, end, rad = (t_src, yb - half), (t_dst, ya - half), -0.5
    arrow = FancyArrowPatch(
        start,
        end,
        arrowstyle="-|>",
        mutation_scale=9,
        linewidth=1.0,
        color=colour,
        linestyle="--" if violated else "-",
        connectionstyle=f"arc3,rad={rad}",
        shrinkA=0.0,
        shrinkB=0.0,
        zorder=5,
    )
    chart.ax.add_patch(arrow)
    chart.ax.plot([start[0]], [start[1]], marker="o", markersize=3, color=colour, zorder=6)
    flag = ""
    if missing:
        flag = "  ✗ never regulated"
    elif violated:
        flag = "  ✗ violated"
    sym_b, sym_a = _EVENT_SYMBOL[ev_b], _EVENT_SYMBOL[ev_a]
    return f"{sym_b}({before}) ≤ {sym_a}({after}){flag}", violated


def _draw_time_marks(ax: Any, n: int, duration: float | None, lower_bound: float | None) -> None:
    """The mission end tEnd (dotted) and a lower bound on it (dashed), if given."""
    if duration is not None:
        ax.axvline(duration, color="black", linestyle=":", linewidth=1.2, zorder=4)
        ax.text(
            duration,
            -0.5,
            f" tEnd = {duration:.3g} s",
            va="bottom",
            ha="center",
            fontsize=8,
            clip_on=False,
        )
    if lower_bound is not None:
        ax.axvline(lower_bound, color="#2a7f2a", linestyle="--", linewidth=1.2, zorder=4)
        ax.text(
            lower_bound,
            n - 0.5,
            f" lower bound {lower_bound:.3g} s",
            va="top",
            ha="left",
            fontsize=8,
            color="#2a7f2a",
            clip_on=False,
        )


def _gantt_legend(
    fig: Figure, rows: list[GanttRow], rels: list[tuple[str, str, str]], violated_any: bool
) -> None:
    """The legend under the chart: bar colours, the relation types drawn, dashed = unmet."""
    handles: list[Any] = [
        Patch(facecolor=_MAIN_DARK, edgecolor="black", label="main: achievement [tI, tR]"),
        Patch(facecolor=_MAIN_LIGHT, edgecolor="black", label="main: kept in SoT [tR, tF]"),
    ]
    if any(r.optional for r in rows):
        handles += [
            Patch(facecolor=_OPT_DARK, edgecolor="black", label="optional: achievement"),
            Patch(facecolor=_OPT_LIGHT, edgecolor="black", label="optional: kept in SoT"),
        ]
    if any(r.regulation is None for r in rows):
        handles.append(
            Patch(facecolor="#777777", edgecolor="white", hatch="///", label="not regulated")
        )
    for kind in RELATION_TYPES:
        if any(k == kind for _, _, k in rels):
            colour, short = _RELATION_STYLE[kind]
            handles.append(Line2D([], [], color=colour, marker=">", label=f"{kind} ({short})"))
    if violated_any:
        handles.append(Line2D([], [], color="#555555", linestyle="--", label="violated / unmet"))
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncols=min(4, len(handles)),
        fontsize=8,
        frameon=False,
    )


def _relation_list(side: Any, notes: list[tuple[str, str]], height: float) -> None:
    """The list of relations beside the chart, in columns, coloured by type."""
    side.set_axis_off()
    side.set_title(f"relations ({len(notes)})", fontsize=9, loc="left")
    per_col = max(8, int((height - 1.2) / 0.17))
    n_col = math.ceil(len(notes) / per_col)
    fontsize = 7.5 if n_col <= 1 else 6.5
    for j, (line, kind) in enumerate(notes):
        col, pos = divmod(j, per_col)
        side.text(
            col / n_col,
            1.0 - pos / per_col,
            line,
            transform=side.transAxes,
            va="top",
            ha="left",
            fontsize=fontsize,
            color=_RELATION_STYLE[kind][0],
            family="DejaVu Sans",
        )


def plot_gantt(
    path: str | os.PathLike[str],
    rows: Sequence[GanttRow],
    relations: Sequence[tuple[str, str, str]] = (),
    *,
    title: str = "",
    duration: float | None = None,
    lower_bound: float | None = None,
    dpi: int = 130,
) -> Path:
    """Draw the schedule of a mission as a Gantt chart (Fig. 3 of the paper).

    Each task is a row (the first one at the top): a dark bar over its achievement
    period [tI, tR] and a light one over the rest of its presence in the stack
    [tR, tF]. A task never regulated gets a single hatched dark bar, marked "not
    regulated". Main tasks are red/yellow, optional ones dark blue/cyan. Each relation
    ``(before, after, type)`` of eq. (6) is an arrow from the event instant of
    ``before`` to that of ``after`` (for example tF of ``before`` → tI of ``after``
    for "end-begin"), coloured by type; a relation the schedule violates (or whose
    regulation instant does not exist) is dashed and flagged in the list beside the
    chart.

    Args:
        path: Output image file; the format follows its suffix (``.png``, ``.svg``,
            ``.pdf``...).
        rows: The tasks, in display order (first at the top).
        relations: Temporal relations ``(before, after, type)``, type being one of
            "begin-begin", "regulated-begin", "end-begin", "regulated-end", "end-end"
            (underscores and capitals accepted).
        title: Figure title.
        duration: Mission end time tEnd [s], drawn as a vertical line if given.
        lower_bound: A lower bound on tEnd [s] (:func:`sotseq.optimization.bound.lower_bound`),
            drawn as a dashed vertical line if given.
        dpi: Resolution of raster output [dots per inch].

    Returns:
        The path written.

    Raises:
        SotseqError: No rows, duplicate task names, a relation naming an unknown task
            or type, or a non-finite duration.
    """
    rows, rels = _check_gantt_input(rows, relations, duration, lower_bound)
    n = len(rows)
    t_min = min(0.0, *(r.entry for r in rows))
    t_max = max([r.removal for r in rows] + ([duration] if duration is not None else []))
    span = max(t_max - t_min, 1e-9)
    right = t_max + 0.03 * span
    for r in rows:  # room for the "not regulated" note after the bar
        if r.regulation is None:
            right = max(right, r.removal + 0.17 * span)

    height = max(3.2, 0.4 * n + 2.2)
    fig = Figure(figsize=(12.5 if rels else 10.0, height), layout="constrained")
    if rels:
        ax, side = fig.subplots(1, 2, width_ratios=[3.2, 1.0])
    else:
        ax, side = fig.subplots(1, 1), None
    chart = _Chart(ax, rows, {row.name: i for i, row in enumerate(rows)}, span)
    for i, row in enumerate(rows):
        _draw_bar(chart, i, row)
    _draw_groups(chart)
    notes: list[tuple[str, str]] = []  # (line, relation type)
    violated_any = False
    for before, after, kind in rels:
        line, violated = _draw_relation(chart, before, after, kind)
        violated_any |= violated
        notes.append((line, kind))
    _draw_time_marks(ax, n, duration, lower_bound)

    ax.set_ylim(n - 0.5, -0.5)
    ax.set_yticks(range(n))
    ax.set_yticklabels([r.name for r in rows], fontsize=9)
    ax.tick_params(axis="y", length=0)
    ax.set_xlim(t_min - 0.01 * span, right)
    ax.set_xlabel("time [s]")
    ax.grid(axis="x", color="#dddddd", linewidth=0.6, zorder=0)
    ax.set_axisbelow(True)
    if title:
        fig.suptitle(title)
    _gantt_legend(fig, rows, rels, violated_any)
    if side is not None:
        _relation_list(side, notes, height)
    return _save(fig, path, dpi)


def _as_float_array(value: npt.ArrayLike, label: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise SotseqError(f"{label} must be numeric: {e}") from e


@dataclass(frozen=True)
class _ErrorSeries:
    """The checked inputs of :func:`plot_errors`.

    Attributes:
        t: Time samples (T,) [s].
        errors: Error norms ‖e_i(t)‖ (T, n).
        active: Whether task i is in the stack at sample k (T, n).
        names: Task names (n).
        tolerances: Tolerance ε_i of each task (n,).
        shown: The errors as drawn (T, n): NaN where the task is not in the stack, and
            on a log axis, values ≤ 0 raised to ``floor``.
        floor: Value drawn for an error ≤ 0 on a log axis; 0 on a linear one.
    """

    t: np.ndarray
    errors: np.ndarray
    active: np.ndarray
    names: list[str]
    tolerances: np.ndarray
    shown: np.ndarray
    floor: float = 0.0


def _check_error_series(
    t: npt.ArrayLike,
    errors: npt.ArrayLike,
    active: npt.ArrayLike,
    names: Sequence[str],
    tolerances: Sequence[float],
) -> _ErrorSeries:
    """The arguments of :func:`plot_errors` as arrays, checked (shapes, signs, finiteness)."""
    tt = _as_float_array(t, "t")
    err = _as_float_array(errors, "errors")
    try:
        act_raw = np.asarray(active)
    except (TypeError, ValueError) as e:
        raise SotseqError(f"active must be a boolean array: {e}") from e
    names = [str(x) for x in names]
    tol = _as_float_array(tolerances, "tolerances")
    n = len(names)

    if tt.ndim != 1 or tt.size == 0:
        raise SotseqError(f"t must be a non-empty 1-D array, got shape {tt.shape}")
    if not np.all(np.isfinite(tt)):
        raise SotseqError("t must contain only finite times [s]")
    if tt.size > 1 and np.any(np.diff(tt) < 0):
        raise SotseqError("t must be non-decreasing")
    if n == 0:
        raise SotseqError("plot_errors needs at least one task name")
    if err.shape != (tt.size, n):
        raise SotseqError(
            f"errors must have shape (len(t), len(names)) = ({tt.size}, {n}), got {err.shape}"
        )
    if act_raw.shape != (tt.size, n):
        raise SotseqError(
            f"active must have shape (len(t), len(names)) = ({tt.size}, {n}), got {act_raw.shape}"
        )
    if act_raw.dtype != bool and not np.all(np.isin(act_raw, (0, 1))):
        raise SotseqError("active must be boolean (or 0/1)")
    act = act_raw.astype(bool)
    if tol.shape != (n,):
        raise SotseqError(f"tolerances must have one value per task ({n}), got shape {tol.shape}")
    if not np.all(np.isfinite(tol)) or np.any(tol < 0):
        raise SotseqError(f"tolerances must be finite and non-negative, got {tol.tolist()}")
    if len(set(names)) != n:
        dup = sorted({x for x in names if names.count(x) > 1})
        raise SotseqError(f"duplicate task names: {', '.join(dup)}")
    shown = np.where(act, err, np.nan)
    if np.any(shown < 0):  # NaN compares False
        bad = [names[i] for i in np.unique(np.nonzero(shown < 0)[1])]
        raise SotseqError(f"error norms must be non-negative; negative for: {', '.join(bad)}")
    return _ErrorSeries(tt, err, act, names, tol, shown)


def _error_panels(
    groups: Mapping[str, Sequence[str]] | None, names: list[str]
) -> list[tuple[str, list[int]]]:
    """(title, task columns) of each panel: one per group, then "other" for the rest."""
    n = len(names)
    if groups is None:
        return [("", list(range(n)))]
    if not groups:
        raise SotseqError("groups is empty; pass None for a single panel")
    col = {name: i for i, name in enumerate(names)}
    panels: list[tuple[str, list[int]]] = []
    seen: set[int] = set()
    for gname, members in groups.items():
        if isinstance(members, str):
            raise SotseqError(f"group '{gname}' must list task names, got the string {members!r}")
        idx = []
        for m in members:
            if m not in col:
                raise SotseqError(
                    f"group '{gname}': unknown task '{m}'; valid: {format_choices(names)}"
                )
            idx.append(col[m])
        if not idx:
            raise SotseqError(f"group '{gname}' lists no task")
        seen.update(idx)
        panels.append((str(gname), idx))
    rest = [i for i in range(n) if i not in seen]
    if rest:
        panels.append(("other", rest))
    return panels


def _on_log_axis(series: _ErrorSeries) -> _ErrorSeries:
    """The series with errors ≤ 0 raised to a floor a decade under the smallest value."""
    shown, tol = series.shown, series.tolerances
    positive = shown[np.isfinite(shown) & (shown > 0)]
    pos_tol = tol[tol > 0]
    candidates = np.concatenate([positive, pos_tol])
    smallest = float(candidates.min()) if candidates.size else 1.0
    floor = 10.0 ** (math.floor(math.log10(smallest)) - 1)
    shown = np.where(np.isfinite(shown) & (shown <= 0), floor, shown)
    return replace(series, shown=shown, floor=floor)


def _draw_error_curve(ax: Any, series: _ErrorSeries, i: int, colour: Any, log: bool) -> None:
    """Task i's ‖e‖ while in the stack, its tolerance (dashed) and a dot at tR."""
    tt, err, tol = series.t, series.errors, series.tolerances
    on = np.nonzero(series.active[:, i])[0]
    label = f"{series.names[i]}  (ε={tol[i]:.2g})"
    if on.size == 0:
        label += " — never active"
    ax.plot(tt, series.shown[:, i], color=colour, linewidth=1.4, label=label)
    if on.size and (tol[i] > 0 or not log):
        ax.hlines(
            tol[i],
            tt[on[0]],
            tt[on[-1]],
            colors=[colour],
            linestyles="--",
            linewidth=0.9,
        )
    reached = on[err[on, i] <= tol[i]] if on.size else on
    if reached.size:
        k = reached[0]
        ax.plot(
            [tt[k]],
            [max(float(err[k, i]), series.floor) if log else err[k, i]],
            marker="o",
            markersize=4,
            color=colour,
            linestyle="none",
        )


def _clip_log_axis(ax: Any, series: _ErrorSeries, idx: list[int]) -> None:
    """Bottom of a log panel: its smallest error, at most three decades under its tolerances.

    Errors far below every tolerance carry no information: the interesting range stays
    readable even if an error decays towards machine precision.
    """
    data = series.shown[:, idx][series.active[:, idx]]
    data = data[np.isfinite(data) & (data > 0)]
    tol = series.tolerances
    tols = tol[idx][tol[idx] > 0]
    if data.size:
        bottom = float(data.min())
        if tols.size:
            bottom = max(bottom, 1e-3 * float(tols.min()))
        ax.set_ylim(bottom=bottom / 1.5)


def plot_errors(
    path: str | os.PathLike[str],
    t: npt.ArrayLike,
    errors: npt.ArrayLike,
    active: npt.ArrayLike,
    names: Sequence[str],
    tolerances: Sequence[float],
    groups: Mapping[str, Sequence[str]] | None = None,
    *,
    title: str = "",
    log: bool = False,
    dpi: int = 130,
) -> Path:
    """Draw the error norm of every task over time (Fig. 4 of the paper).

    Each task's ‖e_i(t)‖ is drawn only while the task is in the stack (its line breaks
    elsewhere), with its tolerance ε_i as a dashed line of the same colour over the
    time the task is active, and a dot where the error first reaches it (tR). One
    panel per group, sharing the time axis.

    Args:
        path: Output image file; the format follows its suffix.
        t: Time samples, shape (T,), non-decreasing [s].
        errors: Error norms ‖e_i(t)‖, shape (T, n), non-negative where active.
        active: Whether task i is in the stack at sample k, shape (T, n), boolean.
        names: Task names, length n, unique.
        tolerances: Tolerance ε_i of each task, length n, non-negative.
        groups: Panel title → names of the tasks drawn in it, in panel order. Tasks
            listed in no group get a final "other" panel. ``None`` draws a single
            panel with every task.
        title: Figure title.
        log: Use a logarithmic error axis (errors span decades); values ≤ 0 are
            drawn at a floor below the smallest positive value.
        dpi: Resolution of raster output [dots per inch].

    Returns:
        The path written.

    Raises:
        SotseqError: Mismatched shapes, duplicate or unknown names, an empty group,
            non-finite times or negative errors or tolerances.
    """
    series = _check_error_series(t, errors, active, names, tolerances)
    panels = _error_panels(groups, series.names)
    if log:
        series = _on_log_axis(series)
    fig = Figure(figsize=(11.0, 0.9 + 2.5 * len(panels)), layout="constrained")
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (gname, idx) in zip(axes, panels, strict=True):
        cmap_name = "tab10" if len(idx) <= 10 else "tab20"
        for colour, i in zip(_colours(cmap_name, len(idx)), idx, strict=True):
            _draw_error_curve(ax, series, i, colour, log)
        if log:
            ax.set_yscale("log")
            _clip_log_axis(ax, series, idx)
        else:
            ax.set_ylim(bottom=0.0)
        ax.set_ylabel("‖e‖")
        if gname:
            ax.set_title(gname, fontsize=10, loc="left")
        _grid_and_legend(ax)
    return _finish_time_panels(fig, axes, series.t, title, path, dpi)


def plot_dynamics(
    path: str | os.PathLike[str],
    t: npt.ArrayLike,
    signals: Sequence[tuple[str, str, npt.ArrayLike, npt.ArrayLike | None]],
    joint_names: Sequence[str],
    order: Sequence[int],
    *,
    title: str = "",
    dpi: int = 120,
) -> Path:
    """Velocity, acceleration and torque of some joints against their limits.

    Args:
        path: Output file (PNG).
        t: Time of each point (N,).
        signals: Per panel (name, unit, values (N, nv), limits (nv,) or None).
        joint_names: Names of the nv joints.
        order: The joints to draw (the most loaded first).
        title: Figure title.
        dpi: Resolution.

    A panel whose values exceed 20× their limit uses a symmetric log axis, linear within
    the limit, so that spikes and the limit both stay readable.
    """
    tt = _as_float_array(t, "t")
    fig = Figure(figsize=(11.0, 0.9 + 2.6 * len(signals)), layout="constrained")
    axes = fig.subplots(len(signals), 1, sharex=True, squeeze=False)[:, 0]
    colours = _colours("tab10", len(order))
    for ax, (name, unit, values, limits) in zip(axes, signals, strict=True):
        vals = np.asarray(values, dtype=float)
        lim = None if limits is None else np.asarray(limits, dtype=float)
        for colour, j in zip(colours, order, strict=True):
            bound = None if lim is None or not np.isfinite(lim[j]) else float(lim[j])
            label = joint_names[j] + (f"  (limit {bound:.3g})" if bound is not None else "")
            ax.plot(tt, vals[:, j], color=colour, linewidth=1.2, label=label)
            if bound is not None:
                ax.hlines(
                    [bound, -bound], tt[0], tt[-1], colors=[colour], linestyles="--", linewidth=0.8
                )
        shown = [float(lim[j]) for j in order if lim is not None and np.isfinite(lim[j])]
        peak = float(np.max(np.abs(vals[:, list(order)]))) if len(order) else 0.0
        if shown and peak > 20.0 * min(shown):
            ax.set_yscale("symlog", linthresh=min(shown))
        ax.set_ylabel(f"{name} [{unit}]")
        _grid_and_legend(ax)
    return _finish_time_panels(fig, axes, tt, title, path, dpi)


def _colours(cmap_name: str, count: int) -> list[tuple[float, float, float, float]]:
    cmap = colormaps[cmap_name]
    n_colours = int(cmap.N)
    out: list[tuple[float, float, float, float]] = []
    for k in range(count):
        r, g, b, a = cmap(k % n_colours)
        out.append((float(r), float(g), float(b), float(a)))
    return out
