"""``sfo-repro train-gqcnn``: re-train the grasp-quality network from scratch.

Labels grasps on ``plain`` heaps of the network's own root seed (uncoded sfo
objects, Dex-Net's robust labels: :mod:`sfo_repro.studies.gqcnn_labels`),
trains one small CNN per gripper kind with torch on the CPU (one thread,
deterministic for ``--seed``: :mod:`sfo_repro.studies.train_gqcnn`), scores
it against the world's outcomes on held-out ``plain`` heaps and on EGAD heaps
(evaluation only), and writes ``gqcnn.npz`` (weights), ``gqcnn.json`` (the
record: dataset size, seeds, held-out AUC, calibration table) and
``gqcnn_report.txt`` into ``--out``. The network is used only with
``--set planner.ranking=gqcnn``; it is not the default planner.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

from sfo_repro.cli import nonnegative_int, positive_int


def register(subparsers) -> None:
    from sfo_repro.studies.gqcnn_labels import GQCNN_HELDOUT_SEED, GQCNN_SEED
    from sfo_repro.studies.train_gqcnn import GqcnnTrainConfig

    d = GqcnnTrainConfig()
    p = subparsers.add_parser(
        "train-gqcnn",
        help="re-train the grasp-quality network (not the default planner; simulator + torch, minutes)",
        description=(
            f"Label every candidate the planner proposes (its 30 best per gripper) at each heap state of N "
            f"'plain' heaps (uncoded sfo objects; root seed {GQCNN_SEED}, no evaluation uses it) as the mean "
            f"success of the world's outcome over 25 perturbations with Dex-Net's robust spreads (grasp 5 mm / "
            f"0.001 rad, object 10 mm / 0.01 rad, friction N(0.5, var 0.1)), positive above 0.5; train one "
            f"small CNN (on the robust fraction, or with --target binary on the label) per gripper kind on 32 x 32 depth crops (torch, CPU, one thread, deterministic for "
            f"--seed); score it against the world's outcomes on held-out plain heaps and EGAD heaps of seed "
            f"{GQCNN_HELDOUT_SEED} (EGAD never enters training); write gqcnn.npz, gqcnn.json and "
            f"gqcnn_report.txt to OUT. Plan with it by '--set planner.ranking=gqcnn' (not the default). "
            f"See environment.md, 'Grasp-quality network (not the default)'."
        ),
    )
    p.add_argument("--heaps", type=positive_int, default=100, metavar="N",
                   help="training heaps, trials 0..N-1 of the training seed (default 100, the shipped weights; ~5.5 s each)")
    p.add_argument("--heldout-heaps", type=nonnegative_int, default=20, metavar="N",
                   help="held-out plain heaps scored (default 20; 0 = none)")
    p.add_argument("--egad-heaps", type=nonnegative_int, default=20, metavar="N",
                   help="EGAD heaps scored, evaluation only (default 20; 0 = none)")
    p.add_argument("--seed", type=nonnegative_int, default=d.seed,
                   help=f"seed of initialisation, batches and augmentation (default {d.seed})")
    p.add_argument("--epochs", type=positive_int, default=d.epochs, help=f"training epochs (default {d.epochs})")
    p.add_argument("--target", choices=("robust", "binary"), default=d.target,
                   help="train on the robust success fraction (default) or on gqcnn's binary label robust > 0.5")
    p.add_argument("--samples", default=None, metavar="DIR",
                   help="keep the labelled grasps here (train.npz, heldout_plain.npz, heldout_egad.npz) and "
                        "reuse those that exist instead of labelling again")
    p.add_argument("--out", default=None,
                   help="output folder (default: the package's sfo_repro/weights/, the shipped weights)")
    p.add_argument("--force", action="store_true", help="overwrite existing weights in OUT")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def _samples(path: Path | None, make):
    from sfo_repro.studies.gqcnn_labels import load_samples, save_samples

    if path is not None and path.exists():
        return load_samples(path)
    data = make()
    if path is not None:
        save_samples(path, data)
    return data


def report_text(record: dict) -> str:
    """The training report as plain text."""
    lines = [f"grasp-quality network, format {record['format']}", ""]
    ds = record["dataset"]
    lines.append(f"training set: {ds['meta']['env']} heaps {ds['meta']['heaps']}, seed {ds['meta']['seed']}, "
                 f"object set {ds['meta']['object_set']}; samples {ds['n_samples']}, robust positives {ds['positive_rate']}")
    lines.append(f"labelling {record.get('label_seconds', float('nan')):.0f} s")
    for kind, r in sorted(record["training"].items()):
        lines.append(f"{kind}: {r['n_train']} train / {r['n_validation']} validation, {r['n_parameters']} parameters, "
                     f"{r['train_seconds']:.0f} s; validation AUC (robust label) network "
                     f"{r.get('validation_auc_robust', float('nan')):.3f}, analytic "
                     f"{r.get('validation_auc_robust_analytic', float('nan')):.3f}; against the world's outcomes "
                     f"network {r.get('validation_auc_world', float('nan')):.3f}, analytic "
                     f"{r.get('validation_auc_world_analytic', float('nan')):.3f}")
    for name, ev in sorted(record.get("evaluation", {}).items()):
        lines.append("")
        lines.append(f"{name} (against the world's outcomes):")
        for kind, e in sorted(ev["scores"].items()):
            lines.append(f"  {kind}: n {e['n']}, world success {e['world_success_rate']:.3f}, AUC network "
                         f"{e['auc_network']:.3f}, analytic {e['auc_analytic']:.3f}")
            if e.get("top_choice"):
                t = e["top_choice"]
                lines.append(f"    world success of each list's top candidate ({t['lists']} lists): network "
                             f"{t['network']:.3f}, analytic {t['analytic']:.3f}, best in hindsight {t['hindsight']:.3f}")
            for g, pg in sorted(e["per_gripper"].items()):
                lines.append(f"    {g}: n {pg['n']}, AUC network {pg['auc_network']:.3f}, analytic {pg['auc_analytic']:.3f}")
            lines.append("    calibration (predicted tenth: n, mean prediction, world success):")
            for b in e["calibration"]:
                if b["n"]:
                    lines.append(f"      [{b['lo']:.1f}, {b['hi']:.1f}): {b['n']}, {b['mean_prediction']:.3f}, "
                                 f"{b['world_success']:.3f}")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:

    from sfo_repro.errors import UserInputError
    from sfo_repro.paths import writable_dir
    from sfo_repro.planner import gqcnn as G
    from sfo_repro.studies import gqcnn_labels as L
    from sfo_repro.studies import train_gqcnn as T

    out = Path(args.out) if args.out is not None else G.weights_dir()
    if out.exists() and not out.is_dir():
        raise UserInputError(f"{out} is not a folder")
    existing = [out / f for f in (G.WEIGHTS_FILE, G.RECORD_FILE) if (out / f).exists()]
    if existing and not args.force:
        raise UserInputError(f"{existing[0]} exists (use --force to overwrite)")
    writable_dir(out)
    cache = Path(args.samples) if args.samples is not None else None
    if cache is not None:
        writable_dir(cache)
    progress = not args.quiet
    t0 = time.perf_counter()
    train_set = _samples(cache / "train.npz" if cache else None,
                         lambda: L.collect(args.heaps, seed=L.GQCNN_SEED, progress=progress))
    if train_set and next(iter(train_set.values())).meta["heaps"] != args.heaps:
        raise UserInputError(f"{cache / 'train.npz'} holds another number of heaps; remove it or pass that --heaps")
    label_s = time.perf_counter() - t0
    config = replace(T.GqcnnTrainConfig(), seed=args.seed, epochs=args.epochs, target=args.target)
    arrays, record = T.train(train_set, config, progress=progress)
    record["label_seconds"] = label_s
    model = G.model_from_arrays(arrays, record)
    evaluation = {}
    for name, env_name, n in (("heldout_plain", "plain", args.heldout_heaps), ("heldout_egad", "egad", args.egad_heaps)):
        if n == 0:
            continue
        data = _samples(cache / f"{name}.npz" if cache else None,
                        lambda env_name=env_name, n=n: L.collect(n, seed=L.GQCNN_HELDOUT_SEED, env_name=env_name,
                                                                 spreads=None, training=False, progress=progress))
        meta = next(iter(data.values())).meta if data else {}
        evaluation[name] = {"meta": meta, "scores": T.score_set(model, data)}
    record["evaluation"] = evaluation
    record["command"] = (f"sfo-repro train-gqcnn --heaps {args.heaps} --heldout-heaps {args.heldout_heaps} "
                         f"--egad-heaps {args.egad_heaps} --seed {args.seed} --epochs {args.epochs} --target {args.target}")
    wpath, rpath = G.save_gqcnn(out, arrays, record)
    text = report_text(record)
    (out / "gqcnn_report.txt").write_text(text)
    print(f"wrote {wpath} ({wpath.stat().st_size / 1024:.0f} KiB), {rpath} and {out / 'gqcnn_report.txt'}",
          file=sys.stderr)
    print(text)
    return 0
