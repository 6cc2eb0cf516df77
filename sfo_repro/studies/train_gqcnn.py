"""Training the grasp-quality network (:mod:`sfo_repro.planner.gqcnn`) on the
robust labels of :mod:`sfo_repro.studies.gqcnn_labels`, and scoring it.

Training (:func:`train_kind`)
-----------------------------
One network per gripper kind (suction; parallel jaw with the opening as an
input), binary cross-entropy against the robust success fraction (a soft
label; ``target = "binary"`` trains on "robust success > 0.5" as gqcnn's
``classification`` mode does, see :class:`GqcnnTrainConfig` for why that is
not the default), Adam
(learning rate 1e-3, weight decay 1e-4), batches of 64 (gqcnn's
``train_batch_size``), ``epochs`` passes. CPU, one thread,
``torch.use_deterministic_algorithms(True)``, initialisation and batches from
``seed``: the same seed and data give the same weights, bit for bit.

Augmentation: the crops' symmetries for both kinds (suction: the 8 turns and
flips of the square, the cup being round; jaw: flips along and across the
closing axis, the jaw being symmetric), and for suction only gqcnn's image
noise (``gqcnn/training/tf/trainer_tf.py`` with the Dex-Net 2.0 training
config; the Dex-Net 4.0 parallel-jaw config switches it off, and so do we for
the jaw):

* a multiplicative Gamma(shape 1000, scale 1/1000) per image on the absolute
  depth, which scales the relative crop and the grasp depth alike;
* with probability 0.5, Gaussian noise of sigma 5 mm drawn on a grid 4 x
  coarser (8 x 8) and upsampled to 32 x 32 by cubic interpolation.

Scoring (:func:`weighted_auc`, :func:`calibration_table`)
---------------------------------------------------------
Held-out AUC is measured against the *world's* outcomes (each sample's
``world_draws`` executions with the world's execution noise: a success
counts as a positive, a failure as a negative, with the sample's score), for
the network's probability and for the planner's analytic quality, per kind,
on ``plain`` heaps of :data:`~sfo_repro.studies.gqcnn_labels.GQCNN_HELDOUT_SEED`
and on EGAD heaps of that seed (EGAD only ever for evaluation). The
calibration table bins the network's probability (tenths) against the
world's success rate.

torch is imported only inside the functions that need it.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np

from sfo_repro.planner.gqcnn import GQCNN_FORMAT, SCALARS, GqcnnSettings, model_from_arrays
from sfo_repro.sim.settings import RobotSettings


@dataclass(frozen=True)
class GqcnnTrainConfig:
    """How the networks are trained (recorded with the weights).

    seed : initialisation, batch order and augmentation.
    epochs, batch_size, learning_rate, weight_decay : the optimiser's.
    gamma_shape : the multiplicative noise's Gamma shape (scale = 1 / shape).
    gp_rate, gp_sigma, gp_factor : probability, metres and coarsening of the
        correlated noise (suction only).
    validation_fraction : the last heaps (by trial) of the training set kept
        out of training to report the robust-label AUC.
    target : ``"robust"`` (default): binary cross-entropy against the robust
        success fraction itself (a soft label); ``"binary"``: against the
        thresholded label (robust > 0.5), gqcnn's classification mode. Why
        not gqcnn's: under Dex-Net's spreads almost no jaw candidate reaches
        0.5 (none of a first 60-heap set, largest 0.44, median 0.04; 2 of
        3256 in the shipped 100-heap set), so the binary
        jaw labels are all negative and the jaw network learns a constant,
        although the robust fraction predicts the world's outcome well (AUC
        0.82 for the jaw, 0.89 for suction, on the training heaps).
    """

    seed: int = 0
    epochs: int = 25
    batch_size: int = 64
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    # gqcnn's image noise: the same published constants as the world's depth-noise model (one source)
    gamma_shape: float = RobotSettings.depth_noise_gamma_shape
    gp_rate: float = RobotSettings.depth_noise_gp_rate
    gp_sigma: float = RobotSettings.depth_noise_gp_sigma
    gp_factor: int = int(RobotSettings.depth_noise_gp_scaling)
    validation_fraction: float = 0.15
    target: str = "robust"


def build_network(settings: GqcnnSettings, n_scalars: int):
    """The torch module whose state :func:`sfo_repro.planner.gqcnn.forward`
    reads (names ``conv0..2``, ``image``, ``scalar``, ``joint``, ``out``)."""
    import torch
    from torch import nn

    class Gqcnn(nn.Module):
        def __init__(self):
            super().__init__()
            c_in = 1
            for i, (c, k) in enumerate(zip(settings.channels, settings.kernels)):
                setattr(self, f"conv{i}", nn.Conv2d(c_in, c, k, padding=k // 2))
                c_in = c
            side = settings.crop_size // 8
            self.image = nn.Linear(c_in * side * side, settings.hidden)
            self.scalar = nn.Linear(n_scalars, settings.scalar_hidden)
            self.joint = nn.Linear(settings.hidden + settings.scalar_hidden, settings.hidden)
            self.out = nn.Linear(settings.hidden, 1)

        def forward(self, x, s):
            for i in range(3):
                x = nn.functional.max_pool2d(torch.relu(getattr(self, f"conv{i}")(x)), 2)
            h = torch.relu(self.image(x.flatten(1)))
            hs = torch.relu(self.scalar(s))
            return self.out(torch.relu(self.joint(torch.cat([h, hs], dim=1))))[:, 0]

    return Gqcnn()


def _cubic_upsampler(coarse: int, fine: int) -> np.ndarray:
    """(fine, coarse) matrix: cubic-spline upsampling of one axis
    (:func:`scipy.ndimage.zoom`, order 3, applied to unit vectors)."""
    from scipy import ndimage

    eye = np.eye(coarse)
    return np.stack([ndimage.zoom(eye[i], fine / coarse, order=3, mode="nearest") for i in range(coarse)], axis=1)


def augment(crops: np.ndarray, scalars: np.ndarray, kind: str, config: GqcnnTrainConfig, settings: GqcnnSettings,
            rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One augmented copy of a batch (see the module docstring); raw scalars."""
    x = crops.copy()
    s = scalars.copy()
    n = len(x)
    if kind == "suction":
        turns = rng.integers(0, 4, n)
        for t in range(1, 4):
            sel = turns == t
            x[sel] = np.rot90(x[sel], k=t, axes=(2, 3))
    flip_r = rng.integers(0, 2, n).astype(bool)
    flip_c = rng.integers(0, 2, n).astype(bool)
    x[flip_r] = x[flip_r, :, ::-1, :]
    x[flip_c] = x[flip_c, :, :, ::-1]
    if kind == "suction":
        g = rng.gamma(config.gamma_shape, 1.0 / config.gamma_shape, n)
        x = x * g[:, None, None, None]
        s[:, 0] = s[:, 0] * g  # the grasp depth scales with the image
        S = settings.crop_size
        c = S // config.gp_factor
        up = _cubic_upsampler(c, S)
        use = rng.random(n) < config.gp_rate
        noise = rng.normal(0.0, config.gp_sigma, (n, c, c))
        field = np.einsum("ik,nkl,jl->nij", up, noise, up) / settings.depth_scale
        x[use, 0] += field[use]
        x = np.clip(x, -settings.clip, settings.clip)
    return np.ascontiguousarray(x, np.float32), s


