"""``sfo-repro train-learned``: the learned policy's across-heap network
(the study of whether it learns is ``sfo-repro learning-curve``,
:mod:`sfo_repro.cli.learning_curve`).

It runs the learned policy (:mod:`sfo_repro.policies.learned`) through
:mod:`sfo_repro.studies.learned`: training heaps are trials of the study's
own root seed (no evaluation uses it) coded with the evaluation's placement
patches, so the network sees the same coded objects in heaps that no
evaluation ever uses. ``train-learned --from-csv`` instead fits the network
to a lab's attempt logs (:func:`sfo_repro.attempt_log.learned_inputs`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sfo_repro.cli import name_list, positive_int


def register(subparsers) -> None:
    from sfo_repro.studies.learned import CURVE_ENVS, LEARN_SEED, TRAINING_SIZES

    p = subparsers.add_parser(
        "train-learned",
        help="re-train the learned policy's across-heap network per environment (simulator + torch, minutes)",
        description=(
            f"Run the learned policy with its within-heap memory only on N training heaps of each environment "
            f"(trials 0..N-1 of root seed {LEARN_SEED}, no evaluation uses it; coded with the evaluation's "
            f"placement patches, root seed 0), keep every attempt's features and reward, and fit the "
            f"across-heap network (one hidden layer; log-loss of the corrected log-odds; early stopping on "
            f"every fifth heap; torch, CPU, one thread). Writes <ENV>.npz (float32 arrays, no pickle) and "
            f"<ENV>.json (record: heaps, samples, held-out AUC, digest) to OUT. The default OUT holds the "
            f"shipped weights that `--policy learned` uses. See environment.md, 'Learned policy'. "
            f"With --from-csv, nothing is simulated: the network is fit to a lab's attempt logs, the rows that give "
            f"the depth image and the grasp in it (data/physical/README.md, 'Train the learned policy'), one heap "
            f"per trial; one --env names the weights and gives the gripper order, and --out is required."
        ),
    )
    p.add_argument("--env", type=name_list("environment", CURVE_ENVS), default=None, metavar="E[,E...]",
                   help=f"environments (default: {','.join(CURVE_ENVS)}; with --from-csv exactly one)")
    p.add_argument("--heaps", type=positive_int, default=None, metavar="N",
                   help=f"training heaps per environment (default {max(TRAINING_SIZES)}, the shipped weights; "
                        "not with --from-csv, whose heaps are the logs' trials)")
    p.add_argument("--from-csv", default=None, metavar="DIR_OR_FILE",
                   help="train on a lab's attempt logs instead of simulated heaps: a CSV file, or a folder's CSVs "
                        "(not template.csv)")
    p.add_argument("--workers", type=positive_int, default=1, help="worker processes (default 1)")
    p.add_argument("--out", default=None, help="output folder (default: sfo_repro/weights/learned/, the shipped "
                                                 "weights; required with --from-csv)")
    p.add_argument("--force", action="store_true", help="overwrite existing weights in OUT")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run_train)


def run_train(args: argparse.Namespace) -> int:
    from sfo_repro.paths import writable_dir
    from sfo_repro.policies.learned import shipped_dir
    from sfo_repro.studies.learned import (
        CURVE_ENVS,
        TRAINING_SIZES,
        train_env,
        write_weights,
    )

    if args.from_csv is not None:
        return run_train_csv(args)
    envs = list(CURVE_ENVS) if args.env is None else list(args.env)
    heaps = max(TRAINING_SIZES) if args.heaps is None else args.heaps
    out = Path(args.out) if args.out is not None else shipped_dir()
    for env in envs:
        _refuse_existing(out, env, args.force)
    writable_dir(out)
    for env in envs:
        model, _ = train_env(env, heaps, workers=args.workers, progress=not args.quiet,
                             extra={"command": f"sfo-repro train-learned --env {env} --heaps {heaps}"})
        npz, rec = write_weights(model, out)
        r = model.record
        print(f"{env}: {r['samples']} attempts on {r['heaps']} heaps ({r['held_out_samples']} held out), "
              f"step {r['steps_kept']} kept; held-out AUC corrected {r['held_out_auc_corrected']:.3f}, planner "
              f"{r['held_out_auc_planner']:.3f}; wrote {npz} and {rec} (digest {model.digest})")
    return 0


def _refuse_existing(out: Path, env: str, force: bool) -> None:
    """Nothing is overwritten: ``<out>/<env>.npz`` or ``.json`` existing stops the command unless ``force``."""
    from sfo_repro.errors import UserInputError

    for ext in (".npz", ".json"):
        if (out / f"{env}{ext}").exists() and not force:
            raise UserInputError(f"{out / f'{env}{ext}'} exists (use --force to overwrite)")


def run_train_csv(args: argparse.Namespace) -> int:
    """``train-learned --from-csv``: the network fit to a lab's logs (data/physical/README.md)."""
    import hashlib

    from sfo_repro.attempt_log import learned_grippers, learned_inputs, load_logs
    from sfo_repro.environments import get_env
    from sfo_repro.errors import UserInputError
    from sfo_repro.paths import writable_dir
    from sfo_repro.policies.learned import shipped_dir
    from sfo_repro.report.physical import data_files
    from sfo_repro.studies.learned import train_correction, write_weights

    if args.out is None:
        raise UserInputError("--from-csv needs --out FOLDER: weights trained on a lab's logs never replace the "
                             f"shipped ones ({shipped_dir()})")
    out = Path(args.out)
    if out.resolve() == shipped_dir().resolve():
        raise UserInputError(f"--out {out} is the shipped weights' folder; choose another for a lab's weights")
    if args.env is None or len(args.env) != 1:
        raise UserInputError("--from-csv needs exactly one --env (it names the weights and gives the gripper "
                             "order), e.g. --env physical")
    if args.heaps is not None:
        raise UserInputError("--heaps counts simulated training heaps; with --from-csv the heaps are the logs' trials")
    env = args.env[0]
    source = Path(args.from_csv)
    if not source.exists():
        raise UserInputError(f"{source}: no such file or directory")
    files = data_files(source) if source.is_dir() else [source]
    if not files:
        raise UserInputError(f"{source}: the folder holds no attempt-log CSVs")
    _refuse_existing(out, env, args.force)
    log = load_logs(files)
    grippers, grippers_from = learned_grippers(log, get_env(env).gripper_names)
    exp = learned_inputs(log, None, grippers, progress=not args.quiet)
    n_heaps = len(set(exp["trial"].tolist()))
    attempts = int((log["attempt"] > 0).sum())
    extra = {"source": "csv", "grippers_from": grippers_from,
             "csv_files": [{"name": f.name, "sha256": hashlib.sha256(f.read_bytes()).hexdigest()[:16]} for f in files],
             "attempts_without_images": attempts - len(exp["reward"]),
             "command": f"sfo-repro train-learned --from-csv {source} --env {env} --out {out}"}
    model = train_correction(exp, env=env, grippers=grippers, n_heaps=n_heaps, extra=extra)
    writable_dir(out)
    npz, rec = write_weights(model, out)
    r = model.record
    which = f"the {env} environment's" if grippers_from == "env" else "the log's (not the environment's)"
    print(f"{env} from {len(files)} file(s): {r['samples']} attempts with images on {r['heaps']} heaps "
          f"({extra['attempts_without_images']} attempts without images skipped; {r['held_out_samples']} held out), "
          f"step {r['steps_kept']} kept; grippers {', '.join(grippers)} ({which}); held-out AUC corrected "
          f"{r['held_out_auc_corrected']:.3f}, planner {r['held_out_auc_planner']:.3f}; wrote {npz} and {rec} "
          f"(digest {model.digest})")
    return 0
