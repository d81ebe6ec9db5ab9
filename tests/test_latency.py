"""Controller latency (issue 15): the world term, both simulators, execution."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from support import assert_same_run, schedule_of

from sotseq.cli.main import main
from sotseq.control.gain import gain_value
from sotseq.errors import SotseqError
from sotseq.execution.execute import Plan, execute
from sotseq.execution.robustness import run_scene
from sotseq.mission.model import Mission, load_mission, mission_from_dict
from sotseq.scene.perturb import (
    PerturbationError,
    World,
    draw_world,
    parse_perturbation,
    scene_seeds,
    world_from_dict,
)
from sotseq.schedule.model import Schedule, schedule_to_dict
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.compiled import FastModel, fast_model
from sotseq.simulation.reference import simulate
from sotseq.simulation.result import check_latency

ROOT = Path(__file__).resolve().parents[1]
PICK = ROOT / "tests" / "data" / "pick_can.yaml"
TWO_HANDS = ROOT / "examples" / "talos_two_hands.yaml"


@cache
def _pick() -> tuple[Mission, Plan]:
    mission = load_mission(PICK)
    return mission, Plan(mission, sequential_baseline(mission, simulator="fast"))


def _one_joint(gain: dict[str, float] | float, end: float = 2.0) -> tuple[Mission, Schedule]:
    """The Panda's first joint driven alone, from rest, towards q0 + 0.5 rad."""
    data = {
        "name": "one-joint",
        "robot": {"model": "panda"},
        "dt": 0.01,
        "tasks": [
            {
                "name": "turn",
                "type": "joints",
                "joints": ["panda_joint1"],
                "target": [0.5],
                "gain": gain,
                "tolerance": 1e-4,
            }
        ],
    }
    mission = mission_from_dict(data)
    return mission, schedule_of(mission, {"turn": (0.0, end)}, end)


def plain_command(mission: Mission, schedule: Schedule, vmax: np.ndarray) -> np.ndarray:
    """The controller's first command (at t = 0, from q0) without latency."""
    return FastModel(mission).simulate(schedule, dt=0.01, velocity_limits=vmax).qd[0]


# -- the world term -------------------------------------------------------------------------


def test_latency_term_and_world_file():
    mission, _ = _pick()
    spec = parse_perturbation("can.position=0.01,latency=0.02", mission)
    assert [t.kind for t in spec.terms] == ["position", "latency"]
    assert spec.text == "can.position=0.01,latency=0.02"
    world = draw_world(spec, mission, 3)
    assert world.latency == 0.02  # not drawn
    # the can's draw is that of the spec without latency (latency draws nothing)
    alone = draw_world(parse_perturbation("can.position=0.01", mission), mission, 3)
    assert np.array_equal(world.moves["can"], alone.moves["can"])
    assert world.to_dict()["latency"] == 0.02
    assert world_from_dict(world.to_dict(), mission).latency == 0.02
    assert world_from_dict({"latency": 0}, mission).latency == 0.0
    assert World().to_dict() == {}


@pytest.mark.parametrize("value", [-0.01, float("inf"), float("nan"), "abc", True, [0.01]])
def test_bad_latency_in_a_world_file(value):
    mission, _ = _pick()
    with pytest.raises(PerturbationError, match="latency must be a finite number of seconds"):
        world_from_dict({"latency": value}, mission)


@pytest.mark.parametrize("text", ["latency=-0.01", "latency=inf", "latency=nan"])
def test_bad_latency_term(text):
    mission, _ = _pick()
    match = "latency must be a delay in seconds, finite and >= 0"
    with pytest.raises(PerturbationError, match=match):
        parse_perturbation(text, mission)


def test_bad_latency_on_the_command_line_is_one_line_exit_2(tmp_path, capsys):
    mission, plan = _pick()
    sched = tmp_path / "s.json"
    sched.write_text(json.dumps(schedule_to_dict(mission, plan.schedule)))
    world = tmp_path / "w.yaml"
    world.write_text("latency: -1\n")
    for extra in (["--perturb", "latency=-0.02"], ["--world", str(world)]):
        argv = ["execute", str(PICK), "--schedule", str(sched), "--out", str(tmp_path / "o")]
        rc = main(argv + extra)
        err = capsys.readouterr().err.strip()
        assert rc == 2, err
        assert len(err.splitlines()) == 1 and "latency" in err and "Traceback" not in err
        assert not (tmp_path / "o").exists()


