"""The search's bisection of a time (moves.earliest), on a one-dimensional feasible set."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sotseq.optimization.moves import SEARCH_HALVINGS, SEARCH_RESOLUTION, earliest

LO, BEST = 0.0, 10.0
GOAL = max(SEARCH_RESOLUTION, (BEST - LO) / 2**SEARCH_HALVINGS)


class Line:
    """A workspace whose x holds where x[0] ≥ ``edge``, and an evaluator of k workers."""

    def __init__(self, edge: float, workers: int) -> None:
        self.edge = edge
        self.workers = workers
        self.stop_requested = False
        self.rounds = 0

    def feasible(self, x: np.ndarray) -> bool:
        return bool(x[0] >= self.edge)

    def past_deadline(self) -> bool:
        return False

    def known(self, _ws: Line, _x: np.ndarray) -> None:
        return None

    def holds(self, ws: Line, xs: list[np.ndarray], keep: int | None = None) -> list[bool]:
        assert len(xs) <= self.workers  # one round: at most one trial per worker
        self.rounds += 1
        return [ws.feasible(x) for x in xs][:keep]


def lowered(edge: float, workers: int) -> tuple[float, int]:
    line = Line(edge, workers)
    x = earliest(line, line, np.array([BEST, 1.0]), 0, LO)  # type: ignore[arg-type]
    assert x[1] == 1.0  # only x[0] moves
    return float(x[0]), line.rounds


@settings(max_examples=300, deadline=None)
@given(edge=st.floats(LO - 1.0, BEST), workers=st.integers(1, 4))
def test_earliest_ends_feasible_and_within_its_goal_of_the_edge(edge, workers):
    x, _ = lowered(edge, workers)
    assert LO <= x <= BEST and x >= edge  # feasible, within the bounds
    if edge > LO:
        assert x - edge <= GOAL + 1e-12
    else:
        assert x == LO


@settings(max_examples=200, deadline=None)
@given(edge=st.floats(LO - 1.0, BEST))
def test_earliest_finds_the_same_time_with_any_number_of_workers(edge):
    """The search's path does not depend on the worker count: the points of a round are
    the same, and with one worker they are tried in order until one holds."""
    found = {workers: lowered(edge, workers)[0] for workers in (1, 2, 3, 4)}
    assert len(set(found.values())) == 1, found


def test_a_time_against_its_constraint_costs_one_round():
    x, rounds = lowered(BEST - GOAL / 2, 2)  # lo and x[i] − goal both fail
    assert (x, rounds) == (BEST, 1)
    x, rounds = lowered(BEST - 5.0, 2)  # a bisection: each round divides the interval by 3
    assert 3 <= rounds <= 5 and x - (BEST - 5.0) <= GOAL
