"""A run: trials of several policies in one environment under one root seed.

Trial ``i`` of every policy starts from the same heap (same objects, coding
and settled poses), and every policy draws its planning and execution noise
from the same per-trial streams: comparisons are paired (common random
numbers).

Heaps are also shared *between* runs through an optional
:class:`~sfo_repro.sim.heap.HeapCache` (``heap_cache``): a heap depends only
on the environment, object set, root seed, trial and simulator, not on the
radius or the perception, so Table III's radius runs and the perception runs
reuse Table II's heaps; and its settled placement does not depend on the
environment's coding, so ``type``, ``placement`` and ``both`` drop and settle
each placement once. A heap read back is the heap generated, so the logs are
the same with or without the cache.
"""

from __future__ import annotations

import itertools
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from sfo_repro.errors import UserInputError
from sfo_repro.paths import file_lock, writable_dir
from sfo_repro.perception import make_perception
from sfo_repro.policies import POLICIES, make_policy
from sfo_repro.run.parallel import _executor_map, _worker_env, close_pool, worker_pool
from sfo_repro.run import spec
from sfo_repro.run.spec import RunConfig
from sfo_repro.run.store import RunDir, _atomic_write_json, _write_rows
from sfo_repro.run.trial import TrialResult, TrialTask, run_task, warm_up


@dataclass(frozen=True)
class RunSummary:
    out_dir: Path
    n_tasks: int
    n_reused: int
    n_run: int
    errors: dict[tuple[str, int], str]
    seconds: float


#: The policy whose memory ``RunConfig.persist_cache`` carries across trials.
PERSISTENT_POLICY = "cache"


def run_persistent(tasks: Sequence[TrialTask], policy=None) -> Iterable[TrialResult]:
    """Run ``tasks`` (one per trial, ascending, each of the cache policy only)
    in this process with one :class:`~sfo_repro.policies.CachePolicy`
    (``persist=True``; ``policy`` to pass your own) carried from trial to
    trial: its failure cache at trial ``i + 1`` holds trial ``i``'s."""
    if policy is None and tasks:
        matcher = getattr(make_perception(tasks[0].config.perception), "matcher", None)
        policy = make_policy(PERSISTENT_POLICY, persist=True, matcher=matcher)
    for task in tasks:
        yield run_task(task, {PERSISTENT_POLICY: policy})


def _split_persistent(config: RunConfig, tasks: list[TrialTask], out: "RunDir", n_trials: int,
                      policies: tuple[str, ...]) -> tuple[list[TrialTask], list[TrialTask]]:
    """(tasks without the persistent policy, the chain of its trials 0 .. n - 1
    if any of them is missing, else [])."""
    if not config.persist_cache or PERSISTENT_POLICY not in policies:
        return tasks, []
    by_trial = {t.trial: t for t in tasks}
    rest = [replace(t, policies=tuple(p for p in t.policies if p != PERSISTENT_POLICY)) for t in tasks]
    rest = [t for t in rest if t.policies]
    if all(out.is_done(PERSISTENT_POLICY, i) for i in range(n_trials)):
        return rest, []
    from sfo_repro.sim.heap import read_heap_dict

    chain = [replace(by_trial[i], policies=(PERSISTENT_POLICY,)) if i in by_trial
             else TrialTask(config, i, (PERSISTENT_POLICY,), read_heap_dict(out.heap(i), config.sim))
             for i in range(n_trials)]
    return rest, chain


def run_experiment(config: RunConfig, policies: Sequence[str], n_trials: int, out_dir: Path | str, *,
                   workers: int = 1, scheduler: str | None = None, progress: bool = True,
                   on_result: Callable[[TrialResult], None] | None = None,
                   heap_cache: Path | str | None = None, keyed: bool = False) -> RunSummary:
    """Run (or finish) ``n_trials`` trials of each policy into ``out_dir``.

    Finished trials found in ``out_dir`` are reused; missing and failed ones
    are run, and so is a finished one whose files are damaged
    (:meth:`RunDir.state`), with one line on stderr naming it. Trials that
    raise are recorded with their traceback under ``done/`` and reported in
    :attr:`RunSummary.errors`; the others go on. ``heap_cache``: folder of a
    :class:`~sfo_repro.sim.heap.HeapCache` shared between runs (``None``:
    heaps come from ``out_dir`` or are generated). A heap file in
    ``out_dir`` or the cache that cannot be read is regenerated and
    rewritten. ``keyed``: ``out_dir`` is named by the run's digest (the
    cache's run folders, :func:`sfo_repro.experiments.run_dir_for`), so a
    damaged ``run.json`` is rewritten.

    One run at a time per folder: a second process on the same ``out_dir``
    waits (one line says so), then reuses what the first finished. Ctrl-C
    or a signal turned into ``KeyboardInterrupt`` (:mod:`sfo_repro.cli`)
    keeps every finished trial, kills the worker pool and re-raises.
    """
    policies = tuple(dict.fromkeys(policies))
    for p in policies:
        if p not in POLICIES:
            raise UserInputError(f"unknown policy {p!r} (choose from {', '.join(POLICIES)})")
    if "learned" in policies and config.policy.learned is None:
        raise UserInputError("the learned policy's settings are part of the run description: pass "
                             "config.for_policies(policies) (the defaults: both memories, shipped weights)")
    if n_trials < 1:
        raise UserInputError(f"--trials must be >= 1, got {n_trials}")
    if workers < 1:
        raise UserInputError(f"--workers must be >= 1, got {workers}")
    out = RunDir(writable_dir(out_dir))
    try:
        with file_lock(out.root / ".lock", waiting=f"sfo-repro: waiting for another run on {out.root} to finish"):
            return _run(config, policies, n_trials, out, workers, scheduler, progress, on_result, heap_cache, keyed)
    except KeyboardInterrupt:
        close_pool(kill=True)  # also a pool still warming up: its workers must not outlive the command
        raise


