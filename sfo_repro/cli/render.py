"""``sfo-repro render``: one simulated heap as a PNG (depth | segmentation).

The heap is trial 0 of a run with root seed ``--seed``: objects chosen from
the ``"heap/objects"`` stream, drop poses from ``"heap"``, coding from
``"coding"`` (:func:`sfo_repro.rng.trial_rng`), placement patches from the
root seed -- the same streams the runner uses for its trial 0. If the planner
is available, its best grasp candidates are drawn on the depth image.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from sfo_repro.cli import nonnegative_int
from sfo_repro.errors import UserInputError

#: Candidates drawn per gripper (the best ones).
N_CANDIDATES_SHOWN = 10


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "render",
        help="render one simulated heap (depth and segmentation) to a PNG",
        description=(
            "Generate one heap of ENV with root seed SEED (the runner's trial 0), render the "
            "overhead depth image and the ground-truth segmentation side by side, draw the "
            "planner's best grasp candidates if the planner is available, and save a PNG."
        ),
    )
    p.add_argument("--env", required=True, help="environment name (type, placement, both, egad, physical, plain)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="root seed of the heap (integer >= 0; default 0)")
    p.add_argument("--out", required=True, help="output PNG file")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.set_defaults(func=run)


def _check_out(path: Path, force: bool) -> None:
    if path.exists() and not force:
        raise UserInputError(f"{path} exists (use --force to overwrite)")
    if path.exists() and path.is_dir():
        raise UserInputError(f"{path} is a directory")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise UserInputError(f"cannot write {path}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise UserInputError(f"cannot write {path}: permission denied")


def run(args: argparse.Namespace) -> int:
    from sfo_repro.environments import get_env

    env = get_env(args.env)
    if args.seed < 0:
        raise UserInputError(f"--seed must be >= 0, got {args.seed}")
    out = Path(args.out)
    _check_out(out, args.force)

    try:
        from sfo_repro.objects.sets import load_object_set
    except ModuleNotFoundError as exc:
        raise UserInputError(f"object sets are not available ({exc.name} is missing)") from None

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from sfo_repro.rng import trial_rng
    from sfo_repro.sim import Simulator, choose_objects, generate_heap

    object_set = load_object_set(env.object_set)
    with Simulator() as sim:
        ids = choose_objects(env, len(object_set), trial_rng(args.seed, 0, "heap/objects"))
        heap = generate_heap(
            sim, env, object_set.objects, ids, trial_rng(args.seed, 0, "heap"),
            coding_rng=trial_rng(args.seed, 0, "coding"), root_seed=args.seed,
        )
        obs = sim.observe(trial_rng(args.seed, 0, "render/depth"))

    candidates, note = {}, ""
    try:
        from sfo_repro.planner import plan_grasps
    except ImportError:
        note = "planner not available: no grasp candidates drawn"
    else:
        candidates = plan_grasps(obs, env.grippers, trial_rng(args.seed, 0, "render/plan"), segments=obs.segmentation)

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    im = axes[0].imshow(obs.depth, cmap="viridis")
    fig.colorbar(im, ax=axes[0], label="depth (m)", shrink=0.8)
    markers, colors = "ox^s", ("red", "orange", "white", "magenta")
    for k, (name, grasps) in enumerate(candidates.items()):
        shown = sorted(grasps, key=lambda g: -g.quality)[:N_CANDIDATES_SHOWN]
        if shown:
            rows, cols = zip(*(g.pixel for g in shown))
            axes[0].scatter(cols, rows, marker=markers[k % len(markers)], s=30, color=colors[k % len(colors)], label=name)
    if any(candidates.values()):
        axes[0].legend(loc="lower right", fontsize=7)
    axes[0].set_title("depth" + (" + best grasps" if any(candidates.values()) else ""))
    seg = np.ma.masked_less(obs.segmentation, 0)
    axes[1].imshow(seg, cmap="tab20", vmin=0, vmax=19, interpolation="nearest")
    axes[1].set_title(f"segmentation ({heap.n_objects} objects)")
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    left = f", left out {list(heap.left_out)}" if heap.left_out else ""
    fig.suptitle(f"env {env.name}, seed {args.seed}: objects {list(heap.object_ids)}{left}", fontsize=8)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    print(f"wrote {out}" + (f" ({note})" if note else ""), file=sys.stderr)
    return 0
