"""A time limit on the optimization: the solve stops with its best point, verified as usual."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support import mission

from sotseq.jobs.demo import print_summary
from sotseq.jobs.optimize import optimize_mission
from sotseq.optimization import FiniteDifferences, Workspace, build_problem, solve

pytestmark = pytest.mark.slow  # optimizations

BEGIN_BEGIN = [{"before": "a", "after": "b", "type": "begin-begin"}]


def _solve(problem, limit, method="search"):
    grad = FiniteDifferences(workers=1)
    return solve(problem, gradient=grad, max_iter=25, method=method, time_limit=limit)


def test_a_time_limited_search_ends_on_the_best_iterate_it_reached(monkeypatch):
    """The search's path does not depend on the clock: cut by its deadline, its iterates
    are the first ones of the whole search, and its result is one of them (each held the
    dt/5 preview). The clock is replaced by a count of the search's rounds (the deadline
    passes at half of the whole search's), so that the cut falls mid-search on any
    machine. With no time at all (the real clock), it stops at its first trial, on its
    start."""
    problem = build_problem(mission(relations=BEGIN_BEGIN), simulator="reference")
    end = problem.end_index
    rounds = {"n": 0, "cut": None}

    def past_deadline(ws):
        rounds["n"] += 1
        return rounds["cut"] is not None and rounds["n"] > rounds["cut"]

    monkeypatch.setattr(Workspace, "past_deadline", past_deadline)
    full = _solve(problem, None)
    path = [h.objective for h in full.history]
    assert full.status != "time_limit" and len(path) >= 4
    rounds.update(n=0, cut=rounds["n"] // 2)
    cut = _solve(problem, 1e9)
    part = [h.objective for h in cut.history]
    assert cut.status == "time_limit" and cut.message == "the time limit was reached"
    assert cut.success and cut.feasible
    assert 0 < len(part) < len(path) and part == path[: len(part)]
    # one of them (the shortest that holds the margins as they grew), or the start
    assert cut.x[end] in [*part, problem.x0[end]] and cut.x[end] >= full.x[end]
    assert Workspace(problem).holds_finer(cut.x)
    monkeypatch.undo()
    start = _solve(problem, 0.0)
    assert start.status == "time_limit" and not start.history
    np.testing.assert_array_equal(start.x, problem.x0)


def test_a_time_limited_sqp_method_stops_after_its_iteration():
    """And the starts after the limit are not run; the workspace's deadline is the
    caller's again after the solve."""
    problem = build_problem(mission(), simulator="reference")
    ws = Workspace(problem)
    grad = FiniteDifferences(workers=1)
    r = solve(problem, gradient=grad, method="slsqp", starts=3, workspace=ws, time_limit=0.0)
    assert r.status == "time_limit" and r.message == "the time limit was reached"
    assert len(r.history) == 1 and len(r.starts) == 1 and r.feasible
    assert ws.deadline is None


def test_a_time_limited_job_skips_the_polish_and_verifies_what_it_has(tmp_path, capsys):
    """With a limit shorter than one trial, optimize writes its start (the baseline as
    build_problem's ``time_scale`` slows it down), verified at dt/5 (exit 0), says the
    polish was not run and why, and records the limit in report.json."""
    outcome = optimize_mission(
        mission(relations=BEGIN_BEGIN),
        tmp_path,
        simulator="reference",
        workers=1,
        time_limit=1e-3,
        log=lambda _line: None,
        progress=None,
    )
    s = outcome.summary
    assert outcome.exit_code == 0 and s["verified"] and s["status"] == "time_limit"
    assert s["ratio"] == pytest.approx(1.05)  # the start: the baseline slowed down 5 %
    assert s["polish"] == {"tried": False, "skipped": "the time limit was reached"}
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["optimization"]["time_limit"] == 1e-3
    print_summary(outcome)
    printed = capsys.readouterr().out
    assert "(time limit 0.001 s)" in printed
    assert "not run (the time limit was reached)" in printed
    assert "time_limit (search)" in printed
