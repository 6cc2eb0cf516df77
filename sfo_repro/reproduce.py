"""Running the notebooks headless, and the one map from notebook to artefact.

:data:`NOTEBOOKS` is the single place that says which notebook produces which
file of ``paper_figures/`` (each artefact has exactly one producer).
:func:`reproduce` executes them with papermill on the project's named kernel,
writes the executed copies to ``<out>/notebooks/`` and a ``MANIFEST.json``
listing every artefact with its producing notebook and its producing commit
(``git``, read from the artefact's provenance record; an executed notebook
copy has none), and ``artefact_commits``, every commit that produced one:
a single commit when one full run from a clean tree made them all, several
after partial ``--only`` runs at different commits.

Notebooks run in the order of :data:`NOTEBOOKS`, which is also their file
numbering: the sensitivity study (08) and then the claims notebook (09) run
after the others because they read their runs (claims reads 07's perception
runs and 08's variant runs through the shared cache); the learned policy (10),
this package's own question, reads none of them and comes last.

What a reader opens: each executed copy, and beside it an HTML rendering
(``<out>/notebooks/<stem>.html``, nbconvert, figures embedded), readable
without Jupyter. Both are portable: the ``out_dir`` papermill injects is
relative to the repository when the output folder lies inside it, papermill's
own record of the input and output paths is made relative too
(:func:`portable_record`), and the kernels run with every progress bar off
(:data:`sfo_repro.progress.ENV`), so no bar or warning lands in a notebook.

Scales: the full scale is the paper's (500 trials per policy and environment,
100 per radius; 100 per cell for the perception runs); ``quick`` is a smoke scale for CI that exercises every code
path in minutes.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from sfo_repro.errors import UserInputError
from sfo_repro.paths import HEAP_RESULTS, REPO_ROOT, atomic_write_text, notebooks_dir, writable_dir

#: The Jupyter kernel ``make install`` registers.
KERNEL_NAME = "sfo_repro"
#: papermill's per-cell timeout (seconds) at full scale.
CELL_TIMEOUT_S = 3 * 3600


@dataclass(frozen=True)
class NotebookSpec:
    """One notebook and what it produces.

    name : short name for ``--only``.  file : under ``notebooks/``.
    artefacts : file names it writes into the output folder.
    simulates : its runs are not in the per-heap results (it trains and
        simulates as it goes), so ``--from-results`` leaves it out and keeps
        its artefacts and manifest entries as they are.
    Its parameters, with their full and quick values, are declared in
    :mod:`sfo_repro.notebook_params` (:attr:`quick` reads them).
    """

    name: str
    file: str
    title: str
    artefacts: tuple[str, ...]
    simulates: bool = False

    @property
    def stem(self) -> str:
        return Path(self.file).stem

    @property
    def quick(self) -> dict:
        """The parameter overrides of ``--quick``."""
        from sfo_repro.notebook_params import quick_overrides

        return quick_overrides(self.stem)


def _table(stem: str) -> tuple[str, ...]:
    return (f"{stem}.csv", f"{stem}.md", f"{stem}.tex")


def _figure(stem: str) -> tuple[str, ...]:
    return (f"{stem}.png", f"{stem}.pdf")


NOTEBOOKS: tuple[NotebookSpec, ...] = (
    NotebookSpec("table1", "01_table1_failure_taxonomy.ipynb", "Table I: failure taxonomy",
                 _table("table1") + _table("table1_sim")),
    NotebookSpec("table2", "02_table2_simulation.ipynb", "Table II: simulation results",
                 _table("table2") + _table("table2_end_reasons") + _figure("planner_calibration")),
    NotebookSpec("table3", "03_table3_circle_radius.ipynb", "Table III: circle radius sensitivity",
                 _table("table3") + _table("table3_correlation")),
    NotebookSpec("physical", "04_fig5_physical.ipynb", "Figure 5: physical results from data/physical",
                 _figure("fig5_physical") + _table("fig5_physical")),
    NotebookSpec("significance", "05_significance.ipynb", "Significance tests and power",
                 _table("significance") + _table("power")),
    NotebookSpec("figures", "06_figures_1_to_4.ipynb", "Figures 1-4 as the simulation sees them",
                 _figure("fig1_failure_modes") + _figure("fig2_policy_masks") + _figure("fig3_egad_levels")
                 + _figure("fig4_physical_objects")),
    # before claims: 09 reads the perception runs 07 simulates (one cache), so it runs last (file numbering matches)
    NotebookSpec("perception", "07_perception.ipynb", "Estimated perception: segmentation, embedding, policies",
                 _table("perception_segmentation") + _table("perception_retrieval") + _table("perception_policies")
                 + _table("perception_posp_deficit") + _table("perception_physical")),
    NotebookSpec("sensitivity", "08_sensitivity.ipynb", "How much each verdict hangs on the open choices",
                 _table("sensitivity") + ("sensitivity_long.csv",) + _figure("sensitivity")),
    NotebookSpec("claims", "09_claims.ipynb", "The paper's claims, checked",
                 ("claims.csv", "claims.md")),
    # this package's own question, not the paper's: after the paper's claims, read by nothing above
    NotebookSpec("learned", "10_learned_policy.ipynb", "The paper's future work: a policy that learns corrections",
                 _table("learned_curve") + _figure("learned_curve") + _table("learned_claims")
                 + _table("learned_vs_swap") + _table("learned_causes") + _table("learned_training")
                 + _table("learned_sensitivity") + _table("learned_robustness"), simulates=True),
)


#: The manifest's entry of the per-heap results a run of every notebook writes (:func:`export_heap_results`).
HEAP_RESULTS_ENTRY = {HEAP_RESULTS: {"path": HEAP_RESULTS, "notebook": "sfo_repro/reproduce.py",
                                     "title": "per-heap results of every simulated run (sfo_repro/run/results.py)"}}


def notebook_names() -> tuple[str, ...]:
    return tuple(nb.name for nb in NOTEBOOKS)


def select(only: list[str] | None) -> list[NotebookSpec]:
    if not only:
        return list(NOTEBOOKS)
    by_name = {nb.name: nb for nb in NOTEBOOKS}
    bad = [n for n in only if n not in by_name]
    if bad:
        raise UserInputError(f"unknown notebook {', '.join(bad)} (choose from {', '.join(by_name)})")
    return [by_name[n] for n in only]


def manifest_entries(spec: NotebookSpec) -> dict[str, dict]:
    """The manifest's entries for one notebook: its artefacts and its executed copy."""
    nb = f"notebooks/{spec.file}"
    out = {a: {"path": a, "notebook": nb, "title": spec.title} for a in spec.artefacts}
    out[nb] = {"path": nb, "notebook": nb, "title": f"executed copy of {spec.file}"}
    html = f"notebooks/{spec.stem}.html"
    out[html] = {"path": html, "notebook": nb, "title": f"HTML rendering of the executed {spec.file}"}
    return out


