"""Solve, verify at dt/5, refine the margins, polish: the loop behind ``sotseq optimize``.

:func:`refine` solves problem (7) in one :class:`~sotseq.optimization.workspace.Workspace`
and checks the result at dt/5 (the verification given by the caller). When the check
fails, the margins grow by the rule of :func:`sotseq.optimization.margins.after_verification`
and the problem is solved again, at most :data:`REFINEMENTS` times. A search result that
holds at dt/5 is then polished by SLSQP (:meth:`_Refiner.polish`); the reference
verification goes to the point written (:meth:`_Refiner._polish_first`). A kept polish
is searched on from and polished again (:meth:`_Refiner.more_rounds`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from sotseq.interrupts import Stopped
from sotseq.optimization.evaluation import TIME_LIMIT_REACHED
from sotseq.optimization.margins import after_verification, skipped_verification
from sotseq.optimization.moves import fine_restore, restore
from sotseq.optimization.parallel import GradientMethod
from sotseq.optimization.solvers import IterationRecord, Result, solve
from sotseq.optimization.workspace import Workspace, passed

#: Re-optimizations with tightened margins when the dt/5 verification fails.
REFINEMENTS = 2
#: Polish: SLSQP iterations from the search's result.
POLISH_ITERATIONS = 20
#: Polish: SLSQP stops once this many iterations together have not shortened its best
#: feasible point by half a step (:func:`~sotseq.optimization.solvers.solve`'s
#: ``patience``). On the fridge its one shorter point came at the first iteration, and the
#: 19 after it (about 14 s) wandered to violations of 1e2–1e6; on the two-hands example
#: the polish shortened it again after 5 iterations without.
POLISH_PATIENCE = 8
#: After a kept polish: rounds of search, then polish, from the last verified point.
POLISH_ROUNDS = 2
#: Time factors tried on the previous result before a re-solve, per solver.
_SQP_RESTARTS = (1.02, 1.05)
_SEARCH_RESTARTS = (1.05, 1.1, 1.2, 1.4, 1.8)


@dataclass(frozen=True)
class RefineOptions:
    """How to solve: ``method`` and its iterations, starts, the SLSQP polish, and a budget.

    ``time_limit`` [s]: the wall time from the start of :func:`refine`, the dt/5
    verifications between its solves included. Each solve gets what is left and stops
    there with its best point (:func:`~sotseq.optimization.solvers.solve`: the search
    before its next round of trials, an SQP method after its iteration); no polish or
    round starts after it. A verification is never cut, and a re-solve after a failed
    one still runs, from the result slowed down to the new margins, or else from the
    furthest point towards it from the start that holds them.
    """

    method: str = "search"
    max_iter: int = 60
    starts: int = 1
    polish: bool = True
    time_limit: float | None = None


@dataclass(frozen=True)
class Hooks:
    """What the command around the loop provides.

    Attributes:
        verify: The dt/5 verification of a result (a record with ``passed``,
            ``violated`` and ``constraints``; see
            :func:`sotseq.optimization.robust.verify_stacked`).
        log: Prints one line.
        report: Called after each iteration of the main solves.
        progress: Called after each iteration of the polish.
        stopping: Whether a signal asked the command to stop.
    """

    verify: Callable[[Result], dict[str, Any]]
    log: Callable[[str], None]
    report: Callable[[IterationRecord], None] | None = None
    progress: Callable[[IterationRecord], None] | None = None
    stopping: Callable[[], bool] = lambda: False


@dataclass
class Refined:
    """What :func:`refine` found.

    Attributes:
        result: The result (verified unless ``check`` says otherwise).
        check: Its dt/5 verification (``constraints`` included).
        iterations: Iterations of every solve.
        last_method: The method of the last solve that counts.
        polish: The polish record for report.json (``tried`` False if not run).
        timed: Wall times [s] of ``solve``, ``verify`` and ``gradient``.
    """

    result: Result | None = None
    check: dict[str, Any] = field(default_factory=dict)
    iterations: int = 0
    last_method: str = ""
    polish: dict[str, Any] = field(default_factory=lambda: {"tried": False})
    timed: dict[str, float] = field(
        default_factory=lambda: {"solve": 0.0, "verify": 0.0, "gradient": 0.0}
    )


def refine(
    ws: Workspace,
    grad: GradientMethod,
    options: RefineOptions,
    hooks: Hooks,
    x_start: np.ndarray | None = None,
) -> Refined:
    """Solve, verify at dt/5, re-solve with grown margins, polish (see the module).

    ``x_start``: the first solve's first start (default: the problem's x0, which is
    still evaluated first; see :func:`~sotseq.optimization.solvers.solve`).

    Signals: a :class:`~sotseq.interrupts.Stopped` between two verifications keeps what
    was found, written as not verified (re-raised if nothing was).
    """
    return _Refiner(ws, grad, options, hooks, x_start).run()


@dataclass
class _Refiner:
    ws: Workspace
    grad: GradientMethod
    options: RefineOptions
    hooks: Hooks
    x_start: np.ndarray | None = None
    out: Refined = field(default_factory=Refined)
    deadline: float | None = None

    def run(self) -> Refined:
        out, opts = self.out, self.options
        if opts.time_limit is not None:
            self.deadline = time.perf_counter() + opts.time_limit
        try:
            result = self.solve(
                opts.method,
                max_iter=opts.max_iter,
                starts=opts.starts,
                progress=self.hooks.report,
                x_start=self.x_start,
            )
            out.result, out.last_method = result, opts.method
            out.iterations = result.nit
            if self._polish_first(result):
                self.polish()
                if out.polish.get("kept"):
                    self.more_rounds()
                    return out
            out.check = self.checked(out.result)
            for round_ in range(REFINEMENTS):
                if out.check["passed"] or not self._may_go_on():
                    break
                if not self.refine_round(round_):
                    break
            if out.check["passed"] and not out.polish["tried"]:
                if self._may_polish():
                    self.polish()
                    if out.polish.get("kept"):
                        self.more_rounds()
                elif self._polish_allowed():  # the time limit alone stops it
                    out.polish["skipped"] = TIME_LIMIT_REACHED
        except Stopped:  # a second signal between two verifications: keep what was found
            if out.result is None:
                raise
            self.hooks.log("stopped: the result of the search is written as not verified")
            out.check = skipped_verification(self.ws.problem.dt)
        return out

    def _may_polish(self) -> bool:
        return self._polish_allowed() and not self._out_of_time()

    def _polish_allowed(self) -> bool:
        """Whether a polish may run, the time limit aside."""
        r = self.out.result
        assert r is not None
        return (
            self.options.polish
            and self.options.method == "search"
            and r.status != "interrupted"
            and not self.hooks.stopping()
        )

    def _out_of_time(self) -> bool:
        return passed(self.deadline)

    def _polish_first(self, result: Result) -> bool:
        """Whether to polish before the reference verification of the search's result.

        When the search's result holds the dt/5 preview (the compiled simulator, which
        agrees with the reference to round-off), the reference verification is spent on
        what will be written: the polished point if the polish is kept, else, after the
        polish, the search's result (so a failed polish costs one verification, as before).
        """
        return self._may_polish() and result.feasible and self.ws.holds_finer(result.x)

    def _may_go_on(self) -> bool:
        r = self.out.result
        assert r is not None
        return r.feasible and r.status != "interrupted" and not self.hooks.stopping()

    def solve(self, method: str, **kw: Any) -> Result:
        """One solve in the workspace, within the time left, its times counted."""
        if self.deadline is not None:
            kw["time_limit"] = max(0.0, self.deadline - time.perf_counter())
        r = solve(self.ws.problem, gradient=self.grad, method=method, workspace=self.ws, **kw)
        self.out.timed["solve"] += r.wall_time
        self.out.timed["gradient"] += r.gradient_time
        return r

    def checked(self, r: Result) -> dict[str, Any]:
        """The dt/5 verification of r, its time counted."""
        t = time.perf_counter()
        out = self.hooks.verify(r)
        self.out.timed["verify"] += time.perf_counter() - t
        return out

    def refine_round(self, round_: int) -> bool:
        """Grow the margins that the verification broke and solve again.

        An SQP method, which cannot climb back from a much slower point, restarts from
        its result (slowed down a little if that meets the new margins); if it finds no
        feasible point, the search goes on from the result slowed down just enough, else
        from the start (it needs a feasible point). Returns False when no re-solve found
        a feasible point (the unverified result is kept rather than nothing).
        """
        ws, out, method = self.ws, self.out, self.options.method
        previous, previous_method = out.result, out.last_method
        assert previous is not None
        ws.set_margins(after_verification(ws, previous.x, out.check))
        self.hooks.log(
            f"verification at dt/5 failed ({', '.join(out.check['violated'])}): "
            f"re-optimizing with larger margins on them ({round_ + 1}/{REFINEMENTS})"
        )
        tries: list[tuple[str, tuple[float, ...], np.ndarray]] = []
        if method != "search":
            tries.append((method, _SQP_RESTARTS, previous.x))
        tries.append(("search", _SEARCH_RESTARTS, ws.problem.x0))
        for solver, factors, fallback in tries:
            candidates = [ws.problem.time_scaled(previous.x, f) for f in factors]
            x_start = next((x for x in candidates if ws.feasible(x)), fallback)
            if x_start is fallback and self._out_of_time() and ws.feasible(fallback):
                # no time to search from the start: the furthest point towards the result
                x_start = restore(ws, fallback, previous.x)
            if solver != method:
                self.hooks.log(
                    f"{method} found no feasible point: the search goes on from its result"
                )
            result = self.solve(
                solver,
                max_iter=max(10, self.options.max_iter // 3),
                progress=self.hooks.report,
                x_start=x_start,
            )
            out.result, out.last_method = result, solver
            out.iterations += result.nit
            if result.feasible:
                break
        if not result.feasible:
            out.result, out.last_method = previous, previous_method
            return False
        out.check = self.checked(result)
        return True

    def polish(self) -> None:
        """SLSQP from the search's result; kept only if it verifies at dt/5.

        The search stops where no coordinate move holds; SLSQP, with the constraint
        Jacobian of the gradient method (exact forward sensitivities by default), moves
        every variable at once along the active constraints. Its best point feasible at
        dt (under the margins the search grew) is previewed at dt/5 (fast simulator); if
        the preview fails, the furthest point towards it from the search's result that
        holds is taken. That point replaces the search's result only if it is shorter
        and passes the dt/5 verification (reference simulator). Ctrl-C during the
        polish keeps the search's result, which is then verified.
        """
        ws, out, log = self.ws, self.out, self.hooks.log
        result = out.result
        assert result is not None
        t0 = time.perf_counter()
        start = result.schedule.duration
        record: dict[str, Any] = {
            "tried": True,
            "kept": False,
            "start": start,
            "simulations_before": result.nfev,
        }
        log(f"polish: SLSQP from the search's {start:.3f} s")
        # the best point so far is the search's result (a point of the search that failed
        # its dt/5 preview is not one); evaluations are cached, so it is set here
        ws.best = ws.evaluate(result.x)
        polished = self.solve(
            "slsqp",
            max_iter=POLISH_ITERATIONS,
            progress=self.hooks.progress,
            x_start=result.x,
            patience=POLISH_PATIENCE,
        )
        record.update(
            iterations=polished.nit,
            status=polished.status,
            end=polished.schedule.duration if polished.feasible else None,
            simulations=polished.nfev,
            solve_wall_time=polished.wall_time,
        )
        kept = None
        if polished.status == "interrupted":
            ws.stop_requested = False
            record["interrupted"] = True
            log("polish interrupted: the search's result stands")
        elif not polished.feasible or polished.schedule.duration >= start - 0.5 * ws.problem.dt:
            log("polish: no shorter feasible point; the search's result stands")
        else:
            kept = self._verified_polish(polished, start, record)
        record["wall_time"] = time.perf_counter() - t0
        if kept is not None:
            out.result, out.check = kept
        out.polish = record
        out.iterations += int(record.get("iterations", 0))

    def more_rounds(self) -> None:
        """Search again from the polished point, then polish again, while that shortens it.

        SLSQP moves every variable at once and leaves the gains in a shape the coordinate
        moves had not reached, from which they may go on (on the two-hands example, when one
        worker bisected each time by halves, a wider eq. (5) of the gripper task regulated
        it 0.6 s sooner; on the path of every worker count now, the round finds nothing
        shorter there or on the fridge). At most
        :data:`POLISH_ROUNDS` rounds; each keeps only a point verified at dt/5 (a polish
        kept, or the search's result verified), else the last verified one stands. A
        signal or the time limit stops the rounds; the last verified point is written.
        """
        out, log, dt = self.out, self.hooks.log, self.ws.problem.dt
        record = out.polish
        rounds: list[dict[str, Any]] = []
        for _ in range(POLISH_ROUNDS):
            if self.hooks.stopping() or not out.polish.get("kept") or self._out_of_time():
                break
            previous, previous_check = out.result, out.check
            assert previous is not None
            start = previous.schedule.duration
            log(f"search again from the polished {start:.3f} s")
            searched = self.solve(
                "search",
                max_iter=max(10, self.options.max_iter // 3),
                progress=self.hooks.report,
                x_start=previous.x,
                finish_each_best=False,
            )
            out.iterations += searched.nit
            record["simulations"] = max(record.get("simulations", 0), searched.nfev)
            done = searched.schedule.duration if searched.feasible else None
            step: dict[str, Any] = {"start": start, "search": done, "polish": None}
            rounds.append(step)
            if searched.status == "interrupted" or done is None or done >= start - 0.5 * dt:
                log("search: no shorter point; the polished result stands")
                break
            out.result = searched
            if not self._out_of_time():
                self.polish()
                record = _merged(record, out.polish)
                if out.polish.get("kept"):
                    step["polish"] = out.result.schedule.duration
                    continue
            check = self.checked(searched)
            step["verified"] = bool(check["passed"])
            if check["passed"]:
                out.check = check
            else:
                out.result, out.check = previous, previous_check
            break
        assert out.result is not None
        record.update(rounds=rounds, end=out.result.schedule.duration, kept=True)
        out.polish = record

    def _verified_polish(
        self, polished: Result, start: float, record: dict[str, Any]
    ) -> tuple[Result, dict[str, Any]] | None:
        """The polished point (or the furthest holding at dt/5) and its check, if it verifies."""
        ws, out, log = self.ws, self.out, self.hooks.log
        assert out.result is not None
        x = polished.x
        if not ws.holds_finer(x):
            x = fine_restore(ws, out.result.x, x)
        ev = ws.evaluate(x)
        if ev.objective >= start - 0.5 * ws.problem.dt:
            log("polish: no shorter point holds at dt/5; the search's result stands")
            return None
        candidate = replace(polished, x=x, schedule=ev.schedule, evaluation=ev)
        verdict = self.checked(candidate)
        if verdict["passed"]:
            record.update(kept=True, end=ev.objective)
            log(f"polish: {ev.objective:.3f} s, verified at dt/5")
            return candidate, verdict
        log(
            f"polish: {ev.objective:.3f} s fails at dt/5 "
            f"({', '.join(verdict['violated'])}); the search's result stands"
        )
        return None


def _merged(first: dict[str, Any], later: dict[str, Any]) -> dict[str, Any]:
    """The polish record of several rounds: the first's start, the sums of their costs."""
    out = dict(first)
    for key in ("iterations", "wall_time", "solve_wall_time"):
        out[key] = first.get(key, 0) + later.get(key, 0)
    out["simulations"] = max(first.get("simulations", 0), later.get("simulations", 0))
    return out
