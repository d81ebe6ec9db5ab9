"""Atomic file output: write to a temporary file in the same folder, then rename."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | os.PathLike[str], suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left untouched, so a
    file written earlier is never left half-written.

    Args:
        path: Final destination.
        suffix: Suffix of the temporary file (defaults to the destination's, so that
            tools choosing a format by extension, such as matplotlib, keep working).
    """
    dest = Path(path)
    dest.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{dest.name}.",
        suffix=suffix if suffix is not None else dest.suffix,
        dir=dest.parent,
    )
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file the usual mode
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, dest)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json(path: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically."""
    write_text(path, json.dumps(obj, indent=2, sort_keys=False) + "\n")


def read_text_limited(path: str | os.PathLike[str], limit: int | None = None) -> str:
    """The UTF-8 text of ``path``, refusing files over ``limit`` bytes or not UTF-8.

    Args:
        path: File to read.
        limit: Largest size [bytes] (default :data:`sotseq.limits.MAX_FILE_BYTES`).

    Raises:
        SotseqError: Unreadable, too large, or not UTF-8 text (one line, naming the file).
    """
    from sotseq.errors import SotseqError
    from sotseq.limits import MAX_FILE_BYTES

    limit = MAX_FILE_BYTES if limit is None else limit
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise SotseqError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    if len(data) > limit:
        raise SotseqError(
            f"{path}: larger than the limit of {limit} bytes (sotseq.limits.MAX_FILE_BYTES)"
        )
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise SotseqError(f"{path}: UTF-16 text; save it as UTF-8")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SotseqError(
            f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "save it as UTF-8"
        ) from exc


@contextmanager
def staged_folder(out: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield an empty folder beside ``out``; on success, move its entries into ``out``.

    The new files are written in a temporary folder of ``out``'s parent (same file
    system), then each entry is renamed onto its place in ``out`` (a sub-folder is
    swapped whole). On an exception the temporary folder is removed and ``out`` is left as
    it was. Callers defer signals around the block (:meth:`SignalGuard.deferred`), so that
    ``out`` holds the old set of files or the whole new one.
    """
    dest = Path(out)
    dest.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{dest.name}.new-", dir=dest.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(stage, 0o777 & ~umask)  # mkdtemp creates 0700; give the folder the usual mode
    try:
        yield stage
        if not dest.exists():
            os.rename(stage, dest)
            return
        entries = sorted(stage.iterdir())
        for entry in entries:
            target = dest / entry.name
            if entry.is_dir() and target.is_dir():
                old = stage / f".old-{entry.name}"
                os.rename(target, old)
                os.rename(entry, target)
            else:
                os.replace(entry, target)
    finally:
        shutil.rmtree(stage, ignore_errors=True)
