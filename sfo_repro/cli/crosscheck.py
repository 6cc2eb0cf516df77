"""``sfo-repro crosscheck``: does this machine give the same science as the committed tables?"""

from __future__ import annotations

import sys

from sfo_repro.cli import nonnegative_int, positive_int


def register(sub) -> None:
    p = sub.add_parser(
        "crosscheck",
        help="regenerate a reduced Table II on this machine and compare it with the committed one",
        description=(
            "Simulate --trials heaps of each Table II policy in each Table II environment on this machine, "
            "build Table II from them exactly as notebook 02 does, write it as DIR/table2.csv, and compare it "
            "cell by cell with the committed paper_figures/table2.csv through 'sfo-repro shift' (written as "
            "DIR/shift.csv). The summary line says how many cells shifted and how many chance alone would "
            "shift at the 95 %% level. Another CPU or numpy build takes other SIMD paths, so the tables are "
            "not byte-identical across machines; they must agree within chance. The default seed (1) differs "
            "from the committed tables' (0), so the two samples are independent, as 'shift' assumes. Runs "
            "are cached under .cache/runs like every simulation (a second call reuses them). Exit code 0 "
            "either way: a shift is a finding, not an error."
        ),
    )
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder for table2.csv and shift.csv (created; existing files there are never overwritten)")
    p.add_argument("--trials", type=positive_int, default=50, metavar="N", help="heaps per policy and environment (default 50)")
    p.add_argument("--seed", type=nonnegative_int, default=1, metavar="S", help="root seed (default 1, independent of the committed tables' 0)")
    p.add_argument("--workers", type=positive_int, default=2, metavar="W", help="local worker processes (default 2)")
    p.add_argument("--resamples", type=positive_int, default=2000, metavar="B", help="bootstrap resamples per interval (default 2000)")
    p.add_argument("--against", default=None, metavar="CSV",
                   help="the table to compare with (default: the repository's paper_figures/table2.csv)")
    p.add_argument("--envs", default=None, metavar="E[,E...]",
                   help="Table II environments to include (default all four: type,placement,both,egad)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    import numpy as np
    import pandas as pd

    from sfo_repro.environments import TABLE_II_ENVS
    from sfo_repro.errors import UserInputError
    from sfo_repro.paths import REPO_ROOT, writable_dir
    from sfo_repro.report import runs, tables
    from sfo_repro.report.shift import shift_summary, table_shift

    envs = TABLE_II_ENVS if args.envs is None else tuple(e.strip() for e in args.envs.split(",") if e.strip())
    bad = [e for e in envs if e not in TABLE_II_ENVS]
    if not envs or bad:
        raise UserInputError(f"--envs: unknown Table II environment {', '.join(bad) or repr(args.envs)} "
                             f"(choose from {', '.join(TABLE_II_ENVS)})")
    against = Path(args.against) if args.against else REPO_ROOT / "paper_figures" / "table2.csv"
    if not against.is_file():
        raise UserInputError(f"{against}: no such file (the committed Table II to compare with)")
    out = writable_dir(args.out)
    targets = [out / "table2.csv", out / "shift.csv"]
    existing = [str(t) for t in targets if t.exists()]
    if existing:
        raise UserInputError(f"{', '.join(existing)}: exists already; not overwritten (choose another --out)")
    committed = pd.read_csv(against)
    from sfo_repro.experiments import Execution

    log = runs.table2_runs(args.trials, Execution(seed=args.seed, workers=args.workers, progress=True), envs=envs)
    table = tables.table2(log, np.random.default_rng(args.seed), n_resamples=args.resamples)
    table.to_csv(targets[0], index=False)
    shift = table_shift(committed[committed["env"].isin(envs)], table)
    shift.to_csv(targets[1], index=False)
    print(shift_summary(shift))
    print(f"wrote {targets[0]} and {targets[1]}", file=sys.stderr)
    return 0
