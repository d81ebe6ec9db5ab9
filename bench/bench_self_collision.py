"""Cost of the self-collision constraints (11c) in the compiled collision model.

Times ``FastCollisionModel.reduced`` (whole run and per task, as the optimizer asks) on a
run of a mission, with its self-collision entries and without them, and counts the coal
queries against the brute force (every pair at every point).

usage: python bench/bench_self_collision.py [MISSION] [--schedule schedule.json] [--repeat 5]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

from sotseq.constraints.collisions import FastCollisionModel
from sotseq.mission.model import Mission, load_mission
from sotseq.schedule.model import load_schedule
from sotseq.simulation.baseline import sequential_baseline
from sotseq.simulation.compiled import simulate_fast

FRIDGE = Path(__file__).resolve().parents[1] / "sotseq" / "scenes" / "fridge" / "mission.yaml"


def _without_self(mission: Mission) -> Mission:
    cons = mission.constraints
    kept = tuple(c for c in cons.collisions if not c.is_self)
    return dataclasses.replace(mission, constraints=dataclasses.replace(cons, collisions=kept))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mission", nargs="?", default=str(FRIDGE))
    parser.add_argument("--schedule", help="schedule.json (default: the sequential baseline)")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    mission = load_mission(args.mission)
    sched = (
        load_schedule(mission, args.schedule)
        if args.schedule
        else sequential_baseline(mission, simulator="fast")
    )
    run = simulate_fast(mission, sched)
    masks = [None, *(run.active[:, k] for k in range(run.active.shape[1]))]
    for name, m in (("with self pairs", mission), ("environment only", _without_self(mission))):
        model = FastCollisionModel(m)
        model.reduced(run, masks)  # compile, warm
        best = min(
            _timed(lambda model=model: model.reduced(run, masks)) for _ in range(args.repeat)
        )
        st = model.stats
        print(
            f"{name}: {len(model.labels)} constraints, {st.pairs} pairs, {st.points} points: "
            f"{best * 1e3:.0f} ms (least of {args.repeat}), {st.exact_calls} coal queries "
            f"({100 * st.fraction:.3f} % of the brute force)"
        )


def _timed(fn) -> float:  # type: ignore[no-untyped-def]
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


if __name__ == "__main__":
    main()
