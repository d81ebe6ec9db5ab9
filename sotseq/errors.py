"""The library's exceptions: one root, specific subclasses that list the valid choices."""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Iterator
from contextlib import contextmanager


class SotseqError(Exception):
    """Root of every error raised by sotseq on bad input or an impossible request."""


def format_choices(valid: Iterable[str], limit: int = 40, near: str | None = None) -> str:
    """The valid names of an error message: sorted, at most ``limit``, closest first.

    With ``near`` (a name that was not found), the names closest to it come first.
    """
    names = sorted(set(valid))
    if near is not None:  # the closest names first, so that a typo shows its fix
        close = difflib.get_close_matches(near, names, n=5, cutoff=0.5)
        names = close + [n for n in names if n not in close]
    shown = ", ".join(names[:limit])
    if len(names) > limit:
        shown += f", ... ({len(names) - limit} more)"
    return shown


class NotFoundError(SotseqError):
    """A name (frame, joint, robot, object, task) that does not exist.

    Attributes:
        kind: What was looked up ("frame", "joint", ...).
        name: The name that was asked for.
        valid: The names that would have been accepted.
    """

    def __init__(self, kind: str, name: str, valid: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.valid = sorted(set(valid))
        super().__init__(f"unknown {kind} '{name}'; valid: {format_choices(self.valid, near=name)}")


class FrameNotFound(NotFoundError):
    """A frame name that the robot model does not have."""

    def __init__(self, name: str, valid: Iterable[str]) -> None:
        super().__init__("frame", name, valid)


class JointNotFound(NotFoundError):
    """A joint name that the robot model does not have."""

    def __init__(self, name: str, valid: Iterable[str]) -> None:
        super().__init__("joint", name, valid)


class RobotNotFound(NotFoundError):
    """A robot name that sotseq cannot load."""

    def __init__(self, name: str, valid: Iterable[str]) -> None:
        super().__init__("robot", name, valid)


class ModelDataMissing(SotseqError):
    """The example-robot-data files (URDFs, meshes) cannot be located."""


class InvalidTarget(SotseqError, ValueError):
    """A task target of the wrong shape or value (a gaze target at its frame's origin)."""


class InvalidConfiguration(SotseqError, ValueError):
    """A configuration q of the wrong size for its robot."""


class InvalidGain(SotseqError):
    """Gain parameters that violate eq. (5)'s assumptions (positive, λI ≤ λF)."""


class StackError(SotseqError):
    """A stack operation on a task that is absent, duplicated or out of range."""


class MissionError(SotseqError):
    """A mission file that is malformed or inconsistent.

    Attributes:
        problems: Every problem found, one line each ("where: what; valid: ...").
    """

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        head = self.problems[0] if self.problems else "invalid mission"
        more = f" (and {len(self.problems) - 1} more)" if len(self.problems) > 1 else ""
        super().__init__(head + more)


class ScheduleError(SotseqError):
    """A schedule that does not match its mission or is malformed."""


class SimulationError(SotseqError):
    """A simulation, a task or a configuration failed on the values it was given.

    The library's own code raises ``ValueError``, ``RuntimeError``, ``TypeError`` or a
    NumPy ``LinAlgError`` deep inside a run (an SVD that does not converge, a non-finite
    number); :func:`library_errors` turns them into this error at the command's boundary.
    """


class RegulationError(SimulationError, ValueError):
    """The instant where ‖e‖ = ε could not be found within a step (root finding failed)."""


#: Exceptions of Python, NumPy, SciPy and Pinocchio that :func:`library_errors` converts.
FOREIGN_ERRORS: tuple[type[Exception], ...] = (ValueError, RuntimeError, TypeError, ArithmeticError)


@contextmanager
def library_errors(what: str) -> Iterator[None]:
    """Re-raise a foreign exception of ``what`` as :class:`SimulationError` (one line)."""
    try:
        yield
    except SotseqError:
        raise
    except FOREIGN_ERRORS as exc:
        text = str(exc).strip().splitlines()
        raise SimulationError(
            f"{what} failed: {type(exc).__name__}: {text[0] if text else ''}"
        ) from exc