def test_latency_is_checked():
    assert check_latency(0) == 0.0 and check_latency(0.0125) == 0.0125
    for bad in (-1e-3, float("inf"), float("nan")):
        with pytest.raises(SotseqError, match="latency"):
            check_latency(bad)


# -- the simulators -------------------------------------------------------------------------


@pytest.mark.slow
def test_zero_latency_is_bitwise_no_latency():
    mission, plan = _pick()
    model = fast_model(mission)
    vmax = 0.5 * mission.robot.velocity_limits
    for limits in (None, vmax):
        base = model.simulate(plan.schedule, velocity_limits=limits)
        for latency in (0.0, 1e-11):  # 1e-11 s: within the merge tolerance, no delay
            run = model.simulate(plan.schedule, velocity_limits=limits, latency=latency)
            for name in ("t", "q", "qd", "errors", "regulation", "object_poses"):
                assert np.array_equal(getattr(run, name), getattr(base, name), equal_nan=True)
    ref = simulate(mission, plan.schedule)
    ref0 = simulate(mission, plan.schedule, latency=0.0)
    assert np.array_equal(ref.q, ref0.q) and np.array_equal(ref.qd, ref0.qd)
    for mode in ("time", "events"):
        a, b = execute(plan, World(), mode), execute(plan, World(latency=0.0), mode)
        assert np.array_equal(a.result.q, b.result.q)
        assert np.array_equal(a.result.schedule.entry, b.result.schedule.entry)
        assert b.to_dict()["world"] == {"latency": 0.0}


@pytest.mark.slow
@pytest.mark.parametrize("latency", [0.03, 0.025])  # 3 steps at dt = 10 ms; 2.5: two commands
def test_compiled_matches_the_reference_with_latency(latency):
    mission = load_mission(TWO_HANDS)
    times = {  # off the grid: the steps that hold an entry or removal are split
        "open_left_gripper": (0.0, 1.5037),
        "reach_left": (0.8123, 3.2071),
        "reach_right": (0.3049, 2.6012),
        "look_ahead": (0.0, 3.4551),
    }
    schedule = schedule_of(mission, times, 3.7)
    vmax = 0.6 * mission.robot.velocity_limits
    ref = simulate(mission, schedule, dt=0.01, velocity_limits=vmax, latency=latency)
    fast = FastModel(mission).simulate(schedule, dt=0.01, velocity_limits=vmax, latency=latency)
    assert_same_run(ref, fast)
    d = int(latency / 0.01)  # whole steps during which nothing has arrived
    assert np.all(fast.q[: d + 1] == fast.q[0]) and np.all(fast.qd[:d] == 0.0)
    assert np.any(fast.qd[d] != 0.0)
    if latency == 0.025:  # the first step that gets a command gets half of the first one
        np.testing.assert_allclose(fast.qd[2], 0.5 * plain_command(mission, schedule, vmax))
    plain = FastModel(mission).simulate(schedule, dt=0.01, velocity_limits=vmax)
    # the applied q̇ is a command of the delayed loop (saturated) and differs from the plain run
    assert np.max(np.abs(fast.qd) / vmax) <= 1 + 1e-12 and np.max(np.abs(plain.qd) / vmax) > 0.99
    assert np.max(np.abs(fast.q - plain.q)) > 1e-3
    assert np.isfinite(fast.regulation).sum() >= 2


@pytest.mark.slow
def test_compiled_matches_the_reference_with_latency_objects_and_hinge(every_task_mission):
    mission, schedule = every_task_mission
    ref = simulate(mission, schedule, latency=0.02)
    fast = FastModel(mission).simulate(schedule, latency=0.02)
    assert_same_run(ref, fast)
    names = mission.task_names
    assert np.isfinite(fast.regulation[names.index("close_right")])  # a grasp at regulation


