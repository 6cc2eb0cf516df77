"""``sfo-repro shift OLD NEW``: how far a simulator change moved a table."""

from __future__ import annotations

from sfo_repro.cli import name_list


def register(subparsers) -> None:
    from sfo_repro.report.shift import DEFAULT_METRICS

    parser = subparsers.add_parser(
        "shift",
        help="compare two versions of a metric table (e.g. Table II before and after a simulator change)",
        description=(
            "Compare two versions of a metric table with 95 % intervals (paper_figures/table2.csv or "
            "table3.csv, e.g. the committed one and a regenerated one) cell by cell: old and new value, "
            "the difference with an approximate 95 % interval (independent samples, standard errors read "
            "off each interval), and whether it excludes 0. Prints a table and a summary line; exit code 0 "
            "either way (a shift is a finding, not an error). Get an old version with "
            "'git show REV:paper_figures/table2.csv > old.csv'."
        ),
    )
    parser.add_argument("old", metavar="OLD", help="CSV of the earlier table")
    parser.add_argument("new", metavar="NEW", help="CSV of the later table")
    parser.add_argument("--metrics", type=name_list("metric", DEFAULT_METRICS), default=DEFAULT_METRICS, metavar="M[,M...]",
                        help=f"metrics to compare (default {','.join(DEFAULT_METRICS)}); each needs <m>, <m>_low "
                             "and <m>_high columns")
    parser.add_argument("--shifted-only", action="store_true", help="list only the cells that shifted")
    parser.add_argument("--csv", metavar="FILE", default=None,
                        help="also write the comparison as CSV to FILE (refuses to overwrite an existing file)")
    parser.set_defaults(func=run)


def _read(path: str):
    from pathlib import Path

    import pandas as pd

    from sfo_repro.errors import UserInputError

    p = Path(path)
    if not p.is_file():
        raise UserInputError(f"{path}: no such file")
    try:
        return pd.read_csv(p)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise UserInputError(f"{path}: not a readable CSV table ({exc})") from None


def run(args) -> int:
    from pathlib import Path

    from sfo_repro.errors import UserInputError
    from sfo_repro.report.shift import shift_summary, table_shift

    if args.csv is not None and Path(args.csv).exists():
        raise UserInputError(f"{args.csv}: exists already; not overwritten (choose another --csv FILE)")
    shift = table_shift(_read(args.old), _read(args.new), metrics=args.metrics)
    if args.csv is not None:
        shift.to_csv(args.csv, index=False)
    shown = shift[shift["shifted"]] if args.shifted_only else shift
    import pandas as pd

    with pd.option_context("display.max_rows", None, "display.width", 200):
        print(shown.to_string(index=False, float_format=lambda v: f"{v:.4g}") if len(shown) else "(no cell)")
    print(shift_summary(shift))
    return 0
