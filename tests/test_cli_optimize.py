"""`sotseq optimize` as a user runs it: exit statuses, files, a clean stop on SIGINT."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from sotseq.cli.main import main

pytestmark = pytest.mark.slow  # compiled kernels, Talos, optimizations


def write(tmp_path, data, name="mission.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_optimize_writes_every_file_and_beats_the_baseline(ur5_joints_mission, tmp_path, capsys):
    path = write(tmp_path, ur5_joints_mission)
    out = tmp_path / "out"
    code = main(
        [
            "optimize",
            str(path),
            "--out",
            str(out),
            "--simulator",
            "reference",
            "--max-iter",
            "15",
            "--workers",
            "1",
        ]
    )
    assert code == 0
    for name in (
        "schedule.json",
        "trajectory.npz",
        "report.json",
        "gantt.png",
        "errors.png",
        "dynamics.png",
        "optimization.json",
    ):
        assert (out / name).is_file(), name
    log = json.loads((out / "optimization.json").read_text())
    assert log["history"] and {"objective", "max_violation", "step"} <= set(log["history"][0])
    report = json.loads((out / "report.json").read_text())
    assert report["verification"]["passed"] and report["optimization"]["ratio"] < 0.8
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["baseline_duration"] > sched["duration"]
    printed = capsys.readouterr().out
    assert "iter" in printed and "ratio" in printed
    dyn = report["dynamics"]
    assert f"{dyn['max_acceleration']:.1f} rad/s² ({dyn['max_acceleration_joint']})" in printed
    assert "largest |τ|/effort" in printed
    assert f"{dyn['torque_ratio']:.2f} ({dyn['torque_ratio_joint']})" in printed
    # --from resumes from a schedule.json
    code = main(
        [
            "optimize",
            str(path),
            "--out",
            str(tmp_path / "again"),
            "--simulator",
            "reference",
            "--max-iter",
            "3",
            "--workers",
            "1",
            "--from",
            str(out / "schedule.json"),
        ]
    )
    assert code == 0


def test_an_infeasible_mission_exits_3_and_names_the_violations(
    ur5_joints_mission, tmp_path, capsys
):
    # task b drives the elbow to 3.3 rad, past its limit (pi): no schedule avoids that (an
    # initial configuration outside the limits is refused as bad input instead)
    ur5_joints_mission["tasks"][1]["target"] = [3.3]
    path = write(tmp_path, ur5_joints_mission)
    code = main(
        [
            "optimize",
            str(path),
            "--out",
            str(tmp_path / "o"),
            "--simulator",
            "reference",
            "--max-iter",
            "3",
            "--workers",
            "1",
        ]
    )
    assert code == 3
    assert "joint_limits" in capsys.readouterr().out
    assert json.loads((tmp_path / "o" / "report.json").read_text())["constraints"]["violated"]


def test_bad_options_exit_2_without_traceback(ur5_joints_mission, tmp_path, capsys):
    path = write(tmp_path, ur5_joints_mission)
    argv = ["optimize", str(path), "--out", str(tmp_path / "o"), "--max-iter", "0"]
    assert main([*argv, "--simulator", "reference"]) == 2
    err = capsys.readouterr().err
    assert "argument --max-iter: must be an integer >= 1, got 0" in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_sigint_stops_cleanly_and_writes_the_best_schedule(ur5_joints_mission, tmp_path):
    path = write(tmp_path, ur5_joints_mission)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sotseq.cli",
            "optimize",
            str(path),
            "--out",
            str(out),
            "--simulator",
            "reference",
            "--max-iter",
            "500",
            "--workers",
            "1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    deadline = time.time() + 120
    assert proc.stdout is not None
    for line in proc.stdout:
        if "iter   2" in line or time.time() > deadline:
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (0, 3)
    assert "Traceback" not in err
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["interrupted"] is True
    report = json.loads((out / "report.json").read_text())
    assert report["optimization"]["status"] == "interrupted"


def test_slsqp_with_exact_gradients_from_the_command_line(ur5_joints_mission, tmp_path, capsys):
    path = write(tmp_path, ur5_joints_mission)
    out = tmp_path / "exact"
    argv = ["optimize", str(path), "--out", str(out), "--method", "slsqp", "--max-iter", "15"]
    assert main([*argv, "--gradient", "exact", "--workers", "1"]) == 0
    log = json.loads((out / "optimization.json").read_text())
    assert log["gradient"] == "exact" and log["method"] == "slsqp"
    assert log["gradient_time"] > 0
    report = json.loads((out / "report.json").read_text())
    assert report["verification"]["passed"] and report["optimization"]["ratio"] < 0.8
    printed = capsys.readouterr().out
    assert "gradients" in printed and "exact" in printed
    # exact gradients are the default
    assert main([*argv, "--workers", "1"]) == 0
    assert json.loads((out / "optimization.json").read_text())["gradient"] == "exact"