def _run(config: RunConfig, policies: tuple[str, ...], n_trials: int, out: RunDir, workers: int,
         scheduler: str | None, progress: bool, on_result, heap_cache, keyed: bool) -> RunSummary:
    from sfo_repro.progress import tqdm

    if workers > 1 and scheduler is None:  # start the workers now: they load while this process hashes the set
        with _worker_env():
            warm = worker_pool(workers)
            for _ in range(workers):
                warm.submit(warm_up, config.spec.object_set, config.sim)
    object_set_hash = spec._object_set_hash(config.spec.object_set)  # through the module: one owner
    out.check_config(config, object_set_hash, keyed=keyed)
    # the simulator's modules import pybullet, which prints a banner: only after the checks above
    from sfo_repro.sim.heap import HeapCache, read_heap_dict

    t0 = time.perf_counter()
    cache = HeapCache(Path(heap_cache), config.sim) if heap_cache is not None else None
    env = config.spec
    tasks = []
    n_reused = 0
    have_heap: set[int] = set()  # trials whose heap file in out_dir is sound
    in_cache: set[int] = set()  # trials whose placement and coded heap are both cached
    for trial in range(n_trials):
        todo = []
        for p in policies:
            done, damage = out.state(p, trial)
            if damage is not None:
                print(f"sfo-repro: re-running trial {trial} of {p}: {damage}", file=sys.stderr)
            if not done:
                todo.append(p)
        todo = tuple(todo)
        n_reused += len(policies) - len(todo)
        if todo:
            heap = read_heap_dict(out.heap(trial), config.sim)
            if heap is not None:
                have_heap.add(trial)
            elif out.heap(trial).exists():
                print(f"sfo-repro: regenerating heap of trial {trial}: {out.heap(trial)} is damaged", file=sys.stderr)
            placement = None
            if cache is not None:
                coded = cache.get_heap(env, object_set_hash, config.seed, trial)
                placement = cache.get(env, object_set_hash, config.seed, trial)
                if coded is not None and placement is not None:
                    in_cache.add(trial)  # both entries sound: nothing to write back
                if heap is None:
                    heap = coded
            tasks.append(TrialTask(config, trial, todo, heap, placement if heap is None else None))
    errors: dict[tuple[str, int], str] = {}
    bar = tqdm(total=len(tasks), desc=f"{config.env}: {len(tasks)} heaps", unit="heap", disable=not progress or not tasks,
               leave=False)

    def record(res: TrialResult) -> None:
        if res.heap is not None:
            if res.trial not in have_heap:
                _atomic_write_json(out.heap(res.trial), res.heap, compact=True)
            if cache is not None and res.trial not in in_cache:
                cache.put(env, object_set_hash, config.seed, res.trial, res.heap)
        for p, rows in res.rows.items():  # the log file first: a marker always has its file
            _write_rows(out.log(p, res.trial), rows)
            out.mark_done(p, res.trial, res.ends[p], sum(r["attempt"] > 0 for r in rows))
        for p, err in res.errors.items():
            errors[(p, res.trial)] = err
            _atomic_write_json(out.done(p, res.trial), {"end_reason": None, "n_attempts": 0, "error": err})
        if on_result is not None:
            on_result(res)
        bar.update(1)

    tasks, chained = _split_persistent(config, tasks, out, n_trials, policies)
    try:
        for res in itertools.chain(_executor_map(tasks, workers, scheduler), run_persistent(chained)):
            record(res)
    finally:
        bar.close()
    return RunSummary(out.root, len(tasks), n_reused, len(tasks), errors, time.perf_counter() - t0)
