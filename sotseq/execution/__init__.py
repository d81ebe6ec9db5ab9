"""Executing a schedule in a world that differs from the plan's.

- :mod:`~sotseq.execution.execute`: supervised execution by time or by events;
- :mod:`~sotseq.execution.robustness`: batches of perturbed executions on Dask distributed.
"""
