"""The dt/5 rule: a schedule must hold at a finer Euler step; margins grow where it does not.

An optimized schedule sits on its constraints, so it can be an artefact of the Euler step
(high gains make the Euler regulation early by about λ·dt/2 of a task's duration). Every
result is therefore re-simulated at dt / :data:`FINER_FACTOR`: previewed with the
problem's simulator inside the search (:meth:`Workspace.holds_finer`,
:func:`after_preview`), verified with the reference simulator at the end
(:func:`sotseq.optimization.verify.verify`). Where the finer step breaks a constraint, its
margin grows by what the finer step moved it (:func:`grown`), and the optimization goes
on under the new margins: inside the search (:func:`after_preview`), or in a re-solve
after a failed verification (:func:`after_verification`). This module is the one home of
that rule.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from sotseq.optimization.evaluation import FEASIBILITY, TRIAL_ERRORS, log_failed_trial

if TYPE_CHECKING:
    from sotseq.optimization.workspace import Workspace

#: The verification's step is dt / FINER_FACTOR.
FINER_FACTOR = 5
#: Constraints this close to their bound (scaled, or within the problem's margin) count
#: as active when a verification fails.
ACTIVE_BAND = 1e-3


def broken_at_finer(fine: np.ndarray, base_margins: np.ndarray) -> np.ndarray:
    """Which constraints a finer step breaks: value/scale there beyond the first margins."""
    return fine + base_margins > FEASIBILITY


def grown(
    margins: np.ndarray,
    margin: float,
    fine: np.ndarray,
    coarse: np.ndarray,
    failed: np.ndarray,
    at_risk: np.ndarray | None = None,
) -> np.ndarray:
    """Margins grown where a finer step breaks a constraint.

    Args:
        margins: The current margins.
        margin: The problem's margin.
        fine: value/scale of each constraint (no margin) at the finer step.
        coarse: The same at the problem's step.
        failed: Which constraints the finer step breaks.
        at_risk: Which others to grow by what the finer step moved them (default: none),
            e.g. active constraints that it moved towards their bound.

    Returns:
        The new margins: on each failed constraint, twice what the finer step moved it,
        plus the problem's margin; on each one at risk, what it moved.
    """
    moved = np.maximum(fine - coarse, 0.0)
    grow = np.where(failed, 2.0 * moved + margin, 0.0)
    if at_risk is not None:
        grow = np.where(at_risk & ~failed, moved, grow)
    return margins + grow


def after_preview(ws: Workspace, x: np.ndarray) -> tuple[bool, np.ndarray | None]:
    """The dt/5 preview of x and the margins it asks for (the search's rule).

    Returns:
        ``(True, None)`` if x holds at dt/5. Else ``(False, margins)``: the margins grown
        on the constraints it breaks, or ``None`` when the preview itself raised (x does
        not hold, and there is nothing to learn for the margins).
    """
    coarse = ws.evaluate(x).g - ws.margins
    try:
        fine = ws.fine_values(x)
    except TRIAL_ERRORS as exc:
        log_failed_trial("the dt/5 preview of a trial", exc)
        return False, None
    failed = broken_at_finer(fine, ws.problem.base_margins)
    if not np.any(failed):
        return True, None
    return False, grown(ws.margins, ws.problem.margin, fine, coarse, failed)


def after_verification(ws: Workspace, x: np.ndarray, check: dict[str, Any]) -> np.ndarray:
    """The margins for a re-solve after x failed its dt/5 verification ``check``.

    The constraints that the finer step broke grow by how much it moved them, and the
    active ones it moved towards their bound by that much (an SQP result sits on many at
    once: growing only the broken ones moves the failure to the next).
    """
    problem = ws.problem
    fine = problem.values(check["constraints"])
    coarse = ws.evaluate(x).g - ws.margins
    active = coarse + ws.margins >= -max(problem.margin, ACTIVE_BAND)
    failed = np.isin(problem.constraint_names, check["violated"])
    return grown(ws.margins, problem.margin, fine, coarse, failed, active & (fine > coarse))


def skipped_verification(dt: float, factor: int = FINER_FACTOR) -> dict[str, Any]:
    """The verification record of a result whose dt/5 check a signal stopped."""
    return {
        "dt": dt / factor,
        "factor": factor,
        "passed": False,
        "interrupted": True,
        "violated": [],
        "constraints": [],
    }
