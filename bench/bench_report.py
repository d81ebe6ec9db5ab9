"""Size of report.html and its time to first paint in headless Chromium.

Run: ``python bench/bench_report.py [RUN_DIR ...]``. Each RUN_DIR is a run folder (e.g.
``./sotseq-demo`` and ``./sotseq-demo/baseline`` after ``sotseq demo``, or the folder of
``sotseq baseline``): its mission (report.json's ``source``) and schedule.json are
simulated again with the compiled simulator and written with ``write_run`` into a
temporary folder. Without RUN_DIR: the fridge's sequential baseline, the longest run of
the demo (39 s of motion). For each: the time to write report.html, its size (the
embedded replay and the chart data apart), then, ``--repeat`` times in a fresh browser,
the page's ``first-contentful-paint`` (Performance API, from the start of navigation),
its load event and the moment the embedded replay is ready. The target of issue 16:
≤ 5 MB and first paint ≤ 3 s.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import statistics
import tempfile
import time
from pathlib import Path

TIMINGS = """(() => {
  const paint = performance.getEntriesByName('first-contentful-paint')[0];
  const nav = performance.getEntriesByType('navigation')[0];
  return {fcp: paint ? paint.startTime : null, load: nav ? nav.loadEventEnd : null};
})()"""


def write(run_dir: Path | None, out: Path) -> dict:
    from sotseq.constraints.collisions import FastCollisionModel
    from sotseq.constraints.evaluate import evaluate_constraints
    from sotseq.mission.model import load_mission
    from sotseq.outputs.run import write_report
    from sotseq.scenes.fridge import fridge_mission_path
    from sotseq.schedule.model import load_schedule
    from sotseq.simulation import get_simulator

    report: dict = {}
    if run_dir is None:
        from sotseq.simulation.baseline import sequential_baseline

        mission = load_mission(fridge_mission_path())
        schedule = sequential_baseline(mission, simulator="fast")
        label = "fridge, sequential baseline"
    else:
        report = json.loads((run_dir / "report.json").read_text())
        mission = load_mission(report["source"])
        schedule = load_schedule(mission, run_dir / "schedule.json")
        label = str(run_dir)
    result = get_simulator("fast")(mission, schedule)
    constraints = evaluate_constraints(mission, result, FastCollisionModel(mission))
    out.mkdir(parents=True, exist_ok=True)
    report.update(duration=result.duration, dt=result.dt, steps=int(result.t.size))
    t0 = time.perf_counter()
    page = write_report(out, mission, result, constraints, report, label)
    wall = time.perf_counter() - t0
    text = page.read_text(encoding="utf-8")
    srcdoc = re.search(r'srcdoc="([^"]*)"', text)
    data = re.search(r'id="sotseq-data">(.*?)</script>', text)
    return {
        "label": label,
        "path": page,
        "duration": result.duration,
        "points": int(result.t.size),
        "write": wall,
        "size": page.stat().st_size,
        "replay": len(srcdoc.group(1).encode()) if srcdoc else 0,
        "data": len(data.group(1).encode()) if data else 0,
    }


def measure(path: Path, repeat: int) -> list[dict]:
    from sotseq.outputs.browser import Chromium, find_chromium

    exe = find_chromium()
    assert exe is not None
    out = []
    for _ in range(repeat):
        with Chromium(exe, width=1400, height=1000, timeout=180) as page:
            t0 = time.perf_counter()
            page.open(path.resolve().as_uri())
            page.wait_for("document.body.dataset.replayReady === '1'")
            ready = time.perf_counter() - t0
            timings = page.evaluate(TIMINGS)
            out.append({**timings, "ready": ready, "errors": list(page.errors)})
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="*", type=Path, help="run folders (default: see above)")
    parser.add_argument("--repeat", type=int, default=3, help="page loads per run (default 3)")
    args = parser.parse_args()
    from sotseq.outputs.browser import find_chromium

    if find_chromium() is None:
        print("bench_report: skipped, Chromium not found (Debian/Ubuntu: apt-get install chromium)")
        return
    print(
        f"{platform.node()}: {platform.processor() or platform.machine()}, Python "
        f"{platform.python_version()}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for k, run in enumerate(args.runs or [None]):
            info = write(run, Path(tmp) / str(k))
            loads = measure(info["path"], args.repeat)
            fcp = statistics.median(x["fcp"] for x in loads if x["fcp"] is not None)
            load = statistics.median(x["load"] for x in loads if x["load"] is not None)
            ready = statistics.median(x["ready"] for x in loads)
            errors = sorted({e for x in loads for e in x["errors"]})
            every = ", ".join(f"{x['fcp'] / 1000:.2f}" for x in loads if x["fcp"] is not None)
            print(
                f"{info['label']}: {info['duration']:.1f} s of motion, {info['points']} points\n"
                f"  report.html {info['size'] / 1e6:.2f} MB (replay {info['replay'] / 1e6:.2f} "
                f"MB, chart data {info['data'] / 1e6:.2f} MB), written in {info['write']:.1f} s\n"
                f"  median of {len(loads)} loads: first contentful paint {fcp / 1000:.2f} s, "
                f"load event {load / 1000:.2f} s, replay ready {ready:.2f} s "
                f"(all: {every} s)\n"
                f"  console errors: {errors or 'none'}"
            )


if __name__ == "__main__":
    main()
