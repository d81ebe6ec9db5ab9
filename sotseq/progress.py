"""Progress of long commands: a bar with ETA on a terminal, plain lines in logs, or nothing.

The simulators, the baseline builder and the optimizer know nothing of it: they take a
callback (``progress=...``) and the command line turns its calls into
:func:`progress` updates. One API for every command::

    from sotseq.progress import progress

    with progress(len(scenes), "robustness", unit="scenes") as bar:
        for scene in scenes:
            ...
            bar.update(advance=1, status=f"{scene.name}: ok")

:func:`configure` chooses the mode once per process (the CLI's ``--quiet``): ``auto``
(a rich bar when stdout is a terminal, else plain lines), ``bar``, ``plain`` or
``quiet``. On a terminal every open :func:`progress` redraws its elapsed time ten
times a second, so a command wrapped in one is never silent; nested calls add lines to
the same display. Plain lines carry no carriage return: at most one every
:data:`PLAIN_INTERVAL` seconds (or a tenth of the elapsed time) while a bar is updated,
and one when it ends.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TextIO

from sotseq.errors import SotseqError

#: Modes of :func:`configure`.
MODES = ("auto", "bar", "plain", "quiet")


class ProgressModeError(SotseqError, ValueError):
    """An unknown progress mode."""


#: Shortest interval between two plain lines of one progress [s] (or a tenth of the
#: time elapsed, whichever is longer: a log gets a few dozen lines, however long the run).
PLAIN_INTERVAL = 5.0

_mode = "auto"
_live: Any = None  # the rich Progress shared by nested bars on a terminal


def add_quiet_option(parser: Any) -> None:
    """Give a command line parser the ``--quiet`` flag that :func:`configure` reads."""
    parser.add_argument(
        "--quiet",
        action="store_true",
        help="no progress (a bar with ETA on a terminal, plain lines otherwise); results "
        "and warnings are still printed",
    )


def configure(mode: str = "auto") -> None:
    """Choose how :func:`progress` reports for the rest of the process.

    Raises:
        ValueError: ``mode`` is not one of :data:`MODES`.
    """
    global _mode
    if mode not in MODES:
        raise ProgressModeError(f"unknown progress mode '{mode}'; valid: {', '.join(MODES)}")
    _mode = mode


def current_mode(stream: TextIO | None = None) -> str:
    """The mode in effect for ``stream`` (default stdout): ``bar``, ``plain`` or ``quiet``."""
    if _mode != "auto":
        return _mode
    stream = stream if stream is not None else sys.stdout
    isatty = getattr(stream, "isatty", None)
    return "bar" if isatty is not None and isatty() else "plain"


class Progress:
    """One progress line. Use :func:`progress` to make one.

    Attributes:
        description: What is being done ("baseline", "simulate"...).
        total: The amount of work (None: unknown, a spinner with the elapsed time).
        completed: The work done so far.
    """

    def __init__(
        self,
        total: float | None,
        description: str,
        unit: str,
        mode: str,
        stream: TextIO,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total, self.description, self.unit = total, description, unit
        self.completed = 0.0
        self.status = ""
        self._mode, self._stream, self._clock = mode, stream, clock
        self._start = clock()
        self._last_line = self._start
        self._task: Any = None

    # -- reporting ------------------------------------------------------------------------

    def update(
        self,
        completed: float | None = None,
        *,
        advance: float | None = None,
        status: str | None = None,
        total: float | None = None,
    ) -> None:
        """Set the work done (``completed``) or add to it (``advance``), and a status text."""
        if total is not None:
            self.total = total
        if completed is not None:
            self.completed = float(completed)
        if advance is not None:
            self.completed += float(advance)
        if status is not None:
            self.status = status
        if self._mode == "bar" and _live is not None:
            _live.update(
                self._task,
                completed=self.completed,
                total=self.total,
                status=self.status,
                amount=self._amount(eta=False),
            )
        elif self._mode == "plain":
            now = self._clock()
            if now - self._last_line >= max(PLAIN_INTERVAL, 0.1 * (now - self._start)):
                self._line(self._amount(eta=True))
                self._last_line = now

    def log(self, text: str) -> None:
        """A line of its own (above the bar on a terminal), in every mode but quiet."""
        if self._mode == "bar" and _live is not None:
            _live.console.print(text, markup=False, highlight=False)
        elif self._mode == "plain":
            print(text, file=self._stream, flush=True)

    # -- lines ----------------------------------------------------------------------------

    def _amount(self, eta: bool) -> str:
        unit = f" {self.unit}" if self.unit else ""
        whole = float(self.completed).is_integer() and float(self.total or 0).is_integer()
        fmt = "{:g}" if whole else "{:.1f}"
        if self.total is None:
            done = fmt.format(self.completed) + unit if self.completed else ""
        else:
            done = f"{fmt.format(self.completed)}/{fmt.format(self.total)}{unit}"
            if eta and 0 < self.completed < self.total:
                rest = (self._clock() - self._start) * (self.total / self.completed - 1)
                done += f", ETA {rest:.0f} s"
        return done

    def _line(self, amount: str) -> None:
        parts = [p for p in (amount, self.status) if p]
        elapsed = self._clock() - self._start
        text = f"{self.description}: {'; '.join(parts)}" if parts else self.description
        print(f"{text} [{elapsed:.1f} s]", file=self._stream, flush=True)

    def _finish(self) -> None:
        if self._mode == "plain":
            amount = self._amount(eta=False)
            self._line(f"{amount}, done" if amount else "done")


def _columns() -> list[Any]:
    from rich.progress import (
        BarColumn,
        SpinnerColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.table import Column

    def text(template: str, width: int | None = None, ratio: int | None = None) -> Any:
        column = Column(width=width, ratio=ratio, no_wrap=True, overflow="ellipsis")
        return TextColumn(template, table_column=column)

    return [
        SpinnerColumn(finished_text="[green]✓"),
        text("{task.description}", width=20),
        BarColumn(bar_width=10),
        text("{task.fields[amount]}", width=14),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        text("{task.fields[status]}", ratio=1),
    ]


@contextmanager
def progress(
    total: float | None,
    description: str,
    unit: str = "",
    *,
    stream: TextIO | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> Iterator[Progress]:
    """Report the progress of a piece of work; see the module's docstring.

    Args:
        total: The amount of work (tasks, seconds of simulated time, iterations), or
            None for a spinner with the elapsed time.
        description: A few words shown before the bar.
        unit: The unit of ``total`` in plain lines ("tasks", "s").
        stream: Where to write (default: stdout).
        clock: Time source (tests).
    """
    global _live
    stream = stream if stream is not None else sys.stdout
    mode = current_mode(stream)
    bar = Progress(total, description, unit, mode, stream, clock)
    owner = False
    if mode == "bar":
        if _live is None:
            from rich.console import Console
            from rich.progress import Progress as RichProgress

            # stdout printed meanwhile goes above the bars; stderr is left alone, so that
            # a forked worker process never writes through the display's lock
            _live = RichProgress(
                *_columns(),
                console=Console(file=stream),
                refresh_per_second=10,
                redirect_stderr=False,
                expand=True,  # the status takes what the fixed columns leave
            )
            _live.start()
            owner = True
        bar._task = _live.add_task(description, total=total, status="", amount="")
    try:
        yield bar
    finally:
        if mode == "bar" and _live is not None:
            if bar.total is None:  # a spinner: show it as done
                _live.update(bar._task, total=1, completed=1)
            else:
                bar.completed = max(bar.completed, bar.total)
                _live.update(bar._task, completed=bar.completed, amount=bar._amount(eta=False))
            if owner:
                _live.stop()
                _live = None
        bar._finish()