def _previous_entries(manifest_path: Path, *, full: bool) -> tuple[dict, dict]:
    """(entries, seconds) to start the manifest from. A full run starts
    empty: the manifest is rebuilt from :data:`NOTEBOOKS` alone. A partial run
    (``--only``) keeps the earlier entries of the notebooks it does not run,
    but only those :data:`NOTEBOOKS` still declares, so a renamed or removed
    notebook never lingers."""
    if full or not manifest_path.exists():
        return {}, {}
    old = json.loads(manifest_path.read_text())
    declared = {k: v for spec in NOTEBOOKS for k, v in manifest_entries(spec).items()} | HEAP_RESULTS_ENTRY
    entries = {a["path"]: declared[a["path"]] for a in old.get("artefacts", []) if a.get("path") in declared}
    seconds = {k: v for k, v in old.get("seconds", {}).items() if k in notebook_names()}
    return entries, seconds


def stale_executed_copies(out: Path) -> list[Path]:
    """Executed copies under ``out/notebooks/`` of notebooks :data:`NOTEBOOKS`
    no longer has (a renamed or renumbered notebook): papermill's own outputs
    only (their metadata has a ``papermill`` record), never a user's file. A
    full run removes them, so the folder holds what the manifest lists."""
    import json as _json

    known = {spec.file for spec in NOTEBOOKS}
    stale = []
    for path in sorted((out / "notebooks").glob("*.ipynb")):
        if path.name in known:
            continue
        try:
            meta = _json.loads(path.read_text()).get("metadata", {})
        except (OSError, ValueError):
            continue
        if "papermill" in meta:
            stale.append(path)
    return stale


def _resolve_out(out_dir: Path | str) -> Path:
    out = Path(out_dir)
    return out if out.is_absolute() else (Path.cwd() / out)


def out_dir_parameter(out: Path) -> str:
    """The ``out_dir`` a notebook is given: relative to the repository when
    ``out`` lies inside it (so the executed copy names no path of this
    machine), else ``out`` as it is."""
    try:
        return Path(os.path.abspath(out)).relative_to(REPO_ROOT.resolve()).as_posix() or "."
    except ValueError:
        return str(out)


