"""The warm-up (sotseq.jobs.warm) compiles what a job compiles: the job then compiles nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from numba.core.registry import CPUDispatcher

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _signatures() -> dict[str, set[str]]:
    """Every compiled signature of every Numba function of sotseq loaded so far."""
    out: dict[str, set[str]] = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("sotseq"):
            continue
        for attr, value in vars(module).items():
            if isinstance(value, CPUDispatcher):
                out[f"{name}.{attr}"] = {str(s) for s in value.signatures}
    return out


_JOB = """
import json, sys
sys.path.insert(0, {tests!r})
from test_warm import _signatures
from sotseq.jobs.optimize import optimize_mission
from sotseq.jobs.warm import warm_up
from sotseq.mission.model import load_mission
from sotseq.simulation.baseline import sequential_baseline

mission = load_mission({mission!r})
warm_up(mission)
left = not _signatures()["sotseq.simulation.compiled._simulate_kernel"]
tangent = bool(_signatures()["sotseq.optimization.tangent.tangent_kernel"])
baseline = sequential_baseline(mission, mission.dt, simulator="fast")
warmed = _signatures()
optimize_mission(mission, {out!r}, max_iter=2, workers=1, baseline=baseline, progress=None,
                 log=lambda _: None)
new = {{name: len(sigs - warmed.get(name, set()))
       for name, sigs in _signatures().items() if sigs - warmed.get(name, set())}}
print(json.dumps({{"left": left, "tangent": tangent, "new": new}}))
"""


@pytest.mark.slow  # an optimization with its polish and verification, in a new process
def test_a_job_after_the_warm_up_compiles_nothing_new(tmp_path) -> None:
    """After :func:`warm_up` on a mission and the job's sequential baseline (the part of
    the job before the warm-up starts, its constraints compiled by both),
    ``optimize_mission`` on it (the search, the SLSQP polish with exact gradients, the
    dt/5 verification) needs no signature that was not compiled (or loaded) already. In
    a process of its own: this one has run every kernel already."""
    code = _JOB.format(
        tests=str(Path(__file__).parent),
        mission=str(EXAMPLES / "talos_two_hands.yaml"),
        out=str(tmp_path / "run"),
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=1200, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
    found = json.loads(done.stdout.strip().splitlines()[-1])
    assert found["left"]  # the simulator's kernel is left to the job
    assert found["tangent"]
    assert not found["new"], found["new"]


_LOCK = """
import fcntl, json, os
from sotseq.jobs import warm
from sotseq.mission.model import load_mission

mission = load_mission({mission!r})
real = warm.cache_is_warm
warm.cache_is_warm = lambda: False
with open(warm._lock_path(), "a") as lock:
    fcntl.flock(lock, fcntl.LOCK_EX)
    held = warm.start_warm_up(mission)
    held = os.waitstatus_to_exitcode(os.waitpid(held, 0)[1]) if held else None
alone = warm.start_warm_up(mission)
alone = os.waitstatus_to_exitcode(os.waitpid(alone, 0)[1]) if alone else None
warm.cache_is_warm = real
print(json.dumps({{"held": held, "alone": alone, "warm": real(),
                  "again": warm.start_warm_up(mission)}}))
"""


def test_one_warm_up_at_a_time_none_on_a_warm_cache() -> None:
    """While one warm-up holds the cache's lock, another exits at once (status 1) instead
    of compiling the same kernels beside it; alone, it warms up (0), and then the cache
    is warm: none starts. In a process of its own: the warm-up forks only where no other
    thread runs, and the test session has some."""
    if len(os.sched_getaffinity(0)) < 2:
        pytest.skip("one core: no warm-up")
    code = _LOCK.format(mission=str(EXAMPLES / "talos_two_hands.yaml"))
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=1200, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
    found = json.loads(done.stdout.strip().splitlines()[-1])
    assert found == {"held": 1, "alone": 0, "warm": True, "again": None}, found
