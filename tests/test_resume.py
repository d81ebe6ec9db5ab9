"""Runs resumed from an earlier run (sotseq.simulation.resume) are the whole runs."""

from __future__ import annotations

import numpy as np
import pytest

from sotseq.simulation.resume import Kept, RunInputs, first_difference, shared_rows

FIELDS = (
    "t",
    "q",
    "qd",
    "errors",
    "active",
    "regulation",
    "object_poses",
    "hinge_angles",
    "grasp_gap",
)


def _inputs(n=10, nt=2, entry=(0, 4), removal=(6, 9)) -> RunInputs:
    t = np.arange(n) * 0.1
    h = np.zeros((n, nt))
    for k in range(nt):
        h[entry[k] : removal[k], k] = 1.0
    return RunInputs(t, np.array(entry), np.array(removal), h, np.ones((3, nt)))


def test_the_first_difference_is_where_a_runs_inputs_first_differ():
    """The first point whose integration point, activations, events or the gains of a task
    in the stack differ; never the last point of either run."""
    a = _inputs()
    assert first_difference(a, a) == 9  # the base's last point is never kept
    assert first_difference(a, _inputs(n=7)) == 6
    moved = _inputs(entry=(0, 6))  # task 1 enters later: its activation differs from 4
    assert first_difference(a, moved) == 4
    assert first_difference(moved, a) == 4
    later = _inputs(removal=(6, 8))  # removal at 8 instead of 9
    assert first_difference(a, later) == 8
    gains = RunInputs(a.t, a.entry_index, a.removal_index, a.activation, a.gains.copy())
    gains.gains[1, 1] = 2.0  # λF of task 1, in the stack from point 4
    assert first_difference(a, gains) == 4
    t = a.t.copy()
    t[3] += 1e-3  # an integration point moved
    assert (
        first_difference(a, RunInputs(t, a.entry_index, a.removal_index, a.activation, a.gains))
        == 3
    )
    h = a.activation.copy()
    h[2, 0] = 0.5  # a transition
    assert first_difference(a, RunInputs(a.t, a.entry_index, a.removal_index, h, a.gains)) == 2


def test_the_kept_runs_give_the_longest_shared_prefix_and_keep_the_last_few():
    kept: Kept[RunInputs, str] = Kept(first_difference, size=2)
    a, b, c = _inputs(), _inputs(entry=(0, 6)), _inputs(removal=(6, 8))
    assert kept.best(a) == (None, 0)
    for run, name in ((a, "a"), (b, "b"), (c, "c")):
        kept.add(run, name)
    assert kept.best(_inputs(removal=(7, 8))) == ((c, "c"), 6)  # b differs at 4
    assert kept.best(a) == ((c, "c"), 8)  # a, the oldest, is gone
    assert kept.best(b) == ((b, "b"), 9)
    off: Kept[RunInputs, str] = Kept(first_difference, size=0)
    off.add(a, "a")
    assert off.best(a) == (None, 0)


def test_shared_rows_counts_the_leading_rows_equal_in_every_array():
    q = np.arange(12.0).reshape(6, 2)
    poses = np.zeros((6, 1, 4, 4))
    other = q.copy()
    other[4, 1] += 1e-12
    assert shared_rows((q, poses), (q, poses)) == 6
    assert shared_rows((q, poses), (other, poses)) == 4
    moved = poses.copy()
    moved[2, 0, 3, 3] = 2.0
    assert shared_rows((q, poses), (q, moved)) == 2
    assert shared_rows((q, poses), (q[:3], poses[:3])) == 3
    assert shared_rows((q, poses), (q[:0], poses[:0])) == 0


@pytest.fixture(scope="module")
def fridge_problem():
    from sotseq.mission.model import load_mission
    from sotseq.optimization import build_problem
    from sotseq.scenes.fridge import fridge_mission_path

    return build_problem(load_mission(fridge_mission_path()), margin=0.02)


def _trials(problem, rng, count):
    """One variable of the baseline moved: a time earlier, or a gain larger."""
    for _ in range(count):
        x = problem.x0.copy()
        i = int(rng.integers(x.size))
        kind = problem.variables[i].kind
        x[i] *= rng.uniform(1.05, 2.0) if kind.is_gain else rng.uniform(0.5, 1.0)
        yield np.clip(x, problem.lower, problem.upper)


@pytest.mark.slow  # the fridge: a hinged door, a carried can
def test_a_resumed_run_is_the_whole_run_to_the_bit(fridge_problem, rng):
    """Trials of one variable from the fridge's baseline, resumed from the runs before
    them, are their whole runs (every logged field, the objects' poses, the door's angle
    and the grasp gaps included); most are resumed after the first point."""
    from sotseq.simulation.compiled import FastModel

    problem = fridge_problem
    mission = problem.mission
    resumed, whole = FastModel(mission), FastModel(mission)
    whole.bases.size = 0
    resumed.simulate(problem.schedule(problem.x0))
    starts = []
    for x in _trials(problem, rng, 16):
        sched = problem.schedule(x)
        starts.append(resumed.bases.best(resumed.run_inputs(sched))[1])
        a, b = resumed.simulate(sched), whole.simulate(sched)
        for field in FIELDS:
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert sum(s > 0 for s in starts) >= 12, starts
    # the door is opened and the can carried: the objects' history is exercised
    assert np.ptp(resumed.bases.best(resumed.run_inputs(sched))[0][1].hinge_angles) > 1.0


@pytest.mark.slow  # the fridge
def test_a_resumed_checked_run_stops_where_the_whole_one_does(fridge_problem, rng):
    """The checks of the search's trials (RunChecks) on a resumed run: the points it keeps
    are checked as those it simulates, so its verdict and its run are the whole run's."""
    from sotseq.optimization import Workspace, evaluation
    from sotseq.simulation.compiled import FastModel

    problem = fridge_problem
    checks = evaluation.run_checks(problem, problem.mission, "", Workspace(problem).margins)
    resumed, whole = FastModel(problem.mission), FastModel(problem.mission)
    whole.bases.size = 0
    resumed.simulate(problem.schedule(problem.x0), checks.dt)
    seen = {"stopped": 0, "run": 0}
    for x in _trials(problem, rng, 16):
        sched = problem.schedule(x)
        a, b = resumed.simulate_checked(sched, checks), whole.simulate_checked(sched, checks)
        assert (a is None) == (b is None)
        seen["stopped" if a is None else "run"] += 1
        if a is not None:
            for field in FIELDS:
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert seen["stopped"] and seen["run"], seen


@pytest.mark.slow  # the fridge
def test_collision_bounds_resumed_from_a_kept_run_are_the_whole_bounds(fridge_problem, rng):
    """The lower bounds and swept lengths of a run that shares its first points with one
    bounded before are those computed from the first point, to the bit."""
    from sotseq.constraints.collisions import FastCollisionModel
    from sotseq.simulation.compiled import FastModel

    problem = fridge_problem
    mission = problem.mission
    sim = FastModel(mission)
    resumed, whole = FastCollisionModel(mission), FastCollisionModel(mission)
    whole._bounded.size = 0
    assert resumed.n_pairs > 0
    base = sim.simulate(problem.schedule(problem.x0))
    resumed.bounds(base.q, base.object_poses)
    starts = []
    for x in _trials(problem, rng, 6):
        run = sim.simulate(problem.schedule(x))
        starts.append(shared_rows((base.q, base.object_poses), (run.q, run.object_poses)))
        for a, b in zip(
            resumed.bounds(run.q, run.object_poses),
            whole.bounds(run.q, run.object_poses),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)
    assert sum(s > 0 for s in starts) >= 4, starts
