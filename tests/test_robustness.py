"""Robustness batches on Dask distributed: a real scheduler and two workers on 127.0.0.1."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import pytest

from sotseq.cli.main import main
from sotseq.execution.robustness import run_robustness, run_scene, summarize
from sotseq.mission.model import load_mission
from sotseq.schedule.model import schedule_to_dict
from sotseq.simulation.baseline import sequential_baseline

ROOT = Path(__file__).resolve().parents[1]
PICK = ROOT / "tests" / "data" / "pick_can.yaml"
SPEC = "can.position=0.03,table.position.z=0.005"


@pytest.fixture(scope="module")
def pick():
    return load_mission(PICK)


@pytest.fixture(scope="module")
def schedule(pick):
    return sequential_baseline(pick, simulator="fast")


def _local(pick, schedule, n, seed):
    """The same scenes run in this process, without Dask."""
    sched = json.dumps(schedule_to_dict(pick, schedule))
    return [run_scene(str(PICK.resolve()), sched, SPEC, seed, i, n) for i in range(n)]


@pytest.mark.slow  # a Dask cluster
def test_cluster_results_equal_the_local_run(pick, schedule, cluster):
    addr, _ = cluster
    n, seed = 4, 11
    report = run_robustness(pick, schedule, SPEC, n, seed=seed, scheduler=addr)
    local = _local(pick, schedule, n, seed)
    assert [s["index"] for s in report.scenes] == list(range(n))
    assert [dict(s) for s in report.scenes] == local  # bit for bit: seeded draws, same code
    assert report.where == addr
    assert report.summary == summarize(local, schedule.duration)
    # the scenes differ from each other (the seed reaches every scene)
    assert len({json.dumps(s["world"]) for s in local}) == n


@pytest.mark.slow  # a Dask cluster
def test_losing_a_worker_loses_no_scene(pick, schedule, cluster):
    addr, workers = cluster
    n, seed = 10, 12
    killed: list[int] = []

    def progress(done: int, total: int) -> None:
        if not killed:  # first result in: kill one worker while the others still run
            workers[0].send_signal(signal.SIGKILL)
            killed.append(done)

    report = run_robustness(pick, schedule, SPEC, n, seed=seed, scheduler=addr, progress=progress)
    assert killed and workers[0].wait(timeout=10) != 0
    assert [s["index"] for s in report.scenes] == list(range(n))
    assert [dict(s) for s in report.scenes] == _local(pick, schedule, n, seed)


@pytest.mark.slow  # a Dask cluster
def test_cli_robustness_local_cluster(tmp_path, pick, schedule, capsys):
    sched = tmp_path / "schedule.json"
    sched.write_text(json.dumps(schedule_to_dict(pick, schedule)))
    out = tmp_path / "rob"
    rc = main(
        ["robustness", str(PICK), "--schedule", str(sched), "--scenarios", "3"]
        + ["--perturb", SPEC, "--seed", "11", "--out", str(out), "--workers", "2"]
    )
    text = capsys.readouterr().out
    assert rc == 0
    assert "events" in text and "time" in text and "success" in text
    rep = json.loads((out / "robustness.json").read_text())
    assert rep["scenarios"] == 3 and rep["cluster"] == "local"
    assert rep["scenes"] == [dict(s) for s in _local(pick, schedule, 3, 11)]
    assert (out / "robustness.png").stat().st_size > 0


def test_cli_robustness_bad_input(tmp_path, capsys):
    sched = tmp_path / "schedule.json"
    sched.write_text("{}")
    rc = main(
        ["robustness", str(PICK), "--schedule", str(sched), "--perturb", "can.position=x"]
        + ["--out", str(tmp_path)]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "not a number" in err[0]
