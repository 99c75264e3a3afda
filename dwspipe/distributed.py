"""Running the chunks of a sequence on a Dask cluster (optional extra).

Install with ``pip install "dwspipe[distributed]"``. The client prepares the
run once, scatters the frame sequence and the plan to the workers, submits
:func:`dwspipe.pipeline.process_chunk` (the function the single-machine run
uses) on the chunks of :func:`dwspipe.pipeline.chunk_ranges`, and merges the
results in frame order. Workers must see the frame files under the same
absolute paths (a shared file system); the results are small tables sent back
to the client, which writes the checkpoint parts and the outputs.

Nothing here imports dask at module import time: ``import dwspipe`` and
single-machine runs work without it.
"""

from __future__ import annotations

import contextlib
import copy
import os
import weakref
from collections.abc import Callable, Iterator
from pathlib import Path

from .errors import InputError

__all__ = ["connect", "map_chunks", "INSTALL_HINT"]

INSTALL_HINT = 'pip install "dwspipe[distributed]"'

#: how long connect() waits for a scheduler
CONNECT_TIMEOUT = "10s"

# Numba threads per task for the clients of local clusters made by connect()
_NUMBA_THREADS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(
            f"--workers/--scheduler: dask.distributed is not installed; install the extra with {INSTALL_HINT}"
        ) from None
    return distributed


@contextlib.contextmanager
def connect(scheduler: str | None = None, workers: int | None = None) -> Iterator[object]:
    """A ``distributed.Client``: to ``scheduler``, or to a local cluster of ``workers`` processes.

    The local cluster has one thread per worker process (Numba parallelises
    inside each task over ``cpu_count // workers`` threads) and serves its
    dashboard on a free port (``dashboard_address=None`` does not disable it
    in recent distributed, and the default 8787 may be taken). The cluster
    is closed on exit.

    Raises
    ------
    InputError
        If dask.distributed is not installed, both or neither option is
        given, ``workers < 1``, or the scheduler cannot be reached.
    """
    if (scheduler is None) == (workers is None):
        raise InputError("distributed: give exactly one of --scheduler ADDRESS or --workers N")
    distributed = _import_distributed()
    if workers is not None:
        if int(workers) < 1:
            raise InputError(f"--workers: must be >= 1, got {workers}")
        cluster = distributed.LocalCluster(
            n_workers=int(workers), threads_per_worker=1, processes=True, dashboard_address=":0"
        )
        client = distributed.Client(cluster)
        _NUMBA_THREADS[client] = max(1, (os.cpu_count() or 1) // int(workers))
        try:
            yield client
        finally:
            client.close()
            cluster.close()
    else:
        try:
            client = distributed.Client(scheduler, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
        try:
            yield client
        finally:
            client.close()


def _absolute(seq):
    """A copy of ``seq`` whose file paths are absolute (workers may run elsewhere)."""
    seq = copy.copy(seq)
    seq._tif = None
    seq.files = [Path(f).resolve() for f in seq.files]
    if getattr(seq, "_stack", None) is not None:
        seq._stack = Path(seq._stack).resolve()
    return seq


def _chunk_task(seq, plan, start: int, stop: int, skip_bad_frames: bool, numba_threads: int | None):
    """What a worker runs: :func:`dwspipe.pipeline.process_chunk` on one frame range."""
    import warnings

    from .errors import DwspipeWarning
    from .pipeline import process_chunk

    if numba_threads:
        import numba

        numba.set_num_threads(min(int(numba_threads), numba.config.NUMBA_NUM_THREADS))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DwspipeWarning)  # no one reads the workers' stderr
        return process_chunk(seq, plan, start, stop, skip_bad_frames=skip_bad_frames)


def map_chunks(
    client,
    seq,
    plan,
    chunks: list[tuple[int, int]],
    todo: list[int],
    on_result: Callable[[int, tuple], None],
    *,
    skip_bad_frames: bool = False,
) -> None:
    """Run chunks ``todo`` (indices into ``chunks``) on ``client``; ``on_result(i, (spots, pairs))``.

    Results are handed over as they complete (any order); the caller merges
    them in frame order. The first failing chunk's exception is raised after
    the remaining tasks are cancelled.
    """
    distributed = _import_distributed()
    if not todo:
        return
    threads = _NUMBA_THREADS.get(client)
    [seq_f] = client.scatter([_absolute(seq)], broadcast=True)
    [plan_f] = client.scatter([plan], broadcast=True)
    futures = {}
    for i in todo:
        start, stop = chunks[i]
        fut = client.submit(_chunk_task, seq_f, plan_f, start, stop, skip_bad_frames, threads, pure=False)
        futures[fut] = i
    try:
        for fut in distributed.as_completed(list(futures)):
            if fut.status == "error":
                fut.result()  # raises the worker's exception
            on_result(futures[fut], fut.result())
            fut.release()
    except BaseException:
        client.cancel(list(futures))
        raise
