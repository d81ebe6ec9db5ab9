"""The packaged fridge experiment: valid, a feasible baseline, and an optimization that helps."""

from __future__ import annotations

import numpy as np
import pytest

from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.evaluate import evaluate_constraints
from sotseq.mission.model import load_mission
from sotseq.optimization import FiniteDifferences, build_problem, solve
from sotseq.scenes.fridge import fridge_mission_path
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.compiled import simulate_fast

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations


@pytest.fixture(scope="module")
def fridge():
    return load_mission(fridge_mission_path())


@pytest.fixture(scope="module")
def baseline(fridge):
    return sequential_baseline(fridge, simulator="fast")


def test_the_fridge_mission_has_the_papers_eleven_tasks(fridge):
    assert len(fridge.tasks) == 11
    assert fridge.robot.nv >= 14
    assert any(t.optional for t in fridge.tasks)
    assert {o.name for o in fridge.objects if o.hinge is not None}
    assert fridge.constraints.collisions


def test_the_baseline_is_feasible_opens_the_door_and_carries_the_can(fridge, baseline):
    run = simulate_fast(fridge, baseline)
    cons = evaluate_constraints(fridge, run, FastCollisionModel(fridge))
    assert [c.name for c in cons if not c.holds] == []
    main = [k for k, t in enumerate(fridge.tasks) if not t.optional]
    assert np.all(np.isfinite(run.regulation[main]))
    assert np.max(np.abs(run.hinge_angles)) > 1.0  # the door really opens
    names = [o.name for o in fridge.objects]
    can = next(n for n in names if "can" in n)
    moved = (
        run.object_poses[-1, names.index(can), :3, 3] - run.object_poses[0, names.index(can), :3, 3]
    )
    assert np.linalg.norm(moved) > 0.1  # the can leaves the shelf with the hand


def test_a_short_optimization_shortens_the_mission_and_stays_feasible(fridge, baseline):
    problem = build_problem(fridge, simulator="fast", start=baseline, margin=0.02)
    result = solve(problem, gradient=FiniteDifferences(workers=2), max_iter=1)
    assert result.feasible
    assert result.evaluation.max_violation <= 1e-6
    s, run = result.schedule, result.evaluation.result
    assert s.duration < baseline.duration - 1.0  # shorter, by more than a second
    # feasible for the exact collision model too, at every point (the search samples the
    # collisions every 40 ms and keeps a margin for what falls between two samples)
    exact = evaluate_constraints(fridge, simulate_fast(fridge, s), FastCollisionModel(fridge))
    assert [c.name for c in exact if not c.holds] == []
    # the optimizer finds the overlap by itself (no relation asks for it): the left arm
    # moves into the fridge area before the door is open
    k = {t.name: i for i, t in enumerate(fridge.tasks)}
    assert s.entry[k["approach_can"]] < run.regulation[k["open_fridge"]]
