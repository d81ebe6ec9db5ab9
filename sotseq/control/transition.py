"""Smooth insertion and removal of tasks: the activations of the continuous inverse.

A task k with transition duration τ_k > 0 enters the stack with an activation h_k that
rises from 0 at its entry tI to 1 at tI + τ_k, and leaves it with one that falls from 1
at its removal tF to 0 at tF + τ_k:

    h_k(t) = s((t − tI)/τ_k) · (1 − s((t − tF)/τ_k)),   s(u) = 3u² − 2u³ on [0, 1],

s clamped to 0 below and 1 above (a C¹ ramp: s'(0) = s'(1) = 0, so the joint velocity is
continuous in time and its derivative has no jump at the ramp's ends either). τ_k = 0 is
the paper's hard switch: h_k = 1 on [tI, tF), 0 elsewhere.

The activations weight the stack by the continuous inverse of Mansard, Remazeilles and
Chaumette ("Continuity of varying-feature-set control laws", IEEE TAC 54(11), 2009),
with whole tasks as its features (:func:`sotseq.control.stack.continuous_solve`). Activations are
evaluated at the integration points (explicit Euler holds q̇ on each step), gated by the
points' indices of the events, so that the simulators and the exact gradients see the
same values.
"""

from __future__ import annotations

import numpy as np

__all__ = ["activation", "activations", "smoothstep"]


def smoothstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """s(u) = 3u² − 2u³ clamped to [0, 1] and its derivative s'(u) (0 outside (0, 1))."""
    return _step(u), _slope(u)


def _step(u: np.ndarray) -> np.ndarray:
    """s(u) = 3u² − 2u³, u clamped to [0, 1]."""
    v = np.clip(u, 0.0, 1.0)
    return v * v * (3.0 - 2.0 * v)


def _slope(u: np.ndarray) -> np.ndarray:
    """s'(u) = 6u(1 − u) inside (0, 1), 0 outside."""
    v = np.clip(u, 0.0, 1.0)
    return np.where((u > 0.0) & (u < 1.0), 6.0 * v * (1.0 - v), 0.0)


def activations(
    t: np.ndarray,
    entry_index: np.ndarray,
    removal_index: np.ndarray,
    entry: np.ndarray,
    removal: np.ndarray,
    tau: np.ndarray,
) -> np.ndarray:
    """The activations h of :func:`activation` alone (the same values), (N, n)."""
    return _activation(t, entry_index, removal_index, entry, removal, tau, partials=False)[0]


def activation(
    t: np.ndarray,
    entry_index: np.ndarray,
    removal_index: np.ndarray,
    entry: np.ndarray,
    removal: np.ndarray,
    tau: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Activation h_k(t_n) of every task at every point, and its partials in tI and tF.

    Args:
        t: Integration points (N,).
        entry_index: Point of each task's entry (n,).
        removal_index: Point of each task's removal (n,).
        entry: tI of each task (n,) [s].
        removal: tF of each task (n,) [s].
        tau: Transition duration of each task (n,) [s], ≥ 0.

    Returns:
        h (N × n) in [0, 1]: 0 before the entry point, the ramp-in from it, the ramp-out
        from the removal point (for τ = 0, exactly 1 on [tI, tF) and 0 elsewhere);
        ∂h/∂tI and ∂h/∂tF (N × n). ∂h/∂t_n = −(∂h/∂tI + ∂h/∂tF).
    """
    h, d_entry, d_removal = _activation(
        t, entry_index, removal_index, entry, removal, tau, partials=True
    )
    assert d_entry is not None and d_removal is not None
    return h, d_entry, d_removal


def _activation(
    t: np.ndarray,
    entry_index: np.ndarray,
    removal_index: np.ndarray,
    entry: np.ndarray,
    removal: np.ndarray,
    tau: np.ndarray,
    *,
    partials: bool,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """h, and with ``partials`` ∂h/∂tI and ∂h/∂tF (see :func:`activation`)."""
    N, n = t.size, entry.size
    idx = np.arange(N)[:, None]
    entered = idx >= np.asarray(entry_index)[None, :]
    removed = idx >= np.asarray(removal_index)[None, :]
    tau = np.asarray(tau, dtype=float)
    smooth = tau > 0.0
    safe = np.where(smooth, tau, 1.0)
    u_in = (t[:, None] - entry[None, :]) / safe[None, :]
    u_out = (t[:, None] - removal[None, :]) / safe[None, :]
    s_in, s_out = _step(u_in), _step(u_out)
    rise = np.where(entered, np.where(smooth, s_in, 1.0), 0.0)
    fall = np.where(removed, np.where(smooth, 1.0 - s_out, 0.0), 1.0)
    h = rise * fall
    assert h.shape == (N, n)
    if not partials:
        return h, None, None
    ds_in, ds_out = _slope(u_in), _slope(u_out)
    d_rise = np.where(entered & smooth, -ds_in / safe, 0.0)  # ∂(rise)/∂tI
    d_fall = np.where(removed & smooth, ds_out / safe, 0.0)  # ∂(fall)/∂tF
    return h, d_rise * fall, rise * d_fall
