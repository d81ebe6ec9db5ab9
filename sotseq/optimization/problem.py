"""Problem (7) as an immutable description: variables, bounds, constraints, scales.

A :class:`Problem` (from :func:`sotseq.optimization.build.build_problem`) says what is
optimized and under which constraints; it is never changed by a solve, so it can be
inspected, reused and solved again. What a solve changes (cached evaluations, the best
point, grown margins, counters, the stop flag, the collision samplers) lives in a
:class:`sotseq.optimization.workspace.Workspace`, as Pinocchio keeps ``model`` apart from
``data``.

Variables per task: timing (relative delays dtI, dtF of eqs. (12)–(13) by default, or
absolute tI, tF) and gains λI, λF, β; plus tEnd. Their kinds are :class:`VariableKind`
values; the names (``dtI:reach_left``, ``t_end``) are those of optimization.json.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from sotseq.constraints.evaluate import Constraint
from sotseq.errors import SotseqError
from sotseq.mission.model import Mission
from sotseq.schedule.model import Schedule, from_relative, to_relative

if TYPE_CHECKING:
    pass

TIMINGS = ("relative", "absolute")


class VariableKind(enum.Enum):
    """What a parameter of problem (7) sets; the value is its slot in a task's five."""

    ENTRY = 0  #: tI (absolute timing) or the delay dtI of eq. (12)
    REMOVAL = 1  #: tF or the duration dtF of eq. (13)
    LAMBDA_I = 2  #: λI of eq. (5)
    LAMBDA_F = 3  #: λF of eq. (5)
    BETA = 4  #: β of eq. (5)
    END = 5  #: tEnd, the objective

    @property
    def is_gain(self) -> bool:
        """Whether it is a gain of eq. (5) (else a time or a delay)."""
        return self in GAIN_KINDS


#: The gain kinds, in the order of :data:`sotseq.mission.model.GAIN_PARAMETERS`.
GAIN_KINDS = (VariableKind.LAMBDA_I, VariableKind.LAMBDA_F, VariableKind.BETA)
#: The timing kinds.
TIME_KINDS = (VariableKind.ENTRY, VariableKind.REMOVAL)


@dataclass(frozen=True)
class Variable:
    """One parameter of problem (7).

    Attributes:
        name: Its name in outputs, e.g. ``dtI:reach_left`` or ``t_end``.
        kind: What it sets.
        task: The task it belongs to (``None`` for tEnd).
    """

    name: str
    kind: VariableKind
    task: str | None = None


def parameter_layout(mission: Mission, timing: str) -> list[Variable]:
    """All 5n + 1 parameters, in the order of the full vector (5 per task, then tEnd)."""
    a, b = ("dtI", "dtF") if timing == "relative" else ("tI", "tF")
    prefixes = (a, b, "lambda_i", "lambda_f", "beta")
    out = [
        Variable(f"{prefix}:{t.name}", VariableKind(slot), t.name)
        for t in mission.tasks
        for slot, prefix in enumerate(prefixes)
    ]
    return [*out, Variable("t_end", VariableKind.END)]


def parameters(mission: Mission, sched: Schedule, timing: str) -> np.ndarray:
    """All 5n + 1 parameters of a schedule, in the timing's coordinates.

    The inverse of :meth:`Problem.schedule`.

    Raises:
        SotseqError: In relative timing, a task enters before its begin-begin/end-begin
            predecessors (a negative delay, outside eq. (14)).
    """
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
    return np.append(cols.reshape(-1), sched.end)


