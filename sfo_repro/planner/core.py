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
jaw kernels (commit 0c09427; 13 ms with the numpy versions, which
``tests/reference_suction.py`` and ``tests/reference_jaw.py`` keep as the
specification the kernels match bit for bit), :func:`prepare` about 2 ms.
The scene caches what re-plans of the same heap share: segment statistics
and every suction evaluation of a pixel that could score (a pixel's evaluation
does not depend on the masks, which only decide where a grasp may be).

Object pixels: see :mod:`sfo_repro.planner.scene`.

Per gripper, candidates come from a cross-entropy search
(:mod:`sfo_repro.planner.cem`): suction seeds are uniform over the unmasked
object pixels, jaw seeds are antipodal pairs found from depth edges
(:func:`sfo_repro.planner.jaw.antipodal_seeds`; a seed whose centre pixel is
masked scores 0, and the refinement moves on from the others) and, for
``jaw.surface_seed_fraction`` of them, uniform unmasked object pixels with
uniform closing angles; with ``jaw.sampler = "antipodal_depth"`` (not the
default) the jaw's seed round is instead gqcnn's antipodal depth-image
sampler's grasps, each at its own depth offset
(:func:`sfo_repro.planner.jaw.antipodal_depth_grasps`). Suction
samples live in (row, col) pixels, jaw samples in (row, col,
a cos 2 phi, a sin 2 phi), so that an axis and its reverse are one point.
Each gripper's search has its own generator (see
:attr:`PlannerSettings.deterministic`): by default a fresh one from the
fixed ``PlannerSettings.seed`` at every call, as gqcnn's deterministic
policies, so one image gives one grasp and two identical grippers with the
same masks give identical candidates (their tie is the policy's coin). All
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
from typing import Mapping, Sequence

import numpy as np

from sfo_repro.grippers import Gripper, ParallelJaw, SuctionGripper
from sfo_repro.planner.calibration import load_calibration
from sfo_repro.planner.cem import cross_entropy
from sfo_repro.planner.jaw import antipodal_depth_grasps, antipodal_seeds, evaluate_jaw
from sfo_repro.planner.scene import PlannerScene, SegmentStats, _scene_segment_stats, prepare, segment_stats
from sfo_repro.planner.settings import PlannerSettings
from sfo_repro.planner.suction import empty_eval, evaluate_into
from sfo_repro.records import Grasp, Observation

__all__ = ["PlannerScene", "PlannerSettings", "SegmentStats", "plan", "plan_grasps", "prepare", "segment_stats"]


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


def _plan_suction(scene, stats, allowed, gripper: SuctionGripper, rng, limit: int) -> list[Grasp]:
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
    for i in _dedup(store.pixel[key], order, s.dedup_radius, limit):
        k = key[i]
        px = (int(k // W), int(k % W))
        out.append(Grasp(gripper=gripper.name, position=tuple(float(v) for v in store.position[k]),
                         approach=tuple(float(v) for v in store.approach[k]), quality=float(q[i]), pixel=px,
                         segment=_segment_of(stats, px)))
    return out


def _plan_jaw(scene, stats, allowed, gripper: ParallelJaw, rng, limit: int) -> list[Grasp]:
    s = scene.settings
    js = s.jaw
    if not allowed.any():
        return []
    seed_offsets = None  # the depth rule's height for every sample
    if js.sampler == "antipodal_depth":
        # gqcnn's antipodal depth-image pairs, each at its own depth offset, seed the search
        centres, phi, seed_offsets = antipodal_depth_grasps(scene, gripper, allowed, rng, js)
    else:
        n_surface = int(round(js.surface_seed_fraction * s.cem.n_seed_samples))
        centres, phi = antipodal_seeds(scene, gripper, s.cem.n_seed_samples - n_surface, rng, js)
        if n_surface > 0:
            # seeds on every visible surface, as Dex-Net samples them, not only where depth edges pair up
            pool = np.flatnonzero(allowed)
            pick = pool[rng.choice(pool.size, size=n_surface, replace=pool.size < n_surface)]
            surface = np.stack(np.divmod(pick, scene.shape[1]), axis=1).astype(np.float64)
            centres = np.concatenate([centres, surface])
            phi = np.concatenate([phi, rng.uniform(0.0, np.pi, n_surface)])
    if len(centres) == 0:
        return []
    A = js.angle_scale
    seeds = np.column_stack([centres, A * np.cos(2 * phi), A * np.sin(2 * phi)])
    evals = []

    def score(x: np.ndarray) -> np.ndarray:
        angle = 0.5 * np.arctan2(x[:, 3], x[:, 2])
        # the seed round (the first call) carries the sampler's offsets; refinements use the rule
        off = seed_offsets if not evals else None
        ev = evaluate_jaw(scene, stats, allowed, gripper, x[:, :2], angle, js, off)
        evals.append((x[:, :2].copy(), angle, np.full(len(x), np.nan) if off is None else off, ev))
        return ev.quality

    floor = np.array([js.position_floor, js.position_floor, A * A * js.angle_floor, A * A * js.angle_floor])
    cross_entropy(seeds, score, floor, rng, s.cem)
    q = np.concatenate([e[3].quality for e in evals])
    pix = np.concatenate([e[3].pixel for e in evals])
    pos = np.concatenate([e[3].position for e in evals])
    axis = np.concatenate([e[3].axis for e in evals])
    width = np.concatenate([e[3].planned_width for e in evals])
    centre = np.concatenate([e[0] for e in evals])
    ang = np.concatenate([e[1] for e in evals])
    offsets = np.concatenate([e[2] for e in evals]) if seed_offsets is not None else None
    valid = np.flatnonzero(q > 0)
    order = valid[np.argsort(-q[valid], kind="stable")]
    if js.robust_samples > 0 and order.size:
        q, order = _robust_jaw(scene, stats, allowed, gripper, js, centre, ang, q, pix, order, rng, offsets)
    out = []
    for i in _dedup(pix, order, s.dedup_radius, limit):
        px = (int(pix[i, 0]), int(pix[i, 1]))
        out.append(Grasp(gripper=gripper.name, position=tuple(float(v) for v in pos[i]),
                         approach=(0.0, 0.0, -1.0), quality=float(q[i]), pixel=px,
                         axis=tuple(float(v) for v in axis[i]), width=float(width[i]),
                         segment=_segment_of(stats, px)))
    return out


def _robust_jaw(scene, stats, allowed, gripper, js, centre, ang, q, pix, order, rng, offsets=None):
    """Dex-Net's robust quality for the best jaw samples: the mean analytic
    quality over the nominal grasp and ``js.robust_samples`` draws of it
    perturbed as the robot executes it (centre N(0, ``robust_position_std``) per horizontal
    axis, closing direction N(0, ``robust_angle_std``)). The best
    ``js.robust_pool`` distinct pixels (by nominal quality) are re-scored; the
    others keep quality 0. ``offsets`` : every sample's depth offset (NaN:
    the rule), kept by its perturbed copies, or None (the rule for all).
    Returns (qualities, order) over all samples."""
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
    off = None if offsets is None else np.repeat(offsets[idx], k)
    ev = evaluate_jaw(scene, stats, allowed, gripper, c, a, js, off)
    # the nominal grasp is one of the k + 1 draws, so every candidate the nominal
    # quality admits stays a candidate (robustness re-ranks, it does not remove)
    robust = (q[idx] + ev.quality.reshape(len(idx), k).sum(axis=1)) / (k + 1)
    out = np.zeros_like(q)
    out[idx] = robust
    return out, idx[np.argsort(-robust, kind="stable")]


def _gripper_streams(settings: PlannerSettings, rng: np.random.Generator | None, n: int) -> list[np.random.Generator]:
    """One generator per gripper: fresh ones from ``settings.seed`` when
    deterministic, else children spawned from ``rng``'s seed sequence (the
    parent's own draws are not consumed, so a later draw from ``rng``, the
    policy's tie coin, does not depend on how much planning sampled)."""
    if settings.deterministic:
        return [np.random.default_rng(settings.seed) for _ in range(n)]
    if rng is None:
        raise ValueError("non-deterministic planning needs a generator")
    return [np.random.default_rng(child) for child in rng.bit_generator.seed_seq.spawn(n)]


def plan(scene: PlannerScene, grippers: Sequence[Gripper], rng: np.random.Generator | None, *,
         masks: Mapping[str, np.ndarray] | None = None, segments: np.ndarray | None = None,
         limit: int | None = None) -> dict[str, list[Grasp]]:
    """Plan grasps on a prepared scene.

    grippers : the robot's grippers; names must be distinct.
    rng : the attempt's generator; read only when
        ``scene.settings.deterministic`` is False (then each gripper draws
        from its own spawned child), may be None otherwise.
    masks : gripper name -> (H, W) bool, True = blocked; a missing name means
        unmasked; a name that is not one of ``grippers`` is an error.
    segments : (H, W) int segment ids (-1 = none), or None for connected
        components of the object pixels.
    limit : candidates per gripper at most (default ``max_candidates``); the
        grasp-quality network's label study asks for its larger pool. The
        first ``max_candidates`` of a longer list are the default list.

    Returns gripper name -> candidates ranked best first (at most
    ``limit``; an empty list = no grasp).

    Ranking (``settings.ranking``): ``"calibrated"`` and ``"analytic"`` as
    :class:`PlannerSettings` says; ``"gqcnn"`` (not the default): the
    analytic search's best ``pool`` candidates per gripper (the shipped
    network's :class:`~sfo_repro.planner.gqcnn.GqcnnSettings`) are scored
    in one batched forward pass of the gripper kind's network
    (:mod:`sfo_repro.planner.gqcnn`), re-ranked by its success probability
    (ties keep the analytic order) and cut to ``limit``; ``quality`` is
    that probability, so grippers compare on it.
    """
    names = [g.name for g in grippers]
    if len(set(names)) != len(names):
        raise ValueError(f"gripper names must be distinct, got {names}")
    masks = dict(masks or {})
    unknown = set(masks) - set(names)
    if unknown:
        raise ValueError(f"masks for unknown grippers {sorted(unknown)} (grippers: {names})")
    ranking = scene.settings.ranking
    if ranking not in ("calibrated", "analytic", "gqcnn"):
        raise ValueError(f"ranking must be 'calibrated', 'analytic' or 'gqcnn', got {ranking!r}")
    limit = scene.settings.max_candidates if limit is None else int(limit)
    search_limit = limit
    if ranking == "gqcnn":
        from sfo_repro.planner.gqcnn import load_gqcnn

        model = load_gqcnn()
        search_limit = max(limit, model.settings.pool)
    stats = _scene_segment_stats(scene, segments)
    streams = _gripper_streams(scene.settings, rng, len(grippers))
    out: dict[str, list[Grasp]] = {}
    for g, g_rng in zip(grippers, streams):
        allowed = scene.object
        if g.name in masks and masks[g.name] is not None:
            m = np.asarray(masks[g.name], bool)
            if m.shape != scene.shape:
                raise ValueError(f"mask for {g.name!r} must have shape {scene.shape}, got {m.shape}")
            allowed = allowed & ~m
        if g.kind == "suction":
            out[g.name] = _plan_suction(scene, stats, allowed, g, g_rng, search_limit)
        elif g.kind == "jaw":
            out[g.name] = _plan_jaw(scene, stats, allowed, g, g_rng, search_limit)
        else:
            raise ValueError(f"unknown gripper kind {g.kind!r}")
    if ranking == "calibrated":
        out = _calibrated(out, {g.name: g.kind for g in grippers})
    elif ranking == "gqcnn":
        out = _network_ranked(scene, out, grippers, model, limit)
    return out


def _network_ranked(scene, out: dict[str, list[Grasp]], grippers, model, limit: int) -> dict[str, list[Grasp]]:
    """Each gripper's candidates re-ranked by the network's success
    probability (stable: ties keep the analytic order), cut to ``limit``."""
    res = {}
    for g in grippers:
        grasps = out[g.name]
        if not grasps:
            res[g.name] = grasps
            continue
        p = model.score(scene, grasps, g)
        order = np.argsort(-p, kind="stable")[:limit]
        res[g.name] = [dataclasses.replace(grasps[i], quality=float(p[i])) for i in order]
    return res


def _calibrated(out: dict[str, list[Grasp]], kinds: dict[str, str]) -> dict[str, list[Grasp]]:
    """Each candidate's quality replaced by its kind's calibrated success
    probability (monotone: the order of each list is kept)."""
    cal = load_calibration()
    res = {}
    for name, grasps in out.items():
        if not grasps:
            res[name] = grasps
            continue
        p = cal.probability(kinds[name], [g.quality for g in grasps])
        res[name] = [dataclasses.replace(g, quality=float(v)) for g, v in zip(grasps, p)]
    return res


def plan_grasps(obs: Observation, grippers: Sequence[Gripper], rng: np.random.Generator | None, *,
                masks: Mapping[str, np.ndarray] | None = None, segments: np.ndarray | None = None,
                settings: PlannerSettings = PlannerSettings()) -> dict[str, list[Grasp]]:
    """One-call convenience: ``plan(prepare(obs, settings), ...)``."""
    return plan(prepare(obs, settings), grippers, rng, masks=masks, segments=segments)
