"""``sfo-repro planner-decision``: may a planner change become the default (the calibration rule)?"""

from __future__ import annotations

import argparse

from sfo_repro.cli import nonnegative_int, positive_int


def register(subparsers) -> None:
    from sfo_repro.studies.planner_decision import DECISION_SEED

    p = subparsers.add_parser(
        "planner-decision",
        help="the calibration rule: does a planner change raise Markov's fresh-state success on plain? (simulator, minutes)",
        description=(
            "Markov clears N heaps of the plain environment (uncoded sfo objects) with the default planner and with "
            "the candidate change (--set planner.PATH=VALUE, repeatable); per heap, the success rate of the grasps "
            "made on a fresh heap state. The change may become the default only when the 95 % paired-bootstrap "
            "interval of the difference (candidate - default) lies above 0. No other policy and no other "
            "environment is looked at, so the decision is taken before any policy comparison. The training and "
            "calibration seeds are refused. Both runs are cached like any simulation. See environment.md, "
            "'Planner decisions'."
        ),
    )
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="planner.PATH=VALUE",
                   required=True, help="the candidate change (repeat for several fields)")
    p.add_argument("--heaps", type=positive_int, default=100, metavar="N", help="heaps, trials 0..N-1 (default 100)")
    p.add_argument("--seed", type=nonnegative_int, default=DECISION_SEED,
                   help=f"root seed of the heaps (default {DECISION_SEED}, used by nothing else)")
    p.add_argument("--workers", type=positive_int, default=1, help="worker processes (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from sfo_repro.studies.planner_decision import decide

    decision = decide(args.assignments, args.heaps, seed=args.seed, workers=args.workers,
                      progress=not args.no_progress)
    print("\n".join(decision.lines()))
    return 0
