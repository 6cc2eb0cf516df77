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
"""

from __future__ import annotations

from collections.abc import Sequence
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


def run_dir_for(config: "RunConfig") -> Path:
    """The cache folder of a configuration: ``<cache>/runs/<env>-<digest>``.
    Any change of a setting, of the object set, of the embedding weights
    (estimated perception) or of the variant gives another folder."""
    return cache_dir() / "runs" / f"{config.env}-{config.digest()}"


def heap_cache_dir() -> Path:
    """The folder of the heap cache shared by every cached run."""
    return cache_dir() / "heaps"


@dataclass(frozen=True)
class Execution:
    """How a notebook's (or a command's) simulations run, passed as one value.

    seed : the root seed (trial i of every policy shares heap i). variant : a
        named modelling variant (:data:`sfo_repro.variants.VARIANTS`), ``None``
        the default model. These two decide the numbers.
    workers, scheduler : local worker processes, or ``"local"`` /
        ``tcp://HOST:PORT`` for dask.distributed; progress : a progress bar.
        These never change a result.
    """

    seed: int = 0
    workers: int = 1
    scheduler: str | None = None
    variant: str | None = None
    progress: bool = False

    @classmethod
    def of(cls, params: dict) -> "Execution":
        """From a notebook's parameters (those it has; the rest at their defaults)."""
        return cls(**{k: params[k] for k in ("seed", "workers", "scheduler", "variant") if k in params})


def simulate(env: str, policies: Sequence[str], n_trials: int, execution: Execution = Execution(), *,
             radius: float = DEFAULT_RADIUS, min_radius: float | None = None, perception: str = "oracle",
             overrides: Sequence[str] | None = None):
    """The attempt log of ``n_trials`` trials of each policy in ``env``
    (pandas DataFrame), simulating only what the cache lacks. ``execution`` :
    seed, variant, workers, scheduler, progress. ``overrides``: ``PATH=VALUE``
    assignments on top of the variant (:mod:`sfo_repro.variants`). A trial
    that fails raises :class:`SfoReproError` naming it."""
    from sfo_repro.run import RunConfig, read_run, run_experiment
    from sfo_repro.variants import apply_variant

    ex = execution
    config = apply_variant(RunConfig(env=env, seed=ex.seed, radius=radius, min_radius=min_radius,
                                     perception=perception), overrides, ex.variant)
    out = run_dir_for(config)
    summary = run_experiment(config, policies, n_trials, out, workers=ex.workers, scheduler=ex.scheduler,
                             progress=ex.progress, heap_cache=heap_cache_dir(), keyed=True)
    if summary.errors:
        (policy, trial), err = sorted(summary.errors.items())[0]
        raise SfoReproError(f"{len(summary.errors)} trial(s) failed in {env}; first: {policy} trial {trial}: "
                            f"{err.strip().splitlines()[-1]} (tracebacks in {out}/done/)")
    return read_run(out, policies, n_trials)
