"""``sfo-repro select-set``: choose the ``physical`` environment's 12 objects by the paper's rule."""

from __future__ import annotations

from sfo_repro.cli import nonnegative_int, positive_int


def register(sub) -> None:
    from sfo_repro.objects.physical_set import SELECTION_SEED, SelectionSettings

    d = SelectionSettings()
    p = sub.add_parser(
        "select-set",
        help="choose the physical emulation's 12 objects by Markov's reliability on calibration heaps",
        description=(
            "Run the paper's selection rule for the physical set: draw candidate objects (half coded porous, half "
            "placement-coded), clear calibration heaps of them with the Markov policy only (their own root seed, "
            "disjoint from the evaluation runs; once with both grippers, once with the jaw alone), and choose per "
            "role the candidates graspable by the other gripper with Markov's lowest reliability. Prints the choice; --out writes it as JSON (the shipped file is "
            "sfo_repro/objects/physical_set.json). See environment.md, 'Physical emulation'."
        ),
    )
    p.add_argument("--seed", type=nonnegative_int, default=SELECTION_SEED, metavar="S",
                   help=f"root seed of the calibration heaps (default {SELECTION_SEED}; not an evaluation seed)")
    p.add_argument("--pool", type=positive_int, default=d.pool, metavar="N", help=f"candidates per role (default {d.pool})")
    p.add_argument("--rounds", type=positive_int, default=d.rounds, metavar="R",
                   help=f"calibration heaps each candidate appears in (default {d.rounds})")
    p.add_argument("--per-role", type=positive_int, default=d.per_role, metavar="K",
                   help=f"objects chosen per role (default {d.per_role})")
    p.add_argument("--max-batches", type=positive_int, default=d.max_batches, metavar="B",
                   help=f"most batches of new candidates calibrated until the rule can be applied (default {d.max_batches})")
    p.add_argument("--out", metavar="FILE", help="write the result as JSON here (refuses to overwrite unless --force)")
    p.add_argument("--force", action="store_true", help="overwrite --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    import subprocess
    from pathlib import Path

    from sfo_repro.errors import UserInputError
    from sfo_repro.objects.physical_set import SelectionSettings, save_physical_set
    from sfo_repro.studies.select_set import select_physical_set
    from sfo_repro.paths import REPO_ROOT

    settings = SelectionSettings(seed=args.seed, pool=args.pool, rounds=args.rounds, per_role=args.per_role,
                                 max_batches=args.max_batches)
    if args.out and Path(args.out).exists() and not args.force:
        raise UserInputError(f"{args.out} exists (use --force to replace it)")
    try:
        commit = subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"], capture_output=True, text=True,
                                check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    result = select_physical_set(settings, progress=not args.no_progress, code_commit=commit)
    cal = result.procedure["markov_calibration"]
    print(f"calibration: {len(result.procedure['pool'])} batch(es), {len(result.procedure['heaps'])} heaps, "
          f"Markov {cal['successes']}/{cal['attempts']} successes")
    print(f"{'id':>5} {'role':<9} {'heaps':>5} {'att':>4} {'succ':>4} {'rel':>6} {'jaw att':>7} {'jaw succ':>8}  chosen")
    for c in result.procedure["candidates"]:
        rel = "-" if c["reliability"] is None else f"{c['reliability']:.3f}"
        print(f"{c['object_id']:>5} {c['role']:<9} {c['heaps']:>5} {c['attempts']:>4} {c['successes']:>4} {rel:>6} "
              f"{c['other_attempts']:>7} {c['other_successes']:>8}  {'*' if c['chosen'] else ''}")
    print("chosen (drop order):", " ".join(str(i) for i in result.object_ids),
          "| porous:", " ".join(str(i) for i in sorted(result.porous_ids)))
    if args.out:
        save_physical_set(result, args.out)
        print(f"wrote {args.out}")
    return 0
