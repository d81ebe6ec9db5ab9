"""Runs resumed from an earlier run (sotseq.simulation.resume) are the whole runs."""

from __future__ import annotations

import numpy as np
import pytest

from sotseq.simulation.resume import Kept, RunInputs, first_difference, shared_rows


def assert_same_bits(a: np.ndarray, b: np.ndarray, what: str = "") -> None:
    """The same shape, type and bytes (NaN, −0.0 and all)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype, what
    assert np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes(), what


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
    small: Kept[RunInputs, str] = Kept(first_difference, nbytes=100)
    small.add(a, "a", 60)
    small.add(b, "b", 60)  # a goes: both would exceed the limit
    assert small.best(a)[0] == (b, "b")
    small.add(c, "c", 101)  # larger than the limit: not kept
    assert small.best(c)[0] == (b, "b")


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
    signed = q.copy()
    signed[0, 0] = -0.0  # the same number, not the same bits
    assert shared_rows((q,), (signed,)) == 0


@pytest.fixture(scope="module")
def fridge_problem():
    from sotseq.mission.model import load_mission
    from sotseq.optimization import build_problem
    from sotseq.scenes.fridge import fridge_mission_path

    return build_problem(load_mission(fridge_mission_path()), margin=0.02)


def _trials(problem, rng, count):
    """A walk from the baseline: one or two variables of the last point moved (a time
    earlier or later, a gain larger or smaller), so that resumed runs resume in turn."""
    x = problem.x0.copy()
    for _ in range(count):
        x = x.copy()
        for i in rng.choice(x.size, size=int(rng.integers(1, 3)), replace=False):
            kind = problem.variables[i].kind
            x[i] *= rng.uniform(0.8, 1.6) if kind.is_gain else rng.uniform(0.7, 1.05)
        x = np.clip(x, problem.lower, problem.upper)
        yield x


def _resumes_after_a_grasp(model, sched) -> tuple[int, bool]:
    """Where the next run of ``sched`` starts, and whether objects changed before it."""
    pair, start = model.bases.best(model.run_inputs(sched))
    if pair is None:
        return 0, False
    log = pair[1]
    return start, bool(np.searchsorted(log.history_points[: log.history_count[0]], start) > 0)


@pytest.mark.slow  # the fridge: a hinged door, a carried can
def test_a_resumed_run_is_the_whole_run_to_the_bit(fridge_problem, rng):
    """A walk of trials from the fridge's baseline, each resumed from the runs before it,
    gives the whole runs to the bit (every logged field, the objects' poses, the door's
    angle and the grasp gaps included); most resume after the first point, some after
    the door or the can was grasped or released. Writing into a result does not change
    the runs kept."""
    from sotseq.simulation.compiled import FastModel

    problem = fridge_problem
    mission = problem.mission
    resumed, whole = FastModel(mission), FastModel(mission)
    whole.bases.size = 0
    first = resumed.simulate(problem.schedule(problem.x0))
    for field in ("t", "entry_index", "removal_index", "q", "regulation"):
        getattr(first, field)[...] = 0  # the caller's arrays: the kept run is a copy
    starts, after_grasp = [], 0
    for x in _trials(problem, rng, 16):
        sched = problem.schedule(x)
        start, grasped = _resumes_after_a_grasp(resumed, sched)
        starts.append(start)
        after_grasp += grasped
        a, b = resumed.simulate(sched), whole.simulate(sched)
        for field in FIELDS:
            assert_same_bits(getattr(a, field), getattr(b, field), field)
    assert sum(s > 0 for s in starts) >= 12, starts
    assert after_grasp >= 3, starts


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
    seen = {"stopped": 0, "run": 0, "resumed": 0}
    for x in _trials(problem, rng, 24):
        sched = problem.schedule(x)
        seen["resumed"] += resumed.bases.best(resumed.run_inputs(sched, checks.dt))[1] > 0
        a, b = resumed.simulate_checked(sched, checks), whole.simulate_checked(sched, checks)
        assert (a is None) == (b is None)
        seen["stopped" if a is None else "run"] += 1
        if a is not None:
            for field in FIELDS:
                assert_same_bits(getattr(a, field), getattr(b, field), field)
    assert seen["stopped"] and seen["run"] and seen["resumed"] >= 18, seen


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
    prev = sim.simulate(problem.schedule(problem.x0))
    resumed.bounds(prev.q, prev.object_poses)
    starts = []
    for x in _trials(problem, rng, 6):
        run = sim.simulate(problem.schedule(x))
        starts.append(shared_rows((prev.q, prev.object_poses), (run.q, run.object_poses)))
        prev = run
        for a, b in zip(
            resumed.bounds(run.q, run.object_poses),
            whole.bounds(run.q, run.object_poses),
            strict=True,
        ):
            assert_same_bits(a, b)
    assert sum(s > 0 for s in starts) >= 4, starts


@pytest.mark.slow  # the fridge
def test_torques_resumed_from_a_kept_run_are_the_whole_torques(fridge_problem, rng):
    """RNEA on the points a run shares with one before it: the torques of the whole run,
    to the bit, the can's load included (some runs share points where it is held)."""
    from sotseq.constraints.dynamics import RobotDynamics, accelerations, held_masks
    from sotseq.simulation.compiled import FastModel

    problem = fridge_problem
    mission = problem.mission
    sim = FastModel(mission)
    resumed, whole = RobotDynamics(mission), RobotDynamics(mission)
    whole._kept.size = 0
    assert resumed.loads  # the can
    resumed.torques(sim.simulate(problem.schedule(problem.x0)))
    starts, loaded = [], 0
    for x in _trials(problem, rng, 16):
        run = sim.simulate(problem.schedule(x))
        qdd = accelerations(run)
        key, _ = resumed._states(run)
        start = resumed._kept.best((run.q, run.qd, qdd, run.object_poses, key))[1]
        starts.append(start)
        held = held_masks(mission, run)
        loaded += any(np.any(mask[:start]) for mask in held.values())
        assert_same_bits(resumed.torques(run, qdd), whole.torques(run, qdd))
    assert sum(s > 0 for s in starts) >= 12, starts
    assert loaded >= 2, starts