@pytest.mark.slow
def test_delay_holds_still_then_follows_the_delayed_loop():
    """One joint from rest: still for d steps, then x_{n+1} = x_n + dt · (−λ(|x_{n−d}|) x_{n−d})."""
    gain = {"lambda_i": 1.0, "lambda_f": 6.0, "beta": 4.0}
    mission, schedule = _one_joint(gain)
    d, dt = 5, mission.dt
    j = mission.robot.joint_index("panda_joint1")
    run = FastModel(mission).simulate(schedule, latency=d * dt)
    nominal = FastModel(mission).simulate(schedule)
    assert np.all(run.q[: d + 1] == mission.q0) and np.all(run.qd[:d] == 0.0)
    # the delayed recurrence, computed independently (the joint error is q − q*)
    x = np.empty(run.t.size)
    x[0] = mission.q0[j] - 0.5
    commands = []
    for n in range(run.t.size - 1):
        commands.append(-gain_value(1.0, 6.0, 4.0, abs(x[n])) * x[n])
        x[n + 1] = x[n] + dt * (commands[n - d] if n >= d else 0.0)
    np.testing.assert_allclose(run.q[:, j] - 0.5, x, rtol=0, atol=1e-12)
    others = np.delete(np.arange(mission.robot.nv), j)
    assert np.max(np.abs(run.q[:, others] - mission.q0[others])) < 1e-12
    # the first command that arrives is the nominal's first, d steps late
    assert run.qd[d, j] == nominal.qd[0, j]
    # the reference agrees
    ref = simulate(mission, schedule, latency=d * dt)
    np.testing.assert_allclose(ref.q, run.q, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_a_long_delay_makes_the_loop_overshoot():
    """ẋ = −λ x(t − T) overshoots once λT > 1/e; the undelayed loop (λ dt = 0.1) never does."""
    mission, schedule = _one_joint(10.0, end=3.0)
    j = mission.robot.joint_index("panda_joint1")
    e0 = mission.q0[j] - 0.5
    nominal = FastModel(mission).simulate(schedule).q[:, j] - 0.5
    delayed = FastModel(mission).simulate(schedule, latency=0.1).q[:, j] - 0.5  # λT = 1
    assert np.all(nominal * e0 > 0)  # approaches from one side
    assert np.min(delayed * e0) < -0.05 * e0**2  # crosses the target by more than 5 %


# -- execution ------------------------------------------------------------------------------


@pytest.mark.slow
def test_execution_with_latency_in_both_modes():
    mission, plan = _pick()
    d = round(0.05 / mission.dt)
    runs = {mode: execute(plan, World(latency=0.05), mode) for mode in ("time", "events")}
    for mode, ex in runs.items():
        assert ex.result is not None, mode
        assert np.all(ex.result.qd[:d] == 0.0) and np.any(ex.result.qd[d] != 0.0)
        assert ex.to_dict()["world"] == {"latency": 0.05}
    ev = runs["events"]
    assert ev.success, ev.failure
    # the events supervision follows the delayed run's own regulations
    reg = ev.result.regulation
    for before, after in ((0, 1), (1, 2), (2, 3)):
        assert ev.result.schedule.entry[after] == pytest.approx(
            reg[before] + plan.delay[after], abs=1e-6
        )
    assert not np.allclose(ev.result.schedule.entry, plan.schedule.entry, atol=1e-3)


@pytest.mark.slow  # a CLI run: figures and report
def test_cli_execute_with_latency(tmp_path, capsys):
    mission, plan = _pick()
    sched = tmp_path / "schedule.json"
    sched.write_text(json.dumps(schedule_to_dict(mission, plan.schedule)))
    out = tmp_path / "run"
    argv = ["execute", str(PICK), "--schedule", str(sched), "--out", str(out), "--quiet"]
    rc = main([*argv, "--mode", "time", "--perturb", "latency=0.02"])
    assert rc in (0, 3), capsys.readouterr()
    rep = json.loads((out / "report.json").read_text())
    assert rep["execution"]["world"] == {"latency": 0.02}
    traj = np.load(out / "trajectory.npz")
    assert np.all(traj["qd"][:2] == 0.0) and np.any(traj["qd"][2] != 0.0)


@pytest.mark.slow
def test_a_robustness_scene_with_latency():
    """One Dask task of ``sotseq robustness --perturb can.position=0.01,latency=0.01``."""
    mission, plan = _pick()
    text = json.dumps(schedule_to_dict(mission, plan.schedule))
    rec = run_scene(str(PICK), text, "can.position=0.01,latency=0.01", 0, 1, 3)
    assert rec["world"]["latency"] == 0.01 and "can" in rec["world"]["objects"]
    spec = parse_perturbation("can.position=0.01,latency=0.01", mission)
    world = draw_world(spec, mission, scene_seeds(0, 3)[1])
    for mode in ("time", "events"):
        ex = execute(plan, world, mode)
        assert rec[mode]["success"] == ex.success and rec[mode]["duration"] == ex.duration
    undelayed = execute(plan, World(moves=world.moves), "time")
    assert not np.array_equal(undelayed.result.q, execute(plan, world, "time").result.q)
