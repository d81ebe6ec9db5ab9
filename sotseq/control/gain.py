"""The adaptive gain of eq. (5)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from sotseq._jit import internal
from sotseq.errors import InvalidGain


@dataclass(frozen=True)
class AdaptiveGain:
    """λ(e) = (λF − λI) exp(−‖e‖ β / (λF − λI)) + λI, eq. (5).

    Attributes:
        lambda_i: Gain at infinity λI (far from the goal) [1/s].
        lambda_f: Gain at regulation λF (at ‖e‖ = 0) [1/s].
        beta: Slope of λ at regulation, −dλ/d‖e‖ at 0 [1/(s·unit of e)].

    A constant gain is the special case λI = λF (``beta`` is then irrelevant).

    Raises:
        InvalidGain: A non-positive or non-finite value, or λI > λF (eq. (8c)).
    """

    lambda_i: float
    lambda_f: float
    beta: float = 1.0

    def __post_init__(self) -> None:
        for label, value in (
            ("lambda_i", self.lambda_i),
            ("lambda_f", self.lambda_f),
            ("beta", self.beta),
        ):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InvalidGain(f"{label} must be a positive finite number, got {value!r}")
        if self.lambda_i > self.lambda_f:
            raise InvalidGain(
                f"lambda_i ({self.lambda_i}) must not exceed lambda_f ({self.lambda_f}): "
                "the gain at infinity is the smaller one, eq. (8c)"
            )

    @classmethod
    def constant(cls, value: float) -> AdaptiveGain:
        """A constant gain λ [1/s]."""
        return cls(value, value, 1.0)

    def __call__(self, error_norm: float) -> float:
        """Gain λ at error norm ‖e‖."""
        return gain_value(self.lambda_i, self.lambda_f, self.beta, error_norm)


def gain_value(lambda_i: float, lambda_f: float, beta: float, error_norm: float) -> float:
    """Eq. (5) without validation, for simulations of candidate schedules.

    An optimizer may try λI > λF (eq. (8c) is one of its constraints, not a bound); the
    gain is then the constant λI, the limit of eq. (5) as λF − λI → 0⁺.
    """
    span = lambda_f - lambda_i
    if span <= 0.0:
        return lambda_i
    return span * math.exp(-error_norm * beta / span) + lambda_i


#: :func:`gain_value` compiled (Numba), for the compiled simulator: the same expression.
compiled_gain = internal(gain_value)


@internal
def gain_and_derivatives(li, lf, beta, n):  # type: ignore[no-untyped-def]
    """λ(‖e‖) of eq. (5) and its derivatives: (λ, ∂λ/∂‖e‖, ∂λ/∂λI, ∂λ/∂λF, ∂λ/∂β).

    Compiled, for the exact gradients (:mod:`sotseq.optimization.tangent`). With
    λF ≤ λI the gain is the constant λI, as in :func:`gain_value`.
    """
    span = lf - li
    if span <= 0.0:
        return li, 0.0, 1.0, 0.0, 0.0
    E = math.exp(-n * beta / span)
    k = E * (1.0 + n * beta / span)
    return span * E + li, -beta * E, 1.0 - k, k, -n * E


def sot_core_gain_adaptive(lambda_i: float, lambda_f: float, beta: float) -> dict[str, float]:
    """Eq. (5) as sot-core's ``GainAdaptive``, λ(x) = a exp(−b x) + c.

    sot-core's ``set(valueAt0, valueAtInfty, tanAt0)`` takes the gain at zero λF, the
    gain at infinity λI and the slope at zero β (λ'(0) = −β), and computes
    a = λF − λI, b = β / (λF − λI) (0 when a = 0), c = λI: eq. (5) term by term.

    Returns:
        ``valueAt0``, ``valueAtInfty``, ``tanAt0`` (the ``set`` arguments) and ``a``,
        ``b``, ``c``.
    """
    a = lambda_f - lambda_i
    return {
        "valueAt0": lambda_f,
        "valueAtInfty": lambda_i,
        "tanAt0": beta,
        "a": a,
        "b": beta / a if a != 0 else 0.0,
        "c": lambda_i,
    }
