"""The jobs behind the command line, from a mission file to written run folders.

- :mod:`~sotseq.jobs.optimize`: `optimize_mission` (baseline, problem, search, polish,
  refinement until verified at dt/5, the files) and the baseline with progress;
- :mod:`~sotseq.jobs.demo`: the fridge demo and the summary table.
"""
