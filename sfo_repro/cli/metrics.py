"""``sfo-repro metrics PATH...``: SFR, MSL, MPPH, POSP of attempt logs."""

from __future__ import annotations

from sfo_repro.cli import positive_float
from sfo_repro.metrics import METRICS
from sfo_repro.paper import paper_values

#: The default T_pick: the paper's (``fig5_t_pick_s``), the same value as
#: ``sfo_repro.metrics.SETTINGS.t_pick_s`` and the column table's duration_s
#: entry (read from here without importing pandas at CLI start-up).
DEFAULT_T_PICK_S: float = float(paper_values()["fig5_t_pick_s"])
T_PICK_HELP = (f"seconds per attempt for attempts without duration_s (default {DEFAULT_T_PICK_S:g}, "
               "the paper's physical T_pick; a note on stderr says when it is used); duration_s wins where present")

#: Columns of the readable table, with their headings.
_TABLE = (
    ("env", "env"), ("policy", "policy"), ("n_trials", "trials"), ("n_attempts", "attempts"),
    ("reliability", METRICS["reliability"].label), ("sfr", METRICS["sfr"].label), ("sfr_se", "SFR se"),
    ("n_no_pick", "r=0"), ("msl", METRICS["msl"].label), ("msl_q1", "MSL q1"), ("msl_q3", "MSL q3"),
    ("n_sequences", "seqs"), ("mpph", METRICS["mpph"].label), ("mpph_se", "MPPH se"), ("posp", METRICS["posp"].label),
)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "metrics",
        help="compute SFR, MSL, MPPH and POSP per (env, policy) from attempt logs",
        description=(
            "Compute the paper's metrics (SFR, MSL, MPPH, POSP, reliability) per (env, policy) from "
            "attempt logs: physical CSVs, simulated Parquet files or a run's output directory. The "
            "logs are validated first (see 'sfo-repro validate')."
        ),
    )
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="CSV / Parquet attempt logs or run output directories")
    parser.add_argument("--t-pick", type=positive_float, default=None, metavar="SECONDS",
                        help=T_PICK_HELP)
    parser.add_argument("--json", action="store_true",
                        help="print a JSON list of group objects instead of a table")
    parser.set_defaults(func=run)


def run(args) -> int:
    import math
    import sys

    from sfo_repro.attempt_log import load_logs
    from sfo_repro.metrics import compute_metrics, metrics_json

    from sfo_repro.metrics import untimed_attempts

    df = load_logs(args.paths)
    untimed = untimed_attempts(df)
    if untimed:
        t_pick = DEFAULT_T_PICK_S if args.t_pick is None else args.t_pick
        source = "default" if args.t_pick is None else "--t-pick"
        print(f"sfo-repro metrics: note: {untimed} attempt(s) without duration_s timed at T_pick = {t_pick:g} s "
              f"({source})", file=sys.stderr)
    elif args.t_pick is not None:
        print("sfo-repro metrics: note: every attempt has duration_s; --t-pick is not used", file=sys.stderr)
    if args.json:
        print(metrics_json(df, args.t_pick))
        return 0
    table = compute_metrics(df, args.t_pick)

    def cell(column, value):
        if isinstance(value, str):
            return value or "-"
        if column.startswith("n_"):
            return str(int(value))
        if value is None or not math.isfinite(float(value)):
            return "-"
        return f"{value:.1f}" if column.startswith("mpph") else f"{value:.3g}" if column.startswith(
            "msl") else f"{value:.3f}"

    columns = [(c, h) for c, h in _TABLE if not (c == "env" and (table["env"] == "").all())]
    rows = [[h for _, h in columns]] + [[cell(c, row[c]) for c, _ in columns] for _, row in table.iterrows()]
    widths = [max(len(r[j]) for r in rows) for j in range(len(columns))]
    for i, r in enumerate(rows):
        print("  ".join(v.ljust(w) if j < 2 else v.rjust(w) for j, (v, w) in enumerate(zip(r, widths))))
    return 0
