"""Schedules: absolute and relative timing (eqs. 12-13), JSON files, the sequential baseline."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
import support

from sotseq.errors import ScheduleError
from sotseq.mission.model import mission_from_dict
from sotseq.schedule.model import (
    Schedule,
    from_relative,
    load_schedule,
    mission_schedule,
    predecessors,
    schedule_from_dict,
    schedule_to_dict,
    to_relative,
    topological_order,
)
from sotseq.simulation.baseline import initial_schedule, sequential_baseline
from sotseq.simulation.reference import simulate


def joints_task(name: str, joint: str, target: float, **extra) -> dict:
    return {
        "name": name,
        "type": "joints",
        "joints": [joint],
        "target": [target],
        "tolerance": 0.01,
        "gain": {"lambda_i": 2.0, "lambda_f": 4.0, "beta": 5.0},
        **extra,
    }


def talos_mission(tasks: list[dict], relations: list[dict] = (), **extra) -> dict:
    fields = {
        "robot": support.talos_robot(initial=None),
        "tasks": tasks,
        "relations": list(relations),
    }
    return support.talos_mission("sched", **(fields | extra))


@pytest.fixture(scope="module")
def graph_mission():
    """Five tasks with begin-begin and end-begin relations (a DAG, not a chain)."""
    tasks = [
        joints_task("a", "gripper_left_joint", -0.3),
        joints_task("b", "gripper_right_joint", -0.3),
        joints_task("c", "head_1_joint", 0.2),
        joints_task("d", "head_2_joint", 0.2),
        joints_task("e", "torso_1_joint", 0.1),
    ]
    relations = [
        {"before": "a", "after": "c", "type": "end-begin"},
        {"before": "b", "after": "c", "type": "begin-begin"},
        {"before": "c", "after": "d", "type": "end-begin"},
        {"before": "a", "after": "d", "type": "begin-begin"},
        {"before": "b", "after": "e", "type": "regulated-begin"},  # not in eq. (12)
    ]
    return mission_from_dict(talos_mission(tasks, relations))


@pytest.fixture(scope="module")
def chain_mission():
    """Three tasks, each entering once the previous one is removed (end-begin chain)."""
    tasks = [
        joints_task("open", "gripper_left_joint", -0.4),
        joints_task("look", "head_2_joint", 0.3),
        joints_task("turn", "torso_1_joint", 0.15),
    ]
    relations = [
        {"before": "open", "after": "look", "type": "end-begin"},
        {"before": "look", "after": "turn", "type": "end-begin"},
    ]
    return mission_from_dict(talos_mission(tasks, relations))


def gains(mission):
    n = len(mission.tasks)
    return np.full(n, 1.0), np.full(n, 2.0), np.full(n, 3.0)


# -- absolute <-> relative, eqs. (12)-(13) --------------------------------------------


def test_predecessors_are_the_begin_begin_and_end_begin_relations_only(graph_mission):
    idx = {n: k for k, n in enumerate(graph_mission.task_names)}
    preds = predecessors(graph_mission)
    assert preds[idx["c"]] == ([idx["b"]], [idx["a"]])
    assert preds[idx["d"]] == ([idx["a"]], [idx["c"]])
    assert preds[idx["e"]] == ([], [])  # regulated-begin is not a predecessor of eq. (12)


def test_from_relative_follows_eq_12_and_13(graph_mission):
    n = len(graph_mission.tasks)
    dti = np.array([0.1, 0.2, 0.3, 0.4, 0.5])
    dtf = np.array([1.0, 1.5, 0.7, 0.2, 0.9])
    s = from_relative(graph_mission, dti, dtf, *gains(graph_mission), end=9.0)
    a, b, c, d, _ = range(n)
    assert s.entry[a] == pytest.approx(0.1) and s.entry[b] == pytest.approx(0.2)
    assert s.entry[c] == pytest.approx(max(s.entry[b], s.removal[a]) + 0.3)  # (12)
    assert s.entry[d] == pytest.approx(max(s.entry[a], s.removal[c]) + 0.4)
    np.testing.assert_allclose(s.removal - s.entry, dtf)  # (13)
    assert s.end == 9.0


def test_relative_to_absolute_round_trips_on_random_delays(graph_mission, rng):
    for _ in range(20):
        dti = rng.uniform(0.0, 2.0, 5)
        dtf = rng.uniform(0.1, 3.0, 5)
        s = from_relative(graph_mission, dti, dtf, *gains(graph_mission), end=0.0)
        back_i, back_f = to_relative(graph_mission, s)
        np.testing.assert_allclose(back_i, dti, atol=1e-12)
        np.testing.assert_allclose(back_f, dtf, atol=1e-12)


def test_absolute_to_relative_round_trips_on_random_absolute_schedules(graph_mission, rng):
    """to_relative then from_relative gives back any absolute schedule (eqs. 12-13)."""
    for _ in range(20):
        entry = rng.uniform(0.0, 3.0, 5)
        removal = entry + rng.uniform(0.1, 2.0, 5)
        s = Schedule(entry, removal, *gains(graph_mission), end=float(removal.max()))
        d_i, d_f = to_relative(graph_mission, s)
        back = from_relative(graph_mission, d_i, d_f, *gains(graph_mission), s.end)
        np.testing.assert_allclose(back.entry, s.entry, atol=1e-12)
        np.testing.assert_allclose(back.removal, s.removal, atol=1e-12)
        assert np.all(d_f > 0)  # (15) follows from (8a)


def test_a_task_entering_before_its_predecessor_gets_a_negative_delay(graph_mission):
    """Such a schedule violates eq. (14), 0 <= dtI; to_relative shows it by the sign."""
    s = from_relative(graph_mission, np.full(5, 0.5), np.ones(5), *gains(graph_mission), 0)
    c = graph_mission.task_index("c")
    early = s.entry.copy()
    early[c] = s.removal[graph_mission.task_index("a")] - 0.25
    d_i, _ = to_relative(graph_mission, s.with_times(early, early + 1.0))
    assert d_i[c] == pytest.approx(-0.25)


def test_a_chain_lasts_the_sum_of_its_delays(chain_mission, rng):
    """For a chain of end-begin tasks, tEnd = sum dtI + sum dtF (the paper's remark)."""
    dti, dtf = rng.uniform(0, 1, 3), rng.uniform(0.2, 2, 3)
    s = from_relative(chain_mission, dti, dtf, *gains(chain_mission), end=0.0)
    assert float(np.max(s.removal)) == pytest.approx(dti.sum() + dtf.sum())
    np.testing.assert_allclose(s.entry[1:], s.removal[:-1] + dti[1:])


def test_duration_is_the_larger_of_tend_and_the_last_removal(chain_mission):
    s = from_relative(chain_mission, np.zeros(3), np.ones(3), *gains(chain_mission), end=1.0)
    assert s.duration == pytest.approx(3.0)
    assert s.with_times(s.entry, s.removal, end=5.0).duration == 5.0


# -- the mission's own schedule and JSON files ----------------------------------------


def test_mission_schedule_names_the_tasks_without_one():
    m = mission_from_dict(
        talos_mission(
            [
                joints_task("a", "gripper_left_joint", -0.3, schedule={"entry": 0, "removal": 1}),
                joints_task("b", "gripper_right_joint", -0.3),
            ]
        )
    )
    with pytest.raises(ScheduleError, match="tasks without a schedule: b"):
        mission_schedule(m)


def test_mission_schedule_reads_times_gains_and_end():
    m = mission_from_dict(
        talos_mission(
            [joints_task("a", "gripper_left_joint", -0.3, schedule={"entry": 0.5, "removal": 2})],
            end=3.0,
        )
    )
    s = mission_schedule(m)
    assert (s.entry[0], s.removal[0], s.end) == (0.5, 2.0, 3.0)
    assert (s.lambda_i[0], s.lambda_f[0], s.beta[0]) == (2.0, 4.0, 5.0)


def test_schedule_json_round_trips(graph_mission, tmp_path, rng):
    s = from_relative(
        graph_mission, rng.uniform(0, 1, 5), rng.uniform(0.1, 2, 5), *gains(graph_mission), 7.5
    )
    reg = s.entry + 0.05
    reg[2] = np.nan
    data = schedule_to_dict(graph_mission, s, reg, 0.01)
    assert data["mission"] == "sched" and data["dt"] == 0.01
    assert data["duration"] == s.duration
    assert data["tasks"][2]["regulation"] is None
    assert set(data["tasks"][0]) == {
        "name",
        "entry",
        "removal",
        "regulation",
        "lambda_i",
        "lambda_f",
        "beta",
        "priority",
    }
    path = tmp_path / "schedule.json"
    path.write_text(json.dumps(data))
    back = load_schedule(graph_mission, path)
    for key in ("entry", "removal", "lambda_i", "lambda_f", "beta"):
        np.testing.assert_array_equal(getattr(back, key), getattr(s, key))
    assert back.end == s.end


def test_schedule_json_task_order_does_not_matter(graph_mission):
    s = from_relative(graph_mission, np.zeros(5), np.ones(5), *gains(graph_mission), 0)
    data = schedule_to_dict(graph_mission, s)
    data["tasks"].reverse()
    np.testing.assert_array_equal(schedule_from_dict(graph_mission, data).entry, s.entry)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["tasks"].pop(), r"missing \['e'\]"),
        (lambda d: d["tasks"][0].update(name="zz"), r"unknown \['zz'\].*valid: a, b, c, d, e"),
        (lambda d: d["tasks"][1].update(entry="soon"), "task 'b' field 'entry' must be a number"),
        (lambda d: d["tasks"][1].update(removal=-1.0), "task 'b' needs 0 <= entry < removal"),
        (lambda d: d["tasks"][1].update(lambda_i=9.0), "task 'b'"),
        (lambda d: d.pop("tasks"), "must be an object with a 'tasks' list"),
    ],
)
def test_bad_schedule_json_is_one_error_naming_the_task_and_field(graph_mission, change, message):
    s = from_relative(graph_mission, np.zeros(5), np.ones(5), *gains(graph_mission), 0)
    data = schedule_to_dict(graph_mission, s)
    change(data)
    with pytest.raises(ScheduleError, match=message):
        schedule_from_dict(graph_mission, data)


