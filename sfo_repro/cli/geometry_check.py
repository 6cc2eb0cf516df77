"""``sfo-repro geometry-check``: the verdicts that change when grasps are judged on the meshes."""

from __future__ import annotations

import argparse

from sfo_repro.cli import nonnegative_int, positive_int


def register(subparsers) -> None:
    from sfo_repro.environments import ENVIRONMENTS

    p = subparsers.add_parser(
        "geometry-check",
        help="judge the same executed grasps on the convex parts and on the objects' own meshes (simulator, minutes)",
        description=(
            "Markov visits the heap states of N heaps of ENV in a world of convex parts (sim.outcome.geometry=parts, "
            "SIM_VERSION 5); at each state the planner's TOP best candidates per gripper are executed DRAWS times "
            "with the world's execution noise, and each executed grasp is judged on the parts and on the meshes "
            "(sim.outcome.geometry=mesh) in the same state. Prints, per gripper kind, the success rate either way "
            "and the share of grasps whose verdict changes, and the commonest label changes. Changes nothing. "
            "See environment.md, 'The outcome's geometry'."
        ),
    )
    p.add_argument("--env", required=True, choices=list(ENVIRONMENTS), help="environment (its object set is the one checked)")
    p.add_argument("--heaps", type=positive_int, default=20, metavar="N", help="heaps, trials 0..N-1 (default 20)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="root seed (default 0)")
    p.add_argument("--top", type=positive_int, default=5, help="candidates per gripper and state (default 5)")
    p.add_argument("--draws", type=positive_int, default=4, help="noisy executions per candidate (default 4)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from sfo_repro.studies.geometry_check import verdict_changes

    check = verdict_changes(args.env, args.heaps, seed=args.seed, top=args.top, draws=args.draws,
                            progress=not args.no_progress)
    print("\n".join(check.lines()))
    return 0
