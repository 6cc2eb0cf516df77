"""The grasp planner's entry point: a Dex-Net 4.0 stand-in that sees only the
observation (depth image, intrinsics, camera pose) plus the robot's
calibration (floor height, bin footprint) and whatever masks and segments the
policy hands it. It never reads ``Observation.segmentation``.

Use :func:`plan_grasps` for one call, or :func:`prepare` once per
observation and :func:`plan` per mask set (the policies re-plan with new
masks on an unchanged heap; world points, heights, object pixels, depth
edges and height gradients are computed once in :func:`prepare`; a
:func:`plan` call on a prepared scene of a 12-object heap, 120 x 160 pixels,
takes about 3 ms of CPU on the project machine with the compiled suction and
jaw kernels (session 4; 13 ms with the numpy versions, which
``tests/reference_suction.py`` and ``tests/reference_jaw.py`` keep as the
specification the kernels match bit for bit), :func:`prepare` about 2 ms.
The scene caches what re-plans of the same heap share: segment statistics
and every suction evaluation of a pixel that could score (a pixel's evaluation
does not depend on the masks, which only decide where a grasp may be).

Object pixels: a pixel with a valid depth whose world point lies inside the
bin footprint and more than ``object_threshold`` (5 mm) above the floor.

Per gripper, candidates come from a cross-entropy search
(:mod:`sfo_repro.planner.cem`): suction seeds are uniform over the unmasked
object pixels, jaw seeds are antipodal pairs found from depth edges
(:func:`sfo_repro.planner.jaw.antipodal_seeds`; a seed whose centre pixel is
masked scores 0, and the refinement moves on from the others). Suction
samples live in (row, col) pixels, jaw samples in (row, col,
a cos 2 phi, a sin 2 phi), so that an axis and its reverse are one point.
The generator is consumed gripper by gripper, in the order given. All
scored samples with quality > 0 are ranked best first (ties keep sampling
order; jaw samples by their robust quality, see
:class:`~sfo_repro.planner.jaw.JawSettings`), thinned so that no two lie within ``dedup_radius`` pixels, and cut
to ``max_candidates``.

Segments: ``Grasp.segment`` is ``segments[pixel]`` (or the connected-component
id when no segments are given); an id of -1 is reported as ``None``, the
records' "unknown".

Masks: a mask is an (H, W) bool image, True = blocked. A candidate whose
``pixel`` is blocked is never returned; for a suction grasp that is its
contact pixel, for a jaw grasp its centre pixel (the top-surface pixel midway
between the two contacts). The cup's disc and the fingers may overlap masked
pixels; masks restrict where grasps are, not what they touch (as Dex-Net's
segmask does).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from scipy import ndimage

from sfo_repro.grippers import Gripper, ParallelJaw, SuctionGripper
from sfo_repro.planner.cem import CemSettings, cross_entropy
from sfo_repro.planner.jaw import JawSettings, antipodal_seeds, evaluate_jaw
from sfo_repro.planner.suction import SuctionSettings, empty_eval, evaluate_into
from sfo_repro.records import CameraIntrinsics, Grasp, Observation


@dataclass(frozen=True)
class PlannerSettings:
    """Everything the planner is told besides the observation.

    floor_z : metres, world height of the bin floor (robot calibration).
    bin_half_extent : metres, half inner size of the bin footprint along world
        x and y, centred on the origin (the bin is 0.40 x 0.30 m).
    object_threshold : metres above the floor for a pixel to count as object
        (5 mm: above depth noise and the floor's own unevenness, below the
        thinnest object the sets contain).
    max_candidates : candidates returned per gripper at most.
    dedup_radius : pixels; no two returned candidates of one gripper are this
        close or closer (3 px, about 9 mm, about a suction cup's radius).
    segment_size_scale : the centroid term's size ``k r_seg``: ``k`` times the
        segment's RMS horizontal radius (2: a rectangle's corner scores about
        0.13, its centre 1).
    min_segment_radius : metres, floor of ``r_seg`` (tiny segments).
    suction, jaw, cem : the sub-modules' settings.
    """

    floor_z: float = 0.0
    bin_half_extent: tuple[float, float] = (0.20, 0.15)
    object_threshold: float = 0.005
    max_candidates: int = 10
    dedup_radius: float = 3.0
    segment_size_scale: float = 2.0
    min_segment_radius: float = 0.005
    suction: SuctionSettings = field(default_factory=SuctionSettings)
    jaw: JawSettings = field(default_factory=JawSettings)
    cem: CemSettings = field(default_factory=CemSettings)


@dataclass(frozen=True, eq=False)
class PlannerScene:
    """What the planner derives once from one observation.

    points : (H, W, 3) float64 world points, metres (NaN without depth).
    depth : (H, W) float64 metres along the optical axis (NaN without depth).
    valid : (H, W) bool, finite positive depth.
    height : (H, W) float64 metres above the floor (NaN without depth).
    blocking_height : (H, W) float64, ``height`` with missing depth as +inf
        (unknown space blocks fingers).
    object : (H, W) bool object pixels (see module docstring).
    grad_row, grad_col : (H, W) float64 Sobel gradient of the height map
        smoothed by a Gaussian of ``jaw.gradient_sigma`` pixels, metres per
        pixel (missing depth read as floor).
    edge : (H, W) bool, object pixels with an 8-neighbour more than
        ``jaw.edge_step`` lower (depth edges).
    min_depth : metres, smallest depth over object pixels (the camera height
        when there are none).

    The scene also keeps a private ``_cache`` of what later calls derive from
    it (padded and flattened maps, segment statistics, suction evaluations
    per cup): a scene stands for one heap state and is never modified, so
    everything cached is a pure function of it (``dataclasses.replace``
    starts a fresh cache).
    """

    intrinsics: CameraIntrinsics
    camera_pose: np.ndarray
    settings: PlannerSettings
    points: np.ndarray
    depth: np.ndarray
    valid: np.ndarray
    height: np.ndarray
    blocking_height: np.ndarray
    object: np.ndarray
    grad_row: np.ndarray
    grad_col: np.ndarray
    edge: np.ndarray
    min_depth: float
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def padded(self, name: str, fill: float, border: int = 1) -> np.ndarray:
        """(H + 2 b, W + 2 b) copy of the map ``name`` (an attribute) with a
        border of ``b = border`` pixels of ``fill``, computed once per scene:
        a lookup reads the border instead of masking off-image positions."""
        key = ("padded", name, fill, border)
        if key not in self._cache:
            image = getattr(self, name)
            b = int(border)
            out = np.full((image.shape[0] + 2 * b, image.shape[1] + 2 * b), fill, dtype=image.dtype)
            out[b:-b, b:-b] = image
            self._cache[key] = out
        return self._cache[key]

    def flat(self, name: str, k: int | None = None) -> np.ndarray:
        """The map ``name`` (its channel ``k`` for ``points``) as a contiguous
        flat (H * W,) array, computed once per scene."""
        key = ("flat", name, k)
        if key not in self._cache:
            image = getattr(self, name)
            self._cache[key] = np.ascontiguousarray(image if k is None else image[..., k]).ravel()
        return self._cache[key]

    @property
    def floor_z(self) -> float:
        return self.settings.floor_z

    @property
    def shape(self) -> tuple[int, int]:
        return self.object.shape


@dataclass(frozen=True, eq=False)
class SegmentStats:
    """Per-call segment bookkeeping for the centroid terms.

    labels : (H, W) int internal labels (>= 0 on object pixels, -1 elsewhere).
    ids : (H, W) int segment ids reported in ``Grasp.segment`` (-1 = none).
    centroid : (L, 2) float64 horizontal centroid per label, metres.
    size : (L,) float64 ``k * max(rms radius, min radius)`` per label, metres.
    """

    labels: np.ndarray
    ids: np.ndarray
    centroid: np.ndarray
    size: np.ndarray

    def centroid_term(self, pixels: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """(n,) ``clip(1 - d / size, 0, 1)`` for (n, 2) int pixels and their
        (n, 2) world xy points; 0 for pixels without a label."""
        pixels = np.asarray(pixels, np.int64)
        lab = self.labels[pixels[:, 0], pixels[:, 1]]
        safe = np.maximum(lab, 0)
        if self.centroid.size == 0:
            return np.zeros(len(pixels))
        dxy = np.asarray(xy, np.float64) - self.centroid[safe]
        d = np.sqrt((dxy * dxy).sum(axis=1))  # np.linalg.norm's arithmetic
        with np.errstate(invalid="ignore"):
            q = np.minimum(np.maximum(1.0 - d / self.size[safe], 0.0), 1.0)
        return np.where((lab >= 0) & np.isfinite(q), q, 0.0)


_SOBEL_ROW = np.array([[-1.0, -2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, 1.0]]) / 8.0


def prepare(obs: Observation, settings: PlannerSettings = PlannerSettings()) -> PlannerScene:
    """Derive the per-observation maps (points, heights, edges, gradients).

    obs : the observation; only ``depth``, ``intrinsics`` and ``camera_pose``
        are read.
    """
    depth = np.asarray(obs.depth, np.float64)
    if depth.ndim != 2 or depth.shape != (obs.intrinsics.height, obs.intrinsics.width):
        raise ValueError(f"depth must be (H, W) = ({obs.intrinsics.height}, {obs.intrinsics.width}), got {depth.shape}")
    valid = np.isfinite(depth) & (depth > 0)
    depth = np.where(valid, depth, np.nan)
    cam = obs.intrinsics.deproject(depth)
    pose = np.asarray(obs.camera_pose, np.float64)
    points = cam @ pose[:3, :3].T + pose[:3, 3]
    height = points[..., 2] - settings.floor_z
    hx, hy = settings.bin_half_extent
    with np.errstate(invalid="ignore"):
        obj = valid & (height > settings.object_threshold) & (np.abs(points[..., 0]) <= hx) & (np.abs(points[..., 1]) <= hy)
    blocking = np.where(valid, height, np.inf)
    h0 = np.where(valid, height, 0.0)
    # smoothed first: a straight edge at an angle to the pixel grid is a staircase, whose
    # raw Sobel normals snap to 0 / 18 / 45 deg
    hs = ndimage.gaussian_filter(h0, settings.jaw.gradient_sigma, mode="nearest")
    grad_row = ndimage.correlate(hs, _SOBEL_ROW, mode="nearest")
    grad_col = ndimage.correlate(hs, _SOBEL_ROW.T, mode="nearest")
    lowest = ndimage.grey_erosion(h0, size=(3, 3), mode="nearest")
    edge = obj & (h0 - lowest > settings.jaw.edge_step)
    min_depth = float(depth[obj].min()) if obj.any() else float(pose[2, 3] - settings.floor_z)
    return PlannerScene(
        intrinsics=obs.intrinsics, camera_pose=pose, settings=settings, points=points, depth=depth, valid=valid,
        height=height, blocking_height=blocking, object=obj, grad_row=grad_row, grad_col=grad_col, edge=edge,
        min_depth=max(min_depth, 1e-3),
    )


def segment_stats(scene: PlannerScene, segments: np.ndarray | None) -> SegmentStats:
    """Labels and centroids for the centroid terms.

    segments : (H, W) int ids (-1 = none) or None. With None, the segments are
        the 8-connected components of the object pixels (ids 0, 1, ...). With
        ids given, object pixels whose id is -1 are grouped into their own
        connected components for the centroid term, and report no segment.
    """
    obj = scene.object
    if segments is None:
        labels, _ = ndimage.label(obj, structure=np.ones((3, 3)))
        labels = labels - 1
        ids = labels
    else:
        ids = np.asarray(segments)
        if ids.shape != obj.shape:
            raise ValueError(f"segments must have shape {obj.shape}, got {ids.shape}")
        ids = ids.astype(np.int64)
        labels = np.where(obj & (ids >= 0), ids, -1)
        orphan = obj & (ids < 0)
        if orphan.any():
            extra, _ = ndimage.label(orphan, structure=np.ones((3, 3)))
            labels = np.where(orphan, extra - 1 + (labels.max() + 1 if (labels >= 0).any() else 0), labels)
    on = labels >= 0
    n_labels = int(labels.max()) + 1 if on.any() else 0
    lab = labels[on]
    xy = scene.points[on][:, :2]
    count = np.bincount(lab, minlength=n_labels).astype(np.float64)
    safe = np.maximum(count, 1.0)
    cx = np.bincount(lab, weights=xy[:, 0], minlength=n_labels) / safe
    cy = np.bincount(lab, weights=xy[:, 1], minlength=n_labels) / safe
    r2 = (xy[:, 0] - cx[lab]) ** 2 + (xy[:, 1] - cy[lab]) ** 2
    rms = np.sqrt(np.bincount(lab, weights=r2, minlength=n_labels) / safe)
    s = scene.settings
    size = s.segment_size_scale * np.maximum(rms, s.min_segment_radius)
    return SegmentStats(labels=labels, ids=ids, centroid=np.stack([cx, cy], axis=1), size=size)


def _scene_segment_stats(scene: PlannerScene, segments: np.ndarray | None) -> SegmentStats:
    """:func:`segment_stats`, remembered on the scene for ``None`` and for the
    last segment image it was asked about (a policy re-plans an unchanged heap
    with the same segments)."""
    seg = None if segments is None else np.asarray(segments)
    key = ("segment_stats", seg is None)
    last = scene._cache.get(key)
    if last is not None:
        seen, stats = last
        if seg is None or (seen.shape == seg.shape and np.array_equal(seen, seg)):
            return stats
    stats = segment_stats(scene, seg)
    scene._cache[key] = (None if seg is None else seg.copy(), stats)
    return stats


def _dedup(pixels: np.ndarray, order: np.ndarray, radius: float, limit: int) -> list[int]:
    """Greedy thinning: walk ``order`` and keep a candidate unless a kept one
    lies within ``radius`` pixels; stop at ``limit``. ``pixels`` : (N, 2) int."""
    if order.size == 0:
        return []
    # the refinement rounds revisit pixels often: drop exact repeats first (first = best)
    key = pixels[order, 0] * 100_003 + pixels[order, 1]
    _, first = np.unique(key, return_index=True)
    order = order[np.sort(first)]
    # integer pixels: Python integer arithmetic is exact, as the float arithmetic was
    r2 = radius * radius
    rows, cols = pixels[order, 0].tolist(), pixels[order, 1].tolist()
    kept: list[int] = []
    kept_px: list[tuple] = []
    for i, r, c in zip(order.tolist(), rows, cols):
        if any((r - kr) ** 2 + (c - kc) ** 2 <= r2 for kr, kc in kept_px):
            continue
        kept_px.append((r, c))
        kept.append(i)
        if len(kept) >= limit:
            break
    return kept


def _segment_of(stats: SegmentStats, pixel) -> int | None:
    sid = int(stats.ids[pixel[0], pixel[1]])
    return sid if sid >= 0 else None


def _suction_memo(scene: PlannerScene, stats: SegmentStats, gripper: SuctionGripper):
    """The scene's memo of suction evaluations for ``stats`` and ``gripper``:
    ``(cup, done, store)``. ``store`` is a :class:`SuctionEval` with one row
    per pixel (row ``r W + c`` is pixel ``(r, c)``), ``done`` (H * W,) bool
    marks the rows evaluated so far, ``cup`` is the gripper without its name:
    an evaluation does not read the name, so cups that differ only by name
    (``suction_a`` and ``suction_b``) share one memo."""
    memo = scene._cache.setdefault("suction", {})
    cup = dataclasses.replace(gripper, name="")
    entry = memo.get(cup)
    if entry is None or entry[0] is not stats:
        H, W = scene.shape
        if "pixel_grid" not in scene._cache:
            scene._cache["pixel_grid"] = np.stack(np.divmod(np.arange(H * W), W), axis=1)
        entry = memo[cup] = (stats, cup, np.zeros(H * W, bool), empty_eval(scene._cache["pixel_grid"]))
    return entry[1], entry[2], entry[3]


def _plan_suction(scene, stats, allowed, gripper: SuctionGripper, rng) -> list[Grasp]:
    s = scene.settings
    H, W = scene.shape
    pool = np.flatnonzero(allowed)
    if pool.size == 0:
        return []
    n0 = s.cem.n_seed_samples
    pick = pool[rng.choice(pool.size, size=n0, replace=pool.size < n0)]
    seeds = np.stack(np.divmod(pick, W), axis=1).astype(np.float64)
    scored = []
    # the rounds, and re-plans of the same heap, revisit pixels: each pixel is evaluated
    # once per scene, segment image and cup (an evaluation depends on its pixel alone, so
    # its row is the same in any batch; masks only decide which pixels may score), and
    # only once it may score here
    cup, done, store = _suction_memo(scene, stats, gripper)
    allowed_flat = allowed.ravel()

    def score(x: np.ndarray) -> np.ndarray:
        px = np.rint(x).astype(np.int64)
        inside = (px[:, 0] >= 0) & (px[:, 0] < H) & (px[:, 1] >= 0) & (px[:, 1] < W)
        key = np.minimum(np.maximum(px[:, 0], 0), H - 1) * W + np.minimum(np.maximum(px[:, 1], 0), W - 1)
        ok = inside & allowed_flat[key]
        new = key[ok]
        evaluate_into(scene, stats, cup, store.pixel[new], new, done, store, s.suction)  # one pass, the new rows
        q = np.zeros(len(key))
        q[ok] = store.quality[new]
        scored.append((q, key))
        return q

    cross_entropy(seeds, score, np.array([1.0, 1.0]), rng, s.cem)
    q = np.concatenate([e[0] for e in scored])
    key = np.concatenate([e[1] for e in scored])
    valid = np.flatnonzero(q > 0)
    order = valid[np.argsort(-q[valid], kind="stable")]
    out = []
    for i in _dedup(store.pixel[key], order, s.dedup_radius, s.max_candidates):
        k = key[i]
        px = (int(k // W), int(k % W))
        out.append(Grasp(gripper=gripper.name, position=tuple(float(v) for v in store.position[k]),
                         approach=tuple(float(v) for v in store.approach[k]), quality=float(q[i]), pixel=px,
                         segment=_segment_of(stats, px)))
    return out


def _plan_jaw(scene, stats, allowed, gripper: ParallelJaw, rng) -> list[Grasp]:
    s = scene.settings
    js = s.jaw
    if not allowed.any():
        return []
    centres, phi = antipodal_seeds(scene, gripper, s.cem.n_seed_samples, rng, js)
    if len(centres) == 0:
        return []
    A = js.angle_scale
    seeds = np.column_stack([centres, A * np.cos(2 * phi), A * np.sin(2 * phi)])
    evals = []

    def score(x: np.ndarray) -> np.ndarray:
        angle = 0.5 * np.arctan2(x[:, 3], x[:, 2])
        ev = evaluate_jaw(scene, stats, allowed, gripper, x[:, :2], angle, js)
        evals.append((x[:, :2].copy(), angle, ev))
        return ev.quality

    floor = np.array([js.position_floor, js.position_floor, A * A * js.angle_floor, A * A * js.angle_floor])
    cross_entropy(seeds, score, floor, rng, s.cem)
    q = np.concatenate([e[2].quality for e in evals])
    pix = np.concatenate([e[2].pixel for e in evals])
    pos = np.concatenate([e[2].position for e in evals])
    axis = np.concatenate([e[2].axis for e in evals])
    width = np.concatenate([e[2].planned_width for e in evals])
    centre = np.concatenate([e[0] for e in evals])
    ang = np.concatenate([e[1] for e in evals])
    valid = np.flatnonzero(q > 0)
    order = valid[np.argsort(-q[valid], kind="stable")]
    if js.robust_samples > 0 and order.size:
        q, order = _robust_jaw(scene, stats, allowed, gripper, js, centre, ang, q, pix, order, rng)
    out = []
    for i in _dedup(pix, order, s.dedup_radius, s.max_candidates):
        px = (int(pix[i, 0]), int(pix[i, 1]))
        out.append(Grasp(gripper=gripper.name, position=tuple(float(v) for v in pos[i]),
                         approach=(0.0, 0.0, -1.0), quality=float(q[i]), pixel=px,
                         axis=tuple(float(v) for v in axis[i]), width=float(width[i]),
                         segment=_segment_of(stats, px)))
    return out


def _robust_jaw(scene, stats, allowed, gripper, js, centre, ang, q, pix, order, rng):
    """Dex-Net's robust quality for the best jaw samples: the mean analytic
    quality over the nominal grasp and ``js.robust_samples`` draws of it
    perturbed as the robot executes it (centre N(0, ``robust_position_std``) per horizontal
    axis, closing direction N(0, ``robust_angle_std``)). The best
    ``js.robust_pool`` distinct pixels (by nominal quality) are re-scored; the
    others keep quality 0. Returns (qualities, order) over all samples."""
    pool = _dedup(pix, order, 0.0, js.robust_pool)
    idx = np.asarray(pool, np.int64)
    k = js.robust_samples
    depth = scene.depth[pix[idx, 0], pix[idx, 1]]
    depth = np.where(np.isfinite(depth), depth, scene.min_depth)
    sigma_px = js.robust_position_std * 0.5 * (scene.intrinsics.fx + scene.intrinsics.fy) / depth  # (m,)
    d_c = rng.normal(0.0, 1.0, (len(idx), k, 2)) * sigma_px[:, None, None]
    d_a = rng.normal(0.0, js.robust_angle_std, (len(idx), k))
    c = (centre[idx][:, None, :] + d_c).reshape(-1, 2)
    a = (ang[idx][:, None] + d_a).reshape(-1)
    ev = evaluate_jaw(scene, stats, allowed, gripper, c, a, js)
    # the nominal grasp is one of the k + 1 draws, so every candidate the nominal
    # quality admits stays a candidate (robustness re-ranks, it does not remove)
    robust = (q[idx] + ev.quality.reshape(len(idx), k).sum(axis=1)) / (k + 1)
    out = np.zeros_like(q)
    out[idx] = robust
    return out, idx[np.argsort(-robust, kind="stable")]


def plan(scene: PlannerScene, grippers: Sequence[Gripper], rng: np.random.Generator, *,
         masks: Mapping[str, np.ndarray] | None = None, segments: np.ndarray | None = None) -> dict[str, list[Grasp]]:
    """Plan grasps on a prepared scene.

    grippers : the robot's grippers; names must be distinct. They are planned
        in the given order from the one ``rng``.
    masks : gripper name -> (H, W) bool, True = blocked; a missing name means
        unmasked; a name that is not one of ``grippers`` is an error.
    segments : (H, W) int segment ids (-1 = none), or None for connected
        components of the object pixels.

    Returns gripper name -> candidates ranked best first (at most
    ``max_candidates``; an empty list = no grasp).
    """
    names = [g.name for g in grippers]
    if len(set(names)) != len(names):
        raise ValueError(f"gripper names must be distinct, got {names}")
    masks = dict(masks or {})
    unknown = set(masks) - set(names)
    if unknown:
        raise ValueError(f"masks for unknown grippers {sorted(unknown)} (grippers: {names})")
    stats = _scene_segment_stats(scene, segments)
    out: dict[str, list[Grasp]] = {}
    for g in grippers:
        allowed = scene.object
        if g.name in masks and masks[g.name] is not None:
            m = np.asarray(masks[g.name], bool)
            if m.shape != scene.shape:
                raise ValueError(f"mask for {g.name!r} must have shape {scene.shape}, got {m.shape}")
            allowed = allowed & ~m
        if g.kind == "suction":
            out[g.name] = _plan_suction(scene, stats, allowed, g, rng)
        elif g.kind == "jaw":
            out[g.name] = _plan_jaw(scene, stats, allowed, g, rng)
        else:
            raise ValueError(f"unknown gripper kind {g.kind!r}")
    return out


def plan_grasps(obs: Observation, grippers: Sequence[Gripper], rng: np.random.Generator, *,
                masks: Mapping[str, np.ndarray] | None = None, segments: np.ndarray | None = None,
                settings: PlannerSettings = PlannerSettings()) -> dict[str, list[Grasp]]:
    """One-call convenience: ``plan(prepare(obs, settings), ...)``."""
    return plan(prepare(obs, settings), grippers, rng, masks=masks, segments=segments)