def test_malformed_schedule_json_names_the_line(graph_mission, tmp_path):
    path = tmp_path / "schedule.json"
    path.write_text('{"tasks": [\n  {"name": "a",\n}')
    with pytest.raises(ScheduleError, match="malformed JSON at line"):
        load_schedule(graph_mission, path)


# -- the sequential baseline -----------------------------------------------------------


def test_topological_order_respects_every_relation_with_priority_ties(graph_mission):
    order = topological_order(graph_mission)
    pos = {graph_mission.task_names[k]: i for i, k in enumerate(order)}
    for r in graph_mission.relations:
        assert pos[r.before] < pos[r.after]
    assert order == [0, 1, 2, 3, 4]  # already consistent: priority order is kept


def test_topological_order_rejects_relations_with_no_sequential_order():
    """a regulated-end b and b regulated-end a can hold together, but not one at a time."""
    m = mission_from_dict(
        talos_mission(
            [joints_task("a", "gripper_left_joint", -0.3), joints_task("b", "head_1_joint", 0.2)],
            [
                {"before": "a", "after": "b", "type": "regulated-end"},
                {"before": "b", "after": "a", "type": "regulated-end"},
            ],
        )
    )
    with pytest.raises(ScheduleError, match="cycle"):
        topological_order(m)


