"""The notebooks' parameters, declared once: name, type, range, full-scale and quick values.

Each notebook's ``parameters`` cell (papermill's; literals only) is the
notebook's own copy of its row of :data:`PARAMETERS`, in the same order, with
the full-scale values: ``tests/test_notebooks.py`` checks name, order, type
and value. The full-scale sizes are read from the experiment plan
(:data:`sfo_repro.experiments.PAPER`) and the paper's values, not retyped;
``sfo-repro reproduce --quick`` passes each parameter's ``quick`` value where
it differs from the full one (:func:`quick_overrides`).

:func:`start` is a notebook's first library call: it validates what papermill
injected against the declaration (papermill only *warns* about a misspelt
parameter) and opens the output folder (:func:`sfo_repro.provenance.start`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from sfo_repro.errors import UserInputError
from sfo_repro.experiments import PAPER, RUN_SOURCES
from sfo_repro.paper import paper_values
from sfo_repro.paths import EXAMPLE_MODES
from sfo_repro.provenance import Artefacts, Param
from sfo_repro.provenance import start as _start_artefacts

#: ``quick`` of a parameter whose quick run uses the full-scale value.
SAME = object()


@dataclass(frozen=True)
class NotebookParam(Param):
    """A notebook parameter (its :class:`~sfo_repro.provenance.Param` check)
    with its full-scale value ``full`` and its ``--quick`` value ``quick``
    (:data:`SAME`: the full one)."""

    full: Any = None
    quick: Any = SAME

    def at(self, full: Any, quick: Any = SAME) -> "NotebookParam":
        """The same parameter with other values."""
        return dataclasses.replace(self, full=full, quick=quick)


# the parameters most notebooks share, at their usual values
OUT_DIR = NotebookParam("out_dir", str, full="paper_figures")
N_TRIALS = NotebookParam("n_trials", int, minimum=1)
SEED = NotebookParam("seed", int, minimum=0, full=0)
WORKERS = NotebookParam("workers", int, minimum=1, maximum=64, full=2)
SCHEDULER = NotebookParam("scheduler", str, optional=True, full=None)
RESAMPLES = NotebookParam("n_resamples", int, minimum=100, full=10000, quick=500)
#: a named modelling variant (:data:`sfo_repro.variants.VARIANTS`) of every simulation the notebook runs
VARIANT = NotebookParam("variant", str, optional=True, full=None)
#: where the notebook's trials come from (:class:`~sfo_repro.experiments.Execution`'s ``runs_from``;
#: ``sfo-repro reproduce --from-results`` passes "results")
RUNS = NotebookParam("runs_from", str, choices=RUN_SOURCES, full="simulate")
PHYSICAL = (NotebookParam("physical_dir", str, full=""),
            NotebookParam("example", str, choices=EXAMPLE_MODES, full="auto"),
            NotebookParam("t_pick_s", (int, float), minimum=1e-6, full=float(paper_values()["fig5_t_pick_s"])))
#: Quick heaps per cell of the perception and sensitivity runs (the claims notebook reads both caches).
_QUICK_PERCEPTION, _QUICK_SENSITIVITY = 1, 1

#: Every notebook's parameters, by file stem, in the order of its parameters cell.
PARAMETERS: dict[str, tuple[NotebookParam, ...]] = {
    "01_table1_failure_taxonomy": (OUT_DIR, N_TRIALS.at(PAPER.table1_trials, 3), SEED, WORKERS, SCHEDULER, VARIANT,
                                   RUNS),
    "02_table2_simulation": (OUT_DIR, N_TRIALS.at(PAPER.table2_trials, 4), SEED, WORKERS, SCHEDULER,
                             RESAMPLES.at(10000), VARIANT, RUNS,
                             NotebookParam("plain_trials", int, minimum=1, full=PAPER.plain_trials, quick=4)),
    "03_table3_circle_radius": (OUT_DIR, N_TRIALS.at(PAPER.table3_trials, 4),
                                NotebookParam("radii", list, full=list(PAPER.table3_radii)), SEED, WORKERS, SCHEDULER,
                                RESAMPLES.at(10000), VARIANT, RUNS),
    "04_fig5_physical": (OUT_DIR, *PHYSICAL, SEED, RESAMPLES),
    "05_significance": (OUT_DIR, N_TRIALS.at(PAPER.table2_trials, 4), SEED, WORKERS, SCHEDULER, RESAMPLES,
                        NotebookParam("n_permutations", int, minimum=100, full=10000, quick=500), *PHYSICAL, VARIANT),
    "06_figures_1_to_4": (OUT_DIR, SEED),
    "07_perception": (OUT_DIR, N_TRIALS.at(PAPER.perception_trials, _QUICK_PERCEPTION),
                      NotebookParam("segmentation_heaps", int, minimum=1, full=15, quick=1),
                      NotebookParam("after_picks", int, minimum=0, full=4, quick=1),
                      NotebookParam("retrieval_heaps", int, minimum=1, full=35, quick=3),
                      SEED, WORKERS, SCHEDULER, RESAMPLES, RUNS),
    "08_sensitivity": (OUT_DIR, N_TRIALS.at(PAPER.sensitivity_trials, _QUICK_SENSITIVITY), SEED, WORKERS, SCHEDULER,
                       RESAMPLES.at(2000, 200), RUNS),
    "09_claims": (OUT_DIR, N_TRIALS.at(PAPER.table2_trials, 4),
                  NotebookParam("radius_trials", int, minimum=1, full=PAPER.table3_trials, quick=4),
                  NotebookParam("perception_trials", int, minimum=1, full=PAPER.perception_trials,
                                quick=_QUICK_PERCEPTION),
                  SEED, WORKERS, SCHEDULER, RESAMPLES, *PHYSICAL, VARIANT,
                  NotebookParam("sensitivity_trials", int, minimum=1, full=PAPER.sensitivity_trials,
                                quick=_QUICK_SENSITIVITY),
                  NotebookParam("plain_trials", int, minimum=1, full=PAPER.plain_trials, quick=4)),
    # quick: one coded suction environment and the physical emulation (suction and jaw, porous objects)
    "10_learned_policy": (OUT_DIR, NotebookParam("envs", list, full=["type", "placement", "both", "egad", "physical"],
                                                 quick=["placement", "physical"]),
                          NotebookParam("sizes", list, full=[0, 10, 30, 100, 300], quick=[0, 2]),
                          NotebookParam("heldout_heaps", int, minimum=1, full=100, quick=2), SEED, WORKERS, RESAMPLES,
                          NotebookParam("sensitivity_trials", int, minimum=1, full=PAPER.sensitivity_trials,
                                        quick=_QUICK_SENSITIVITY)),
}


def declared(notebook: str) -> tuple[NotebookParam, ...]:
    """The parameters of the notebook with file stem ``notebook``."""
    try:
        return PARAMETERS[notebook]
    except KeyError:
        raise UserInputError(f"no parameters are declared for notebook {notebook!r} "
                             f"(declared: {', '.join(PARAMETERS)})") from None


def full_values(notebook: str) -> dict[str, Any]:
    return {p.name: p.full for p in declared(notebook)}


def quick_overrides(notebook: str) -> dict[str, Any]:
    """What ``--quick`` passes to the notebook: the parameters whose quick
    value differs from the full one."""
    return {p.name: p.quick for p in declared(notebook) if p.quick is not SAME and p.quick != p.full}


def start(notebook: str, **params) -> Artefacts:
    """Validate a notebook's parameters against its declaration and open its
    output folder: every shipped notebook's first library call.

    The run is **full scale** when every parameter that ``--quick`` changes
    (:func:`quick_overrides`: heaps, resamples, ...) has its full value, or,
    for a notebook without such parameters (its quick run is its full run),
    when it writes into the committed ``paper_figures/``; its artefacts are
    then written only from a clean tree and record the commit
    (:meth:`sfo_repro.provenance.Artefacts.check_clean`)."""
    from pathlib import Path

    from sfo_repro.paths import REPO_ROOT

    decl = declared(notebook)
    scale = [p for p in decl if p.name in quick_overrides(notebook)]
    if scale:
        full_scale = all(params.get(p.name, p.full) == p.full for p in scale)
    else:
        out = Path(str(params.get("out_dir", "")))
        full_scale = (out if out.is_absolute() else REPO_ROOT / out).resolve() == (REPO_ROOT / "paper_figures").resolve()
    return _start_artefacts(notebook, {p.name: p for p in decl}, full_scale=full_scale, **params)


#: The notebooks that only compute statistics from runs: they never simulate
#: (``runs_from="results"``: the run cache when warm, else the per-heap results), so a
#: lab re-running them on its own trials needs no simulator.
STATISTICS_NOTEBOOKS = ("05_significance", "09_claims")


def execution(art: Artefacts):
    """The :class:`~sfo_repro.experiments.Execution` of a notebook's
    simulations, from its validated parameters (seed, workers, scheduler,
    variant, runs_from; those it lacks at their defaults; ``runs_from="results"`` for
    :data:`STATISTICS_NOTEBOOKS`)."""
    import dataclasses

    from sfo_repro.experiments import Execution

    ex = Execution.of(art.params)
    return dataclasses.replace(ex, runs_from="results") if art.notebook in STATISTICS_NOTEBOOKS else ex
