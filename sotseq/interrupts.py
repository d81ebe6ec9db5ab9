"""SIGINT and SIGTERM: stop cleanly, keep the best result, leave no process behind.

The command line installs one :class:`SignalGuard` for the whole command. Its modes:

- by default a signal raises :class:`Stopped` (a ``KeyboardInterrupt``), so that every
  ``finally`` runs: temporary files and staged folders are removed, worker pools shut;
- inside :meth:`SignalGuard.finishing` (the dt/5 verification of a finished search) the
  first signal only announces that the work ends soon; a second one raises;
- inside :meth:`SignalGuard.deferred` (writing a run folder) signals wait until the
  block ends, so that a folder is always the old set of files or the whole new one.

The search itself installs its own handler (``sotseq.optimization.solvers``), which stops at the
next simulation and keeps the best feasible point.
"""

from __future__ import annotations

import ctypes
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from types import FrameType
from typing import Any

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Stopped(KeyboardInterrupt):
    """Raised by the guard's handler: the command was asked to stop by ``signum``."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum

    @property
    def exit_code(self) -> int:
        """128 + the signal number, as a shell reports a process killed by it."""
        return 128 + self.signum


def die_with_parent() -> None:
    """Ask Linux to kill this (worker) process when its parent dies (``PR_SET_PDEATHSIG``).

    A worker then never outlives the command, even one killed by SIGKILL. A no-op where
    ``prctl`` is missing.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):
        pass


class SignalGuard:
    """Process-wide SIGINT/SIGTERM policy of one command (see the module docstring).

    Args:
        log: Where the announcements go (default: stderr).
    """

    def __init__(self, log: Callable[[str], None] | None = None) -> None:
        self.log = log or (lambda m: print(f"sotseq: {m}", file=sys.stderr, flush=True))
        self.received: list[int] = []
        self._deferring = 0
        self._pending: int | None = None
        self._finishing: str | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> SignalGuard:
        try:
            for sig in SIGNALS:
                self._old[sig] = signal.signal(sig, self._handle)
        except ValueError:  # not the main thread: leave signals alone
            self._old.clear()
        return self

    def __exit__(self, *_exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old.clear()

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        self.received.append(signum)
        if self._deferring:
            self._pending = signum
            return
        if self._finishing is not None:
            message, self._finishing = self._finishing, None
            self.log(f"{signal.Signals(signum).name}: {message} (signal again to stop now)")
            return
        raise Stopped(signum)

    @contextmanager
    def finishing(self, message: str) -> Iterator[None]:
        """The first signal in this block logs ``message`` and lets the work go on."""
        self._finishing = message
        try:
            yield
        finally:
            self._finishing = None

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """Signals in this block are remembered, not raised (see :meth:`settle`)."""
        self._deferring += 1
        try:
            yield
        finally:
            self._deferring -= 1

    def finish_soon(self, message: str) -> None:
        """From now on, as inside :meth:`finishing` (until :meth:`resume`)."""
        self._finishing = message

    def defer(self) -> None:
        """From now on, as inside :meth:`deferred` (until :meth:`resume`)."""
        self._deferring += 1

    def resume(self) -> None:
        """End :meth:`finish_soon` and :meth:`defer`: signals raise again."""
        self._finishing = None
        self._deferring = 0

    def settle(self) -> None:
        """Raise :class:`Stopped` for a signal deferred earlier, if any."""
        if self._pending is not None and not self._deferring:
            signum, self._pending = self._pending, None
            raise Stopped(signum)

    @property
    def stop_requested(self) -> bool:
        """Whether any signal arrived."""
        return bool(self.received)


_CURRENT: SignalGuard | None = None


def current() -> SignalGuard:
    """The guard of the running command, or an inactive one (library use)."""
    return _CURRENT if _CURRENT is not None else SignalGuard()


@contextmanager
def guarded(log: Callable[[str], None] | None = None) -> Iterator[SignalGuard]:
    """Install a :class:`SignalGuard` for the duration of a command."""
    global _CURRENT
    previous = _CURRENT
    with SignalGuard(log) as guard:
        _CURRENT = guard
        try:
            yield guard
        finally:
            _CURRENT = previous