@pytest.fixture(scope="module")
def baseline_case():
    """Three tasks whose relations reverse the priority order: c, then b, then a."""
    tasks = [
        joints_task("a", "gripper_left_joint", -0.4),
        joints_task("b", "head_1_joint", 0.3),
        joints_task("c", "head_2_joint", -0.3, gain={"lambda_i": 1.0, "lambda_f": 3.0}),
    ]
    relations = [
        {"before": "c", "after": "b", "type": "regulated-begin"},
        {"before": "b", "after": "a", "type": "end-end"},
    ]
    m = mission_from_dict(talos_mission(tasks, relations))
    s = sequential_baseline(m)
    return m, s, simulate(m, s)


def test_baseline_runs_one_task_at_a_time_in_an_order_that_respects_relations(baseline_case):
    m, s, result = baseline_case
    order = np.argsort(s.entry)
    assert [m.task_names[k] for k in order] == ["c", "b", "a"]
    assert s.entry[order[0]] == 0.0
    for prev, nxt in itertools.pairwise(order):
        assert s.entry[nxt] == s.removal[prev]  # enters when the previous one is removed
    assert s.end == pytest.approx(float(np.max(s.removal)))
    assert np.all(result.active.sum(axis=1) <= 1)  # never two tasks in the stack


def test_baseline_removes_each_task_at_its_regulation_time(baseline_case):
    m, s, result = baseline_case
    np.testing.assert_allclose(result.regulation, s.removal, atol=1e-9)
    for k, spec in enumerate(m.tasks):
        assert result.errors[result.removal_index[k], k] == pytest.approx(spec.tolerance, abs=1e-9)
    # regulation instants are not snapped to the grid
    assert np.all(np.abs(s.removal / m.dt - np.round(s.removal / m.dt)) > 1e-6)


def test_baseline_meets_every_sequencing_constraint(baseline_case):
    from sotseq.constraints.evaluate import evaluate_constraints

    m, _, result = baseline_case
    seq = [c for c in evaluate_constraints(m, result) if c.kind == "sequencing"]
    assert seq and all(c.holds for c in seq), [c for c in seq if not c.holds]


def test_baseline_reports_a_task_that_never_reaches_its_tolerance():
    """A joint target beyond reach of a tiny gain within the time limit is named."""
    m = mission_from_dict(
        talos_mission(
            [joints_task("slow", "head_1_joint", 0.5, gain={"lambda_i": 0.01, "lambda_f": 0.01})]
        )
    )
    with pytest.raises(ScheduleError, match="task 'slow' does not reach its tolerance"):
        sequential_baseline(m, max_task_time=2.0)


def test_initial_schedule_is_the_missions_own_else_the_sequential_baseline(chain_mission):
    fallback = initial_schedule(chain_mission)  # no task has a schedule
    np.testing.assert_array_equal(fallback.removal, sequential_baseline(chain_mission).removal)
    m = mission_from_dict(
        talos_mission(
            [joints_task("a", "gripper_left_joint", -0.3, schedule={"entry": 0.2, "removal": 1})]
        )
    )
    s = initial_schedule(m)
    assert (s.entry[0], s.removal[0]) == (0.2, 1.0)
