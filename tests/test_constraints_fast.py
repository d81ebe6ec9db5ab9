"""The culling collision model gives evaluate_constraints the same values as sampling."""

from __future__ import annotations

import pytest
from support import TWO_HANDS

from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.evaluate import CollisionModel, evaluate_constraints
from sotseq.mission.model import load_mission
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.reference import simulate

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations


def test_fast_collision_reductions_equal_sampled_ones_in_every_constraint():
    m = load_mission(TWO_HANDS)
    result = simulate(m, sequential_baseline(m))
    plain = evaluate_constraints(m, result, CollisionModel(m))
    fast = evaluate_constraints(m, result, FastCollisionModel(m))
    assert [c.name for c in plain] == [c.name for c in fast]
    for a, b in zip(plain, fast, strict=True):
        assert abs(a.value - b.value) <= 1e-12, a.name
        assert a.unit == b.unit and a.task == b.task
