"""The Numba decorator of the compiled simulator's internal functions."""

from __future__ import annotations

from typing import Any

from numba import njit

__all__ = ["INTERNAL_OPTIONS", "internal", "phase"]

#: Numba options of the internal functions: cached; without the CPython and C-callback
#: wrappers, which they do not need (they are only called from compiled code) and which
#: would double their compile time; NumPy's error model (no ZeroDivisionError branch after
#: every division: no division in these functions can be by zero, and the branches keep
#: LLVM from removing reference-count updates).
INTERNAL_OPTIONS: dict[str, Any] = {
    "cache": True,
    "no_cpython_wrapper": True,
    "no_cfunc_wrapper": True,
    "error_model": "numpy",
}

#: ``@internal``: compile a function that is only called from other compiled functions.
internal = njit(**INTERNAL_OPTIONS)

#: ``@phase``: a part of a kernel's body, inlined into its caller by Numba (before typing),
#: so that splitting a kernel into phases costs no compile time: a separately compiled
#: function re-optimizes, when it is linked, every function it calls.
phase = njit(inline="always", **INTERNAL_OPTIONS)
