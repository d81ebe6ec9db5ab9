"""The solve-verify-polish loop: the reference verification goes to the point written."""

from __future__ import annotations

import pytest
from support import mission

from sotseq.optimization import Workspace, build_problem
from sotseq.optimization.gradients import ExactGradient
from sotseq.optimization.refine import Hooks, RefineOptions, refine
from sotseq.optimization.robust import verify_stacked


def _refined(polish: bool):
    m = mission([{"before": "a", "after": "b", "type": "end-begin"}])
    problem = build_problem(m)
    ws = Workspace(problem)
    checked: list[float] = []

    def verify(r):
        checked.append(r.schedule.duration)
        return verify_stacked(problem, r.schedule, coarse=r.evaluation.result)

    grad = ExactGradient(workers=1)
    try:
        out = refine(ws, grad, RefineOptions(max_iter=4, polish=polish), Hooks(verify, print))
    finally:
        grad.close()
    return out, checked


@pytest.mark.slow  # two optimizations with a polish
def test_one_reference_verification_of_the_schedule_written():
    search, search_checked = _refined(polish=False)
    assert search.check["passed"] and not search.polish["tried"]
    assert search_checked == [search.result.schedule.duration]

    out, checked = _refined(polish=True)
    assert out.check["passed"] and out.polish["tried"]
    # the search's result held the dt/5 preview: polished first, then one verification,
    # of what is returned (the polished point if kept, else the search's result)
    assert checked == [out.result.schedule.duration]
    assert out.polish["start"] == pytest.approx(search.result.schedule.duration, abs=1e-12)
    if out.polish["kept"]:
        assert out.result.schedule.duration < out.polish["start"]
    else:
        assert out.result.schedule.duration == out.polish["start"]
