"""The cache policy's learned object embedding, for inference: crops, the
CNN, the Siamese distance, and the shipped weights.

Crops (:func:`crop_segment`)
----------------------------
A segment's crop is a ``crop_size`` x ``crop_size`` window of the height map
(metres above the floor), centred on the segment's pixel centroid, with two
channels: the segment's silhouette (1 inside, 0 outside) and its height
relative to the segment's mean height, divided by ``height_scale`` (0
outside). Subtracting the mean removes how high the object lies in the heap
(which changes when objects below it are picked) and keeps its shape; the
silhouette keeps its size (the camera is fixed, so pixels are comparable).

Network (:func:`build_network`)
-------------------------------
Three 3x3 conv + ReLU + 2x2 max-pool stages (``channels``), global average
pooling, a linear map to ``embedding_dim`` and L2 normalisation: the
embedding ``e`` of a crop. The Siamese head maps ``|e1 - e2|`` (element-wise)
through one hidden layer to the probability that the two crops show
*different* objects -- the learned distance ``d(e1, e2)`` in (0, 1). Both of
its layers use non-negative weights (softplus of the raw parameters) and a
softplus activation (strictly monotone: no flat region where distinct pairs
tie, as a ReLU would give), so ``d`` never decreases as any component of
``|e1 - e2|`` grows: an unchanged segment is always the closest match to
itself.

Matching (:class:`Matcher`, numpy only)
---------------------------------------
A failure cache holds embeddings. For each segment, the ``k`` cache entries
nearest in Euclidean embedding distance are proposed (kNN), and each proposal
whose learned distance is below ``epsilon`` is a match. ``epsilon`` is fixed
at training time on validation objects (neither trained on nor used for the
reported metrics): the largest value whose false-match rate on validation
pairs of different objects stays within ``TrainConfig.max_false_match``.

Training data and training live in :mod:`sfo_repro.studies.train_embedding`
(they render heaps with the simulator); this module is inference only.

torch is imported only inside the functions that need it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Format of the weights file; bump when the network or crop changes.
WEIGHTS_FORMAT = 1
WEIGHTS_FILE = "embedding.npz"
CONFIG_FILE = "embedding.json"


def weights_dir() -> Path:
    """``sfo_repro/weights/``: the shipped weights (package data)."""
    return Path(__file__).resolve().parent.parent / "weights"


@dataclass(frozen=True)
class EmbeddingSettings:
    """The crop and the network's shape.

    crop_size : pixels (48: the largest sfo objects, 0.15 m, span 40 - 48
        pixels at the camera's 3.1 - 3.9 mm per pixel on the heap).
    height_scale : metres; relative heights are divided by it (5 cm, the
        half-extent of a typical object, so values lie mostly in [-1, 1]).
    channels : conv stages' widths.
    embedding_dim : length of the embedding.
    head_hidden : the Siamese head's hidden width.
    """

    crop_size: int = 48
    height_scale: float = 0.05
    channels: tuple[int, ...] = (16, 32, 64)
    embedding_dim: int = 16
    head_hidden: int = 16


@dataclass(frozen=True)
class TrainConfig:
    """How the embedding is trained (recorded with the weights).

    seed : seeds the object pool, the heaps, batches, augmentation and the
        network's initialisation.
    n_objects : sfo objects in the pool (split by object into train /
        validation / held-out by ``split``).
    views_per_object : heaps are rendered until each object has appeared
        this often on average (``n_heaps = ceil(n_objects * views / 12)``).
    split : fractions of the pool for validation and held-out evaluation.
    min_label_iou : an estimated segment is labelled with the ground-truth
        object it overlaps most when their IoU is at least this.
    epochs : passes over the training objects.
    batch_objects : objects per step (two crops each).
    learning_rate, weight_decay : Adam's.
    temperature : InfoNCE temperature on cosine similarities.
    max_false_match : epsilon is the largest distance threshold whose
        false-match rate on validation negative pairs stays within this (2 %:
        a failure then falsely masks about 0.2 of the 11 other objects of a
        heap for one gripper).
    k : proposals per segment in the kNN search (5: more than the failures
        one object usually collects in a trial).
    """

    seed: int = 0
    n_objects: int = 300
    views_per_object: int = 8
    split: tuple[float, float] = (0.1, 0.2)
    min_label_iou: float = 0.5
    epochs: int = 60
    batch_objects: int = 32
    learning_rate: float = 3e-3
    weight_decay: float = 1e-4
    temperature: float = 0.1
    max_false_match: float = 0.02
    k: int = 5
    settings: EmbeddingSettings = field(default_factory=EmbeddingSettings)


# --------------------------------------------------------------------- crops


def crop_segment(height: np.ndarray, labels: np.ndarray, segment: int,
                 settings: EmbeddingSettings = EmbeddingSettings()) -> np.ndarray:
    """The (2, S, S) float32 crop of one segment (see the module docstring).

    height : (H, W) float metres above the floor (NaN without depth).
    labels : (H, W) int segment ids.  segment : the id to crop.
    Raises ValueError if the segment has no pixel.
    """
    S = settings.crop_size
    mask = labels == segment
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        raise ValueError(f"segment {segment} has no pixel")
    r0 = int(round(rows.mean())) - S // 2
    c0 = int(round(cols.mean())) - S // 2
    H, W = mask.shape
    out = np.zeros((2, S, S), np.float32)
    # window and image overlap
    rs, re = max(r0, 0), min(r0 + S, H)
    cs, ce = max(c0, 0), min(c0 + S, W)
    m = mask[rs:re, cs:ce]
    h = np.nan_to_num(np.asarray(height, np.float64)[rs:re, cs:ce], nan=0.0)
    mean = float(np.nan_to_num(np.asarray(height, np.float64)[mask], nan=0.0).mean())
    out[0, rs - r0:re - r0, cs - c0:ce - c0] = m
    out[1, rs - r0:re - r0, cs - c0:ce - c0] = np.where(m, (h - mean) / settings.height_scale, 0.0)
    return out


def crop_segments(height: np.ndarray, labels: np.ndarray,
                  settings: EmbeddingSettings = EmbeddingSettings()) -> tuple[list[int], np.ndarray]:
    """Crops of every segment: (ids ascending, (n, 2, S, S) float32).

    Equal, bit for bit, to stacking :func:`crop_segment` over the ids, in
    one pass over the image: centres from integer row / column sums (exact
    in float64), each segment's mean height from its pixels in raster order
    (the same pairwise sum as ``height[mask].mean()``), then per-segment
    work only inside its S x S window.
    """
    S = settings.crop_size
    labels = np.asarray(labels)
    on = labels >= 0
    if not on.any():
        return [], np.zeros((0, 2, S, S), np.float32)
    rows, cols = np.nonzero(on)
    lab = labels[on]
    height = np.asarray(height, np.float64)
    order = np.argsort(lab, kind="stable")  # segment by segment, raster order within each
    seg_ids, starts, counts = np.unique(lab[order], return_index=True, return_counts=True)
    n_lab = int(seg_ids[-1]) + 1
    row_sum = np.bincount(lab, weights=rows, minlength=n_lab)
    col_sum = np.bincount(lab, weights=cols, minlength=n_lab)
    h_sorted = np.nan_to_num(height[on][order], nan=0.0)
    H, W = labels.shape
    crops = np.zeros((len(seg_ids), 2, S, S), np.float32)
    for k, (seg, start, n) in enumerate(zip(seg_ids.tolist(), starts.tolist(), counts.tolist())):
        r0 = int(round(row_sum[seg] / n)) - S // 2
        c0 = int(round(col_sum[seg] / n)) - S // 2
        rs, re = max(r0, 0), min(r0 + S, H)
        cs, ce = max(c0, 0), min(c0 + S, W)
        m = labels[rs:re, cs:ce] == seg
        h = np.nan_to_num(height[rs:re, cs:ce], nan=0.0)
        mean = float(h_sorted[start:start + n].mean())
        crops[k, 0, rs - r0:re - r0, cs - c0:ce - c0] = m
        crops[k, 1, rs - r0:re - r0, cs - c0:ce - c0] = np.where(m, (h - mean) / settings.height_scale, 0.0)
    return [int(i) for i in seg_ids], crops


# ------------------------------------------------------------------- network


def build_network(settings: EmbeddingSettings = EmbeddingSettings()):
    """(embedding net, Siamese head) as torch modules (imports torch)."""
    import torch
    from torch import nn

    class EmbeddingNet(nn.Module):
        def __init__(self):
            super().__init__()
            layers, c_in = [], 2
            for c in settings.channels:
                layers += [nn.Conv2d(c_in, c, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2)]
                c_in = c
            self.features = nn.Sequential(*layers)
            self.project = nn.Linear(c_in, settings.embedding_dim)

        def forward(self, x):
            z = self.features(x).mean(dim=(2, 3))
            return nn.functional.normalize(self.project(z), dim=1)

    class SiameseHead(nn.Module):
        """Logit of "different objects" from |e1 - e2|, monotone non-decreasing."""

        def __init__(self):
            super().__init__()
            self.w1 = nn.Parameter(torch.randn(settings.head_hidden, settings.embedding_dim) * 0.5)
            self.b1 = nn.Parameter(torch.zeros(settings.head_hidden))
            # softplus(-3) ~ 0.05: the initial logit is near 0 (distance ~ 0.5), not saturated
            self.w2 = nn.Parameter(torch.randn(settings.head_hidden) * 0.1 - 3.0)
            self.b2 = nn.Parameter(torch.zeros(()))

        def forward(self, diff):
            f = nn.functional.softplus
            h = f(diff @ f(self.w1).T + self.b1)
            return h @ f(self.w2) + self.b2

    return EmbeddingNet(), SiameseHead()


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x)


@dataclass(frozen=True, eq=False)
class Matcher:
    """The learned distance and the kNN proposals, in numpy (no torch).

    w1 : (hidden, D), b1 : (hidden,), w2 : (hidden,), b2 : float -- the
    Siamese head's raw parameters.  epsilon : match threshold on the
    distance.  k : proposals per query.
    """

    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: float
    epsilon: float
    k: int

    def _from_diff(self, diff: np.ndarray) -> np.ndarray:
        h = _softplus(diff @ _softplus(self.w1).T + self.b1)
        logit = h @ _softplus(self.w2) + self.b2
        return 1.0 / (1.0 + np.exp(-logit))

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(n, m) learned distances in (0, 1) between (n, D) and (m, D) embeddings."""
        a = np.asarray(a, np.float64).reshape(-1, self.w1.shape[1])
        b = np.asarray(b, np.float64).reshape(-1, self.w1.shape[1])
        return self._from_diff(np.abs(a[:, None, :] - b[None, :, :]))

    def pair_distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(n,) learned distances between the rows of two (n, D) arrays."""
        a = np.asarray(a, np.float64).reshape(-1, self.w1.shape[1])
        b = np.asarray(b, np.float64).reshape(-1, self.w1.shape[1])
        return self._from_diff(np.abs(a - b))

    def matches(self, queries: np.ndarray, cache: np.ndarray) -> list[list[int]]:
        """Per query, the cache rows matched: the ``k`` nearest in Euclidean
        embedding distance (ties by row order), kept if their learned
        distance is below ``epsilon``.

        queries : (n, D).  cache : (m, D).  Returns n lists of row indices.
        """
        queries = np.asarray(queries, np.float64).reshape(-1, self.w1.shape[1])
        cache = np.asarray(cache, np.float64).reshape(-1, self.w1.shape[1])
        if len(cache) == 0:
            return [[] for _ in range(len(queries))]
        e2 = np.sum((queries[:, None, :] - cache[None, :, :]) ** 2, axis=-1)
        near = np.argsort(e2, axis=1, kind="stable")[:, : self.k]
        out = []
        for qi, rows in enumerate(near):
            d = self.distance(queries[qi], cache[rows])[0]
            out.append([int(r) for r, di in zip(rows, d) if di < self.epsilon])
        return out


def _max_pool_2(x):
    """``max_pool2d(x, 2)`` as the maximum of the four strided sub-grids:
    the same values (a maximum is exact), about 3x faster on CPU for the
    small batches of one view."""
    import torch

    H, W = x.shape[2] // 2 * 2, x.shape[3] // 2 * 2
    return torch.maximum(torch.maximum(x[:, :, 0:H:2, 0:W:2], x[:, :, 0:H:2, 1:W:2]),
                         torch.maximum(x[:, :, 1:H:2, 0:W:2], x[:, :, 1:H:2, 1:W:2]))


def _fast_convs(net) -> list | None:
    """The convolutions of ``net`` when its features are (Conv2d, ReLU,
    MaxPool2d(2)) stages, as :func:`build_network` makes them; else None."""
    from torch import nn

    layers = list(net.features)
    stages = [layers[i:i + 3] for i in range(0, len(layers), 3)]
    if len(layers) % 3 or not all(
            isinstance(c, nn.Conv2d) and isinstance(r, nn.ReLU) and isinstance(m, nn.MaxPool2d)
            and m.kernel_size in (2, (2, 2)) and m.stride in (2, (2, 2)) and m.padding in (0, (0, 0))
            and m.dilation in (1, (1, 1)) and not m.ceil_mode
            for c, r, m in stages):
        return None
    return [c for c, _, _ in stages]


def _forward(net, x):
    """``net(x)`` for :func:`build_network`'s embedding net, bit for bit, in
    less time: each stage pools before its ReLU (ReLU is monotone, so
    ``relu(max(.)) == max(relu(.))`` exactly) with :func:`_max_pool_2`.
    Falls back to ``net(x)`` for any other layer layout."""
    import torch
    from torch import nn

    convs = _fast_convs(net)
    if convs is None:
        return net(x)
    for conv in convs:
        x = torch.relu_(_max_pool_2(conv(x)).contiguous())
    return nn.functional.normalize(net.project(x.mean(dim=(2, 3))), dim=1)


class Embedder:
    """The trained embedding network (torch, CPU, eval mode)."""

    def __init__(self, net, settings: EmbeddingSettings):
        self.net = net
        self.settings = settings

    def embed(self, crops: np.ndarray) -> np.ndarray:
        """(n, 2, S, S) crops -> (n, D) float32 unit embeddings."""
        import torch

        crops = np.asarray(crops, np.float32)
        if len(crops) == 0:
            return np.zeros((0, self.settings.embedding_dim), np.float32)
        with torch.inference_mode():
            return _forward(self.net, torch.from_numpy(crops)).numpy().astype(np.float32)

    def embed_segments(self, height: np.ndarray, labels: np.ndarray) -> dict[int, np.ndarray]:
        """Segment id -> (D,) embedding, for every segment of ``labels``."""
        ids, crops = crop_segments(height, labels, self.settings)
        return dict(zip(ids, self.embed(crops)))


# ------------------------------------------------------------ save and load


def _state_arrays(net, head) -> dict[str, np.ndarray]:
    arrays = {f"net.{k}": v.detach().numpy().copy() for k, v in net.state_dict().items()}
    arrays.update({f"head.{k}": v.detach().numpy().copy() for k, v in head.state_dict().items()})
    return arrays


def save_weights(out_dir: Path, arrays: dict[str, np.ndarray], record: dict) -> tuple[Path, Path]:
    """Write ``embedding.npz`` (float32 arrays) and ``embedding.json``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    wpath, cpath = out_dir / WEIGHTS_FILE, out_dir / CONFIG_FILE
    np.savez_compressed(wpath, **{k: np.asarray(v, np.float32) for k, v in arrays.items()})
    cpath.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return wpath, cpath


def _settings_from(record: dict) -> EmbeddingSettings:
    s = dict(record["config"]["settings"])
    s["channels"] = tuple(s["channels"])
    return EmbeddingSettings(**s)


def load_train_config(directory: Path | None = None) -> TrainConfig:
    """The :class:`TrainConfig` the shipped (or ``directory``'s) weights were
    trained with, read back from ``embedding.json`` (lists become tuples), so
    that their held-out objects can be found again."""
    from dataclasses import replace

    directory = weights_dir() if directory is None else Path(directory)
    record = json.loads((directory / CONFIG_FILE).read_text())
    fields = {k: (tuple(v) if isinstance(v, list) else v) for k, v in record["config"].items() if k != "settings"}
    return replace(TrainConfig(), **fields, settings=_settings_from(record))


def load_matcher(directory: Path | None = None) -> Matcher:
    """The shipped (or ``directory``'s) Siamese head and epsilon, k; numpy only."""
    directory = weights_dir() if directory is None else Path(directory)
    record = json.loads((directory / CONFIG_FILE).read_text())
    with np.load(directory / WEIGHTS_FILE) as z:
        return Matcher(w1=z["head.w1"].astype(np.float64), b1=z["head.b1"].astype(np.float64),
                       w2=z["head.w2"].astype(np.float64), b2=float(z["head.b2"]),
                       epsilon=float(record["epsilon"]), k=int(record["config"]["k"]))


def load_embedder(directory: Path | None = None) -> Embedder:
    """The shipped (or ``directory``'s) embedding network (imports torch).

    Sets torch to one intra-op thread: the runner parallelises over
    processes, and on the 2-core project machine embedding the 34 segments of
    a 12-object heap took 27 ms on one thread, 190 ms on two (contention).
    """
    import torch

    torch.set_num_threads(1)

    directory = weights_dir() if directory is None else Path(directory)
    record = json.loads((directory / CONFIG_FILE).read_text())
    if record.get("format") != WEIGHTS_FORMAT:
        raise ValueError(f"{directory / CONFIG_FILE}: weights format {record.get('format')}, expected {WEIGHTS_FORMAT}")
    settings = _settings_from(record)
    net, _ = build_network(settings)
    with np.load(directory / WEIGHTS_FILE) as z:
        state = {k[4:]: torch.from_numpy(z[k].copy()) for k in z.files if k.startswith("net.")}
    net.load_state_dict(state)
    net.eval()
    return Embedder(net, settings)


_DEFAULT: dict[str, object] = {}


def default_embedder() -> Embedder:
    """The shipped embedder, loaded once per process."""
    if "embedder" not in _DEFAULT:
        _DEFAULT["embedder"] = load_embedder()
    return _DEFAULT["embedder"]


def default_matcher() -> Matcher:
    """The shipped matcher, loaded once per process."""
    if "matcher" not in _DEFAULT:
        _DEFAULT["matcher"] = load_matcher()
    return _DEFAULT["matcher"]


def weights_digest(directory: Path | None = None) -> str:
    """SHA-256 (hex, 16 characters) of the weights and their record: a run
    made with estimated perception depends on it, so a run directory should
    record it next to its configuration."""
    import hashlib

    directory = weights_dir() if directory is None else Path(directory)
    h = hashlib.sha256()
    for name in (WEIGHTS_FILE, CONFIG_FILE):
        h.update((directory / name).read_bytes())
    return h.hexdigest()[:16]
