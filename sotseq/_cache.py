"""One object per live mission, built on first use: the compiled models and their kept runs."""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable
from typing import Generic, TypeVar

__all__ = ["PerMission"]

M = TypeVar("M")  # a mission (any object a weak reference can point to)
T = TypeVar("T")


class PerMission(Generic[M, T]):
    """``build(mission)`` for each mission object (by identity), kept while it lives.

    Missions hold arrays, so they are not hashed: an entry is keyed by ``id`` and checked
    by a weak reference (a new mission at a freed id is built anew). Each thread has its
    own objects (they keep runs and change their own state while they compute; a Dask
    worker may run starts on several threads).

    Args:
        build: Makes the object of a mission.
        size: Missions kept (the oldest goes first).
    """

    def __init__(self, build: Callable[[M], T], size: int = 32) -> None:
        self.build = build
        self.size = size
        self._local = threading.local()

    def __call__(self, mission: M) -> T:
        """The object of ``mission`` (built now if it has none)."""
        kept: dict[int, tuple[weakref.ref[M], T]] = self._local.__dict__.setdefault("kept", {})
        key = id(mission)
        hit = kept.get(key)
        if hit is not None and hit[0]() is mission:
            return hit[1]
        value = self.build(mission)
        for k in [k for k, (ref, _) in kept.items() if ref() is None]:
            del kept[k]
        if len(kept) >= self.size:
            del kept[next(iter(kept))]
        kept[key] = (weakref.ref(mission), value)
        return value
