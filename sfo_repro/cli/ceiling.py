"""``sfo-repro ceiling``: how good the best candidate of each gripper's list is on fresh heaps."""

from __future__ import annotations

import argparse

from sfo_repro.cli import positive_int, nonnegative_int


def register(subparsers) -> None:
    from sfo_repro.environments import ENVIRONMENTS
    from sfo_repro.studies.ceiling import CEILING_SEED

    p = subparsers.add_parser(
        "ceiling",
        help="the best-of-list ceiling of the planner's candidates on fresh heaps (simulator, minutes)",
        description=(
            "For the first state of N heaps of ENV (oracle perception), plan each gripper's candidate list with up "
            "to LIMIT candidates, execute every candidate DRAWS times with the world's execution noise without "
            "changing the world, and print per gripper: the mean list length, the share of heaps with no candidate, "
            "the planner's top-1 success, the best-in-hindsight candidate's success (the ceiling no ranking of "
            "that list can pass) and the share of heaps whose best candidate reaches 0.5 and 0.9 (a heap without "
            "a candidate counts 0). Planner and world settings as in simulate (--set, --variant), e.g. "
            "--set planner.jaw.sampler=antipodal_depth. Changes nothing. See environment.md, "
            "'Jaw candidates that cover the heap'."
        ),
    )
    p.add_argument("--env", required=True, choices=list(ENVIRONMENTS), help="environment")
    p.add_argument("--heaps", type=positive_int, default=20, metavar="N", help="heaps, trials 0..N-1 (default 20)")
    p.add_argument("--seed", type=nonnegative_int, default=CEILING_SEED,
                   help=f"root seed (default {CEILING_SEED}, which no evaluation uses)")
    p.add_argument("--draws", type=positive_int, default=8, help="noisy executions per candidate (default 8)")
    p.add_argument("--limit", type=positive_int, default=50, help="candidates per gripper at most (default 50)")
    p.add_argument("--set", action="append", default=None, metavar="PATH=VALUE", dest="assignments",
                   help="override one setting of the run description (repeatable), as in simulate, e.g. "
                        "planner.jaw.sampler=antipodal_depth")
    p.add_argument("--variant", default=None, metavar="NAME",
                   help="a named modelling variant (sfo_repro.variants.VARIANTS), applied before --set")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from sfo_repro.run import RunConfig
    from sfo_repro.studies.ceiling import candidate_ceiling
    from sfo_repro.variants import apply_variant

    config = apply_variant(RunConfig(env=args.env, seed=args.seed), args.assignments, args.variant)
    result = candidate_ceiling(config, args.heaps, draws=args.draws, limit=args.limit, progress=not args.no_progress)
    print("\n".join(result.lines()))
    return 0
