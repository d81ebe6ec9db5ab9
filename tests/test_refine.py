"""The solve-verify-polish loop: the reference verification goes to the point written."""

from __future__ import annotations

from pathlib import Path

import pytest
from support import mission

from sotseq.mission.model import load_mission
from sotseq.optimization import Workspace, build_problem
from sotseq.optimization.gradients import ExactGradient
from sotseq.optimization.refine import Hooks, RefineOptions, refine
from sotseq.optimization.robust import verify_stacked

TWO_HANDS = Path(__file__).resolve().parents[1] / "examples" / "talos_two_hands.yaml"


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
    # the search's result held the dt/5 preview: polished first, then one verification
    # per point kept (the polished point, then each round's), the last of what is returned
    assert checked[-1] == out.result.schedule.duration
    assert out.polish["start"] == pytest.approx(search.result.schedule.duration, abs=1e-12)
    if out.polish["kept"]:
        assert checked == sorted(checked, reverse=True)
        assert out.result.schedule.duration < out.polish["start"]
        rounds = out.polish["rounds"]
        assert rounds and rounds[0]["start"] == checked[0]
        assert len(checked) == 1 + sum(
            r["polish"] is not None or bool(r.get("verified")) for r in rounds
        )
    else:  # a polished point that held the preview failed its verification, at most
        assert out.result.schedule.duration == out.polish["start"]
        assert len(checked) <= 2 and all(d < out.polish["start"] for d in checked[:-1])


@pytest.mark.slow  # the two-hands example: search, polish, and two more rounds
def test_search_goes_on_from_the_polished_point():
    """After a kept polish the search starts again from it, and every point kept is
    verified at dt/5. (On the two-hands example the round's search shortened the polished
    point while one worker bisected each time by halves; with the search's path now that
    of every worker count, it ends where the polish did.)"""
    m = load_mission(TWO_HANDS)
    problem = build_problem(m, margin=0.02)
    ws = Workspace(problem)
    checked: list[tuple[float, bool]] = []

    def verify(r):
        record = verify_stacked(problem, r.schedule, coarse=r.evaluation.result)
        checked.append((r.schedule.duration, record["passed"]))
        return record

    grad = ExactGradient(workers=1)
    try:
        out = refine(ws, grad, RefineOptions(max_iter=30), Hooks(verify, lambda _m: None))
    finally:
        grad.close()
    assert out.polish["kept"] and out.check["passed"]
    rounds = out.polish["rounds"]
    assert checked[0] == (rounds[0]["start"], True)  # the polished point, verified
    assert rounds[0]["search"] is not None and rounds[0]["search"] <= rounds[0]["start"]
    assert out.result.schedule.duration <= rounds[0]["start"] < out.polish["start"]
    assert checked[-1] == (out.result.schedule.duration, True)
    assert out.polish["end"] == out.result.schedule.duration
