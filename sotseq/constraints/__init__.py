"""Constraints of problem (7) evaluated on a simulated run, as named values g ≤ 0.

- :mod:`~sotseq.constraints.evaluate`: sequencing, limits, reductions (8)-(10), the reference
  collision model;
- :mod:`~sotseq.constraints.collisions`: the exact collision model used on every path (bounds,
  then few coal queries);
- :mod:`~sotseq.constraints.dynamics`: accelerations and RNEA torques of a run, with held loads.
"""