def _frozen(a: np.ndarray, dtype: type = float) -> np.ndarray:
    out: np.ndarray = np.array(a, dtype=dtype)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Problem:
    """Problem (7) for one mission, ready to solve or inspect; never changed by a solve.

    Attributes:
        mission: The mission.
        timing: ``relative`` (eqs. 12–13) or ``absolute``.
        variables: The free variables (fixed parameters are not variables).
        lower: Lower bounds of the free variables.
        upper: Upper bounds.
        x0: Starting point (the sequential baseline unless given).
        constraint_names: Names of the constraints g ≤ 0, in vector order.
        scale: Magnitude of each constraint at x0 (floored), used to normalize.
        base_margins: The margin of each scaled constraint, g/scale ≤ −margin, before a
            solve grows any (see :mod:`sotseq.optimization.margins`).
        simulator: Simulator name (``fast`` or ``reference``).
        margin: Safety margin on the scaled constraints that depend on the Euler step
            (errors at events, velocities, collisions).
        dt: Euler step [s].
        start_parameters: All 5n + 1 parameters at x0 (the fixed ones keep these values).
        free_indices: Indices of the free variables in the full vector.
        scenes: Problems of the perturbed scenes whose constraints are stacked under the
            nominal ones (:func:`sotseq.optimization.build.with_scenes`; empty: the
            nominal problem alone).
        nominal_constraints: How many of ``constraint_names`` are the nominal mission's
            (0: all of them).
    """

    mission: Mission
    timing: str
    variables: tuple[Variable, ...]
    lower: np.ndarray
    upper: np.ndarray
    x0: np.ndarray
    constraint_names: tuple[str, ...]
    scale: np.ndarray
    base_margins: np.ndarray = field(repr=False)
    simulator: str
    margin: float
    dt: float
    start_parameters: np.ndarray = field(repr=False)
    free_indices: np.ndarray = field(repr=False)
    scenes: tuple[Problem, ...] = field(default=(), repr=False)
    nominal_constraints: int = 0
    _index: dict[tuple[VariableKind, str | None], int] = field(
        init=False, repr=False, compare=False
    )
    _rows: dict[str, int] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "x0", "scale", "base_margins", "start_parameters"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        object.__setattr__(self, "free_indices", _frozen(self.free_indices, int))
        object.__setattr__(self, "variables", tuple(self.variables))
        object.__setattr__(self, "constraint_names", tuple(self.constraint_names))
        object.__setattr__(self, "scenes", tuple(self.scenes))
        index = {(v.kind, v.task): i for i, v in enumerate(self.variables)}
        object.__setattr__(self, "_index", index)
        rows = {name: i for i, name in enumerate(self.constraint_names)}
        object.__setattr__(self, "_rows", rows)

    @property
    def variable_names(self) -> list[str]:
        """Names of the free variables, e.g. ``dtI:reach_left``."""
        return [v.name for v in self.variables]

    @property
    def n_variables(self) -> int:
        """Number of free variables."""
        return len(self.variables)

    @property
    def n_constraints(self) -> int:
        """Number of constraints g ≤ 0 (bounds not counted)."""
        return len(self.constraint_names)

    @property
    def end_index(self) -> int:
        """Index of tEnd in x."""
        return self._index[VariableKind.END, None]

    def index(self, kind: VariableKind, task: str | None = None) -> int:
        """Index in x of a task's parameter of this kind; −1 when it is fixed."""
        return self._index.get((kind, task), -1)

    def full(self, x: np.ndarray) -> np.ndarray:
        """All 5n + 1 parameters, fixed ones at their x0 values."""
        full = np.array(self.start_parameters)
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

    def point(self, schedule: Schedule) -> np.ndarray:
        """The x of a schedule (the inverse of :meth:`schedule`), clipped to the bounds.

        Raises:
            SotseqError: A fixed parameter would change, or (relative timing) a delay
                would be negative.
        """
        full = parameters(self.mission, schedule, self.timing)
        fixed = np.setdiff1d(np.arange(full.size), self.free_indices)
        if not np.allclose(full[fixed], self.start_parameters[fixed], rtol=0.0, atol=1e-12):
            raise SotseqError("the schedule changes a fixed parameter")
        return np.clip(full[self.free_indices], self.lower, self.upper)

    def row(self, name: str) -> int:
        """The row in g of the constraint called ``name``; −1 when it is not one."""
        return self._rows.get(name, -1)

    def rows(self, constraints: list[Constraint]) -> np.ndarray:
        """The row in g of each of ``constraints``, by name."""
        return np.array([self._rows[c.name] for c in constraints], dtype=int)

    def values(self, constraints: list[Constraint]) -> np.ndarray:
        """value/scale of each of the problem's constraints (no margin), by name."""
        by_name = {c.name: c.value for c in constraints}
        return np.array([by_name[n] for n in self.constraint_names]) / self.scale

    def time_scaled(self, x: np.ndarray, factor: float) -> np.ndarray:
        """Return x with every time and delay multiplied by ``factor`` (gains unchanged).

        Slowing a schedule down leaves every task more time to converge: a point that
        violates (8b), (9) or (10) slightly becomes feasible.
        """
        out = np.array(x, dtype=float)
        for k, v in enumerate(self.variables):
            if not v.kind.is_gain:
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
