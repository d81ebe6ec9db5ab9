"""A trial schedule whose simulation raises is infeasible; the optimization goes on."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from sotseq.errors import SimulationError, library_errors
from sotseq.mission.model import mission_from_dict
from sotseq.optimization import (
    FAILED_TRIAL,
    FEASIBILITY,
    Workspace,
    build_problem,
    evaluation,
    solve,
)
from sotseq.simulation.reference import simulate


@pytest.mark.slow  # an optimization
def test_a_trial_that_raises_counts_as_infeasible_and_the_search_goes_on(
    ur5_joints_mission, monkeypatch, caplog
):
    mission = mission_from_dict(ur5_joints_mission)
    problem = build_problem(mission, simulator="reference")
    ws = Workspace(problem)
    calls = [0]

    def flaky(m, sched, dt=None):
        calls[0] += 1
        if calls[0] % 3 == 0:  # every third trial: what an SVD that diverges raises
            raise np.linalg.LinAlgError("SVD did not converge")
        return simulate(m, sched, dt)

    monkeypatch.setattr(evaluation, "get_simulator", lambda _name: flaky)
    with caplog.at_level(logging.WARNING, logger="sotseq.optimization"):
        result = solve(problem, max_iter=2, method="search")
    assert calls[0] >= 6  # several trials failed...
    failed = [r for r in caplog.records if "SVD did not converge" in r.getMessage()]
    assert failed and "counts as infeasible" in failed[0].getMessage()
    assert result.feasible and result.evaluation.max_violation <= FEASIBILITY  # ...it went on
    assert result.schedule.duration <= problem.x0[problem.end_index] + 1e-9
    # a failed trial itself is infeasible by FAILED_TRIAL in every constraint
    x = problem.x0.copy()
    x[problem.end_index] *= 1.01
    calls[0] = 2  # the next call raises
    ev = ws.evaluate(x)
    assert np.all(ev.g == FAILED_TRIAL) and ev.max_violation == FAILED_TRIAL


def test_foreign_errors_become_one_line_simulation_errors():
    for exc in (ValueError("a\nb"), RuntimeError("r"), TypeError("t"), ZeroDivisionError("z")):
        try:
            with library_errors("the simulation"):
                raise exc
        except SimulationError as err:
            assert str(err).startswith(f"the simulation failed: {type(exc).__name__}")
            assert "\n" not in str(err)
        else:
            raise AssertionError("not converted")


@pytest.mark.slow  # Talos, collisions
def test_a_trials_verdict_is_that_of_its_full_evaluation(rng):
    """The search's trials reduce the collisions last (evaluation.trial): a trial that
    fails before them is infeasible in full, and one that does not is evaluated in full,
    to the bit; the workspace's verdict, and the workers' (evaluation.verdict, the
    collisions decided against floors), are the full evaluation's."""
    from support import TWO_HANDS

    from sotseq.mission.model import load_mission

    problem = build_problem(load_mission(TWO_HANDS))
    full, lazy = Workspace(problem), Workspace(problem)
    collision = np.array([c.startswith("collision") for c in problem.constraint_names])
    assert np.any(collision)
    gains = [i for i, v in enumerate(problem.variables) if v.kind.is_gain]
    seen = {"cut": 0, "full": 0}
    for k in range(12):
        if k % 2:  # slower than the baseline: every constraint but the collisions holds
            x = problem.time_scaled(problem.x0, rng.uniform(1.0, 1.3))
        else:  # faster, with larger gains: most fail before the collisions
            x = problem.time_scaled(problem.x0, rng.uniform(0.3, 1.0))
            x[gains] *= rng.uniform(0.8, 3.0, size=len(gains))
        x = np.clip(x, problem.lower, problem.upper)
        ev = full.evaluate(x)
        cut = evaluation.trial(lazy, x)
        if cut is None:
            seen["cut"] += 1
            assert np.max(ev.g[~collision]) > FEASIBILITY  # it failed before the collisions
        else:
            seen["full"] += 1
            np.testing.assert_array_equal(cut.g, ev.g)
            assert [c.name for c in cut.constraints] == [c.name for c in ev.constraints]
        assert Workspace(problem).feasible(x) == (ev.max_violation <= FEASIBILITY)
        assert evaluation.verdict(Workspace(problem), x) == (ev.max_violation <= FEASIBILITY)
    assert seen["cut"] and seen["full"], seen


