"""The examples run as a user runs them."""

from __future__ import annotations

import contextlib
import io
import itertools
import re
import runpy
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def test_talos_two_hands_script_reaches_its_target():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        runpy.run_path(str(EXAMPLES / "talos_two_hands.py"), run_name="__main__")
    errors = [float(e) for e in re.findall(r"\|e_reach_left\| = ([0-9.]+) m", out.getvalue())]
    assert len(errors) == 7  # t = 0, 0.5, ..., 3 s
    assert errors[0] > 0.25  # the target is 0.29 m away at the start
    assert all(b < a for a, b in itertools.pairwise(errors))  # it converges
    assert errors[-1] < 1e-3