def portable_record(executed: Path) -> None:
    """Rewrite papermill's record in an executed notebook (``metadata.papermill``:
    ``input_path``, ``output_path``) with paths relative to the repository."""
    import nbformat

    from sfo_repro.provenance import portable_params

    nb = nbformat.read(str(executed), as_version=4)
    record = nb.metadata.get("papermill")
    if not record:
        return
    for key in ("input_path", "output_path"):
        if isinstance(record.get(key), str):
            record[key] = portable_params({key: record[key]})[key]
    atomic_write_text(executed, nbformat.writes(nb) + "\n")


def write_html(executed: Path) -> Path:
    """An HTML rendering of an executed notebook beside it (nbconvert's lab
    template; figures embedded as base64 PNGs, so the file stands alone)."""
    from nbconvert import HTMLExporter

    body, _ = HTMLExporter(template_name="lab").from_filename(str(executed))
    html = executed.with_suffix(".html")
    atomic_write_text(html, body)
    return html


#: Python's warning filter for the kernels: a kernel ended by a stop (Ctrl-C, SIGTERM) leaves its
#: worker pool's semaphores to its resource tracker, which unlinks them and then warns, on the
#: user's terminal, that they "appear to be leaked"; only that message is silenced.
KERNEL_WARNINGS = "ignore:resource_tracker:UserWarning"


#: Arguments added to every kernel's command line: its own log shows critical messages only, so
#: the terminal running ``reproduce`` is not given ipykernel's "Kernel is running over TCP without
#: encryption" warning once per notebook (papermill connects to its own kernel on localhost), nor
#: its "KeyboardInterrupt caught in kernel" when the kernel is shut down with its worker pool. A
#: notebook's own output, warnings and errors included, is unaffected: it goes to the executed
#: notebook, and a kernel that dies is papermill's error in this process.
KERNEL_ARGUMENTS = ("--IPKernelApp.log_level=CRITICAL",)


@contextlib.contextmanager
def _kernel_environment():
    """Every progress bar off in the kernels started meanwhile (they inherit
    this process's environment), and :data:`KERNEL_WARNINGS` added to their
    warning filters."""
    from sfo_repro.progress import ENV

    saved = {k: os.environ.get(k) for k in (ENV, "PYTHONWARNINGS")}
    os.environ[ENV] = "0"
    os.environ["PYTHONWARNINGS"] = ",".join(w for w in (saved["PYTHONWARNINGS"], KERNEL_WARNINGS) if w)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _scale(stem: str, name: str, quick: bool):
    from sfo_repro.notebook_params import full_values, quick_overrides

    return {**full_values(stem), **(quick_overrides(stem) if quick else {})}[name]


def export_heap_results(out_dir: Path | str, *, quick: bool = False) -> Path:
    """Write ``<out_dir>/heap_results.parquet``: the per-heap results
    (:mod:`sfo_repro.run.results`) of every simulated run behind the
    notebooks' tables at their full (``quick``: quick) scale -- Tables I-III,
    the perception runs, the sensitivity variants -- read from the run cache
    (never simulated: :class:`~sfo_repro.experiments.Execution` ``runs_from="results"``)."""
    from sfo_repro.experiments import Execution, heap_results_of, recording
    from sfo_repro.provenance import Artefacts
    from sfo_repro.report import perception, runs, sensitivity
    from sfo_repro.run.results import write_results

    n = lambda stem, name="n_trials": _scale(stem, name, quick)  # noqa: E731
    ex = Execution(seed=_scale("02_table2_simulation", "seed", quick), runs_from="results")
    with recording() as recorded:
        runs.table1_runs(n("01_table1_failure_taxonomy"), ex)
        runs.table2_runs(n("02_table2_simulation"), ex)
        runs.table2_runs(n("02_table2_simulation", "plain_trials"), ex, envs=("plain",), policies=("markov",))
        runs.table3_runs(n("03_table3_circle_radius"), n("03_table3_circle_radius", "radii"), ex)
        perception.table2_perception_runs(n("07_perception"), ex)
        perception.physical_perception_runs(n("07_perception"), ex)
        sensitivity.sensitivity_runs(n("08_sensitivity"), execution=ex)
    out = _resolve_out(out_dir)
    # a provenance record like every artefact's (commit, scale, versions); a full-scale one from a clean tree only
    art = Artefacts("sfo_repro/reproduce.py", {}, out, full_scale=not quick)
    stem = HEAP_RESULTS.split(".", 1)[0]
    git = art.check_clean(stem)
    path = write_results(heap_results_of(recorded), out / HEAP_RESULTS)
    art.record(stem, [HEAP_RESULTS], git=git)
    return path


