"""``sfo-repro learning-curve``: does the learned policy learn? MPPH, SFR and
POSP against the number of training heaps, beside Markov and swap on the same
held-out heaps (:func:`sfo_repro.studies.learned.learning_curve`; notebook 10
runs the same)."""

from __future__ import annotations

import argparse
import sys

from sfo_repro.cli import name_list, nonnegative_int, positive_int


def register(subparsers) -> None:
    from sfo_repro.studies.learned import CURVE_ENVS, TRAINING_SIZES

    q = subparsers.add_parser(
        "learning-curve",
        help="does the learned policy learn? MPPH/SFR/POSP against training heaps, beside Markov and swap",
        description=(
            "For each environment: collect the largest number of training heaps once, fit one network per "
            "size (0 = the within-heap memory alone), run the learned policy on the held-out heaps (trials "
            "0..N-1 of root seed 0, Table II's heaps, so Markov and swap come from the same runs), and write "
            "learning_curve.csv (metrics with 95 % bootstrap intervals), learned_vs_swap.csv (paired "
            "differences, permutation p), learned_causes.csv (AUC of the correction for each failure cause, "
            "objects seen or not in training) and learned_training.csv into OUT. Notebook 10 runs the same."
        ),
    )
    q.add_argument("--env", type=name_list("environment", CURVE_ENVS), default=list(CURVE_ENVS), metavar="E[,E...]",
                   help=f"environments (default: {','.join(CURVE_ENVS)})")
    q.add_argument("--sizes", type=_sizes, default=list(TRAINING_SIZES), metavar="N[,N...]",
                   help=f"training heaps of each point (default {','.join(map(str, TRAINING_SIZES))})")
    q.add_argument("--heldout-heaps", type=positive_int, default=100, metavar="N",
                   help="held-out heaps per point (default 100)")
    q.add_argument("--resamples", type=positive_int, default=2000, help="bootstrap resamples (default 2000)")
    q.add_argument("--workers", type=positive_int, default=1, help="worker processes (default 1)")
    q.add_argument("--out", required=True, help="folder for the four CSV files (nothing is overwritten)")
    q.add_argument("--quiet", action="store_true", help="no progress bars")
    q.set_defaults(func=run_curve)


def _sizes(text: str) -> list[int]:
    out = []
    for part in text.split(","):
        try:
            out.append(nonnegative_int(part.strip()))
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"--sizes {text!r}: {exc}") from None
    return out


CURVE_FILES = {"curve": "learning_curve.csv", "versus_swap": "learned_vs_swap.csv",
               "causes": "learned_causes.csv", "training": "learned_training.csv"}


def run_curve(args: argparse.Namespace) -> int:
    from sfo_repro.errors import UserInputError
    from sfo_repro.paths import writable_dir
    from sfo_repro.studies.learned import learning_curve

    out = writable_dir(args.out)
    for name in CURVE_FILES.values():
        if (out / name).exists():
            raise UserInputError(f"{out / name} exists; choose another --out (nothing is overwritten)")
    lc = learning_curve(tuple(args.env), tuple(args.sizes), args.heldout_heaps, workers=args.workers,
                        progress=not args.quiet, n_resamples=args.resamples, n_permutations=args.resamples)
    for attr, name in CURVE_FILES.items():
        getattr(lc, attr).to_csv(out / name, index=False)
    vs = lc.versus_swap
    for _, r in vs.iterrows():
        print(f"{r['env']:>9} after {int(r['training_heaps']):>3} heaps: learned - swap MPPH {r['mpph_diff']:+.1f} "
              f"[{r['mpph_diff_low']:+.1f}, {r['mpph_diff_high']:+.1f}], SFR {r['sfr_diff']:+.3f} "
              f"[{r['sfr_diff_low']:+.3f}, {r['sfr_diff_high']:+.3f}]")
    print(f"wrote {', '.join(CURVE_FILES.values())} to {out}", file=sys.stderr)
    return 0
