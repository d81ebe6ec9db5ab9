"""Robust schedules: problem (7) stacked over K drawn scenes (optimize --scenarios)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from support import _assert_matches_central_differences, _smooth_point

from sotseq.cli.main import main
from sotseq.constraints.collisions import FastCollisionModel
from sotseq.constraints.evaluate import evaluate_constraints
from sotseq.execution.execute import Plan, execute
from sotseq.execution.robustness import run_robustness
from sotseq.jobs.optimize import optimize_mission
from sotseq.mission.model import load_mission
from sotseq.optimization import Workspace, build_problem, scene_prefix, with_scenes, world_dependent
from sotseq.optimization.gradients import ExactGradient
from sotseq.optimization.robust import draw_scenes, scene_missions
from sotseq.scene.perturb import World
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.reference import simulate

ROOT = Path(__file__).resolve().parents[1]
PICK = ROOT / "tests" / "data" / "pick_can.yaml"
TWO_HANDS = ROOT / "examples" / "talos_two_hands.yaml"
SPEC = "can.position=0.03"
OWN_SEED, FRESH_SEED = 7, 100


@pytest.mark.parametrize(
    ("extra", "words"),
    [
        (["--scenarios", "0", "--perturb", SPEC], "--scenarios must be >= 1"),
        (["--scenarios", "3"], "--scenarios needs --perturb"),
        (["--perturb", SPEC], "--perturb needs --scenarios"),
        (["--scenarios", "3", "--perturb", "cann.position=0.03"], "unknown object 'cann'"),
        (["--scenarios", "3", "--perturb", "can.position"], "is not KEY=VALUE"),
        (["--scenarios", "3", "--perturb", "can.noise=0.01"], "does not model sensing noise"),
        (
            ["--scenarios", "3", "--perturb", "can.position=0.01,latency=0.01"],
            "does not model controller latency",
        ),
        (["--scenarios", "x", "--perturb", SPEC], "invalid int value"),
    ],
)
def test_bad_robust_options_are_one_line_exit_2(tmp_path, capsys, extra, words):
    argv = ["optimize", str(PICK), "--out", str(tmp_path / "o"), "--quiet", *extra]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and words in err[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_stacked_rows_are_each_scenes_problem_and_their_exact_jacobian():
    """Scene k's rows are problem (7) in scene k; the stacked exact Jacobian matches
    central differences of the stacked constraints."""
    mission = load_mission(TWO_HANDS)
    worlds = draw_scenes(mission, "initial=0.03,table.position.xyz=0.01", 2, seed=3)
    scenes = scene_missions(mission, worlds)
    problem = build_problem(mission)
    n0 = problem.n_constraints
    problem = with_scenes(problem, scenes)
    ws = Workspace(problem)
    x = _smooth_point(problem)
    ev = ws.evaluate(x)
    assert ev.max_violation <= 0
    names = problem.constraint_names
    assert list(names[:n0]) == [c.name for c in ev.constraints[:n0]]
    values = dict(zip(names, (c.value for c in ev.constraints), strict=True))
    for k, scene in enumerate(scenes):
        alone = build_problem(scene, start=problem.schedule(problem.x0), time_scale=1.0)
        own = Workspace(alone).evaluate(x).constraints
        kept = [c for c in own if world_dependent(c)]
        assert kept and len(kept) < len(own)  # the linear rows are not repeated
        for c in kept:
            assert values[scene_prefix(k) + c.name] == c.value
        # the scene differs from the nominal world
        assert any(values[scene_prefix(k) + c.name] != values[c.name] for c in kept)
    J = ExactGradient(workers=1).raw(ws, x)
    assert J.shape == (problem.n_constraints, problem.n_variables)
    _assert_matches_central_differences(problem, x, J, (1e-5, 1e-6), floor=1e-12)


@pytest.fixture(scope="module")
def schedules(tmp_path_factory):
    """The nominal and the robust (4 scenes) schedules of the pick, same baseline."""
    mission = load_mission(PICK)
    baseline = sequential_baseline(mission, simulator="fast")
    opts = {
        "baseline": baseline,
        "max_iter": 20,
        "workers": 1,
        "polish": False,
        "progress": None,
        "log": lambda _m: None,
    }
    nominal = optimize_mission(mission, tmp_path_factory.mktemp("nominal"), **opts)
    robust = optimize_mission(
        mission,
        tmp_path_factory.mktemp("robust"),
        scenarios=4,
        perturb=SPEC,
        seed=OWN_SEED,
        **opts,
    )
    return mission, nominal, robust


@pytest.mark.slow
def test_robust_schedule_holds_in_each_of_its_scenes(schedules):
    mission, _, robust = schedules
    assert robust.exit_code == 0 and robust.verification["passed"]
    assert [v["passed"] for v in robust.verification["scenes"]] == [True] * 5
    assert robust.summary["scenarios"] == 4
    sched = robust.result.schedule
    plan = Plan(mission, sched)
    worlds = draw_scenes(mission, SPEC, 4, OWN_SEED)
    for world, scene in zip(worlds, scene_missions(mission, worlds), strict=True):
        # independently of the optimizer: the reference simulator in the scene, every
        # constraint with exact collision distances
        run = simulate(scene, sched)
        cons = evaluate_constraints(scene, run, FastCollisionModel(scene))
        bad = [c.name for c in cons if not c.holds]
        assert not bad, bad
        # and executed by its instants, as sotseq execute --mode time does
        ex = execute(plan, world, "time")
        assert ex.success, ex.failure
    # no comparison of durations with the nominal schedule: both are local optima of the
    # search, and the robust one, feasible in the nominal world (verified above), may be
    # the shorter (4.48 s against 4.80 s since the search retries before it stops)


@pytest.mark.slow
def test_robust_schedule_is_at_least_as_robust_on_fresh_scenes(schedules):
    mission, nominal, robust = schedules
    counts = {}
    for name, outcome in (("nominal", nominal), ("robust", robust)):
        report = run_robustness(
            mission, outcome.result.schedule, SPEC, 20, seed=FRESH_SEED, workers=1
        )
        counts[name] = sum(s["time"]["success"] for s in report.scenes)
    assert counts["robust"] >= counts["nominal"], counts
    assert counts["robust"] >= 15, counts  # not trivially equal: most scenes succeed


def test_scene_asks_what_the_execution_asks():
    """A scene keeps the URDF effort, not the mission's dynamics budget (the plan's)."""
    mission = load_mission(ROOT / "sotseq" / "scenes" / "fridge" / "mission.yaml")
    assert mission.constraints.acceleration_limits is not None
    (scene,) = scene_missions(mission, [World(moves={"can": np.array([0.01, 0.0, 0.0])})])
    assert scene.constraints.acceleration_limits is None
    np.testing.assert_array_equal(scene.constraints.torque_limits, mission.robot.effort_limits)
    assert scene.constraints.velocity_scale == mission.constraints.velocity_scale


@pytest.mark.slow
def test_scene_the_baseline_breaks_is_discarded_and_start_pulled_back(
    schedules, tmp_path, monkeypatch
):
    """A drawn scene that the sequential baseline breaks (the table raised into the hand's
    path) is left out and named; a start (--from) that breaks a kept scene is pulled back
    towards the baseline until it holds there; the result holds in the kept scene."""
    mission, nominal, _ = schedules
    worlds = [
        World(moves={"can": np.array([0.03, 0.03, 0.0])}),
        World(moves={"table": np.array([0.0, 0.0, 0.15])}),
    ]
    monkeypatch.setattr("sotseq.jobs.optimize.draw_scenes", lambda *a, **k: list(worlds))
    lines: list[str] = []
    start = nominal.result.schedule
    out = optimize_mission(
        mission,
        tmp_path / "o",
        start=start,
        scenarios=2,
        perturb=SPEC,
        max_iter=3,
        workers=1,
        polish=False,
        progress=None,
        log=lines.append,
    )
    text = "\n".join(lines)
    assert "scene 2 discarded: the sequential baseline breaks collision" in text
    assert "search starts from the furthest point towards it" in text
    record = json.loads((tmp_path / "o" / "optimization.json").read_text())["robust"]
    assert [d["scene"] for d in record["discarded"]] == [2] and record["kept"] == [1]
    assert out.summary["scenarios"] == 1 and out.summary["discarded_scenes"] == 1
    assert out.exit_code == 0 and out.verification["passed"]
    ex = execute(Plan(mission, out.result.schedule), worlds[0], "time")
    assert ex.success, ex.failure