def weighted_auc(score: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> float:
    """AUC of ``score`` where sample i counts ``pos[i]`` times as a positive
    and ``neg[i]`` times as a negative (ties count half): the probability that
    a random positive outscores a random negative."""
    score = np.asarray(score, np.float64)
    pos = np.asarray(pos, np.float64)
    neg = np.asarray(neg, np.float64)
    P, N = pos.sum(), neg.sum()
    if P == 0 or N == 0:
        return float("nan")
    order = np.argsort(score, kind="stable")
    s, p, q = score[order], pos[order], neg[order]
    uniq, start = np.unique(s, return_index=True)
    p_tie = np.add.reduceat(p, start)
    n_tie = np.add.reduceat(q, start)
    n_below = np.cumsum(n_tie) - n_tie
    return float(((n_below + 0.5 * n_tie) * p_tie).sum() / (P * N))


def calibration_table(prob: np.ndarray, successes: np.ndarray, draws: int) -> list[dict]:
    """Per tenth of predicted probability: count, mean prediction, the
    world's success rate over the draws."""
    idx = np.clip((np.asarray(prob) * 10).astype(int), 0, 9)
    out = []
    for b in range(10):
        m = idx == b
        out.append({"lo": b / 10, "hi": (b + 1) / 10, "n": int(m.sum()),
                    "mean_prediction": float(prob[m].mean()) if m.any() else None,
                    "world_success": float(successes[m].sum() / (draws * m.sum())) if m.any() else None})
    return out


def _split(samples, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    heaps = np.unique(samples.heap)
    n_val = int(round(fraction * len(heaps)))
    val_heaps = heaps[len(heaps) - n_val:] if n_val else heaps[:0]
    val = np.isin(samples.heap, val_heaps)
    return np.flatnonzero(~val), np.flatnonzero(val)


def train_kind(samples, kind: str, config: GqcnnTrainConfig = GqcnnTrainConfig(),
               settings: GqcnnSettings = GqcnnSettings(), progress: bool = True) -> tuple[dict[str, np.ndarray], dict]:
    """Train one kind's network on ``samples`` (a
    :class:`~sfo_repro.studies.gqcnn_labels.GraspSamples`); returns (arrays
    named ``<kind>.<param>`` plus the scalars' mean and spread, record)."""
    import torch
    from sfo_repro.progress import tqdm

    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(config.seed)
    rng = np.random.default_rng([config.seed, len(kind)])
    tr, va = _split(samples, config.validation_fraction)
    if len(tr) == 0:
        raise ValueError(f"no {kind} training samples")
    if config.target not in ("robust", "binary"):
        raise ValueError(f"target must be 'robust' or 'binary', got {config.target!r}")
    y = (samples.robust if config.target == "robust" else samples.label).astype(np.float32)
    mean = samples.scalars[tr].mean(axis=0)
    std = samples.scalars[tr].std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    net = build_network(settings, len(SCALARS[kind]))
    opt = torch.optim.Adam(net.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    losses = []
    t0 = time.perf_counter()
    bar = tqdm(range(config.epochs), desc=f"training {kind} network", unit="epoch", disable=not progress)
    for _ in bar:
        perm = rng.permutation(tr)
        total = 0.0
        for b in range(0, len(perm), config.batch_size):
            rows = perm[b:b + config.batch_size]
            x, s = augment(samples.crops[rows], samples.scalars[rows], kind, config, settings, rng)
            z = ((s - mean) / std).astype(np.float32)
            logit = net(torch.from_numpy(x), torch.from_numpy(z))
            loss = torch.nn.functional.binary_cross_entropy_with_logits(logit, torch.from_numpy(y[rows]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(rows)
        losses.append(total / len(tr))
        bar.set_postfix(loss=f"{losses[-1]:.4f}")
    seconds = time.perf_counter() - t0
    net.eval()
    arrays = {f"{kind}.{k}": v.detach().numpy().copy() for k, v in net.state_dict().items()}
    arrays[f"{kind}.scalar_mean"] = mean.astype(np.float32)
    arrays[f"{kind}.scalar_std"] = std.astype(np.float32)
    record = {"n_train": int(len(tr)), "n_validation": int(len(va)),
              "train_positive_rate": float(samples.label[tr].mean()), "train_mean_target": float(y[tr].mean()),
              "loss_per_epoch": losses, "train_seconds": seconds,
              "n_parameters": int(sum(v.size for k, v in arrays.items() if "scalar_" not in k))}
    if len(va):
        model = model_from_arrays(arrays, {"settings": asdict(settings)})
        p = model.probability(kind, samples.crops[va], samples.scalars[va])
        lab = samples.label[va]
        record["validation_auc_robust"] = weighted_auc(p, lab, ~lab)
        record["validation_auc_robust_analytic"] = weighted_auc(samples.analytic[va], lab, ~lab)
        w = samples.world_successes[va]
        draws = int(samples.meta["world_draws"])
        record["validation_auc_world"] = weighted_auc(p, w, draws - w)
        record["validation_auc_world_analytic"] = weighted_auc(samples.analytic[va], w, draws - w)
    return arrays, record


def top_choice(s, p: np.ndarray, draws: int) -> dict | None:
    """The world's success rate of the candidate each ranking would execute:
    per (heap, state, gripper) list, the network's most probable candidate
    against the analytic best (the list's first) and the best in hindsight;
    ``None`` when the samples carry no state."""
    if (s.state < 0).any():
        return None
    net, ana, best, n = 0.0, 0.0, 0.0, 0
    key = np.stack([s.heap, s.state, np.unique(s.gripper, return_inverse=True)[1]], axis=1)
    _, group = np.unique(key, axis=0, return_inverse=True)
    rate = s.world_successes / draws
    for gidx in range(group.max() + 1 if len(group) else 0):
        rows = np.flatnonzero(group == gidx)
        net += rate[rows[np.argmax(p[rows])]]
        ana += rate[rows[np.argmax(s.analytic[rows])]]
        best += rate[rows].max()
        n += 1
    return {"lists": n, "network": net / max(n, 1), "analytic": ana / max(n, 1), "hindsight": best / max(n, 1)}


def score_set(model, samples: dict, meta_draws: int | None = None) -> dict:
    """Per kind: held-out AUC of the network and of the analytic quality
    against the world's outcomes, counts, and the calibration table."""
    out = {}
    for kind, s in sorted(samples.items()):
        if kind not in model.params or len(s) == 0:
            continue
        draws = int(s.meta["world_draws"]) if meta_draws is None else meta_draws
        p = model.probability(kind, s.crops, s.scalars)
        pos, neg = s.world_successes, draws - s.world_successes
        per_gripper = {}
        for name in sorted(set(s.gripper.tolist())):
            m = s.gripper == name
            per_gripper[name] = {"n": int(m.sum()), "auc_network": weighted_auc(p[m], pos[m], neg[m]),
                                 "auc_analytic": weighted_auc(s.analytic[m], pos[m], neg[m])}
        top = top_choice(s, p, draws)
        out[kind] = {"n": int(len(s)), "world_success_rate": float(pos.sum() / (draws * len(s))), "top_choice": top,
                     "auc_network": weighted_auc(p, pos, neg), "auc_analytic": weighted_auc(s.analytic, pos, neg),
                     "per_gripper": per_gripper, "calibration": calibration_table(p, s.world_successes, draws)}
    return out


def train(samples: dict, config: GqcnnTrainConfig = GqcnnTrainConfig(), settings: GqcnnSettings = GqcnnSettings(),
          progress: bool = True) -> tuple[dict[str, np.ndarray], dict]:
    """Both kinds' networks; returns (arrays, record without evaluation sets)."""
    import torch

    arrays, per_kind = {}, {}
    for kind in sorted(samples):
        a, r = train_kind(samples[kind], kind, config, settings, progress)
        arrays.update(a)
        per_kind[kind] = r
    meta = next(iter(samples.values())).meta
    record = {"format": GQCNN_FORMAT, "settings": asdict(settings), "train_config": asdict(config),
              "dataset": {"meta": meta, "n_samples": {k: int(len(v)) for k, v in samples.items()},
                          "positive_rate": {k: float(v.label.mean()) for k, v in samples.items()}},
              "training": per_kind, "torch_version": torch.__version__}
    return arrays, record
