"""Cached simulation runs for the notebooks.

A run's results depend only on its :class:`~sfo_repro.run.spec.RunConfig`; the
cache folder of a config is named by its digest
(:meth:`~sfo_repro.run.spec.RunConfig.digest`: every setting by value, the
object set's and weights' digests, the variant), under ``<cache>/runs/``. Asking for more trials or more policies extends the cached
run; asking for fewer reads a prefix. A second ``make reproduce`` therefore
simulates nothing. Heaps are shared between configurations through one
:class:`~sfo_repro.sim.heap.HeapCache` under ``<cache>/heaps/``: a radius
or perception run in an environment reuses the heaps of every earlier run
there with the same seed.

Runs can also come from the per-heap results (:mod:`sfo_repro.run.results`,
``paper_figures/heap_results.parquet``) instead of the simulator:
``Execution(runs_from="results")`` reads the cache when it holds the run, else
the file when it holds the run's digest, and never simulates; the statistics
notebooks always do (a lab's path needs no simulator), ``sfo-repro reproduce
--from-results`` makes every notebook do so. :func:`recording` collects the
runs :func:`simulate` returns, for the file.
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from typing import TYPE_CHECKING
from pathlib import Path

from sfo_repro.errors import SfoReproError
from sfo_repro.environments import TABLE_II_ENVS
from sfo_repro.paths import cache_dir
from sfo_repro.policies import DEFAULT_RADIUS, SIM_POLICIES

if TYPE_CHECKING:  # the runner loads the planner; the plan above is read by light modules too
    from sfo_repro.run import RunConfig


@dataclass(frozen=True)
class ExperimentPlan:
    """The paper's experiments, at full scale: the one place their sizes live.

    The notebooks' parameter cells carry the same numbers as literals (papermill
    needs literals; tests/test_notebooks.py checks they equal this plan), and
    ``sfo-repro bench`` projects the paper-scale wall time from it.

    table2_envs, table2_policies : Table II's 4 x 4 cells. table2_trials :
        heaps per cell (the paper: 500).
    table3_env, table3_policy, table3_radii : Table III (circle in placement,
        radii in metres, the paper's). table3_trials : heaps per radius (100).
    table1_trials : Markov heaps in ``physical`` for Table I's simulated breakdown.
    perception_trials : heaps per cell of the estimated-perception runs.
    sensitivity_trials : heaps per cell and variant of the sensitivity study
        (50: ten variants at Table II's 500 would take ten times its ~20 min;
        at 50 an interval is ~3x as wide, enough to see a sign flip).
    plain_trials : Markov heaps in ``plain`` for the claim on Dex-Net 4.0's
        reliability on standard objects (100: ~1,500 attempts put the
        interval on the success rate near +-0.02, a tenth of the gap to 95 %;
        the paper prints no n for it).
    """

    table2_envs: tuple[str, ...] = TABLE_II_ENVS
    table2_policies: tuple[str, ...] = SIM_POLICIES
    table2_trials: int = 500
    table3_env: str = "placement"
    table3_policy: str = "circle"
    table3_radii: tuple[float, ...] = (0.005, DEFAULT_RADIUS, 0.030, 0.045)
    table3_trials: int = 100
    table1_trials: int = 100
    perception_trials: int = 100
    sensitivity_trials: int = 50
    plain_trials: int = 100

    @property
    def table2_total(self) -> int:
        return len(self.table2_envs) * len(self.table2_policies) * self.table2_trials

    @property
    def table3_total(self) -> int:
        return len(self.table3_radii) * self.table3_trials

    @property
    def table3_new(self) -> int:
        """Table III trials not already in Table II (its r = 0.015 m run is Table II's)."""
        shared = self.table3_env in self.table2_envs and DEFAULT_RADIUS in self.table3_radii
        return self.table3_total - (self.table3_trials if shared else 0)


#: The paper's plan.
PAPER = ExperimentPlan()


def run_dir_for(config: "RunConfig", digest: str | None = None) -> Path:
    """The cache folder of a configuration: ``<cache>/runs/<env>-<digest>``
    (``digest``: the config's, when the caller has it).
    Any change of a setting, of the object set, of the embedding weights
    (estimated perception) or of the variant gives another folder."""
    return cache_dir() / "runs" / f"{config.env}-{digest or config.digest()}"


def heap_cache_dir() -> Path:
    """The folder of the heap cache shared by every cached run."""
    return cache_dir() / "heaps"


@dataclass(frozen=True)
class Execution:
    """How a notebook's (or a command's) simulations run, passed as one value.

    seed : the root seed (trial i of every policy shares heap i). variant : a
        named modelling variant (:data:`sfo_repro.variants.VARIANTS`), ``None``
        the default model. These two decide the numbers.
    runs_from : where trials come from. ``"simulate"``: the run cache, simulating
        what it lacks. ``"results"``: never simulate; the run cache when it
        holds every trial asked for, else the per-heap results
        (:func:`sfo_repro.paths.heap_results_path`) when they hold the run's
        digest, else :class:`SfoReproError` naming the command that
        regenerates them. Either gives the same attempt-log columns the
        statistics read, so the same numbers.
    workers, scheduler : local worker processes, or ``"local"`` /
        ``tcp://HOST:PORT`` for dask.distributed; progress : a progress bar.
        These never change a result.
    """

    seed: int = 0
    workers: int = 1
    scheduler: str | None = None
    variant: str | None = None
    progress: bool = False
    runs_from: str = "simulate"

    def __post_init__(self):
        if self.runs_from not in RUN_SOURCES:
            raise SfoReproError(f"runs_from must be one of {', '.join(RUN_SOURCES)}, got {self.runs_from!r}")

    @classmethod
    def of(cls, params: dict) -> "Execution":
        """From a notebook's parameters (those it has; the rest at their defaults)."""
        return cls(**{k: params[k] for k in ("seed", "workers", "scheduler", "variant", "runs_from") if k in params})


#: Where :class:`Execution` takes trials from (see its ``runs_from``).
RUN_SOURCES = ("simulate", "results")


@dataclass(frozen=True)
class Recorded:
    """One run :func:`simulate` returned while :func:`recording`: its digest,
    variant, object set (cache key and hash) and attempt log."""

    digest: str
    variant: str | None
    object_set: str
    object_set_hash: str
    log: object


_RECORDING: list[list[Recorded]] = []


@contextmanager
def recording():
    """Collect every run :func:`simulate` returns inside the block (a list of
    :class:`Recorded`): what :func:`heap_results_of` writes out."""
    runs: list[Recorded] = []
    _RECORDING.append(runs)
    try:
        yield runs
    finally:
        _RECORDING.remove(runs)


def heap_results_of(recorded: Sequence[Recorded]):
    """The per-heap rows (:mod:`sfo_repro.run.results`) of recorded runs, one
    row per (run, policy, heap) however often a run was read."""
    import pandas as pd

    from sfo_repro.run.results import COLUMNS, heap_results

    frames = [heap_results(r.log, digest=r.digest, variant=r.variant, object_set=r.object_set,
                           object_set_hash=r.object_set_hash) for r in recorded]
    if not frames:
        return pd.DataFrame(columns=list(COLUMNS))
    frame = pd.concat(frames, ignore_index=True)
    return frame.drop_duplicates(["digest", "policy", "trial"], ignore_index=True)


_COMMITTED: dict[tuple[str, int, int], object] = {}


def _committed_results():
    """The per-heap results file's rows (read once per file version), or ``None`` if there is none."""
    from sfo_repro.paths import heap_results_path
    from sfo_repro.run.results import read_results

    path = heap_results_path()
    if not path.exists():
        return path, None
    st = path.stat()
    key = (str(path), st.st_size, st.st_mtime_ns)
    if key not in _COMMITTED:
        _COMMITTED.clear()
        _COMMITTED[key] = read_results(path)
    return path, _COMMITTED[key]


def _object_set_identity(config: "RunConfig", committed) -> tuple[str, str]:
    """(cache key, content hash) of the config's object set, without building it:
    the cached set's hash if it is cached, else (runs from the per-heap results
    only) the hash the results record for a set of the same cache key (name,
    generator version, shipped data digest)."""
    from sfo_repro.objects.sets import cache_path, cached_hash

    name = config.spec.object_set
    key = cache_path(name).stem
    h = cached_hash(name)
    if h is None and committed is not None:
        known = committed.loc[committed["object_set"] == key, "object_set_hash"]
        h = str(known.iloc[0]) if len(known) else None
    if h is None:
        from sfo_repro.objects.sets import load_object_set

        h = load_object_set(name).hash
    return key, h


def _cached_log(out: Path, policies: Sequence[str], n_trials: int):
    """The cached run's attempt log if it holds every trial asked for, else ``None``."""
    from sfo_repro.run import RunDir, read_run

    run = RunDir(out)
    if not (out / "run.json").exists() or not all(run.is_done(p, t) for p in policies for t in range(n_trials)):
        return None
    return read_run(out, policies, n_trials)


def _from_results(config: "RunConfig", policies: Sequence[str], n_trials: int, digest: str, path: Path, committed):
    """The attempt log of ``config``'s run from the per-heap results, or :class:`SfoReproError`."""
    from sfo_repro import SIM_VERSION
    from sfo_repro.run.results import REGENERATE, attempt_log, select_run

    what = f"{config.env} ({config.variant or 'default model'}, {config.perception}, r = {config.radius} m)"
    if committed is None:
        raise SfoReproError(f"no cached run and no per-heap results ({path}) for {what}: "
                            f"run `{REGENERATE}` to simulate them")
    rows = select_run(committed, digest, policies, n_trials)
    if rows is not None and not rows["sim_version"].astype(str).eq(SIM_VERSION).all():
        rows = None  # the digest holds SIM_VERSION already; a file edited by hand still says which it was
    if rows is None:
        versions = sorted(set(committed["sim_version"].astype(str)))
        why = (f"made by SIM_VERSION {', '.join(versions)}, this is {SIM_VERSION}" if versions != [SIM_VERSION]
               else f"no run with digest {digest} and {n_trials} heaps of {', '.join(policies)}")
        raise SfoReproError(f"{path} is stale for {what} ({why}); regenerate it with `{REGENERATE}`")
    return attempt_log(rows)


def simulate(env: str, policies: Sequence[str], n_trials: int, execution: Execution = Execution(), *,
             radius: float = DEFAULT_RADIUS, min_radius: float | None = None, perception: str = "oracle",
             overrides: Sequence[str] | None = None):
    """The attempt log of ``n_trials`` trials of each policy in ``env``
    (pandas DataFrame), simulating only what the cache lacks (with
    ``execution.runs_from == "results"``: nothing; see :class:`Execution`).
    ``execution`` : seed, variant, workers, scheduler, progress, runs_from.
    ``overrides``: ``PATH=VALUE`` assignments on top of the variant
    (:mod:`sfo_repro.variants`). A trial that fails raises
    :class:`SfoReproError` naming it."""
    from sfo_repro.run import RunConfig
    from sfo_repro.variants import apply_variant

    ex = execution
    policies = list(dict.fromkeys(policies))
    config = apply_variant(RunConfig(env=env, seed=ex.seed, radius=radius, min_radius=min_radius,
                                     perception=perception).for_policies(policies), overrides, ex.variant)
    path, committed = _committed_results() if ex.runs_from == "results" else (None, None)
    object_set, object_set_hash = _object_set_identity(config, committed)
    digest = config.digest(object_set_hash)
    out = run_dir_for(config, digest)
    if ex.runs_from == "results":
        log = _cached_log(out, policies, n_trials)
        if log is None:
            log = _from_results(config, policies, n_trials, digest, path, committed)
    else:
        log = _simulate(config, policies, n_trials, out, ex)
    for runs in _RECORDING:
        runs.append(Recorded(digest, config.variant, object_set, object_set_hash, log))
    return log


def _simulate(config: "RunConfig", policies: list[str], n_trials: int, out: Path, ex: Execution):
    from sfo_repro.run import read_run, run_experiment

    env = config.env
    summary = run_experiment(config, policies, n_trials, out, workers=ex.workers, scheduler=ex.scheduler,
                             progress=ex.progress, heap_cache=heap_cache_dir(), keyed=True)
    if summary.errors:
        (policy, trial), err = sorted(summary.errors.items())[0]
        raise SfoReproError(f"{len(summary.errors)} trial(s) failed in {env}; first: {policy} trial {trial}: "
                            f"{err.strip().splitlines()[-1]} (tracebacks in {out}/done/)")
    return read_run(out, policies, n_trials)