def reproduce(out_dir: Path | str, *, quick: bool = False, only: list[str] | None = None,
              progress: bool = True, cell_timeout: int | None = None, extra_params: dict | None = None,
              from_results: bool = False) -> dict:
    """Execute the selected notebooks into ``out_dir``; returns the manifest.

    Notebooks run with the repository as working directory and
    ``out_dir`` as their ``out_dir`` parameter. A notebook that fails stops
    the run with :class:`UserInputError` naming it and the executed copy
    (which holds the traceback); artefacts already written stay.

    from_results : no notebook simulates a trial: every run comes from the
        run cache when it holds it, else from the per-heap results
        (:func:`sfo_repro.paths.heap_results_path`; notebooks with a ``runs_from``
        parameter get ``"results"``). Otherwise, a run of every notebook
        (no ``only``) ends by writing ``<out_dir>/heap_results.parquet``
        (:func:`export_heap_results`).
    """
    from sfo_repro.notebook_params import declared
    import papermill as pm
    from tqdm.auto import tqdm

    out = _resolve_out(out_dir)
    writable_dir(out / "notebooks")
    specs = select(only)
    left_out = [s for s in specs if s.simulates] if from_results else []
    if left_out and only:
        raise UserInputError(f"notebook {left_out[0].file} cannot run --from-results: it trains and simulates as it "
                             f"goes (no per-heap results hold its runs); run `sfo-repro reproduce --only "
                             f"{left_out[0].name}`")
    for spec in left_out:
        print(f"sfo-repro: {spec.file} left out: it trains and simulates as it goes (no per-heap results hold its "
              f"runs); its artefacts stay as they are (`sfo-repro reproduce --only {spec.name}` runs it)",
              file=sys.stderr)
    specs = [s for s in specs if s not in left_out]
    manifest_path = out / "MANIFEST.json"
    entries, timings = _previous_entries(manifest_path, full=only is None and not left_out)
    for spec in tqdm(specs, desc="notebooks", unit="nb", disable=not progress):
        params = {"out_dir": out_dir_parameter(out), **(spec.quick if quick else {}), **(extra_params or {})}
        if from_results and any(p.name == "runs_from" for p in declared(spec.stem)):
            params["runs_from"] = "results"
        executed = out / "notebooks" / spec.file
        t0 = time.time()
        try:
            with _kernel_environment():
                pm.execute_notebook(
                    str(notebooks_dir() / spec.file), str(executed), parameters=params, kernel_name=KERNEL_NAME,
                    cwd=str(REPO_ROOT), progress_bar=False, log_output=False,
                    execution_timeout=cell_timeout or CELL_TIMEOUT_S, extra_arguments=list(KERNEL_ARGUMENTS),
                )
        except pm.PapermillExecutionError as exc:
            raise UserInputError(
                f"notebook {spec.file} failed in cell {exc.exec_count}: {exc.ename}: {exc.evalue} "
                f"(executed copy with the traceback: {executed})") from None
        finally:
            if executed.exists():
                portable_record(executed)
        write_html(executed)
        timings[spec.name] = round(time.time() - t0, 1)
        missing = [a for a in spec.artefacts if not (out / a).exists()]
        if missing:
            raise UserInputError(f"notebook {spec.file} ran but did not write {', '.join(missing)}")
        entries.update(manifest_entries(spec))
    if only is None and not from_results:
        t0 = time.time()
        export_heap_results(out, quick=quick)
        timings["heap_results"] = round(time.time() - t0, 1)
    if (out / HEAP_RESULTS).exists():  # written now, or by an earlier run of every notebook
        entries.update(HEAP_RESULTS_ENTRY)
    if only is None:
        for stale in stale_executed_copies(out):
            stale.unlink()  # an executed copy of a notebook the map no longer has (e.g. one renumbered)
            stale.with_suffix(".html").unlink(missing_ok=True)  # and its rendering
    from sfo_repro.provenance import git_commit, machine, package_versions

    from sfo_repro.provenance import artefact_git

    artefacts = [{**a, "git": artefact_git(out, a["path"])} for a in sorted(entries.values(), key=lambda a: a["path"])]
    commits = sorted({a["git"]["commit"] for a in artefacts if a["git"]["commit"]})
    manifest = {
        "quick": quick, "git": git_commit(), "versions": package_versions(), "machine": machine(),
        "written_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "seconds": timings,
        # cite each artefact's own producing commit (artefacts[].git); one commit when a full run made them all
        "artefact_commits": commits,
        "artefacts": artefacts,
    }
    atomic_write_text(manifest_path, json.dumps(manifest, indent=1) + "\n")
    return manifest
