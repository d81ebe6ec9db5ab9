"""Dask distributed for the batches: a client on a local or an existing cluster, keyed tasks.

Used by the robustness batches (:mod:`sotseq.execution.robustness`, one task per scene)
and the multi-start of ``sotseq optimize`` (:mod:`sotseq.jobs.starts`, one task per
start). Each task is a pure function of its arguments, keyed by its index: a worker lost
mid-batch loses nothing (Dask runs its tasks again elsewhere, :data:`RETRIES` times),
and :func:`gather` returns one result per task, in task order, whatever the order in
which they finished.

With no scheduler address a ``LocalCluster`` is started: one single-threaded worker
process per core (the compiled simulator holds the GIL, so threads would not help);
with ``tcp://HOST:PORT`` an existing cluster is used, whose workers must import sotseq
and read the mission file by the same path.
"""

from __future__ import annotations

import hashlib
import logging
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

from sotseq.errors import SotseqError

if TYPE_CHECKING:
    from distributed import Client, Future, LocalCluster

__all__ = [
    "RETRIES",
    "batch_tag",
    "check_address",
    "dask_client",
    "gather",
    "submit_indexed",
    "worker_name",
]

#: Times Dask runs a task again after its worker was lost.
RETRIES = 3
#: Seconds between two calls of ``poll`` while :func:`gather` waits.
POLL_S = 0.25


@contextmanager
def dask_client(scheduler: str | None, workers: int | None = None) -> Iterator[tuple[Client, str]]:
    """A Dask client, and where it runs: ``local`` or the scheduler's address.

    Args:
        scheduler: ``tcp://HOST:PORT`` of a running scheduler; None starts a local
            cluster, closed on exit.
        workers: Processes of the local cluster (default: the machine's cores).

    Raises:
        SotseqError: The scheduler cannot be reached.
    """
    from distributed import Client

    cluster = None
    if scheduler is None:
        cluster = _local_cluster(workers or os.cpu_count() or 1)
        client = Client(cluster)
        where = "local"
    else:
        check_address(scheduler)
        try:
            client = Client(scheduler, timeout=10)
        except (OSError, TimeoutError) as exc:
            raise SotseqError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
        where = scheduler
    try:
        yield client, where
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def check_address(address: str) -> str:
    """``address`` if it is a scheduler address Dask can dial (``tcp://HOST:PORT``).

    Raises:
        SotseqError: Not one, with the valid form.
    """
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import backends

    try:
        scheme, location = parse_address(address, strict=True)
        if scheme not in backends:
            raise ValueError(f"unknown scheme '{scheme}'")
        if scheme in ("tcp", "tls"):
            parse_host_port(location)
    except ValueError as exc:
        raise SotseqError(
            f"--scheduler: bad address '{address}' ({exc}); valid: tcp://HOST:PORT"
        ) from exc
    return address


def _local_cluster(workers: int) -> LocalCluster:
    """A local cluster whose worker processes ignore SIGINT.

    A Ctrl-C at the terminal reaches the whole process group: the workers would die
    with their tasks, and the command could no longer stop cleanly (see
    :mod:`sotseq.interrupts`). A process started while SIGINT is ignored keeps ignoring
    it, so it is ignored while the workers start, here, then restored.
    """
    from distributed import LocalCluster

    try:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are not ours to change
        old = None
    try:
        return LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)


def batch_tag(*parts: object) -> str:
    """A short hash of what defines a batch, for its tasks' keys."""
    return hashlib.sha1("|".join(map(str, parts)).encode()).hexdigest()[:12]


def submit_indexed(
    client: Client, fn: Callable[..., Any], args: Sequence[tuple[Any, ...]], prefix: str
) -> list[Future]:
    """One task per argument tuple, keyed ``PREFIX-INDEX``, rerun if its worker is lost."""
    return [
        client.submit(fn, *a, key=f"{prefix}-{i}", pure=False, retries=RETRIES)
        for i, a in enumerate(args)
    ]


def gather(
    futures: Sequence[Future],
    progress: Callable[[int, int, Any], None] | None = None,
    poll: Callable[[], None] | None = None,
) -> list[Any]:
    """The tasks' results in task order, as they finish.

    Args:
        futures: From :func:`submit_indexed`.
        progress: Called with (tasks done, tasks, the result) as each one finishes.
        poll: Called about every :data:`POLL_S` seconds while waiting (e.g. to pass a
            stop request on to the tasks).
    """
    from distributed import wait

    index = {f.key: i for i, f in enumerate(futures)}
    results: dict[int, Any] = {}
    pending = set(futures)
    while pending:
        try:
            done, pending = wait(pending, timeout=POLL_S, return_when="FIRST_COMPLETED")
        except TimeoutError:
            done = set()
        for fut in sorted(done, key=lambda f: index[f.key]):
            results[index[fut.key]] = fut.result()
            if progress is not None:
                progress(len(results), len(futures), results[index[fut.key]])
        if poll is not None and pending:
            poll()
    return [results[i] for i in range(len(futures))]


def worker_name() -> str:
    """The Dask worker running this task (its name and address), or ``in-process``."""
    try:
        from distributed import get_worker

        w = get_worker()
    except (ImportError, ValueError):
        return "in-process"
    return f"{w.name} ({w.address})" if str(w.name) != w.address else str(w.address)
