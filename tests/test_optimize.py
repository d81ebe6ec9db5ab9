"""Problem (7) on small missions whose optimum is known (joint tasks on a UR5)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from support import joint_task, mission

from sotseq.errors import SotseqError
from sotseq.jobs.optimize import optimize_mission
from sotseq.optimization import (
    FEASIBILITY,
    FiniteDifferences,
    ParallelEvaluator,
    Workspace,
    build_problem,
    solve,
)
from sotseq.optimization.moves import SEARCH_RESOLUTION
from sotseq.optimization.search import SEARCH_PATIENCE
from sotseq.simulation.reference import simulate

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations


def optimize(m, iterations=25, method="search", **kw):
    problem = build_problem(m, simulator="reference", **kw)
    grad = FiniteDifferences(workers=1)
    return problem, solve(problem, gradient=grad, max_iter=iterations, method=method)


def test_build_problem_counts_variables_and_constraints():
    m = mission(relations=[{"before": "a", "after": "b", "type": "regulated-begin"}])
    p = build_problem(m, simulator="reference")
    assert p.n_variables == 2 * 5 + 1 == m.parameter_count
    assert p.variable_names[:5] == ["dtI:a", "dtF:a", "lambda_i:a", "lambda_f:a", "beta:a"]
    assert p.variable_names[-1] == "t_end"
    # 1 relation, 2 terminations (8b), 2 x (7e), 2 x (8c), 2 robot families x (run + 2 tasks)
    assert p.n_constraints == 1 + 2 + 2 + 2 + 2 * 3
    assert "relation:a regulated-begin b" in p.constraint_names
    assert np.all(p.lower <= p.x0) and np.all(p.x0 <= p.upper)
    assert p.lower[p.variable_names.index("dtF:a")] > 0  # eq. (15) as a bound
    absolute = build_problem(m, simulator="reference", timing="absolute")
    assert absolute.variable_names[0] == "tI:a"
    assert absolute.n_constraints == p.n_constraints + 2 * 2  # (8a) is no longer a bound


def test_fixed_parameters_are_not_variables():
    tasks = [joint_task("a", "shoulder_pan_joint", 0.8), joint_task("b", "elbow_joint", 0.6)]
    tasks[0]["fixed"] = ["lambda_i", "beta"]
    p = build_problem(mission(tasks=tasks), simulator="reference")
    assert p.n_variables == 9
    assert "lambda_i:a" not in p.variable_names and "lambda_f:a" in p.variable_names


@pytest.mark.parametrize("method", ["search", "slsqp"])
def test_independent_tasks_on_disjoint_joints_run_concurrently(method):
    m = mission()
    p, r = optimize(m, method=method)
    assert r.feasible
    s = r.schedule
    assert s.entry[1] < s.removal[0] and s.entry[0] < s.removal[1]  # they overlap
    alone = [s.removal[k] - s.entry[k] for k in range(2)]
    # near the longer of the two, far from their sum
    assert s.duration <= max(alone) * 1.05 + m.dt
    assert s.duration < 0.7 * sum(alone)
    assert s.duration < 0.6 * p.x0[p.end_index]


def test_slsqp_with_patience_stops_where_its_best_point_stalls():
    m = mission()
    problem = build_problem(m, simulator="reference")

    def run(patience):
        grad = FiniteDifferences(workers=1)
        return solve(problem, gradient=grad, max_iter=25, method="slsqp", patience=patience)

    full, stopped = run(None), run(2)
    path = [(h.objective, h.best_feasible) for h in full.history]
    cut = [(h.objective, h.best_feasible) for h in stopped.history]
    assert len(cut) < len(path) and cut == path[: len(cut)]  # the same iterates, fewer
    assert stopped.status == "converged" and "the last 2 iterations" in stopped.message
    bests = [h.best_feasible for h in stopped.history]
    step = 0.5 * m.dt
    assert len(bests) >= 4  # it found shorter points before it stalled
    assert bests[-1] > bests[-3] - step  # the last two shortened it by less than half a step
    # and no earlier window of two did
    assert all(bests[k] <= bests[k - 2] - step for k in range(2, len(bests) - 1))
    assert stopped.x[problem.end_index] <= full.x[problem.end_index] + 2 * step


def test_end_begin_chain_never_overlaps_and_keeps_tolerances(tmp_path):
    rel = [{"before": "a", "after": "b", "type": "end-begin"}]
    m = mission(relations=rel)
    outcome = optimize_mission(
        m,
        tmp_path,
        simulator="reference",
        max_iter=25,
        workers=1,
        progress=None,
        log=lambda _m: None,
    )
    s = outcome.result.schedule
    assert outcome.exit_code == 0 and outcome.result.feasible
    assert s.removal[0] <= s.entry[1] + 1e-9
    check = outcome.verification
    assert check["passed"] and check["main_tasks_regulated_before_removal"]
    assert outcome.summary["ratio"] < 0.8
    assert outcome.summary["workers"] == 1  # the search's path depends on it


def test_a_binding_velocity_limit_is_just_met_and_verified(tmp_path):
    m = mission(velocity=0.3)  # the baseline (about 0.82 rad/s) is feasible
    outcome = optimize_mission(
        m,
        tmp_path,
        simulator="reference",
        max_iter=25,
        workers=1,
        progress=None,
        log=lambda _m: None,
    )
    assert outcome.exit_code == 0 and outcome.verification["passed"]
    run = simulate(m, outcome.result.schedule)
    ratio = np.max(np.abs(run.qd) / (0.3 * m.robot.velocity_limits))
    assert 0.9 <= ratio <= 1.0  # the limit binds, and holds
    fine = simulate(m, outcome.result.schedule, m.dt / 5)
    assert np.max(np.abs(fine.qd) / (0.3 * m.robot.velocity_limits)) <= 1.0
    _, free = optimize(mission())  # without the limit, the same tasks go faster
    assert outcome.result.schedule.duration > free.schedule.duration
    # the binding constraints: the gains stop at the velocity limit, or (at eq. (5)'s best
    # 1-D shape, at 99 % of the limit, where the probe's gains × 1.1 make the task miss
    # ε at its removal) at the task's own termination (8b); off the critical path (removed
    # before the end) they may be free
    binding = outcome.summary["binding"]
    assert set(binding) == {"a", "b"}, binding
    sched = outcome.result.schedule
    for name, b in binding.items():
        if b["gains"] == "free":
            assert sched.removal[m.task_index(name)] < sched.duration - m.dt, binding
        else:
            assert b["gains"].startswith(("velocity_limits", f"termination:{name}")), binding
    # each entry is at t = 0, kept later by the shared velocity limit, or free: an entry
    # off the critical path (its task removed before the end) may keep some slack
    for name, b in binding.items():
        assert b["entry"].startswith(("its bound", "velocity_limits", "free")), binding
        if b["entry"] == "free":
            assert sched.removal[m.task_index(name)] < sched.duration - m.dt, binding
    assert any(b["entry"] != "free" for b in binding.values())


def test_an_infeasible_mission_is_reported_with_its_violated_constraints():
    # task b drives the elbow to 3.3 rad, past its limit (pi); an initial configuration
    # beyond the limits is refused as bad input, so the violation comes from a task
    m = mission(
        tasks=[joint_task("a", "shoulder_pan_joint", 0.8), joint_task("b", "elbow_joint", 3.3)]
    )
    p, r = optimize(m, iterations=5)
    assert not r.feasible and r.status == "infeasible"
    violated = {n for n, g in zip(p.constraint_names, r.evaluation.g, strict=True) if g > 0}
    assert "joint_limits" in violated


def test_bad_problem_options_raise_library_errors():
    m = mission()
    with pytest.raises(SotseqError, match="valid: relative, absolute"):
        build_problem(m, timing="sideways", simulator="reference")
    with pytest.raises(SotseqError, match="valid: reference, fast"):
        build_problem(m, simulator="warp")
    with pytest.raises(SotseqError, match="margin"):
        build_problem(m, simulator="reference", margin=-1)
    problem = build_problem(m, simulator="reference")
    with pytest.raises(SotseqError, match="patience must be at least 1"):
        solve(problem, method="slsqp", patience=0)
    for limit in (-1.0, float("nan")):
        with pytest.raises(SotseqError, match="time limit must be >= 0 s"):
            solve(problem, time_limit=limit)


def test_every_search_iterate_is_feasible_and_the_result_holds_at_a_finer_step():
    p, r = optimize(mission(relations=[{"before": "a", "after": "b", "type": "begin-begin"}]))
    assert r.success and r.history
    assert all(h.max_violation <= FEASIBILITY for h in r.history)
    assert r.schedule.duration < 0.8 * p.x0[p.end_index]
    # the search previews the dt/5 verification: its result holds there too
    assert Workspace(p).holds_finer(r.x)


def test_parallel_evaluations_match_this_process_and_follow_new_margins():
    p = build_problem(mission(), simulator="fast", margin=0.02)
    ws = Workspace(p)
    xs = [p.x0, p.time_scaled(p.x0, 0.8), p.time_scaled(p.x0, 1.2)]
    ev = ParallelEvaluator(workers=2)
    try:
        for margins in (p.base_margins, p.base_margins + 0.5):  # the workers see new margins
            ws.set_margins(margins)
            expected = [ws.evaluate(x).g for x in xs]
            for got, want in zip(ev.g(ws, xs), expected, strict=True):
                np.testing.assert_array_equal(got, want)
    finally:
        ev.close()


def test_multi_start_search_reports_each_start_and_keeps_the_best():
    problem = build_problem(mission(), simulator="reference")
    grad = FiniteDifferences(workers=1)
    r = solve(problem, gradient=grad, max_iter=10, starts=2, seed=3)
    assert len(r.starts) == 2 and r.feasible
    held = [s["objective"] for s in r.starts if s["max_violation"] <= FEASIBILITY]
    assert held and r.schedule.duration <= min(held) + 1e-9
    assert Workspace(problem).holds_finer(r.x)


def test_a_solve_leaves_the_problem_unchanged_and_a_second_solve_repeats_it():
    p = build_problem(mission(), simulator="reference", margin=0.02)
    before = (p.x0.copy(), p.scale.copy(), p.base_margins.copy(), p.constraint_names)
    with pytest.raises(ValueError):  # the description is read-only
        p.x0[0] = 1.0
    grad = FiniteDifferences(workers=1)
    first, second = (solve(p, gradient=grad, max_iter=3) for _ in range(2))
    np.testing.assert_array_equal(first.x, second.x)  # a fresh workspace each time
    assert first.nfev == second.nfev
    np.testing.assert_array_equal(p.x0, before[0])
    np.testing.assert_array_equal(p.scale, before[1])
    np.testing.assert_array_equal(p.base_margins, before[2])
    assert p.constraint_names == before[3]
    ws = Workspace(p)  # a workspace carries its state into the next solve
    solve(p, gradient=grad, max_iter=3, workspace=ws)
    assert ws.evaluations > 0 and ws.best is not None
    with pytest.raises(SotseqError, match="another problem"):
        solve(build_problem(mission(), simulator="reference"), workspace=ws)


def test_the_search_retries_every_gain_move_before_it_stops(monkeypatch):
    """The move memory skips moves that failed; before stopping for lack of progress the
    search runs one more iteration with it cleared (every move at every factor)."""
    import sotseq.optimization.search as search_module

    memories: list[dict] = []
    speed_up = search_module.speed_up

    def recording(ws, evaluator, x, memory=None):
        memories.append(dict(memory or {}))
        return speed_up(ws, evaluator, x, memory)

    monkeypatch.setattr(search_module, "speed_up", recording)
    _, r = optimize(mission(relations=[{"before": "a", "after": "b", "type": "begin-begin"}]))
    assert "ftol" in r.message  # stopped for lack of progress, not by the iteration limit
    assert memories[0] == {} and any(memories[1:])  # the memory was in use
    used = next(i for i, m in enumerate(memories) if m)
    assert {} in memories[used:]  # and was cleared to retry every move


@pytest.mark.parametrize("each_best", [True, False])
def test_the_finishing_moves_run_from_each_new_best_iterate(monkeypatch, each_best):
    """Not only before stopping: after each iteration that shortens the best iterate, the
    finishing moves (shapes, gaps, compress) run from it, once per best, and the search
    goes on from their point when it is shorter, else from its own. With
    ``finish_each_best=False`` (a search from a polished point), only when it would stop
    (it needs :data:`SEARCH_PATIENCE` iterations without progress first)."""
    import sotseq.optimization.search as search_module

    calls: list[tuple[int, float]] = []  # (iterations before, start tEnd)
    iterations = {"n": 0}
    speed_up, finish = search_module.speed_up, search_module.finish

    def counting(ws, evaluator, x, memory=None):
        iterations["n"] += 1
        return speed_up(ws, evaluator, x, memory)

    def recording(ws, evaluator, x):
        calls.append((iterations["n"], float(x[ws.problem.end_index])))
        return finish(ws, evaluator, x)

    monkeypatch.setattr(search_module, "speed_up", counting)
    monkeypatch.setattr(search_module, "finish", recording)
    problem = build_problem(
        mission(relations=[{"before": "a", "after": "b", "type": "begin-begin"}]),
        simulator="reference",
    )
    r = solve(
        problem,
        gradient=FiniteDifferences(workers=1),
        max_iter=25,
        finish_each_best=each_best,
    )
    assert r.success and calls
    if each_best:  # after the first iteration, long before the search stops; it went on
        assert calls[0][0] == 1 and iterations["n"] > 1 and len(calls) >= 2
    else:
        assert calls[0][0] > SEARCH_PATIENCE
    starts = [start for _, start in calls]
    assert all(b < a - SEARCH_RESOLUTION for a, b in itertools.pairwise(starts))
    assert r.x[problem.end_index] <= min(starts) + 1e-12  # the best iterates stand


def test_margins_grown_by_the_preview_let_the_finishing_moves_run_again(monkeypatch):
    """Once the dt/5 preview grows the margins, the best that holds them may be one the
    finishing moves already started from: they run from it again (under the new
    margins). The preview is made to report a growth (none, in fact) on an iterate that
    is not a new best, after the moves first ran."""
    import sotseq.optimization.search as search_module

    starts: list[float] = []
    at_growth: list[int] = []
    finish, check_step = search_module.finish, search_module.check_step

    def recording(ws, evaluator, x):
        starts.append(float(x[ws.problem.end_index]))
        return finish(ws, evaluator, x)

    def growing_once(ws, x, passed, *, may_tighten):
        if starts and not at_growth and float(x[ws.problem.end_index]) > min(starts):
            at_growth.append(len(starts))
            return False, x  # "margins grown; x holds them"
        return check_step(ws, x, passed, may_tighten=may_tighten)

    monkeypatch.setattr(search_module, "finish", recording)
    monkeypatch.setattr(search_module, "check_step", growing_once)
    problem = build_problem(
        mission(relations=[{"before": "a", "after": "b", "type": "begin-begin"}]),
        simulator="reference",
    )
    r = solve(problem, gradient=FiniteDifferences(workers=1), max_iter=25)
    assert r.success and at_growth
    k = at_growth[0]
    assert len(starts) > k  # they ran again after the growth
    assert starts[k] >= min(starts[:k]) - SEARCH_RESOLUTION  # from no shorter a best


def test_a_schedule_maps_back_to_its_point():
    for timing in ("relative", "absolute"):
        p = build_problem(
            mission([{"before": "a", "after": "b", "type": "end-begin"}]),
            simulator="fast",
            timing=timing,
        )
        x = p.time_scaled(p.x0, 0.9)
        np.testing.assert_allclose(p.point(p.schedule(x)), x, atol=1e-12)
    fixed = [joint_task("a", "shoulder_pan_joint", 0.8), joint_task("b", "elbow_joint", 0.6)]
    fixed[1]["fixed"] = ["entry"]
    p = build_problem(mission(tasks=fixed), simulator="fast")
    s = p.schedule(p.x0)
    with pytest.raises(SotseqError, match="fixed parameter"):
        p.point(s.with_times(s.entry + np.array([0.0, 0.5]), s.removal + 0.5))


def test_close_gaps_shifts_what_follows_an_idle_stretch_together():
    """Two tasks, the second long after the first: shifting it with its removal and tEnd
    by the gap keeps the run feasible and the second task's own timing."""
    from sotseq.optimization.moves import SEARCH_GAP_MIN, close_gaps

    rel = [{"before": "a", "after": "b", "type": "regulated-begin"}]
    p = build_problem(mission(rel), simulator="fast")
    ws = Workspace(p)
    s = p.schedule(p.x0)
    late = s.with_times(s.entry + np.array([0.0, 3.0]), s.removal + np.array([0.0, 3.0]))
    x = p.point(late)
    assert ws.feasible(x)
    out = close_gaps(ws, ParallelEvaluator(workers=1), x)
    t = p.schedule(out)
    assert ws.feasible(out)
    assert t.duration <= late.duration - 3.0 + SEARCH_GAP_MIN
    assert t.removal[1] - t.entry[1] == pytest.approx(late.removal[1] - late.entry[1])
    assert t.entry[0] == late.entry[0] and t.removal[0] == late.removal[0]


