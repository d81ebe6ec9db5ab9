"""The controller: the Stack of Tasks of eq. (4) and the adaptive gain of eq. (5).

- :mod:`~sotseq.control.gain`: :class:`AdaptiveGain`, eq. (5);
- :mod:`~sotseq.control.stack`: :class:`Stack`, the hierarchical solve of eq. (4) and its
  continuous inverse;
- :mod:`~sotseq.control.transition`: activation ramps of smooth task insertion and removal;
- :mod:`~sotseq.control.linalg`: the compiled twin of the hierarchical solve.
"""

from sotseq.control.gain import AdaptiveGain
from sotseq.control.stack import Stack, continuous_solve, hierarchical_solve

__all__ = ["AdaptiveGain", "Stack", "continuous_solve", "hierarchical_solve"]