@pytest.mark.slow  # Talos
def test_the_workers_verdict_is_no_where_only_a_collision_fails(rng):
    """The table raised into the hands' way: slow trials break their collision
    constraints alone, and evaluation.verdict (the collisions decided against floors)
    says no, as the full evaluation."""
    import yaml
    from support import TWO_HANDS

    data = yaml.safe_load(TWO_HANDS.read_text())
    data["objects"][0]["pose"]["position"] = [0.6, 0.0, 0.78]
    problem = build_problem(mission_from_dict(data, base_dir=TWO_HANDS.parent), margin=0.02)
    collision = np.array([n.startswith("collision") for n in problem.constraint_names])
    ws = Workspace(problem)
    for _ in range(4):
        x = problem.time_scaled(problem.x0, rng.uniform(1.0, 1.3))
        ev = ws.evaluate(x)
        assert np.max(ev.g[~collision]) <= FEASIBILITY < np.max(ev.g[collision])
        assert not evaluation.verdict(ws, x)


@pytest.mark.slow  # Talos
@pytest.mark.parametrize(("acceleration", "margin"), [(None, 0.0), (150.0, 0.02)])
def test_a_checked_run_stops_where_a_checked_constraint_fails(rng, acceleration, margin):
    """A run with the search's checks (evaluation.checked_runs) stops only where its full
    evaluation breaks a termination, a regulated relation or a limit (velocity,
    acceleration), and always where it breaks one of the first two; otherwise it is the
    plain run, to the bit; the trial's verdict is the full one. With acceleration limits
    (150 rad/s²: the slow trials' first switch reaches 182), a run also stops where they
    alone fail; with a margin, the checks take it."""
    import yaml
    from support import TWO_HANDS

    data = yaml.safe_load(TWO_HANDS.read_text())
    if acceleration is not None:
        data["constraints"]["acceleration_limits"] = acceleration
    problem = build_problem(mission_from_dict(data, base_dir=TWO_HANDS.parent), margin=margin)
    names = problem.constraint_names
    ws = Workspace(problem)
    events = np.array([n.startswith("termination:") or "regulated-" in n for n in names])
    accelerations = np.array([n.startswith("acceleration_limits") for n in names])
    limited = accelerations | np.array([n.startswith("velocity_limits") for n in names])
    assert any(n.startswith("velocity_limits@") for n in names)
    assert any("regulated-begin" in n for n in names)
    assert np.any(accelerations) == (acceleration is not None)
    gains = [i for i, v in enumerate(problem.variables) if v.kind.is_gain]
    seen = {"stopped": 0, "run": 0, "by acceleration alone": 0}
    for k in range(16):
        x = problem.time_scaled(problem.x0, rng.uniform(1.0, 1.3) if k % 3 == 0 else 0.5)
        if k % 3:  # faster, larger gains: most break a checked constraint
            x[gains] *= rng.uniform(0.8, 6.0 if k % 3 == 1 else 2.0, size=len(gains))
        x = np.clip(x, problem.lower, problem.upper)
        sched = problem.schedule(x)
        ev = ws.evaluate(x)
        runs = evaluation.checked_runs(problem, sched, ws.margins)
        if runs is None:
            seen["stopped"] += 1
            assert np.max(ev.g[events | limited]) > FEASIBILITY
            seen["by acceleration alone"] += bool(np.max(ev.g[~accelerations]) <= FEASIBILITY)
        else:
            assert np.max(ev.g[events]) <= FEASIBILITY
            seen["run"] += 1
            plain = evaluation.stacked_runs(problem, sched, problem.dt)
            for field in ("t", "q", "qd", "errors", "active", "regulation"):
                np.testing.assert_array_equal(getattr(runs[0], field), getattr(plain[0], field))
        assert evaluation.holds(evaluation.trial(Workspace(problem), x)) == (
            ev.max_violation <= FEASIBILITY
        )
    assert seen["stopped"] and (seen["run"] or acceleration), seen
    if acceleration is not None:
        assert seen["by acceleration alone"], seen
