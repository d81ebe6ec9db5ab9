"""Solving problem (7): the problem, its gradients, the search and polish, verification.

- :mod:`~sotseq.optimization.optimize`: :func:`build_problem` and :func:`solve`;
- :mod:`~sotseq.optimization.gradients` and :mod:`~sotseq.optimization.tangent`: exact
  gradients by forward sensitivities of the compiled simulation;
- :mod:`~sotseq.optimization.bound`: the lower bound on tEnd;
- :mod:`~sotseq.optimization.verify`: re-simulation at dt/5;
- :mod:`~sotseq.optimization.robust`: the scenario approach;
- :mod:`~sotseq.optimization.workflow`: search, polish and refinement until verified.
"""