def test_trials_run_ahead_leave_the_search_where_it_would_be(monkeypatch):
    """A round of one gain trial gives the idle worker the next move's first trial
    (moves.speed_up); the sweep ends at the same point with the same memory as without
    them, and every verdict kept for later is that of the workspace."""
    from support import TWO_HANDS

    import sotseq.optimization.moves as moves
    from sotseq.mission.model import load_mission

    problem = build_problem(load_mission(TWO_HANDS), margin=0.02)
    x = problem.time_scaled(problem.x0, 1.05)
    memory = {(t, m): 1.1 for t in problem.mission.task_names for m in moves.GAIN_MOVES}
    ev, other = ParallelEvaluator(workers=2), ParallelEvaluator(workers=2)
    try:
        ws = Workspace(problem)
        ahead_memory = dict(memory)
        ahead = moves.speed_up(ws, ev, x, ahead_memory)  # one factor each: rounds of one
        kept = dict(ev._ahead(ws))
        with monkeypatch.context() as m:
            m.setattr(moves, "_next_gain_trials", lambda *a, **k: [])
            plain_memory = dict(memory)
            plain = moves.speed_up(Workspace(problem), other, x, plain_memory)
    finally:
        ev.close()
        other.close()
    np.testing.assert_array_equal(ahead, plain)
    assert ahead_memory == plain_memory
    assert kept  # trials were run ahead
    for key, ok in kept.items():
        assert Workspace(problem).feasible(np.frombuffer(key)) == ok
    # a verdict kept answers the search without a simulation, a "no" as a "yes"
    gains = [i for i, v in enumerate(problem.variables) if v.kind.is_gain]
    bad = x.copy()
    bad[gains] = problem.upper[gains]
    assert not Workspace(problem).feasible(bad) and Workspace(problem).feasible(x)
    ev = ParallelEvaluator(workers=2)
    try:
        ws = Workspace(problem)
        assert moves.feasible(ws, ev, [problem.x0], spare=[bad, x]) == [True]
        runs = ev.simulations
        assert ev.known(ws, bad) is False and ev.known(ws, x) is None  # one idle worker
        assert moves.feasible(ws, ev, [bad]) == [False] and ev.simulations == runs
        assert moves.feasible(ws, ev, [problem.x0], spare=[bad, x]) == [True]
        assert ev.known(ws, x) is True  # the known spare is not run again: the next one is
        ws.set_margins(ws.margins + 0.5)
        assert ev.known(ws, bad) is None  # forgotten under new margins
    finally:
        ev.close()
