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
