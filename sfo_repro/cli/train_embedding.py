"""``sfo-repro train-embedding``: train the cache policy's object embedding.

Renders heaps of sfo objects with the simulator (one process), cuts the
estimated segments' depth crops, trains the CNN and its Siamese head with
torch on the CPU (one thread, deterministic for ``--seed``), and writes
``embedding.npz`` (weights) and ``embedding.json`` (training config, epsilon,
held-out metrics) into ``--out`` -- by default the package's
``sfo_repro/weights/``, the weights the estimated perception ships with.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from sfo_repro.cli import positive_int, nonnegative_int
from sfo_repro.errors import UserInputError
from sfo_repro.paths import writable_dir


def register(subparsers) -> None:
    from sfo_repro.perception.embedding import TrainConfig

    d = TrainConfig()
    p = subparsers.add_parser(
        "train-embedding",
        help="train the cache policy's depth-crop embedding (torch, CPU, minutes)",
        description=(
            "Render heaps of N sfo objects with the simulator, segment them from depth alone, "
            "train a small CNN embedding and Siamese distance on the segments' depth crops "
            "(the same object in different heaps = positive pairs; objects held out for "
            "evaluation), and write the weights, training config and metrics to OUT. "
            "Deterministic for a seed."
        ),
    )
    p.add_argument("--seed", type=nonnegative_int, default=d.seed, help=f"seed of everything (default {d.seed})")
    p.add_argument("--objects", type=positive_int, default=d.n_objects,
                   help=f"sfo objects in the pool, split into train/validation/held-out (default {d.n_objects})")
    p.add_argument("--epochs", type=positive_int, default=d.epochs, help=f"training epochs (default {d.epochs})")
    p.add_argument("--views", type=positive_int, default=d.views_per_object,
                   help=f"heaps per object on average (default {d.views_per_object})")
    p.add_argument("--out", default=None,
                   help="output folder (default: the package's sfo_repro/weights/, the shipped weights)")
    p.add_argument("--force", action="store_true", help="overwrite existing weights in OUT")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from sfo_repro.environments import HEAP_SIZE
    from sfo_repro.perception import embedding as E
    from sfo_repro.studies import train_embedding as T

    out = Path(args.out) if args.out is not None else E.weights_dir()
    if out.exists() and not out.is_dir():
        raise UserInputError(f"{out} is not a folder")
    existing = [out / f for f in (E.WEIGHTS_FILE, E.CONFIG_FILE) if (out / f).exists()]
    if existing and not args.force:
        raise UserInputError(f"{existing[0]} exists (use --force to overwrite)")
    if args.objects < HEAP_SIZE:
        raise UserInputError(f"--objects must be >= {HEAP_SIZE} (one heap), got {args.objects}")
    writable_dir(out)
    config = replace(E.TrainConfig(), seed=args.seed, n_objects=args.objects, epochs=args.epochs,
                     views_per_object=args.views)
    t0 = time.perf_counter()
    data = T.render_dataset(config, progress=not args.quiet)
    render_s = time.perf_counter() - t0
    arrays, record = T.train(data, config, progress=not args.quiet)
    record["render_seconds"] = render_s
    record["command"] = (f"sfo-repro train-embedding --seed {args.seed} --objects {args.objects} "
                         f"--epochs {args.epochs} --views {args.views}")
    wpath, cpath = E.save_weights(out, arrays, record)
    held = record["metrics"].get("held_out", {})
    print(f"wrote {wpath} ({wpath.stat().st_size / 1024:.0f} KiB) and {cpath}", file=sys.stderr)
    print(json.dumps({"epsilon": record["epsilon"], "held_out": held, "segmentation": record["segmentation"],
                      "render_seconds": round(render_s, 1), "train_seconds": round(record["train_seconds"], 1)},
                     indent=1))
    return 0
