"""``sotseq optimize --starts N`` on Dask: independent starts, seeded by index, keyed, best wins."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import numpy as np
import pytest
import yaml

from sotseq.cli.main import main
from sotseq.jobs.optimize import optimize_mission
from sotseq.jobs.starts import StartSetup, best_start, solve_start, start_point
from sotseq.mission.model import load_mission, mission_from_dict
from sotseq.optimization.build import build_problem
from sotseq.scene.perturb import scene_seeds
from sotseq.simulation.baseline import sequential_baseline

#: Few iterations: the starts are compared, not optimized to the end.
MAX_ITER = 4


@pytest.fixture(scope="module")
def ur5_file(tmp_path_factory):
    from conftest import UR5_TWO_JOINTS

    path = tmp_path_factory.mktemp("mission") / "ur5.yaml"
    path.write_text(yaml.safe_dump(UR5_TWO_JOINTS))
    return path


@pytest.fixture(scope="module")
def ur5(ur5_file):
    mission = load_mission(ur5_file)
    return mission, sequential_baseline(mission, simulator="fast")


def _record(rec, keys=("start", "duration", "verified", "feasible", "iterations")):
    return {k: rec[k] for k in keys} | {"simulations": rec["simulations"]}


def test_start_points_are_a_function_of_the_index(ur5):
    mission, baseline = ur5
    problem = build_problem(mission, start=baseline)
    assert np.array_equal(start_point(problem, 0, 7), problem.x0)
    forward = [start_point(problem, s, 7) for s in range(1, 4)]
    backward = [start_point(problem, s, 7) for s in (3, 2, 1)][::-1]
    for a, b in zip(forward, backward, strict=True):
        assert np.array_equal(a, b)  # not a shared generator: the order does not matter
    assert not np.array_equal(forward[0], forward[1])
    assert not np.array_equal(start_point(problem, 1, 8), forward[0])  # the seed reaches it
    # their own stream, not a scene's: scene s of the same seed draws other numbers
    scene = np.random.default_rng(scene_seeds(7, 3)[1]).uniform(0.6, 1.0, 2)
    start = np.random.default_rng(np.random.SeedSequence(7, spawn_key=(1, 1))).uniform(0.6, 1, 2)
    assert not np.array_equal(scene, start)


def test_the_best_start_is_verified_then_shortest_then_first():
    def rec(s, d, verified=True, feasible=True, ran=True):
        return {"start": s, "duration": d, "verified": verified, "feasible": feasible, "ran": ran}

    assert best_start([rec(0, 2.0), rec(1, 1.0, verified=False), rec(2, 1.5)]) == 2
    assert best_start([rec(0, 2.0), rec(1, 1.5), rec(2, 1.5)]) == 1  # a tie: the lower index
    assert best_start([rec(0, 1.0, False, False), rec(1, 3.0, False)]) == 1  # feasible first
    assert best_start([rec(0, 1.0, ran=False), rec(1, 3.0, False, False)]) == 1
    assert best_start([rec(0, 1.0, ran=False)]) == -1


@pytest.mark.slow  # two optimizations in this process, two on a Dask cluster
def test_starts_on_a_cluster_equal_the_in_process_run(ur5_file, ur5, cluster, tmp_path):
    addr, _ = cluster
    mission, baseline = ur5
    # the reference: the same starts one after another here (a mission without a file)
    here = mission_from_dict(yaml.safe_load(ur5_file.read_text()))
    assert here.source is None
    opts = {"max_iter": MAX_ITER, "starts": 2, "baseline": baseline, "log": lambda _m: None}
    local = optimize_mission(here, tmp_path / "here", **opts)
    remote = optimize_mission(mission, tmp_path / "remote", scheduler=addr, **opts)
    a = json.loads((tmp_path / "here" / "optimization.json").read_text())
    b = json.loads((tmp_path / "remote" / "optimization.json").read_text())
    assert a["cluster"] == "in-process" and b["cluster"] == addr
    assert [s["start"] for s in b["starts"]] == [0, 1]  # every start once, in order
    assert [_record(s) for s in a["starts"]] == [_record(s) for s in b["starts"]]
    assert {s["worker"].split(" ")[0] for s in b["starts"]} <= {"w0", "w1"}
    assert a["x"] == b["x"] and a["best_start"] == b["best_start"]  # bit for bit
    sa = json.loads((tmp_path / "here" / "schedule.json").read_text())
    sb = json.loads((tmp_path / "remote" / "schedule.json").read_text())
    assert sa["tasks"] == sb["tasks"]
    assert local.exit_code == remote.exit_code == 0
    # each start ran its trials in its own process, whatever the cores here
    assert local.summary["workers"] == remote.summary["workers"] == 1
    # the written result is the winner's, re-evaluated in this process
    win = b["starts"][b["best_start"]]
    assert win["best"] and b["optimized_duration"] == win["duration"]
    assert min(s["duration"] for s in b["starts"] if s["verified"]) == win["duration"]
    # the two starts are different solves (start 1 from a perturbed point)
    assert a["starts"][0]["duration"] != a["starts"][1]["duration"]


@pytest.mark.slow  # a Dask cluster, a worker killed mid-start
def test_a_lost_worker_start_is_run_again_and_counted_once(ur5_file, ur5, cluster, tmp_path):
    addr, workers = cluster
    mission, baseline = ur5
    setup = StartSetup(baseline, max_iter=MAX_ITER)
    expected = [_record(solve_start(mission, setup, s)) for s in range(3)]
    killed: list[str] = []

    def kill_w0_while_it_runs_a_start() -> None:
        from distributed import Client

        with Client(addr, timeout=30) as client:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed:
                info = client.scheduler_info()["workers"]
                w0 = next((a for a, w in info.items() if w["name"] == "w0"), None)
                busy = client.processing().get(w0, ()) if w0 else ()
                running = [k for k in busy if "sotseq-start" in str(k)]
                if running:
                    time.sleep(0.5)  # inside its solve
                    workers[0].send_signal(signal.SIGKILL)
                    killed.append(str(running[0]))
                time.sleep(0.1)

    killer = threading.Thread(target=kill_w0_while_it_runs_a_start)
    killer.start()
    optimize_mission(
        mission,
        tmp_path / "o",
        max_iter=MAX_ITER,
        starts=3,
        baseline=baseline,
        scheduler=addr,
        log=lambda _m: None,
    )
    killer.join()
    assert killed and workers[0].wait(timeout=10) != 0
    record = json.loads((tmp_path / "o" / "optimization.json").read_text())
    assert [_record(s) for s in record["starts"]] == expected  # each once, as if never lost
    assert all(s["worker"].startswith("w1") for s in record["starts"])  # all ran on w1 at last


@pytest.mark.slow  # a local cluster and a subprocess
def test_cli_starts_on_a_local_cluster_and_ctrl_c(ur5_file, tmp_path):
    import subprocess
    import sys

    from support import ROOT

    out = tmp_path / "o"
    argv = [sys.executable, "-m", "sotseq.cli", "optimize", str(ur5_file), "--out", str(out)]
    argv += ["--starts", "3", "--workers", "1", "--max-iter", "40"]
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    pipe = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, "text": True}
    proc = subprocess.Popen(argv, env=env, start_new_session=True, **pipe)
    lines = []
    assert proc.stdout is not None
    for line in proc.stdout:  # one worker: the starts run in turn; stop during the second
        lines.append(line)
        if line.startswith("start 0:"):
            # start 1 began as start 0 ended, and takes about 1 s on an idle machine (more
            # when loaded): 0.3 s lands in its search (1 s raced its convergence)
            time.sleep(0.3)
            os.killpg(proc.pid, signal.SIGINT)  # as a terminal does: the workers get it too
            break
    lines += proc.stdout.readlines()
    rc = proc.wait(timeout=120)
    text = "".join(lines)
    assert rc in (0, 3), text
    record = json.loads((out / "optimization.json").read_text())
    starts = record["starts"]
    assert [s["start"] for s in starts] == [0, 1, 2]
    assert starts[0]["ran"] and starts[0]["verified"]
    assert starts[1]["status"] == "interrupted"  # stopped in its search, then verified
    assert not starts[2]["ran"] and starts[2]["status"] == "not run"  # skipped, reported
    assert record["cluster"] == "local" and record["best_start"] in (0, 1)
    assert "stopping the starts" in text


def test_cli_starts_bad_scheduler_exits_2(ur5_file, tmp_path, capsys):
    rc = main(
        ["optimize", str(ur5_file), "--out", str(tmp_path / "o"), "--starts", "2"]
        + ["--max-iter", "1", "--scheduler", "tcp://127.0.0.1:9"]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.slow  # robust starts: each trial simulates the nominal mission and 2 scenes
def test_starts_with_scenarios_on_a_local_cluster_equal_the_in_process_run(ur5_file, ur5, tmp_path):
    mission, baseline = ur5
    here = mission_from_dict(yaml.safe_load(ur5_file.read_text()))
    opts = {"max_iter": 2, "starts": 2, "baseline": baseline, "log": lambda _m: None}
    opts |= {"scenarios": 2, "perturb": "initial=0.02", "seed": 3, "workers": 2}
    optimize_mission(here, tmp_path / "here", **opts)
    optimize_mission(mission, tmp_path / "local", **opts)
    a = json.loads((tmp_path / "here" / "optimization.json").read_text())
    b = json.loads((tmp_path / "local" / "optimization.json").read_text())
    assert a["cluster"] == "in-process" and b["cluster"] == "local"
    assert [_record(s) for s in a["starts"]] == [_record(s) for s in b["starts"]]
    assert a["x"] == b["x"]
    # every start optimized on the same scenes, and the winner verified in each of them
    assert a["robust"]["worlds"] == b["robust"]["worlds"] and len(b["robust"]["worlds"]) == 2
    scenes = b["robust"]["verification"]
    assert [v["scene"] for v in scenes] == [0, 1, 2]
    assert all(v["passed"] for v in scenes) == b["starts"][b["best_start"]]["verified"]
    assert any(n.startswith("scene") for n in b["constraints"])  # the stacked problem


@pytest.mark.parametrize("address", ["foo", "tcp://127.0.0.1:x", "http://h:1"])
def test_cli_starts_bad_scheduler_address_exits_2_before_the_baseline(
    ur5_file, tmp_path, capsys, address
):
    rc = main(
        ["optimize", str(ur5_file), "--out", str(tmp_path / "o"), "--starts", "2"]
        + ["--scheduler", address]
    )
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert f"--scheduler: bad address '{address}'" in err[0] and "tcp://HOST:PORT" in err[0]
    assert "baseline:" not in captured.out
