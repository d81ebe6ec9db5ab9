"""Supervised execution (sotseq/execution/), perturbed worlds (sotseq/scene/), saturation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sotseq.cli.main import main
from sotseq.execution.execute import Plan, execute
from sotseq.mission.model import load_mission
from sotseq.scene.perturb import (
    PerturbationError,
    World,
    apply_world,
    draw_world,
    parse_perturbation,
    world_from_dict,
)
from sotseq.schedule.model import schedule_to_dict
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.compiled import fast_model

PICK = Path(__file__).resolve().parent / "data" / "pick_can.yaml"
FRIDGE = Path(__file__).resolve().parents[1] / "sotseq" / "scenes" / "fridge" / "mission.yaml"


@pytest.fixture(scope="module")
def pick():
    return load_mission(PICK)


@pytest.fixture(scope="module")
def plan(pick):
    return Plan(pick, sequential_baseline(pick, simulator="fast"))


# -- perturbation spec and worlds -----------------------------------------------------------


@pytest.mark.parametrize(
    "spec, words",
    [
        ("", "empty"),
        ("can.position", "KEY=VALUE"),
        ("can.positio=0.02", "unknown key"),
        ("cann.position=0.02", "unknown object 'cann'"),
        ("can.position=abc", "not a number"),
        ("can.position=-1", ">= 0"),
        ("can.position.w=0.01", "subset of xyz"),
        ("can.axis=0.1", "hinged object"),
        ("saturation=1.5", "(0, 1]"),
    ],
)
def test_bad_specs_name_the_term(pick, spec, words):
    with pytest.raises(PerturbationError, match=None) as info:
        parse_perturbation(spec, pick)
    assert words in str(info.value)


def test_bad_spec_is_one_line_exit_2(tmp_path, capsys):
    sched = tmp_path / "s.json"
    sched.write_text("{}")
    rc = main(
        ["execute", str(PICK), "--schedule", str(sched), "--out", str(tmp_path / "o")]
        + ["--perturb", "can.speed=1"]
    )
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "can.speed=1" in err and "Traceback" not in err


def test_draws_are_seeded_and_in_bounds(pick):
    spec = parse_perturbation("can.position=0.02,table.position.z=0.01,initial=0.05", pick)
    a, b = draw_world(spec, pick, 7), draw_world(spec, pick, 7)
    c = draw_world(spec, pick, 8)
    assert np.array_equal(a.moves["can"], b.moves["can"])
    assert np.array_equal(a.initial, b.initial)
    assert not np.array_equal(a.moves["can"], c.moves["can"])
    assert np.all(np.abs(a.moves["can"][:2]) <= 0.02) and a.moves["can"][2] == 0.0
    assert a.moves["table"][0] == 0.0 and 0 < abs(a.moves["table"][2]) <= 0.01
    assert np.all(np.abs(a.initial) <= 0.05)


def test_fridge_group_moves_children_and_hinge():
    fridge = load_mission(FRIDGE)
    spec = parse_perturbation("fridge_back+door.position=0.01,door.axis=0.02", fridge)
    world = draw_world(spec, fridge, 3)
    moved = apply_world(fridge, world)
    d = world.moves["door"]
    assert np.array_equal(world.moves["fridge_back"], d)
    for name in ("fridge_back", "shelf", "cabinet"):  # children of fridge_back
        delta = moved.object(name).pose.translation - fridge.object(name).pose.translation
        np.testing.assert_allclose(delta, d, atol=1e-15)
    h0, h1 = fridge.object("door").hinge, moved.object("door").hinge
    assert h0 is not None and h1 is not None
    np.testing.assert_allclose(h1.point, h0.point + d, atol=1e-15)
    assert abs(np.linalg.norm(h1.axis) - 1) < 1e-12 and not np.allclose(h1.axis, h0.axis)
    # the handle turns with the door about the hinge point, then moves with it
    hp = moved.object("handle").pose.translation
    assert (
        abs(
            np.linalg.norm(hp - h1.point)
            - np.linalg.norm(fridge.object("handle").pose.translation - h0.point)
        )
        < 1e-12
    )
    assert fridge.object("can").pose.translation[0] == moved.object("can").pose.translation[0]


def test_world_file_validation(pick):
    w = world_from_dict({"objects": {"can": {"position": [0.01, 0, 0]}}, "saturation": 0.5}, pick)
    assert w.saturation == 0.5 and w.moves["can"][0] == 0.01
    with pytest.raises(PerturbationError, match="unknown object 'mug'"):
        world_from_dict({"objects": {"mug": {"position": [0, 0, 0]}}}, pick)
    with pytest.raises(PerturbationError, match="3 numbers"):
        world_from_dict({"objects": {"can": {"position": [0, 0]}}}, pick)
    with pytest.raises(PerturbationError, match="unknown keys"):
        world_from_dict({"delay": 0.1}, pick)


# -- velocity saturation in the compiled kernel ---------------------------------------------


def test_saturation_off_is_bitwise_unchanged_and_bounds_qd(pick, plan):
    model = fast_model(pick)
    ref = model.simulate(plan.schedule)
    loose = model.simulate(plan.schedule, velocity_limits=np.full(pick.robot.nv, 1e9))
    assert np.array_equal(ref.q, loose.q) and np.array_equal(ref.qd, loose.qd)
    vmax = 0.3 * pick.robot.velocity_limits
    sat = model.simulate(plan.schedule, velocity_limits=vmax)
    ratio = np.max(np.abs(sat.qd) / vmax, axis=1)
    assert ratio.max() <= 1 + 1e-12
    assert np.max(np.abs(ref.qd) / vmax) > 1.5  # the bound was active
    # uniform scaling: at the first point the saturated q̇ is the unsaturated one, scaled
    q0, q1 = ref.qd[0], sat.qd[0]
    s = np.max(np.abs(q0) / vmax)
    assert s > 1
    np.testing.assert_allclose(q1, q0 / s, rtol=1e-12, atol=1e-15)


# -- execution ------------------------------------------------------------------------------


def test_nominal_world_replays_the_plan(pick, plan):
    t = execute(plan, World(), "time")
    e = execute(plan, World(), "events")
    assert t.success and e.success
    assert np.array_equal(t.result.q, plan.nominal.q)
    # events mode at the plan's own world finds the plan's instants again
    np.testing.assert_allclose(e.result.schedule.entry, plan.schedule.entry, atol=1e-9)
    np.testing.assert_allclose(e.result.schedule.removal, plan.schedule.removal, atol=1e-9)
    assert e.passes <= 2 * len(pick.tasks) + 2


def test_events_mode_fixed_point_obeys_the_relations(pick, plan):
    world = draw_world(parse_perturbation("can.position=0.03", pick), pick, 1)
    ex = execute(plan, world, "events")
    assert ex.success, ex.failure
    res, sched = ex.result, ex.result.schedule
    reg = res.regulation
    # each entry is the realized regulation of its predecessor plus the optimized delay
    for before, after in ((0, 1), (1, 2), (2, 3)):
        assert sched.entry[after] == pytest.approx(reg[before] + plan.delay[after], abs=1e-6)
    # main tasks leave at their regulation plus the plan's hold
    for k in range(4):
        assert sched.removal[k] == pytest.approx(reg[k] + plan.hold[k], abs=1e-6)
    assert ex.passes < plan.max_passes


def test_time_mode_fails_where_events_mode_adapts(pick, plan):
    world = draw_world(parse_perturbation("can.position=0.03", pick), pick, 1)
    t = execute(plan, world, "time")
    e = execute(plan, world, "events")
    assert not t.success and t.failure is not None
    assert t.failure.cause in ("not_regulated", "grasp")
    assert t.failure.time <= t.duration
    assert e.success


def test_grasp_checked_against_the_true_object(pick, plan):
    # the robot senses the can 2 cm off: it reaches the sensed can and misses the true one
    world = World(sensed={"can": np.array([0.02, 0.0, 0.0])})
    ex = execute(plan, world, "events")
    assert not ex.success
    grasp = [f for f in ex.failures if f.cause == "grasp"]
    assert grasp and "can" in grasp[0].detail
    assert ex.grasps[0]["error"] == pytest.approx(0.02, abs=0.006)


def test_collision_is_a_named_failure(pick, plan):
    # the table raised 15 cm: the hand passes through it on the way to the can
    world = World(moves={"table": np.array([0.0, 0.0, 0.15])})
    ex = execute(plan, world, "time")
    causes = {f.cause for f in ex.failures}
    assert "collision" in causes


def test_timeout_is_a_named_failure(pick):
    mission = pick
    base = sequential_baseline(mission, simulator="fast")
    plan = Plan(mission, base, timeout_factor=1.0)
    # actuators at 10 % of their limits: nothing is reached in time
    ex = execute(plan, World(saturation=0.1), "events")
    assert not ex.success
    assert any(f.cause == "timeout" for f in ex.failures)


@pytest.mark.slow  # a CLI run: three simulations, figures, report and replay
def test_cli_execute_writes_the_files(tmp_path, pick, plan, capsys):
    sched = tmp_path / "schedule.json"
    sched.write_text(json.dumps(schedule_to_dict(pick, plan.schedule)))
    out = tmp_path / "run"
    rc = main(
        ["execute", str(PICK), "--schedule", str(sched), "--out", str(out)]
        + ["--perturb", "can.position=0.03", "--seed", "1"]
    )
    assert rc == 0, capsys.readouterr()
    for f in ("schedule.json", "trajectory.npz", "report.json", "gantt.png", "errors.png"):
        assert (out / f).is_file()
    rep = json.loads((out / "report.json").read_text())
    assert rep["execution"]["mode"] == "events" and rep["execution"]["success"]
    executed = json.loads((out / "schedule.json").read_text())
    assert executed["executed"] == "events"
    rc = main(
        ["execute", str(PICK), "--schedule", str(sched), "--out", str(out), "--mode", "time"]
        + ["--perturb", "can.position=0.03", "--seed", "1"]
    )
    assert rc == 3
    assert "first failure at t =" in capsys.readouterr().out
    # the same world written out: the same executed run
    world = tmp_path / "world.yaml"
    world.write_text(json.dumps(rep["execution"]["world"]))  # JSON is YAML
    out2 = tmp_path / "run2"
    rc = main(
        ["execute", str(PICK), "--schedule", str(sched), "--out", str(out2)]
        + ["--world", str(world)]
    )
    assert rc == 0
    rep2 = json.loads((out2 / "report.json").read_text())
    assert rep2["execution"]["duration"] == rep["execution"]["duration"]


def _pick_with(tmp_path, torque_limits, acceleration_limits=None, mass=None):
    import yaml

    d = yaml.safe_load(PICK.read_text())
    d["transition"] = 0.3  # smooth entries: no velocity step, torques within the effort
    d["constraints"]["torque_limits"] = torque_limits
    if acceleration_limits is not None:
        d["constraints"]["acceleration_limits"] = acceleration_limits
    if mass is not None:
        next(o for o in d["objects"] if o["name"] == "can")["mass"] = mass
    path = tmp_path / f"pick-{torque_limits}-{mass}.yaml"
    path.write_text(yaml.safe_dump(d))
    return load_mission(path)


def test_dynamics_budget_exceeded_is_reported_not_a_failure(tmp_path):
    # 5 % of the effort and 0.5 rad/s²: the plan's budget, broken by gravity and the
    # first task's ramp; the URDF effort itself holds, so the run succeeds
    m = _pick_with(tmp_path, 0.05, acceleration_limits=0.5)
    ex = execute(Plan(m, sequential_baseline(m, simulator="fast")), World(), "events")
    assert ex.success, ex.failures
    over = {f.cause: f for f in ex.over_budget}
    assert set(over) == {"torque_limits", "acceleration_limits"}
    assert "by up to" in over["torque_limits"].detail
    assert ex.to_dict()["over_budget"][0]["cause"] in over


def test_torque_beyond_the_urdf_effort_is_a_failure(tmp_path):
    # a 40 kg can in the hand: the arm's torques exceed the URDF effort once it is held
    m = _pick_with(tmp_path, 1.0, mass=40.0)
    ex = execute(Plan(m, sequential_baseline(m, simulator="fast")), World(), "time")
    assert not ex.success
    effort = [f for f in ex.failures if f.cause == "effort_limits"]
    assert effort and "effort_limits exceeded" in effort[0].detail
    assert {f.cause for f in ex.over_budget} == {"torque_limits"}  # 100 % of it: the same bound
    grasped = next(g["time"] for g in ex.grasps if g["object"] == "can")
    assert effort[0].time >= grasped - 1e-9


def test_first_contact_matches_coal_at_every_point(pick, plan):
    # the pruned check (bounds, then swept lengths between coal queries) finds the same
    # first contact as coal queried at every point for every pair
    from sotseq.execution.execute import _collision_failures

    world = World(moves={"table": np.array([0.0, 0.0, 0.15])})
    result = execute(plan, world, "time").result
    model = plan.collisions
    expected = {}
    for label, ids in zip(model.labels, model.spec_pairs, strict=True):
        for n in range(result.t.size):
            d = [model.distance(result.q[n], result.object_poses[n], int(i)) for i in ids]
            if min(d) < 0.0:
                expected[label] = (float(result.t[n]), -min(d))
                break
    found = {f.detail.rsplit(": penetration", 1)[0]: f for f in _collision_failures(plan, result)}
    assert expected and set(found) == set(expected)
    for label, (t, depth) in expected.items():
        assert found[label].time == t
        assert f"penetration {depth:.3g} m" in found[label].detail
