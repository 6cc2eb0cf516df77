"""Running the simulator: the run description, trials, runs on disk, parallel execution.

- :mod:`~sfo_repro.run.spec`: :class:`RunConfig`, every setting that decides a
  run, and its digest.
- :mod:`~sfo_repro.run.trial`: the attempt-log row (:class:`Attempt`), one
  trial (:func:`run_trial`), the worker side (tasks, heaps, the worker's
  simulator).
- :mod:`~sfo_repro.run.store`: the run folder (:class:`RunDir`), the log
  snapshot, :func:`read_run`.
- :mod:`~sfo_repro.run.parallel`: chunks, the kept process pool, dask.
- :mod:`~sfo_repro.run.execute`: :func:`run_experiment`, the cache policy's
  persistent chain.
- :mod:`~sfo_repro.run.results`: the per-heap results (one row per heap:
  what the statistics read), their file and the attempt log rebuilt from them.
"""

from sfo_repro.run.execute import RunSummary, run_experiment, run_persistent
from sfo_repro.run.spec import RunConfig, canonical_digest
from sfo_repro.run.store import RunDir, read_run
from sfo_repro.run.trial import (
    ATTEMPT_COLUMNS, WALL_TIME_COLUMNS, Attempt, TrialResult, TrialTask, make_episode, make_heap, no_attempt_row, run_trial,
)

__all__ = ["ATTEMPT_COLUMNS", "WALL_TIME_COLUMNS", "Attempt", "RunConfig", "RunDir", "RunSummary", "TrialResult",
           "TrialTask", "canonical_digest", "make_episode", "make_heap", "no_attempt_row", "read_run", "run_experiment",
           "run_persistent", "run_trial"]
