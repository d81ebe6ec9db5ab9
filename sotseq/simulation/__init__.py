"""Simulation, Algorithm 1 of the paper: the reference simulator and its compiled twin.

- :mod:`~sotseq.simulation.result`: :class:`SimulationResult` and the integration grid;
- :mod:`~sotseq.simulation.reference`: plain NumPy + Pinocchio, the reference;
- :mod:`~sotseq.simulation.compiled`: the same loop in Numba (with
  :mod:`~sotseq.simulation.encode`, the mission as arrays);
- :mod:`~sotseq.simulation.instantiate`: task specs bound to task functions;
- :mod:`~sotseq.simulation.baseline`: the sequential baseline.
"""

from __future__ import annotations

from collections.abc import Callable

from sotseq.errors import SotseqError
from sotseq.simulation.result import SimulationResult

#: Simulator names accepted by :func:`get_simulator`.
SIMULATOR_NAMES = ("reference", "fast")


def get_simulator(name: str) -> Callable[..., SimulationResult]:
    """The simulator called ``name``: ``reference`` or ``fast`` (compiled).

    Both take ``(mission, schedule, dt=None)`` and return a :class:`SimulationResult`.
    """
    if name == "reference":
        from sotseq.simulation.reference import simulate

        return simulate
    if name == "fast":
        from sotseq.simulation.compiled import simulate_fast

        return simulate_fast
    raise SotseqError(f"unknown simulator '{name}'; valid: {', '.join(SIMULATOR_NAMES)}")
