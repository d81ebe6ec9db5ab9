"""One object per live mission, built on first use: the compiled models and their kept runs."""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import Generic, TypeVar

__all__ = ["PerMission"]

M = TypeVar("M")  # a mission (any object a weak reference can point to)
T = TypeVar("T")


class PerMission(Generic[M, T]):
    """``build(mission)`` for each mission object (by identity), kept while it lives.

    Missions hold arrays, so they are not hashed: an entry is keyed by ``id`` and checked
    by a weak reference (a new mission at a freed id is built anew). The objects built
    are not shared between threads: one process runs one trial at a time.

    Args:
        build: Makes the object of a mission.
        size: Missions kept (the oldest goes first).
    """

    def __init__(self, build: Callable[[M], T], size: int = 32) -> None:
        self.build = build
        self.size = size
        self._kept: dict[int, tuple[weakref.ref[M], T]] = {}

    def __call__(self, mission: M) -> T:
        """The object of ``mission`` (built now if it has none)."""
        key = id(mission)
        hit = self._kept.get(key)
        if hit is not None and hit[0]() is mission:
            return hit[1]
        value = self.build(mission)
        for k in [k for k, (ref, _) in self._kept.items() if ref() is None]:
            del self._kept[k]
        if len(self._kept) >= self.size:
            del self._kept[next(iter(self._kept))]
        self._kept[key] = (weakref.ref(mission), value)
        return value
