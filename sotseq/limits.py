"""Documented limits on what sotseq reads, so that a bad input fails fast with one line.

Every limit is a module constant, listed in ``docs/mission-format.md`` ("Limits"). They
bound the work done *before* anything large is allocated or simulated: the size of an
input file, the YAML nesting depth and alias expansion, the magnitude of a number, and
the number of integration points of a run.
"""

from __future__ import annotations

import math

from sotseq.errors import SotseqError

#: Largest mission or schedule file read [bytes] (the fridge mission is 11 KiB).
MAX_FILE_BYTES = 2**20
#: Deepest nesting of YAML/JSON collections (the fridge mission nests 5 levels).
MAX_DEPTH = 64
#: Most YAML values after alias expansion (a billion-laughs bomb stops here; the fridge
#: mission has about 1,500). PyYAML composes about 20,000 a second.
MAX_NODES = 50_000
#: Largest magnitude of any number in a mission (positions [m], angles [rad], sizes...).
MAX_MAGNITUDE = 1e6
#: Most integration points of one simulated run (duration / dt, plus the events).
MAX_POINTS = 2_000_000


def check_points(duration: float, dt: float, where: str) -> None:
    """Refuse a run of ``duration`` at step ``dt`` with more than :data:`MAX_POINTS` points.

    Called before the time grid is allocated.

    Raises:
        SotseqError: Non-finite or non-positive ``dt``, or too many points; the message
            starts with ``where`` (the field or option that sets the length).
    """
    if not (math.isfinite(dt) and dt > 0):
        raise SotseqError(f"{where}: the step dt must be a finite number > 0, got {dt}")
    if not math.isfinite(duration) or duration < 0:
        raise SotseqError(f"{where}: the run length must be finite and >= 0, got {duration}")
    points = duration / dt
    if not points <= MAX_POINTS:
        raise SotseqError(
            f"{where}: a run of {duration:g} s at dt = {dt:g} s needs {points:.3g} points, "
            f"more than the limit of {MAX_POINTS} (sotseq.limits.MAX_POINTS); shorten the "
            "schedule or use a larger dt"
        )


def finite(value: object) -> float | None:
    """``value`` as a float if it is a finite int or float of magnitude ≤ MAX_MAGNITUDE.

    Booleans, strings, huge integers (which do not fit a float), NaN and ±inf give None.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        f = float(value)
    except OverflowError:
        return None
    return f if math.isfinite(f) and abs(f) <= MAX_MAGNITUDE else None
