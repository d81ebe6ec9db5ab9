"""The warm-up (sotseq.jobs.warm) compiles what a job compiles: the job then compiles nothing."""

from __future__ import annotations

import os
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


@pytest.mark.slow  # an optimization with its polish and verification
def test_a_job_after_the_warm_up_compiles_nothing_new(tmp_path) -> None:
    """After :func:`warm_up` on a mission, and the first simulation of the job's baseline
    (the simulator's kernel, which the job compiles itself meanwhile), ``optimize_mission``
    on it (the baseline, the search, the SLSQP polish with exact gradients, the dt/5
    verification) needs no signature that was not compiled (or loaded) already."""
    from sotseq.jobs.optimize import optimize_mission
    from sotseq.jobs.warm import warm_up
    from sotseq.mission.model import load_mission
    from sotseq.simulation.baseline import sequential_baseline

    mission = load_mission(EXAMPLES / "talos_two_hands.yaml")
    warm_up(mission)
    assert not _signatures()["sotseq.simulation.compiled._simulate_kernel"]  # left to the job
    assert _signatures()["sotseq.optimization.tangent.tangent_kernel"]
    baseline = sequential_baseline(mission, mission.dt, simulator="fast")
    warmed = _signatures()
    optimize_mission(
        mission, tmp_path, max_iter=2, workers=1, baseline=baseline, progress=None, log=print
    )
    after = _signatures()
    new = {
        name: sorted(sigs - warmed.get(name, set()))
        for name, sigs in after.items()
        if sigs - warmed.get(name, set())
    }
    assert not new, {name: len(sigs) for name, sigs in new.items()}


def test_one_warm_up_at_a_time_none_on_a_warm_cache(monkeypatch) -> None:
    """A warm cache starts none; while one holds the cache's lock, another exits at once
    (status 1) instead of compiling the same kernels beside it; alone, it warms up (0)."""
    import fcntl

    from sotseq.jobs import warm
    from sotseq.mission.model import load_mission

    mission = load_mission(EXAMPLES / "talos_two_hands.yaml")
    if warm.cache_is_warm():  # the tests' cache, once the gradients have run
        assert warm.start_warm_up(mission) is None
    monkeypatch.setattr(warm, "cache_is_warm", lambda: False)
    with open(warm._lock_path(), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        held = warm.start_warm_up(mission)
        assert held is not None
        assert os.waitstatus_to_exitcode(os.waitpid(held, 0)[1]) == 1
    alone = warm.start_warm_up(mission)
    assert alone is not None
    assert os.waitstatus_to_exitcode(os.waitpid(alone, 0)[1]) == 0
