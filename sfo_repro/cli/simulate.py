"""``sfo-repro simulate``: run policies on simulated heaps."""

from __future__ import annotations

import os
import sys

from sfo_repro.cli import name_list, nonnegative_int, positive_float, positive_int
from sfo_repro.errors import UserInputError


def register(sub) -> None:
    from sfo_repro.environments import ENVIRONMENTS
    from sfo_repro.policies import DEFAULT_RADIUS, POLICIES

    p = sub.add_parser(
        "simulate",
        help="run policies on simulated heaps and write the attempt log",
        description=(
            "Run each policy on N simulated heaps of one environment. Trial i of every policy starts from "
            "the same heap (paired comparisons). Results are written per finished trial under --out; "
            "running the same command again reuses finished trials and runs only the missing ones."
        ),
    )
    p.add_argument("--env", required=True, choices=sorted(ENVIRONMENTS), metavar="ENV",
                   help=f"environment: {', '.join(ENVIRONMENTS)}")
    p.add_argument("--policy", required=True, type=name_list("policy", tuple(POLICIES)), metavar="P[,P...]",
                   help=f"policies, comma-separated: {', '.join(POLICIES)}")
    p.add_argument("--trials", required=True, type=positive_int, metavar="N", help="heaps per policy")
    p.add_argument("--seed", type=nonnegative_int, default=0, metavar="S", help="root seed (default 0)")
    p.add_argument("--workers", type=positive_int, default=1, metavar="W", help="worker processes (default 1)")
    p.add_argument("--scheduler", default=None, metavar="local|ADDRESS",
                   help="run on dask.distributed: 'local' starts a LocalCluster of --workers processes, "
                        "tcp://HOST:PORT uses an existing scheduler (default: no dask)")
    p.add_argument("--radius", type=positive_float, default=DEFAULT_RADIUS, metavar="R",
                   help=f"circle/swap disc radius in metres on the heap (default {DEFAULT_RADIUS}, the paper's)")
    p.add_argument("--min-radius", type=positive_float, default=None, metavar="R'",
                   help="swap's smallest radius after halving (default radius/4)")
    p.add_argument("--perception", default="oracle", choices=["oracle", "estimated"],
                   help="segmentation and tracking: oracle = simulator ground truth (the paper's setting); "
                        "estimated = Euclidean clustering of the depth image, tracking, learned embedding")
    p.add_argument("--persist-cache", action="store_true",
                   help="the cache policy keeps its failure cache from one heap to the next (the paper notes it "
                        "can); its trials then run in trial order in this process, whatever --workers")
    p.add_argument("--set", action="append", default=None, metavar="PATH=VALUE", dest="assignments",
                   help="a modelling variant: override one setting of the run description (repeatable), e.g. "
                        "sim.outcome.exec_position_std=0.004, planner.cem.n_seeds=500, timing.exec_s=2.0; the value is a "
                        "JSON literal; recorded in run.json (see sfo_repro/variants.py)")
    p.add_argument("--variant", default=None, metavar="NAME",
                   help="a named modelling variant (sfo_repro.variants.VARIANTS), applied before --set")
    p.add_argument("--out", required=True, metavar="DIR", help="run directory (created; reused if it exists)")
    p.add_argument("--csv", default=None, metavar="FILE",
                   help="also export the selected policies' attempt log (trials < N) to FILE as CSV "
                        "(refuses to overwrite an existing file)")
    p.add_argument("--no-heap-cache", action="store_true",
                   help="generate every heap missing from --out instead of reusing (and filling) the heap cache "
                        "shared by all runs under the project's cache folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run, resume_hint=resume_hint)


def run(args) -> int:
    from sfo_repro.experiments import heap_cache_dir
    from sfo_repro.metrics import compute_metrics
    from sfo_repro.run import RunConfig, read_run, run_experiment
    from sfo_repro.variants import apply_variant

    if args.csv is not None and os.path.exists(args.csv):
        raise UserInputError(f"{args.csv} exists; choose another --csv file (nothing is overwritten)")
    config = RunConfig(env=args.env, seed=args.seed, radius=args.radius, min_radius=args.min_radius,
                       perception=args.perception, persist_cache=args.persist_cache).for_policies(args.policy)
    config = apply_variant(config, args.assignments, args.variant)
    summary = run_experiment(config, args.policy, args.trials, args.out, workers=args.workers,
                             scheduler=args.scheduler, progress=not args.no_progress,
                             heap_cache=None if args.no_heap_cache else heap_cache_dir())
    df = read_run(summary.out_dir, args.policy, args.trials)
    if args.csv is not None:
        _export_csv(df, args.csv)
    if len(df):
        table = compute_metrics(df)
        cols = [c for c in ("env", "policy", "n_trials", "reliability", "sfr", "msl", "mpph", "posp") if c in table]
        print(table[cols].to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    print(f"{summary.out_dir}: ran {summary.n_run} heaps, reused {summary.n_reused} finished trials "
          f"in {summary.seconds:.1f} s", file=sys.stderr)
    if summary.errors:
        for (policy, trial), err in sorted(summary.errors.items()):
            last = err.strip().splitlines()[-1] if err.strip() else "error"
            print(f"trial {trial} of {policy} failed: {last}", file=sys.stderr)
        print(f"{len(summary.errors)} trial(s) failed; their tracebacks are in {summary.out_dir}/done/", file=sys.stderr)
        return 1
    return 0


def resume_hint(args) -> str:
    """The line a stopped ``simulate`` ends with (:func:`sfo_repro.cli.main`)."""
    from pathlib import Path

    from sfo_repro.run import RunDir

    out = RunDir(Path(args.out))
    n = sum(out.is_done(m.parent.name, int(m.stem.removeprefix("trial-"))) for m in out.root.glob("done/*/trial-*.json"))
    return f"{n} finished trial(s) kept in {args.out}: run the same command again to resume"


def _export_csv(df, path: str) -> None:
    """Write the attempt log as CSV atomically, never replacing a file."""
    tmp = f"{path}.{os.getpid()}.tmp"
    try:
        df.to_csv(tmp, index=False)
        os.link(tmp, path)  # fails if `path` appeared meanwhile: never overwrite
    except FileExistsError:
        raise UserInputError(f"{path} exists; choose another --csv file (nothing is overwritten)") from None
    except OSError as exc:
        raise UserInputError(f"cannot write {path}: {exc.strerror or exc}") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    print(f"{path}: {len(df)} attempts", file=sys.stderr)
