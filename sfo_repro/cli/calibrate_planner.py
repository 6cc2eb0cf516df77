"""``sfo-repro calibrate-planner``: refit the planner's success-probability scale on ``plain`` heaps."""

from __future__ import annotations

from sfo_repro.cli import nonnegative_int, positive_int


def register(sub) -> None:
    from sfo_repro.planner.calibration import CALIBRATION_ENV, CALIBRATION_FILE, CALIBRATION_SEED

    p = sub.add_parser(
        "calibrate-planner",
        help="refit the planner's per-gripper success-probability map in the simulator (minutes)",
        description=(
            f"Label grasps in the simulator: Markov clears N '{CALIBRATION_ENV}' heaps (uncoded objects, the "
            f"calibration root seed, disjoint from every evaluation seed), and at every new heap state each "
            f"candidate of each gripper is executed DRAWS times under execution noise. A logistic map from the "
            f"planner's quality to success is fitted per gripper kind and written as JSON to --out (the shipped "
            f"file is {CALIBRATION_FILE.name} in sfo_repro/planner/). See environment.md, 'Calibration'."
        ),
    )
    p.add_argument("--heaps", type=positive_int, default=30, metavar="N",
                   help="calibration heaps, trials 0..N-1 of the calibration seed (default 30)")
    p.add_argument("--draws", type=positive_int, default=4, metavar="K", help="noisy executions per candidate (default 4)")
    p.add_argument("--seed", type=nonnegative_int, default=CALIBRATION_SEED, metavar="S",
                   help=f"root seed of the calibration heaps (default {CALIBRATION_SEED}; not an evaluation seed)")
    p.add_argument("--out", required=True, metavar="FILE", help="write the fit here (refuses to overwrite unless --force)")
    p.add_argument("--force", action="store_true", help="overwrite --out")
    p.set_defaults(func=run)


def run(args) -> int:
    import json
    from pathlib import Path

    from sfo_repro.errors import UserInputError
    from sfo_repro.paths import atomic_write_text
    from sfo_repro.studies.calibrate import refit

    out = Path(args.out)
    if out.exists() and not args.force:
        raise UserInputError(f"{out} exists (use --force to replace it)")
    record = refit(args.heaps, seed=args.seed, draws=args.draws)
    atomic_write_text(out, json.dumps(record, indent=1, sort_keys=True) + "\n")
    print(json.dumps({k: {kk: v[kk] for kk in ("a", "b", "n", "success_rate")} for k, v in record["maps"].items()}))
    print(f"wrote {out}")
    return 0
