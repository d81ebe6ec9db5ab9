"""SIGINT and SIGTERM at every stage of `sotseq optimize`: the best result is written
whole, the run folder is the old set or the new one, no temporary file or worker is left.

The signals are sent by the process to itself at a chosen instant (inside the dt/5
verification, inside the final writes), so that each stage is hit every time.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml
from support import RUN_FILES

from sotseq.cli.main import main
from sotseq.jobs import optimize as workflow
from sotseq.outputs import run as outputs

pytestmark = pytest.mark.slow
FILES = set(RUN_FILES)


def setup(tmp_path: Path, mission: dict) -> tuple[Path, Path, list[str]]:
    path = tmp_path / "mission.yaml"
    path.write_text(yaml.safe_dump(mission))
    out = tmp_path / "out"
    argv = ["optimize", str(path), "--out", str(out), "--simulator", "reference"]
    return path, out, [*argv, "--max-iter", "3", "--workers", "1"]


def assert_whole_new_set(tmp_path: Path, out: Path) -> dict:
    assert {p.name for p in out.iterdir()} == FILES | {"optimization.json"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mission.yaml", "out"]  # no staging
    report = json.loads((out / "report.json").read_text())
    sched = json.loads((out / "schedule.json").read_text())
    assert sched["duration"] == pytest.approx(report["duration"])
    return report


def test_one_signal_in_the_verification_lets_it_finish_and_writes_everything(
    ur5_joints_mission, tmp_path, monkeypatch, capsys
):
    _, out, argv = setup(tmp_path, ur5_joints_mission)
    real = workflow.verify_stacked

    def verify(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        return real(*args, **kwargs)

    monkeypatch.setattr(workflow, "verify_stacked", verify)
    assert main(argv) == 0
    report = assert_whole_new_set(tmp_path, out)
    assert report["verification"]["passed"] is True
    assert report["optimization"]["interrupted"] is True
    assert "finishing the dt/5 verification" in capsys.readouterr().err


def test_two_sigints_0_6_s_apart_write_the_result_as_not_verified(
    ur5_joints_mission, tmp_path, monkeypatch, capsys
):
    _, out, argv = setup(tmp_path, ur5_joints_mission)
    real = workflow.verify_stacked

    def slow_verify(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        threading.Timer(0.6, os.kill, (os.getpid(), signal.SIGINT)).start()
        for _ in range(100):  # the verification takes longer than 0.6 s
            time.sleep(0.05)
        return real(*args, **kwargs)

    monkeypatch.setattr(workflow, "verify_stacked", slow_verify)
    assert main(argv) == 3  # written, but not verified at dt/5
    report = assert_whole_new_set(tmp_path, out)
    assert report["verification"]["interrupted"] is True
    assert report["verification"]["passed"] is False
    assert report["optimization"]["verification_interrupted"] is True
    assert "written as not verified" in capsys.readouterr().out


def test_sigterm_during_the_final_writes_completes_the_whole_set(
    ur5_joints_mission, tmp_path, monkeypatch
):
    _, out, argv = setup(tmp_path, ur5_joints_mission)
    out.mkdir()
    (out / "schedule.json").write_text("old")  # an earlier run's file is replaced
    real = outputs.write_figures
    sent = []

    def figures(*args, **kwargs):
        if not sent:
            sent.append(os.kill(os.getpid(), signal.SIGTERM))
        return real(*args, **kwargs)

    monkeypatch.setattr(outputs, "write_figures", figures)
    assert main(argv) == 0
    assert sent
    assert_whole_new_set(tmp_path, out)
    assert (out / "schedule.json").read_text() != "old"


def test_a_failure_in_the_final_writes_leaves_the_old_set(
    ur5_joints_mission, tmp_path, monkeypatch
):
    _, out, argv = setup(tmp_path, ur5_joints_mission)
    out.mkdir()
    (out / "schedule.json").write_text("old")

    def figures(*_args, **_kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(outputs, "write_figures", figures)
    assert main(argv) == 2
    assert [p.name for p in out.iterdir()] == ["schedule.json"]
    assert (out / "schedule.json").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mission.yaml", "out"]


def test_sigterm_in_the_verification_with_workers_leaves_no_process(
    ur5_joints_mission, tmp_path, monkeypatch
):
    _, out, argv = setup(tmp_path, ur5_joints_mission)
    argv[-1] = "2"  # --workers 2: forked worker processes
    real = workflow.verify_stacked

    def verify(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)
        return real(*args, **kwargs)

    monkeypatch.setattr(workflow, "verify_stacked", verify)
    assert main(argv) == 0
    assert_whole_new_set(tmp_path, out)
    assert multiprocessing.active_children() == []


def _processes_mentioning(text: str) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if text in (entry / "cmdline").read_bytes().decode(errors="replace"):
                    found.append(int(entry.name))
            except OSError:
                pass
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_to_a_running_search_with_workers_leaves_no_process(ur5_joints_mission, tmp_path):
    _, out, argv = setup(tmp_path, ur5_joints_mission)
    argv[argv.index("--max-iter") + 1] = "500"
    argv[-1] = "2"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sotseq.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    assert proc.stdout is not None
    deadline = time.time() + 300
    for line in proc.stdout:
        if "iter   1" in line or time.time() > deadline:
            break
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode in (0, 3) and "Traceback" not in err
    assert_whole_new_set(tmp_path, out)
    time.sleep(0.5)
    assert _processes_mentioning(str(out)) == []  # every worker died with the command
