"""Robustness of a schedule: batches of perturbed executions on Dask distributed.

:func:`run_robustness` draws N worlds once (scene i from ``SeedSequence(seed).spawn(N)[i]``,
so a scene is the same wherever and in whatever order it runs), executes each in both
modes (:func:`sotseq.execution.execute.execute`) as one Dask task, and gathers the results in
scene order. With no scheduler address a local cluster is started (one single-threaded
worker process per core: the compiled simulator holds the GIL); with
``scheduler="tcp://HOST:PORT"`` an existing cluster is used, whose workers must be able to
import sotseq and read the mission file by the same path.

Each scene is a pure function of (mission file, schedule, spec, seed, index): a worker
that dies mid-batch loses nothing, Dask runs its scenes again elsewhere (``retries``),
and every scene is counted once (results are keyed by scene index).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sotseq.cluster import batch_tag, check_address, dask_client, gather, submit_indexed
from sotseq.execution.execute import MODES, Plan, execute_both
from sotseq.mission.model import Mission, load_mission
from sotseq.scene.perturb import PerturbationSpec, draw_world, parse_perturbation, scene_seeds
from sotseq.schedule.model import Schedule, schedule_from_dict, schedule_to_dict

__all__ = [
    "RobustnessReport",
    "run_robustness",
    "run_scene",
    "summarize",
]

Progress = Callable[[int, int], None]
_PLANS: dict[tuple[str, str], Plan] = {}


def _plan(mission_path: str, schedule_json: str) -> Plan:
    """The plan of a mission and schedule, built once per process."""
    key = (mission_path, schedule_json)
    plan = _PLANS.get(key)
    if plan is None:
        mission = load_mission(mission_path)
        plan = Plan(mission, schedule_from_dict(mission, json.loads(schedule_json)))
        _PLANS.clear()  # one plan at a time per worker
        _PLANS[key] = plan
    return plan


def run_scene(
    mission_path: str, schedule_json: str, spec_text: str, seed: int, index: int, n: int
) -> dict[str, Any]:
    """Draw scene ``index`` of ``n`` and execute it in both modes (one Dask task).

    Returns:
        The scene's record: index, world, size, and per mode success, duration,
        passes and first failure.
    """
    plan = _plan(mission_path, schedule_json)
    spec = parse_perturbation(spec_text, plan.mission)
    world = draw_world(spec, plan.mission, scene_seeds(seed, n)[index])
    rec: dict[str, Any] = {"index": index, "world": world.to_dict(), "size": world.size}
    runs = execute_both(plan, world)
    for mode in MODES:
        ex = runs[mode]
        f = ex.failure
        rec[mode] = {
            "success": ex.success,
            "duration": None if math.isnan(ex.duration) else ex.duration,
            "passes": ex.passes,
            "failure": f.to_dict() if f else None,
            "over_budget": [b.to_dict() for b in ex.over_budget],
        }
    return rec


def _timed_scene(*args: Any) -> tuple[dict[str, Any], float]:
    """:func:`run_scene` and the CPU seconds it took in its worker."""
    t0 = time.process_time()
    rec = run_scene(*args)
    return rec, time.process_time() - t0


@dataclass(frozen=True)
class RobustnessReport:
    """A robustness batch.

    Attributes:
        scenes: One record per scene (see :func:`run_scene`), in scene order.
        nominal: The optimized schedule's duration [s].
        spec: The perturbation spec, normalized.
        seed: The root seed.
        summary: Per mode: success rate, duration median and 95th percentile, failures
            by cause, scenes over the plan's dynamics budget by limit (see
            :func:`summarize`).
        wall_time: Seconds for the whole batch (cluster start excluded).
        where: ``local`` or the scheduler's address.
        cpu_time: CPU seconds of the scenes in their workers (the plan of each worker
            included once), summed.
    """

    scenes: tuple[Mapping[str, Any], ...]
    nominal: float
    spec: str
    seed: int
    summary: Mapping[str, Any]
    wall_time: float
    where: str
    cpu_time: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """The content of robustness.json."""
        return {
            "spec": self.spec,
            "seed": self.seed,
            "scenarios": len(self.scenes),
            "nominal_duration": self.nominal,
            "summary": dict(self.summary),
            "wall_time": self.wall_time,
            "cpu_time": self.cpu_time,
            "cluster": self.where,
            "scenes": [dict(s) for s in self.scenes],
        }


def summarize(scenes: Sequence[Mapping[str, Any]], nominal: float) -> dict[str, Any]:
    """Success rate, durations (median, 95th percentile, and over nominal), failure causes.

    ``over_budget`` counts, per limit, the scenes that exceeded the mission's
    acceleration or torque limits (the plan's budget, not a failure); ``successes_within_budget``
    the successes that exceeded neither.
    """
    out: dict[str, Any] = {}
    for mode in MODES:
        recs = [s[mode] for s in scenes]
        dur = np.array([np.nan if r["duration"] is None else r["duration"] for r in recs])
        dur = dur[np.isfinite(dur)]
        causes: dict[str, int] = {}
        budgets: dict[str, int] = {}
        for r in recs:
            if r["failure"] is not None:
                c = r["failure"]["cause"]
                causes[c] = causes.get(c, 0) + 1
            for b in r.get("over_budget", ()):
                budgets[b["cause"]] = budgets.get(b["cause"], 0) + 1
        med = float(np.median(dur)) if dur.size else math.nan
        out[mode] = {
            "success_rate": float(np.mean([r["success"] for r in recs])) if recs else math.nan,
            "successes": int(sum(r["success"] for r in recs)),
            "duration_median": med,
            "duration_p95": float(np.percentile(dur, 95)) if dur.size else math.nan,
            "median_over_nominal": med / nominal if nominal > 0 else math.nan,
            "failures": dict(sorted(causes.items(), key=lambda kv: -kv[1])),
            "over_budget": dict(sorted(budgets.items(), key=lambda kv: -kv[1])),
            "successes_within_budget": int(
                sum(r["success"] and not r.get("over_budget") for r in recs)
            ),
            "passes_max": int(max((r["passes"] for r in recs), default=0)),
        }
    return out


def run_robustness(
    mission: Mission,
    schedule: Schedule,
    spec: PerturbationSpec | str,
    n: int,
    *,
    seed: int = 0,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: Progress | None = None,
) -> RobustnessReport:
    """Execute ``n`` drawn scenes in both modes on a Dask cluster.

    Args:
        mission: The mission (must have been loaded from a file: workers read it).
        schedule: The schedule to test.
        spec: The perturbation spec.
        n: Number of scenes.
        seed: Root seed of the draws.
        scheduler: ``tcp://HOST:PORT`` of a running Dask scheduler; None starts a local
            cluster.
        workers: Processes of the local cluster (default: the machine's cores).
        progress: Called with (scenes done, n) as results arrive.
    """
    from sotseq.errors import SotseqError

    if n < 1:
        raise SotseqError(f"--scenarios must be >= 1, got {n}")
    if mission.source is None:
        raise SotseqError("robustness needs a mission loaded from a file (workers read it)")
    if scheduler is not None:
        check_address(scheduler)
    text = spec.text if isinstance(spec, PerturbationSpec) else spec
    parse_perturbation(text, mission)  # bad specs fail here, not on a worker
    sched_json = json.dumps(schedule_to_dict(mission, schedule))
    path = str(Path(mission.source).resolve())
    with dask_client(scheduler, workers) as (client, where):
        t0 = time.perf_counter()
        tag = batch_tag(path, sched_json, text, seed, n)
        args = [(path, sched_json, text, int(seed), i, int(n)) for i in range(n)]
        futures = submit_indexed(client, _timed_scene, args, f"sotseq-scene-{tag}")

        def report(done: int, total: int, _rec: Any) -> None:
            if progress is not None:
                progress(done, total)

        timed = gather(futures, report)
        wall = time.perf_counter() - t0
    scenes = tuple(rec for rec, _ in timed)
    cpu = float(sum(used for _, used in timed))
    return RobustnessReport(
        scenes,
        schedule.duration,
        text,
        int(seed),
        summarize(scenes, schedule.duration),
        wall,
        where,
        cpu,
    )


def format_table(report: RobustnessReport) -> str:
    """The table printed by ``sotseq robustness``."""
    nom = report.nominal
    lines = [
        f"{len(report.scenes)} scenes, perturbation {report.spec}, seed {report.seed}; "
        f"nominal duration {nom:.3f} s",
        f"{'mode':<8} {'success':>9} {'median [s]':>11} {'p95 [s]':>9} {'median/nom':>11}  "
        "failures",
    ]
    for mode in MODES:
        s = report.summary[mode]
        causes = ", ".join(f"{c} {k}" for c, k in s["failures"].items()) or "none"
        lines.append(
            f"{mode:<8} {s['successes']:>4}/{len(report.scenes):<4} {s['duration_median']:>11.3f} "
            f"{s['duration_p95']:>9.3f} {s['median_over_nominal']:>11.3f}  {causes}"
        )
    for mode in MODES:
        over = report.summary[mode].get("over_budget") or {}
        if over:
            lines.append(
                f"{mode} mode over the plan's dynamics budget (not failures): "
                + ", ".join(f"{c} in {k} scenes" for c, k in over.items())
                + f"; {report.summary[mode]['successes_within_budget']} successes within it"
            )
    lines.append(
        f"wall time {report.wall_time:.1f} s ({report.where}); CPU time of the scenes "
        f"{report.cpu_time:.1f} s"
    )
    return "\n".join(lines)


def plot_robustness(path: str | Path, report: RobustnessReport) -> None:
    """robustness.png: success against perturbation size, and the duration distribution."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sotseq._io import atomic_path

    size = np.array([s["size"] for s in report.scenes], dtype=float)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    edges = np.linspace(0.0, max(float(size.max()) if size.size else 0.0, 1e-6), 6)
    mids = 0.5 * (edges[1:] + edges[:-1]) * 1000
    which = np.clip(np.digitize(size, edges[1:-1]), 0, edges.size - 2)
    every = np.array(
        [s[m]["duration"] or np.nan for s in report.scenes for m in MODES] + [report.nominal],
        dtype=float,
    )
    every = every[np.isfinite(every)]
    lo, hi = float(every.min()), float(every.max())
    pad = max(0.05 * (hi - lo), 1e-3 * max(abs(hi), 1.0))
    bins = np.linspace(lo - pad, hi + pad, 31)  # the same bins for both modes
    for mode, color in zip(MODES, ("tab:blue", "tab:orange"), strict=True):
        ok = np.array([s[mode]["success"] for s in report.scenes], dtype=float)
        rate = [ok[which == b].mean() if np.any(which == b) else np.nan for b in range(mids.size)]
        ax1.plot(mids, rate, "o-", color=color, label=mode)
        dur = np.array([s[mode]["duration"] or np.nan for s in report.scenes], dtype=float)
        ax2.hist(dur[np.isfinite(dur)], bins=bins, alpha=0.6, color=color, label=mode)
    ax1.set_xlabel("largest object displacement [mm]")
    ax1.set_ylabel("success rate")
    ax1.set_ylim(-0.05, 1.05)
    ax1.legend()
    ax1.grid(alpha=0.3)
    ax2.axvline(report.nominal, color="k", ls="--", label="nominal")
    ax2.set_xlabel("duration [s]")
    ax2.set_ylabel("scenes")
    ax2.legend()
    fig.suptitle(f"{len(report.scenes)} scenes: {report.spec}")
    fig.tight_layout()
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
