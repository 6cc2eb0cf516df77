"""``sfo-repro reproduce``: execute the notebooks headless with papermill."""

from __future__ import annotations

import sys


def register(sub) -> None:
    from sfo_repro.reproduce import NOTEBOOKS

    listing = "; ".join(f"{nb.name} ({nb.title})" for nb in NOTEBOOKS)
    p = sub.add_parser(
        "reproduce",
        help="rebuild the paper's tables and figures by running every notebook headless",
        description=(
            "Execute the notebooks under notebooks/ with papermill on the project's kernel, write each "
            "artefact into --out, an executed copy of each notebook (figures inline) and its HTML rendering into "
            "--out/notebooks/, and MANIFEST.json listing which notebook produced which file. Paths in the "
            f"executed copies are relative to the repository. Notebooks: {listing}. Simulation runs are cached, so a second "
            "run reuses them; a run of every notebook ends by writing heap_results.parquet (the per-heap "
            "results of every simulated run) into --out. The significance and claims notebooks never simulate: "
            "they read the run cache, else paper_figures/heap_results.parquet. --from-results makes every "
            "notebook do so."
        ),
    )
    p.add_argument("--quick", action="store_true", help="smoke scale (a few trials): minutes instead of the paper's scale")
    p.add_argument("--out", default="paper_figures", metavar="DIR", help="output folder (default paper_figures)")
    p.add_argument("--only", action="append", metavar="NAME", default=None,
                   help="run only this notebook (repeatable): " + ", ".join(nb.name for nb in NOTEBOOKS))
    p.add_argument("--from-results", action="store_true",
                   help="simulate no trial: every run from the run cache, else from paper_figures/heap_results.parquet "
                        "($SFO_REPRO_RESULTS); a stale file is refused (minutes instead of about an hour)")
    p.add_argument("--cell-timeout", type=int, default=None, metavar="SECONDS", help="papermill per-cell timeout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run, resume_hint=resume_hint)


def run(args) -> int:
    from sfo_repro.reproduce import reproduce

    manifest = reproduce(args.out, quick=args.quick, only=args.only, progress=not args.no_progress,
                         cell_timeout=args.cell_timeout, from_results=args.from_results)
    print(f"{args.out}: {len(manifest['artefacts'])} artefacts listed in MANIFEST.json "
          f"({', '.join(f'{k} {v:.0f} s' for k, v in manifest['seconds'].items())})", file=sys.stderr)
    return 0


def resume_hint(args) -> str:
    """The line a stopped ``reproduce`` ends with (:func:`sfo_repro.cli.main`)."""
    from sfo_repro.paths import cache_dir

    return (f"finished trials are kept in {cache_dir() / 'runs'}: run the same command again to resume "
            "(the notebooks run again and simulate only the trials still missing)")
