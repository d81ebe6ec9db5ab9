"""sotseq: time-optimal realization of a robot mission executed by a Stack of Tasks.

The pipeline, one package per stage::

    robot → tasks → control → mission → scene → schedule → simulation → constraints
          → optimization → execution → outputs → jobs → cli

The main API, importable from here::

    mission = load_mission("mission.yaml")
    start = sequential_baseline(mission)
    problem = build_problem(mission, start=start)
    result = solve(problem)
    check = verify(mission, result.schedule)
    write_run(out, mission, simulate(mission, result.schedule), ...)

Names are imported on first use, so ``import sotseq`` stays light.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sotseq.control.gain import AdaptiveGain
    from sotseq.control.stack import Stack, hierarchical_solve
    from sotseq.errors import SotseqError
    from sotseq.mission.model import Mission, load_mission
    from sotseq.optimization.bound import lower_bound
    from sotseq.optimization.build import build_problem
    from sotseq.optimization.problem import Problem
    from sotseq.optimization.solvers import solve
    from sotseq.optimization.verify import verify
    from sotseq.outputs.run import write_run
    from sotseq.robot.configuration import Configuration
    from sotseq.robot.model import RobotModel, load_robot, robot_names
    from sotseq.schedule.model import Schedule, load_schedule
    from sotseq.simulation import get_simulator
    from sotseq.simulation.baseline import sequential_baseline
    from sotseq.simulation.compiled import simulate_fast
    from sotseq.simulation.reference import simulate
    from sotseq.simulation.result import SimulationResult

#: Public name → the module that defines it.
_EXPORTS = {
    "AdaptiveGain": "sotseq.control.gain",
    "Configuration": "sotseq.robot.configuration",
    "Mission": "sotseq.mission.model",
    "Problem": "sotseq.optimization.problem",
    "RobotModel": "sotseq.robot.model",
    "Schedule": "sotseq.schedule.model",
    "SimulationResult": "sotseq.simulation.result",
    "SotseqError": "sotseq.errors",
    "Stack": "sotseq.control.stack",
    "build_problem": "sotseq.optimization.build",
    "get_simulator": "sotseq.simulation",
    "hierarchical_solve": "sotseq.control.stack",
    "load_mission": "sotseq.mission.model",
    "load_robot": "sotseq.robot.model",
    "load_schedule": "sotseq.schedule.model",
    "lower_bound": "sotseq.optimization.bound",
    "robot_names": "sotseq.robot.model",
    "sequential_baseline": "sotseq.simulation.baseline",
    "simulate": "sotseq.simulation.reference",
    "simulate_fast": "sotseq.simulation.compiled",
    "solve": "sotseq.optimization.solvers",
    "verify": "sotseq.optimization.verify",
    "write_run": "sotseq.outputs.run",
}

__all__ = [
    "AdaptiveGain",
    "Configuration",
    "Mission",
    "Problem",
    "RobotModel",
    "Schedule",
    "SimulationResult",
    "SotseqError",
    "Stack",
    "build_problem",
    "get_simulator",
    "hierarchical_solve",
    "load_mission",
    "load_robot",
    "load_schedule",
    "lower_bound",
    "robot_names",
    "sequential_baseline",
    "simulate",
    "simulate_fast",
    "solve",
    "verify",
    "write_run",
]

__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    """Import a public name from its stage's module on first use (PEP 562)."""
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'sotseq' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
