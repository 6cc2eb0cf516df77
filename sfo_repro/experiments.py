"""Cached simulation runs for the notebooks.

A run's results depend only on its :class:`~sfo_repro.runner.RunConfig`; the
cache folder of a config is named by a hash of it, under
``<cache>/runs/``. Asking for more trials or more policies extends the cached
run; asking for fewer reads a prefix. A second ``make reproduce`` therefore
simulates nothing. Heaps are shared between configurations through one
:class:`~sfo_repro.sim.heap.HeapCache` under ``<cache>/heaps/``: a radius
or perception run in an environment reuses the heaps of every earlier run
there with the same seed.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from pathlib import Path

from sfo_repro.errors import SfoReproError
from sfo_repro.paths import cache_dir
from sfo_repro.runner import RunConfig, read_run, run_experiment


def run_dir_for(config: RunConfig) -> Path:
    """The cache folder of a configuration. Runs with ``estimated``
    perception depend on the shipped embedding weights too, so their digest is
    part of the key: new weights get a fresh folder instead of a refusal."""
    key_dict = config.to_dict()
    if config.perception == "estimated":
        from sfo_repro.perception.embedding import weights_digest

        key_dict["embedding_digest"] = weights_digest()
    key = hashlib.sha256(json.dumps(key_dict, sort_keys=True).encode()).hexdigest()[:16]
    return cache_dir() / "runs" / f"{config.env}-{key}"


def heap_cache_dir() -> Path:
    """The folder of the heap cache shared by every cached run."""
    return cache_dir() / "heaps"


def simulate(env: str, policies: Sequence[str], n_trials: int, *, seed: int = 0, workers: int = 1,
             scheduler: str | None = None, radius: float = 0.015, min_radius: float | None = None,
             perception: str = "oracle", progress: bool = True):
    """The attempt log of ``n_trials`` trials of each policy in ``env``
    (pandas DataFrame), simulating only what the cache lacks. A trial that
    fails raises :class:`SfoReproError` naming it."""
    config = RunConfig(env=env, seed=seed, radius=radius, min_radius=min_radius, perception=perception)
    out = run_dir_for(config)
    summary = run_experiment(config, policies, n_trials, out, workers=workers, scheduler=scheduler, progress=progress,
                             heap_cache=heap_cache_dir())
    if summary.errors:
        (policy, trial), err = sorted(summary.errors.items())[0]
        raise SfoReproError(f"{len(summary.errors)} trial(s) failed in {env}; first: {policy} trial {trial}: "
                            f"{err.strip().splitlines()[-1]} (tracebacks in {out}/done/)")
    return read_run(out, policies, n_trials)
