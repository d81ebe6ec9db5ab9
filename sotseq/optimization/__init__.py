"""Solving problem (7): the problem, its gradients, the search and polish, verification.

A :class:`Problem` is an immutable description; a :class:`Workspace` is the state of one
optimization of it (as Pinocchio keeps ``model`` apart from ``data``):

- :mod:`~sotseq.optimization.problem`: :class:`Problem`, its variables
  (:class:`Variable`, :class:`VariableKind`);
- :mod:`~sotseq.optimization.build`: :func:`build_problem`, :func:`with_scenes`;
- :mod:`~sotseq.optimization.evaluation`: one point simulated, its constraints reduced
  and scaled (collisions sampled);
- :mod:`~sotseq.optimization.workspace`: :class:`Workspace` (cache, best point, margins,
  counters, stop flag, collision samplers);
- :mod:`~sotseq.optimization.margins`: the dt/5 rule and how margins grow;
- :mod:`~sotseq.optimization.parallel`: worker processes, finite differences,
  :class:`GradientMethod`;
- :mod:`~sotseq.optimization.moves`, :mod:`~sotseq.optimization.search`: the
  feasible-path search;
- :mod:`~sotseq.optimization.solvers`: :func:`solve` (search, SLSQP, trust-constr);
- :mod:`~sotseq.optimization.binding`: what stops each task at a solution;
- :mod:`~sotseq.optimization.gradients` and :mod:`~sotseq.optimization.tangent`: exact
  gradients by forward sensitivities of the compiled simulation;
- :mod:`~sotseq.optimization.bound`: the lower bound on tEnd;
- :mod:`~sotseq.optimization.verify`: re-simulation at dt/5;
- :mod:`~sotseq.optimization.robust`: the scenario approach;
- :mod:`~sotseq.optimization.refine`: solve, verify, refine the margins, polish;

The jobs that also write run folders (``sotseq optimize``, ``sotseq demo``) are in
:mod:`sotseq.jobs`, after :mod:`sotseq.outputs`.

The names below are imported on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sotseq.optimization.binding import binding_constraints
    from sotseq.optimization.build import build_problem, with_scenes
    from sotseq.optimization.evaluation import (
        FAILED_TRIAL,
        FEASIBILITY,
        Evaluation,
        scene_prefix,
        world_dependent,
    )
    from sotseq.optimization.parallel import FiniteDifferences, GradientMethod, ParallelEvaluator
    from sotseq.optimization.problem import Problem, Variable, VariableKind
    from sotseq.optimization.solvers import IterationRecord, Result, perturb, solve
    from sotseq.optimization.workspace import Workspace

#: Public name → the module that defines it.
_EXPORTS = {
    "FAILED_TRIAL": "evaluation",
    "FEASIBILITY": "evaluation",
    "Evaluation": "evaluation",
    "FiniteDifferences": "parallel",
    "GradientMethod": "parallel",
    "IterationRecord": "solvers",
    "ParallelEvaluator": "parallel",
    "Problem": "problem",
    "Result": "solvers",
    "Variable": "problem",
    "VariableKind": "problem",
    "Workspace": "workspace",
    "binding_constraints": "binding",
    "build_problem": "build",
    "perturb": "solvers",
    "scene_prefix": "evaluation",
    "solve": "solvers",
    "with_scenes": "build",
    "world_dependent": "evaluation",
}

__all__ = [
    "FAILED_TRIAL",
    "FEASIBILITY",
    "Evaluation",
    "FiniteDifferences",
    "GradientMethod",
    "IterationRecord",
    "ParallelEvaluator",
    "Problem",
    "Result",
    "Variable",
    "VariableKind",
    "Workspace",
    "binding_constraints",
    "build_problem",
    "perturb",
    "scene_prefix",
    "solve",
    "with_scenes",
    "world_dependent",
]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
