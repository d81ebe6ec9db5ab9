"""The adaptive gain of eq. (5) and its validation."""

from __future__ import annotations

import math

import pytest

from sotseq.control.gain import AdaptiveGain, gain_value, sot_core_gain_adaptive
from sotseq.errors import InvalidGain


def test_gain_limits_and_slope():
    g = AdaptiveGain(lambda_i=0.5, lambda_f=3.0, beta=5.0)
    assert g(0.0) == pytest.approx(3.0)
    assert g(1e3) == pytest.approx(0.5)
    h = 1e-7
    assert (g(h) - g(0.0)) / h == pytest.approx(-5.0, rel=1e-5)
    assert g(0.1) == pytest.approx(2.5 * math.exp(-0.1 * 5.0 / 2.5) + 0.5)


def test_constant_gain_is_lambda_i_equal_lambda_f():
    g = AdaptiveGain.constant(2.0)
    assert g(0.0) == g(0.3) == g(10.0) == 2.0


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((3.0, 1.0, 1.0), "must not exceed"),
        ((-1.0, 1.0, 1.0), "lambda_i must be a positive"),
        ((1.0, 2.0, 0.0), "beta must be a positive"),
        ((1.0, float("nan"), 1.0), "lambda_f"),
    ],
)
def test_invalid_gains_are_rejected_at_construction(args, match):
    with pytest.raises(InvalidGain, match=match):
        AdaptiveGain(*args)


@pytest.mark.parametrize("li, lf, beta", [(0.5, 3.0, 20.0), (1.0, 2.0, 5.0), (2.0, 2.0, 1.0)])
def test_sot_core_gain_adaptive_is_eq_5(li, lf, beta):
    g = sot_core_gain_adaptive(li, lf, beta)
    # sot-core: a = valueAt0 - valueAtInfty, b = tanAt0 / a (0 if a == 0), c = valueAtInfty,
    # gain = a exp(-b ||e||) + c (src/task/gain-adaptive.cpp)
    a = g["valueAt0"] - g["valueAtInfty"]
    assert (g["a"], g["b"], g["c"]) == (a, g["tanAt0"] / a if a else 0.0, g["valueAtInfty"])
    for x in (0.0, 1e-3, 0.05, 0.3, 2.0, 50.0):
        sot = g["a"] * math.exp(-g["b"] * x) + g["c"]
        assert sot == pytest.approx(gain_value(li, lf, beta, x), rel=1e-14, abs=1e-14)
    assert g["valueAt0"] == pytest.approx(gain_value(li, lf, beta, 0.0))
    if lf > li:  # slope at zero: -a b = -tanAt0 = -beta
        h = 1e-7
        slope = (gain_value(li, lf, beta, h) - gain_value(li, lf, beta, 0.0)) / h
        assert slope == pytest.approx(-beta, rel=1e-5)
