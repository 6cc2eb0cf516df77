"""Depth-only segmentation: Euclidean clustering of the observed point cloud.

Connected components of the 4-neighbour pixel graph whose 3-D point distance
is below ``neighbour_distance``; segments under ``min_pixels`` are dropped and
their pixels absorbed by the nearest labelled neighbour. Used by the
estimated perception (:mod:`sfo_repro.perception.estimated`) and by the
embedding's training data (:mod:`sfo_repro.studies.train_embedding`), which labels its segments against the truth with :func:`label_segments`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components

from sfo_repro.planner import PlannerSettings, prepare
from sfo_repro.records import Observation


@dataclass(frozen=True)
class SegmentationSettings:
    """Euclidean clustering of the organised point cloud.

    neighbour_distance : metres; two 4-neighbouring object pixels belong to
        one segment when their world points are closer than this. The
        camera's pixels lie 3.1 - 3.9 mm apart on the heap, so a surface
        sloping up to about 55 - 65 deg stays connected, while a step of more
        than about 6 mm between a top object and the one below splits them.
        7 mm gave the best mean IoU against the simulator's ground truth over
        15 rendered 12-object heaps (4 / 5 / 6 / 7 / 8 / 10 mm: 0.54 / 0.72 /
        0.74 / 0.76 / 0.73 / 0.68, before fragment absorption).
    min_pixels : segments with fewer pixels are dropped (slivers between
        objects, single-pixel spikes): a 20 mm suction cup covers about 25.
    absorb_passes : dropped pixels then join their 3-D nearest labelled
        4-neighbour, growing this many pixels deep (3: the steep sides seen
        obliquely near the image border are 1 - 3 pixels wide); pixels
        farther inside a dropped fragment stay -1.
    """

    neighbour_distance: float = 0.007
    min_pixels: int = 10
    absorb_passes: int = 3



def segment_depth(obs: Observation, settings: SegmentationSettings = SegmentationSettings(),
                  planner: PlannerSettings = PlannerSettings()) -> np.ndarray:
    """Segment the depth image by Euclidean clustering.

    obs : only ``depth``, ``intrinsics`` and ``camera_pose`` are read.
    Returns (H, W) int64 labels ``0 .. n-1`` numbered in raster order of each
    segment's first pixel, ``-1`` for non-object pixels and dropped slivers.
    """
    scene = prepare(obs, planner)
    return cluster_points(scene.points, scene.object, settings)


def cluster_points(points: np.ndarray, object_mask: np.ndarray,
                   settings: SegmentationSettings = SegmentationSettings()) -> np.ndarray:
    """Connected components of the neighbour graph of an organised cloud.

    points : (H, W, 3) float world points, metres.  object_mask : (H, W) bool.
    Returns (H, W) int64 labels as :func:`segment_depth`.
    """
    H, W = object_mask.shape
    labels = np.full((H, W), -1, np.int64)
    if not object_mask.any():
        return labels
    # graph nodes: the object pixels only, numbered in raster order
    n = int(object_mask.sum())
    node = np.full((H, W), -1, np.int64)
    node[object_mask] = np.arange(n)
    d2 = settings.neighbour_distance ** 2
    rows, cols = [], []
    for first, second in ((np.s_[:, :-1], np.s_[:, 1:]), (np.s_[:-1, :], np.s_[1:, :])):  # right, lower
        both = object_mask[first] & object_mask[second]
        with np.errstate(invalid="ignore"):
            near = np.sum((points[first][both] - points[second][both]) ** 2, axis=-1) < d2
        rows.append(node[first][both][near])
        cols.append(node[second][both][near])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    graph = sparse.csr_matrix((np.ones(len(r), np.int8), (r, c)), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    ids, first, counts = np.unique(comp, return_index=True, return_counts=True)
    keep = counts >= settings.min_pixels
    # raster order of first pixels: nodes are in raster order
    order = np.argsort(first[keep], kind="stable")
    new = np.full(comp.max() + 1, -1, np.int64)
    new[ids[keep][order]] = np.arange(int(keep.sum()))
    labels[object_mask] = new[comp]
    return _absorb_fragments(labels, points, object_mask, settings.absorb_passes)


def _absorb_fragments(labels: np.ndarray, points: np.ndarray, object_mask: np.ndarray, passes: int) -> np.ndarray:
    """Give dropped object pixels the label of their 3-D nearest labelled
    4-neighbour, growing ``passes`` pixels into the fragments. Fragments are
    mostly the steep sides of objects seen obliquely, whose pixels lie
    centimetres apart vertically and so fail the neighbour test."""
    labels = labels.copy()
    points = np.asarray(points, np.float64)
    H, W = labels.shape
    for _ in range(passes):
        # only the pixels still to label: the same distances, ties and
        # direction order as a whole-image pass, on a few hundred pixels
        r, c = np.nonzero(object_mask & (labels < 0))
        if r.size == 0:
            break
        p = points[r, c]
        best_d = np.full(r.size, np.inf)
        best_l = np.full(r.size, -1, np.int64)
        for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            nr, nc = r + dr, c + dc
            inside = (nr >= 0) & (nr < H) & (nc >= 0) & (nc < W)
            nr, nc = np.where(inside, nr, 0), np.where(inside, nc, 0)
            nl = np.where(inside, labels[nr, nc], -1)
            with np.errstate(invalid="ignore"):
                d = np.sqrt(np.sum((p - points[nr, nc]) ** 2, axis=-1))
            better = (nl >= 0) & (d < best_d)
            best_d[better] = d[better]
            best_l[better] = nl[better]
        grow = best_l >= 0
        if not grow.any():
            break
        labels[r[grow], c[grow]] = best_l[grow]
    return labels


def label_segments(labels: np.ndarray, truth: np.ndarray, min_iou: float) -> tuple[dict[int, int], dict]:
    """Match estimated segments to ground-truth objects.

    labels, truth : (H, W) int, -1 = none. Returns (segment -> truth id for
    segments whose best-overlapping object has IoU >= ``min_iou``, stats)
    with stats ``ious`` (best IoU per ground-truth object), ``over`` (truth
    objects split across two or more segments that each cover >= 10 % of
    it), ``under`` (segments covering >= 10 % of two or more objects).
    """
    seg_ids = [int(i) for i in np.unique(labels) if i >= 0]
    gt_ids = [int(i) for i in np.unique(truth) if i >= 0]
    inter = {}
    both = (labels >= 0) & (truth >= 0)
    pairs, counts = np.unique(np.stack([labels[both], truth[both]]), axis=1, return_counts=True)
    for (s, g), n in zip(pairs.T, counts):
        inter[(int(s), int(g))] = int(n)
    seg_area = {s: int((labels == s).sum()) for s in seg_ids}
    gt_area = {g: int((truth == g).sum()) for g in gt_ids}
    iou = {k: n / (seg_area[k[0]] + gt_area[k[1]] - n) for k, n in inter.items()}
    out = {}
    for s in seg_ids:
        cands = [(v, g) for (ss, g), v in iou.items() if ss == s]
        if cands:
            v, g = max(cands)
            if v >= min_iou:
                out[s] = g
    best = [max([v for (s, gg), v in iou.items() if gg == g], default=0.0) for g in gt_ids]
    over = sum(1 for g in gt_ids if sum(1 for (s, gg), n in inter.items() if gg == g and n >= 0.1 * gt_area[g]) >= 2)
    under = sum(1 for s in seg_ids if sum(1 for (ss, g), n in inter.items() if ss == s and n >= 0.1 * gt_area[g]) >= 2)
    return out, {"ious": best, "over": over, "under": under, "n_objects": len(gt_ids), "n_segments": len(seg_ids)}
