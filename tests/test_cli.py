"""The command line: validate, simulate, baseline; exit 2 without traceback on bad input."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from support import LEGS, RUN_FILES, mission_dict

from sotseq.cli.main import EXIT_BAD_INPUT, EXIT_OK, main

OUTPUTS = set(RUN_FILES)


def write_mission(folder: Path, data, name: str = "mission.yaml") -> Path:
    path = folder / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False))
    return path


def run_cli(*args) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in args])
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One simulate and one baseline run of the same mission, written once."""
    root = tmp_path_factory.mktemp("cli")
    mission = write_mission(root, mission_dict())
    sim = run_cli("simulate", mission, "--out", root / "sim")
    base = run_cli("baseline", mission, "--out", root / "base")
    return {"root": root, "mission": mission, "simulate": sim, "baseline": base}


# -- validate ---------------------------------------------------------------------------


def test_validate_prints_a_summary_of_a_valid_mission_and_exits_0(tmp_path, capsys):
    path = write_mission(tmp_path, mission_dict())
    assert main(["validate", str(path)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "mission 'cli-test': valid" in out
    assert "robot: talos" in out and "20 DOF" in out and "12 locked joints" in out
    assert "0  grip" in out and "joints" in out  # priority, name, type
    assert "1  reach" in out and "position" in out
    assert "grip begin-begin reach" in out
    assert "joint limits on" in out and "1 collision sets" in out
    assert "arm_left_7_link <-> table" in out
    assert "parameters: 11" in out  # 2 tasks x 5 + tEnd


BAD = [
    ("malformed yaml", "name: x\ntasks: [\n", ["malformed YAML", " line "]),
    ("unknown robot", lambda d: d["robot"].update(model="robby"), ["unknown robot 'robby'"]),
    (
        "unknown frame",
        lambda d: d["tasks"][1].update(frame="hand"),
        ["task 'reach'.frame: unknown frame 'hand'"],
    ),
    (
        "unknown relation task",
        lambda d: d["relations"][0].update(before="gripp"),
        ["relations[0].before: unknown task 'gripp'; valid: grip, reach"],
    ),
    (
        "strict cycle",
        lambda d: d.update(
            relations=[
                {"before": "grip", "after": "reach", "type": "end-begin"},
                {"before": "reach", "after": "grip", "type": "end-begin"},
            ]
        ),
        ["relations: cannot all hold"],
    ),
    ("not a mapping", "- just\n- a list\n", ["mission: must be a mapping"]),
]


@pytest.mark.parametrize(("label", "content", "expected"), BAD, ids=[b[0] for b in BAD])
def test_validate_exits_2_on_bad_input_with_one_line_per_problem(
    tmp_path, capsys, label, content, expected
):
    data = content
    if callable(content):
        data = mission_dict()
        content(data)
    path = write_mission(tmp_path, data)
    assert main(["validate", str(path)]) == EXIT_BAD_INPUT
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.strip().splitlines()
    assert all(line.startswith("sotseq: error: ") for line in lines)
    assert any(all(s in line for s in expected) for line in lines), lines
    assert "Traceback" not in captured.err


def test_validate_lists_every_problem_on_its_own_line(tmp_path, capsys):
    data = mission_dict()
    data["dt"] = -1
    data["tasks"][0]["tolerance"] = 0
    data["tasks"][1]["gain"] = {"lambda_i": 5.0, "lambda_f": 1.0}
    path = write_mission(tmp_path, data)
    assert main(["validate", str(path)]) == EXIT_BAD_INPUT
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3
    assert lines[0].startswith("sotseq: error: mission.dt: must be > 0")
    assert any("task 'grip'.tolerance: must be > 0" in line for line in lines)
    assert any("task 'reach'.gain: lambda_i (5.0) must not exceed" in line for line in lines)


def test_a_missing_mission_file_exits_2(tmp_path, capsys):
    assert main(["validate", str(tmp_path / "nope.yaml")]) == EXIT_BAD_INPUT
    assert "cannot read" in capsys.readouterr().err


def test_the_installed_command_never_shows_a_traceback_on_bad_input(tmp_path):
    """Run as a process: exit status 2 and one readable line per problem on stderr."""
    data = mission_dict()
    data["tasks"][0]["joints"] = ["gripper_lft_joint"]
    data["robot"]["initial"]["elbow"] = 1.0
    path = write_mission(tmp_path, data)
    for command in (["validate", str(path)], ["simulate", str(path), "--out", str(tmp_path / "o")]):
        proc = subprocess.run(
            [sys.executable, "-m", "sotseq.cli", *command],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert proc.returncode == 2, proc.stderr
        assert "Traceback" not in proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 2, lines  # both problems, simulate included
        assert any("unknown joint 'gripper_lft_joint'" in line for line in lines)
        assert any("robot.initial: unknown joint 'elbow'" in line for line in lines)
    assert not (tmp_path / "o").exists()


# -- simulate and baseline ----------------------------------------------------------------


@pytest.mark.slow  # simulates the two-hands example
@pytest.mark.parametrize("command", ["simulate", "baseline"])
def test_simulate_and_baseline_write_every_output_file(runs, command):
    code, out, err = runs[command]
    assert code == EXIT_OK, err
    folder = runs["root"] / ("sim" if command == "simulate" else "base")
    assert {p.name for p in folder.iterdir()} == OUTPUTS  # and no temporary files left
    assert f"{command}: duration" in out
    report = json.loads((folder / "report.json").read_text())
    dyn = report["dynamics"]
    assert f"dynamics: largest |q̈| {dyn['max_acceleration']:.1f} rad/s²" in out
    assert f"largest |τ|/effort {dyn['torque_ratio']:.2f}" in out
    for png in ("gantt.png", "errors.png", "dynamics.png"):
        assert (folder / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    sched = json.loads((folder / "schedule.json").read_text())
    assert sched["mission"] == "cli-test" and sched["dt"] == 0.01
    assert [t["name"] for t in sched["tasks"]] == ["grip", "reach"]
    for t in sched["tasks"]:
        assert set(t) >= {
            "name",
            "entry",
            "removal",
            "regulation",
            "lambda_i",
            "lambda_f",
            "beta",
            "priority",
        }
    report = json.loads((folder / "report.json").read_text())
    assert report["duration"] == pytest.approx(sched["duration"])
    assert report["robot"]["locked_joints"].keys() == set(LEGS)
    values = report["constraints"]["values"]
    assert {"name", "value", "holds"} <= set(values[0])
    assert report["constraints"]["violated"] == [v["name"] for v in values if not v["holds"]]
    traj = np.load(folder / "trajectory.npz")
    n = traj["t"].size
    assert traj["q"].shape == (n, 20) and traj["errors"].shape == (n, 2)
    assert traj["qdd"].shape == (n, 20) and traj["tau"].shape == (n, 20)
    assert traj["active"].shape == (n, 2) and traj["active"].dtype == bool
    assert list(traj["joint_names"]) == report["robot"]["joint_names"]
    assert list(traj["task_names"]) == ["grip", "reach"]
    assert list(traj["object_names"]) == ["table"] and traj["object_poses"].shape == (n, 1, 4, 4)
    assert traj["t"][-1] == pytest.approx(sched["duration"])


@pytest.mark.slow  # simulates the two-hands example
def test_simulate_runs_the_missions_own_schedule(runs):
    sched = json.loads((runs["root"] / "sim" / "schedule.json").read_text())
    assert [(t["entry"], t["removal"]) for t in sched["tasks"]] == [(0.0, 1.4), (0.3, 1.6)]
    assert sched["duration"] == pytest.approx(1.6)


@pytest.mark.slow  # simulates the two-hands example
def test_a_baseline_schedule_passes_back_into_simulate_with_the_same_duration(runs, tmp_path):
    base = json.loads((runs["root"] / "base" / "schedule.json").read_text())
    entries = sorted((t["entry"], t["removal"]) for t in base["tasks"])
    assert entries[1][0] == entries[0][1]  # one at a time
    code, _, err = run_cli(
        "simulate",
        runs["mission"],
        "--schedule",
        runs["root"] / "base" / "schedule.json",
        "--out",
        tmp_path,
    )
    assert code == EXIT_OK, err
    again = json.loads((tmp_path / "schedule.json").read_text())
    assert again["duration"] == pytest.approx(base["duration"], abs=1e-12)
    for a, b in zip(again["tasks"], base["tasks"], strict=True):
        assert a["entry"] == b["entry"] and a["removal"] == b["removal"]
        assert a["regulation"] == pytest.approx(b["regulation"], abs=1e-9)


def test_simulate_without_a_schedule_exits_2_and_suggests_baseline(tmp_path):
    path = write_mission(tmp_path, mission_dict(with_schedule=False))
    code, _, err = run_cli("simulate", path, "--out", tmp_path / "o")
    assert code == EXIT_BAD_INPUT
    assert "tasks without a schedule: grip, reach" in err and "baseline" in err
    assert "Traceback" not in err


@pytest.mark.slow  # simulates the two-hands example
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--dt", "0"], "argument --dt: must be a finite number > 0"),
        (["--schedule", "missing.json"], "cannot read"),
    ],
)
def test_bad_simulate_options_exit_2(runs, tmp_path, args, message):
    code, _, err = run_cli("simulate", runs["mission"], *args, "--out", tmp_path / "o")
    assert code == EXIT_BAD_INPUT and message in err


@pytest.mark.slow  # simulates the two-hands example
def test_an_out_path_that_is_a_file_exits_2(runs, tmp_path):
    target = tmp_path / "taken"
    target.write_text("keep me")
    code, _, err = run_cli("baseline", runs["mission"], "--out", target)
    assert code == EXIT_BAD_INPUT and "is not a folder" in err
    assert target.read_text() == "keep me"


@pytest.mark.slow  # simulates the two-hands example
def test_files_written_earlier_stay_intact_when_a_later_run_fails_on_bad_input(runs, tmp_path):
    folder = tmp_path / "out"
    shutil.copytree(runs["root"] / "sim", folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    bad = tmp_path / "bad.json"
    bad.write_text('{"tasks": [{"name": "grip", "entry": 0.0}]}')  # reach missing
    code, _, err = run_cli("simulate", runs["mission"], "--schedule", bad, "--out", folder)
    assert code == EXIT_BAD_INPUT and "missing ['reach']" in err
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    json.loads((folder / "schedule.json").read_text())  # still valid JSON


def test_a_file_interrupted_while_written_leaves_the_previous_one_whole(
    runs, tmp_path, monkeypatch
):
    """Atomic writes: a failure half-way through trajectory.npz keeps the earlier file."""
    import sotseq.outputs.run

    folder = tmp_path / "out"
    shutil.copytree(runs["root"] / "sim", folder)
    before = (folder / "trajectory.npz").read_bytes()

    def broken(path, **arrays):
        Path(path).write_bytes(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(sotseq.outputs.run.np, "savez_compressed", broken)
    code, _, err = run_cli("simulate", runs["mission"], "--out", folder)
    assert code == EXIT_BAD_INPUT and "disk full" in err and "Traceback" not in err
    assert (folder / "trajectory.npz").read_bytes() == before
    assert {p.name for p in folder.iterdir()} == OUTPUTS  # no temporary file left behind
    np.load(folder / "trajectory.npz")["q"]


# -- an independent check with Pinocchio alone ---------------------------------------------


def rebuild_model(robot: dict) -> pin.Model:
    """The run's model from report.json: URDF, base placement, locked joints."""
    full = pin.buildModelFromUrdf(robot["urdf"])
    base = pin.SE3(np.array(robot["base_placement"]))
    for jid in range(1, full.njoints):
        if full.parents[jid] == 0:
            full.jointPlacements[jid] = base * full.jointPlacements[jid]
    for fid in range(len(full.frames)):
        frame = full.frames[fid]
        if frame.parentJoint == 0:
            frame.placement = base * frame.placement
            full.frames[fid] = frame
    q_full = pin.neutral(full)
    for name, value in robot["locked_joints"].items():
        q_full[full.joints[full.getJointId(name)].idx_q] = value
    locked = [full.getJointId(name) for name in robot["locked_joints"]]
    return pin.buildReducedModel(full, locked, q_full)


@pytest.mark.slow  # simulates the two-hands example
@pytest.mark.parametrize("command", ["simulate", "baseline"])
def test_pinocchio_alone_reproduces_the_recorded_task_errors(runs, command):
    folder = runs["root"] / ("sim" if command == "simulate" else "base")
    report = json.loads((folder / "report.json").read_text())
    traj = np.load(folder / "trajectory.npz")
    model = rebuild_model(report["robot"])
    assert list(model.names[1:]) == report["robot"]["joint_names"]
    data = model.createData()
    mission = yaml.safe_load(Path(report["source"]).read_text())
    grip, reach = mission["tasks"]
    k_grip, k_reach = (list(traj["task_names"]).index(t["name"]) for t in (grip, reach))
    fid = model.getFrameId(reach["frame"])
    jq = model.joints[model.getJointId(grip["joints"][0])].idx_q
    points = np.linspace(0, traj["t"].size - 1, 7).astype(int)
    for n in points:
        q = traj["q"][n]
        pin.framesForwardKinematics(model, data, q)
        reach_error = np.linalg.norm(
            data.oMf[fid].translation - np.array(reach["target"]["position"])
        )
        assert abs(reach_error - traj["errors"][n, k_reach]) < 1e-9
        assert abs(abs(q[jq] - grip["target"][0]) - traj["errors"][n, k_grip]) < 1e-9
    np.testing.assert_allclose(traj["q"][0], report["robot"]["q0"])
