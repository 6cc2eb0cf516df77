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
    environment is restored on exit; its own BLAS is already loaded), and
    start with Ctrl-C ignored: an ignored signal stays ignored across the
    spawn's ``exec``, and Python then installs no ``KeyboardInterrupt``
    handler, so a Ctrl-C (or a notebook kernel's shutdown, which interrupts
    its whole process group) that reaches a worker still importing the
    package prints no traceback; :func:`_worker_init` keeps it ignored. This
    process's own handler is restored on exit."""
    import signal
    import threading

    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)
    main = threading.current_thread() is threading.main_thread()
    handler = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGINT, handler)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def map_chunks(fn, chunks: list, workers: int) -> Iterable:
    """``fn(chunk)`` for each chunk, on the kept worker pool (serially when
    ``workers`` is 1), yielding results as they finish; Ctrl-C as for a run.
    ``fn`` must be a module-level function (it is pickled by name); the
    workers have the run's start-up (kernels, Ctrl-C ignored). For studies
    whose tasks are not a run's trials (:mod:`sfo_repro.studies.learned`)."""
    return _chunk_map(list(chunks), workers, None, fn=fn)


def _chunk_map(chunks: list[tuple[TrialTask, ...]], workers: int, scheduler: str | None,
               fn=run_chunk) -> Iterable[list[TrialResult]]:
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
        taken, futures = set(), []
        try:
            futures = client.map(fn, chunks, pure=False)
            for fut in as_completed(futures):
                taken.add(fut.key)
                yield fut.result()
        except KeyboardInterrupt:  # Ctrl-C or a signal: keep what finished, then stop the cluster
            finished = [f.result() for f in futures if f.key not in taken and f.status == "finished"]
            client.cancel(futures)
            for results in finished:
                yield results
            raise
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        return
    if workers <= 1:
        for c in chunks:
            yield fn(c)
        return
    from concurrent.futures import as_completed as cf_completed
    from concurrent.futures.process import BrokenProcessPool

    from sfo_repro.errors import SfoReproError

    pool = worker_pool(workers)
    with _worker_env():  # the pool starts its processes on submit
        futures = [pool.submit(fn, c) for c in chunks]
    taken = set()
    try:
        for fut in cf_completed(futures):
            taken.add(fut)
            yield fut.result()
    except KeyboardInterrupt:
        # Ctrl-C or a signal (sfo_repro.cli): keep the chunks that finished, kill the workers
        # (their chunks are lost, a resume runs them again), then hand the finished ones over
        finished = [f.result() for f in futures if f not in taken and f.done() and not f.cancelled()
                    and f.exception() is None]
        close_pool(kill=True)
        for results in finished:
            yield results
        raise
    except BrokenProcessPool:
        close_pool(kill=True)  # a worker died: the next run starts a fresh pool
        raise SfoReproError("a worker process died (killed, or out of memory?); finished trials are kept: "
                            "run the same command again to resume") from None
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
                                            initializer=_worker_init, initargs=(os.getpid(),))
        _POOL["workers"] = workers
        if not _POOL.get("atexit"):
            atexit.register(close_pool)
            _POOL["atexit"] = True
    return _POOL["pool"]


#: Seconds between a worker's checks that the process that started it is alive.
PARENT_POLL_S = 0.5


def _worker_init(parent: int) -> None:
    """Worker start-up. Workers leave Ctrl-C to the main process: it keeps
    the finished chunks and kills the pool (a notebook kernel's shutdown also
    interrupts its whole process group, which would print a traceback per
    idle worker). And a worker exits as soon as its parent is gone: a parent
    killed outright (SIGKILL, a crash) cannot stop its pool, and the workers
    would otherwise wait on the task queue forever. Last, the planner's
    kernels are loaded, or compiled by one worker while the others wait
    (:func:`_compile_kernels`)."""
    import signal
    import threading

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_exit_with_parent, args=(parent,), name="sfo-repro-parent-watch", daemon=True).start()
    _compile_kernels()


def _compile_kernels() -> None:
    """The planner's kernels, compiled by one worker while the others wait
    (:func:`sfo_repro.planner.warmup.compile_kernels`), before the first
    chunk. A failure here is left to the first trial, which reports it."""
    import numba

    if numba.config.DISABLE_JIT:
        return
    from sfo_repro.planner.warmup import compile_kernels

    try:
        compile_kernels()
    except Exception:  # noqa: BLE001 - the trial that needs the kernel raises it with context
        pass


def _exit_with_parent(parent: int) -> None:
    import time

    while os.getppid() == parent:
        time.sleep(PARENT_POLL_S)
    os._exit(1)


def close_pool(kill: bool = False) -> None:
    """Shut down the process's worker pool, if any (the next run starts a new
    one): after its running chunks finish, or at once (``kill``: the workers
    are terminated and their chunks lost)."""
    pool = _POOL.pop("pool", None)
    _POOL.pop("workers", None)
    if pool is None:
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())
    if kill:
        for proc in procs:
            proc.terminate()
    pool.shutdown(wait=True, cancel_futures=True)
    for proc in procs:
        proc.join(5)
