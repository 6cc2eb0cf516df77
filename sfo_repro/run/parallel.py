"""Running a run's tasks: serially, on a kept process pool, or on
dask.distributed.

Workers receive chunks of heaps (:func:`~sfo_repro.run.trial.run_chunk`), a
few per task, so that the per-task overhead of a process pool or dask is paid
once per chunk. Chunking and the executor never change a result: every trial
has its own streams.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable, Sequence

from sfo_repro.run.trial import TrialResult, TrialTask, run_chunk


#: Most heaps per worker task (8 heaps x 4 policies of an SFO environment are ~7 s).
MAX_CHUNK = 8


def chunk_tasks(tasks: Sequence[TrialTask], workers: int) -> list[tuple[TrialTask, ...]]:
    """Consecutive chunks of ``tasks`` (one task per chunk when serial).

    Guided sizes: each chunk holds a quarter of a worker's share of the
    tasks still unassigned, at most :data:`MAX_CHUNK`, so the chunks shrink
    towards one task at the end of a run. With equal chunks of 8 heaps (~7 s
    of SFO trials) one worker sat idle for half a chunk on average while the
    other finished the last one; shrinking chunks cut that tail to about a
    heap. Chunking never changes a result: every trial has its own streams.
    """
    if workers <= 1:
        return [(t,) for t in tasks]
    chunks, i = [], 0
    while i < len(tasks):
        size = max(1, min(MAX_CHUNK, -(-(len(tasks) - i) // (4 * workers))))
        chunks.append(tuple(tasks[i:i + size]))
        i += size
    return chunks


def _executor_map(tasks: list[TrialTask], workers: int, scheduler: str | None) -> Iterable[TrialResult]:
    """Yield results as their chunks finish (serial, local processes, or dask)."""
    for results in _chunk_map(chunk_tasks(tasks, workers), workers, scheduler):
        yield from results


#: Environment of the worker processes this module starts: one BLAS thread
#: each. OpenBLAS otherwise starts one thread per core in every worker, and
#: their busy-waiting halved each of 2 workers' speed on 2 cores (measured:
#: 2 workers no faster than 1).
WORKER_ENV = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _worker_env():
    """Processes started inside inherit :data:`WORKER_ENV` (this process's
    environment is restored on exit; its own BLAS is already loaded)."""
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _chunk_map(chunks: list[tuple[TrialTask, ...]], workers: int, scheduler: str | None) -> Iterable[list[TrialResult]]:
    if scheduler is not None:
        from distributed import Client, LocalCluster, as_completed

        if scheduler == "local":
            with _worker_env():
                cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
            client = Client(cluster)
        else:
            cluster = None
            client = Client(scheduler)
        try:
            futures = client.map(run_chunk, chunks, pure=False)
            for fut in as_completed(futures):
                yield fut.result()
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        return
    if workers <= 1:
        for c in chunks:
            yield run_chunk(c)
        return
    from concurrent.futures import as_completed as cf_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = worker_pool(workers)
    with _worker_env():  # the pool starts its processes on submit
        futures = [pool.submit(run_chunk, c) for c in chunks]
    try:
        for fut in cf_completed(futures):
            yield fut.result()
    except BrokenProcessPool:
        close_pool()  # a worker died: the next run starts a fresh pool
        raise
    finally:
        for fut in futures:
            fut.cancel()


_POOL: dict = {}


def worker_pool(workers: int):
    """The process's pool of ``workers`` worker processes, started on first
    use and kept for every later run of this process (a notebook's several
    runs, a ``reproduce``'s cached runs): its workers keep their simulator,
    loaded object sets and compiled planner kernels, so only the first run
    pays the start-up (measured in environment.md, "Start-up"). Worker
    state never changes a result: every trial has its own streams and
    builds its world from its heap. A pool of another size replaces it;
    :func:`close_pool` (also run at exit) shuts it down."""
    import atexit
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    if _POOL.get("workers") != workers:
        close_pool()
        _POOL["pool"] = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                            initializer=_ignore_interrupts)
        _POOL["workers"] = workers
        if not _POOL.get("atexit"):
            atexit.register(close_pool)
            _POOL["atexit"] = True
    return _POOL["pool"]


def _ignore_interrupts() -> None:
    """Workers leave Ctrl-C to the main process: it cancels the run and shuts
    the pool down (a notebook kernel's shutdown also interrupts its whole
    process group, which would print a traceback per idle worker)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def close_pool() -> None:
    """Shut down the process's worker pool, if any (the next run starts a new one)."""
    pool = _POOL.pop("pool", None)
    _POOL.pop("workers", None)
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)
