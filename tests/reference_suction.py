"""The numpy suction evaluation the compiled kernel replaced (commit 0c09427,
a speed change at SIM_VERSION 4), kept verbatim as its specification:
tests/test_suction_kernel.py checks :func:`sfo_repro.planner.suction.evaluate_suction` against
:func:`evaluate_suction` here. The planner's memo and suction loop of that
version (``_suction_memo``, ``_plan_suction`` of sfo_repro/planner/core.py)
are here too, for the test that the new loop draws from the generator as the
old one did. Changed: the imports, and the memo's cache key (``"suction"`` ->
``"reference_suction"``, so that both versions can share a scene).
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import numpy as np

from sfo_repro.contact import ring_offsets, suction_stretch
from sfo_repro.grippers import SuctionGripper
from sfo_repro.planner.cem import cross_entropy
from sfo_repro.planner.core import _dedup, _segment_of
from sfo_repro.planner.suction import SuctionEval, SuctionSettings, disc_offsets
from sfo_repro.records import Grasp

if TYPE_CHECKING:  # pragma: no cover
    from sfo_repro.planner.core import PlannerScene, SegmentStats


_EYE_EVALS, _EYE_EVECS = np.linalg.eigh(np.eye(3))


def _disc_maps(scene: PlannerScene, offsets: np.ndarray) -> tuple[dict, int, np.ndarray]:
    """Flat copies of the scene's x, y, z points (NaN border), object mask
    (False border) and an ``inside`` mask (True on the image), padded by the
    disc's radius ``R`` (cached on the scene per radius); returns them, ``R``
    and the disc's offsets as flat steps in them."""
    R = int(np.abs(offsets).max()) if offsets.size else 0
    H, W = scene.shape
    key = ("disc_maps", R)
    if key not in scene._cache:
        def padded(image, fill):
            out = np.full((H + 2 * R, W + 2 * R), fill, dtype=image.dtype)
            out[R:R + H, R:R + W] = image
            return out.ravel()

        pad = {k: padded(scene.points[..., i], np.nan) for i, k in enumerate("xyz")}
        pad["object"] = padded(scene.object, False)
        pad["inside"] = padded(np.ones((H, W), bool), False)
        scene._cache[key] = pad
    return scene._cache[key], R, offsets[:, 0] * (W + 2 * R) + offsets[:, 1]


def evaluate_suction(scene: PlannerScene, stats: SegmentStats, gripper: SuctionGripper, pixels: np.ndarray,
                     settings: SuctionSettings = SuctionSettings()) -> SuctionEval:
    """Score suction contacts at integer pixels.

    pixels : (n, 2) int (row, col), each an object pixel (the caller ensures it).
    Returns a :class:`SuctionEval`; the formula is in the module docstring.
    """
    pixels = np.asarray(pixels, np.int64).reshape(-1, 2)
    H, W = scene.object.shape
    key = ("disc_offsets", gripper.cup_diameter)
    if key not in scene._cache:
        scene._cache[key] = disc_offsets(scene, gripper)
    offsets = scene._cache[key]
    on_image = pixels.size and pixels.min() >= 0 and pixels[:, 0].max() < H and pixels[:, 1].max() < W
    if on_image:
        # the disc's pixels index maps padded by the disc's radius (off the image they
        # read NaN points, no object and ``inside`` False; every use is masked by it)
        pad, R, off_flat = _disc_maps(scene, offsets)
        flat = ((pixels[:, 0] + R) * (W + 2 * R) + pixels[:, 1] + R)[:, None] + off_flat[None, :]  # (n, m)
        inside = pad["inside"][flat]
        px, py, pz = (pad[k][flat] for k in "xyz")
        blocked = ~pad["object"][flat]  # floor, background, no depth or off the image
    else:
        rr = pixels[:, 0:1] + offsets[None, :, 0]
        cc = pixels[:, 1:2] + offsets[None, :, 1]
        inside = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
        flat = np.minimum(np.maximum(rr, 0), H - 1) * W + np.minimum(np.maximum(cc, 0), W - 1)  # (n, m)
        px, py, pz = (scene.flat("points", k)[flat] for k in range(3))
        blocked = ~scene.object.ravel()[flat]  # floor, background or no depth
    centre = scene.points[pixels[:, 0], pixels[:, 1]]  # (n, 3)
    radius = 0.5 * gripper.cup_diameter
    dx, dy = px - centre[:, 0:1], py - centre[:, 1:2]
    with np.errstate(invalid="ignore"):
        in_disc = inside & (dx * dx + dy * dy <= radius * radius)
    # the cup's footprint in pixels at the contact depth: where the floor next to an
    # edge is occluded, no floor point falls in the metric disc, but these pixels show it
    f = max(scene.intrinsics.fx, scene.intrinsics.fy)
    radius_px = radius * f / scene.depth[pixels[:, 0], pixels[:, 1]]
    near_px = (offsets[None, :, 0] ** 2 + offsets[None, :, 1] ** 2) <= (radius_px[:, None] ** 2)
    off_image = (~inside & near_px).any(axis=1)
    over_edge = (inside & (in_disc | near_px) & blocked).any(axis=1)
    count = in_disc.sum(axis=1)
    ok = ~(off_image | over_edge) & (count >= settings.min_disc_points)

    # the plane fit, on the accepted rows only (every step is per row, so their numbers
    # are those of a fit over all rows); rejected rows get the identity's decomposition
    evals = np.repeat(_EYE_EVALS[None], len(pixels), axis=0)
    evecs = np.repeat(_EYE_EVECS[None], len(pixels), axis=0)
    fit = np.flatnonzero(ok)
    if fit.size:
        d_in, c_fit = in_disc[fit], centre[fit]
        safe = np.maximum(count[fit], 1).astype(np.float64)
        x = np.where(d_in, dx[fit], 0.0)
        y = np.where(d_in, dy[fit], 0.0)
        z = np.where(d_in, pz[fit] - c_fit[:, 2:3], 0.0)
        mx, my, mz = x.sum(1) / safe, y.sum(1) / safe, z.sum(1) / safe
        cov = np.empty((fit.size, 3, 3))
        for i, (a, ma) in enumerate(((x, mx), (y, my), (z, mz))):
            for j, (b, mb) in enumerate(((x, mx), (y, my), (z, mz))):
                if j >= i:
                    cov[:, i, j] = cov[:, j, i] = (a * b).sum(1) / safe - ma * mb
        evals[fit], evecs[fit] = np.linalg.eigh(cov)
    normal = evecs[:, :, 0]
    normal = normal * np.where(normal[:, 2] < 0, -1.0, 1.0)[:, None]
    rms = np.where(ok, np.sqrt(np.maximum(evals[:, 0], 0.0)), np.inf)
    angle = np.arccos(np.minimum(np.maximum(normal[:, 2], -1.0), 1.0))

    q_plan = np.minimum(np.maximum(1.0 - rms / settings.planarity_scale, 0.0), 1.0)
    q_angle = np.minimum(np.maximum(1.0 - angle / settings.max_approach_angle, 0.0), 1.0)
    approach = -normal
    stretch = np.full(len(pixels), np.inf)
    if ok.any():
        idx = np.flatnonzero(ok)
        ring = ring_offsets(approach[idx], gripper) + centre[idx, None, :]  # (k, N, 3)
        projected, ri, ci, on = project_along(scene, ring, approach[idx], settings.seal_iterations)
        r_on, c_on = np.minimum(np.maximum(ri, 0), H - 1), np.minimum(np.maximum(ci, 0), W - 1)
        label = np.where(on, stats.labels[r_on, c_on], -2)
        own = stats.labels[pixels[idx, 0], pixels[idx, 1]]
        hole = (label != own[:, None]).any(axis=1)
        with np.errstate(invalid="ignore"):
            sig = suction_stretch(centre[idx], projected, approach[idx], gripper)
        stretch[idx] = np.where(hole | ~np.isfinite(sig), np.inf, sig)
    ok &= stretch <= gripper.seal_tolerance
    q_seal = np.minimum(np.maximum(1.0 - stretch / gripper.seal_tolerance, 0.0), 1.0)

    q_centroid = stats.centroid_term(pixels, centre[:, :2])
    quality = np.where(ok, q_plan * q_angle * q_centroid * q_seal, 0.0)
    return SuctionEval(quality=quality, pixel=pixels, position=centre, approach=approach, rms=rms, angle=angle,
                       stretch=stretch)


def _bilinear(image: np.ndarray, rows: np.ndarray, cols: np.ndarray, quad: np.ndarray | None = None) -> np.ndarray:
    """Bilinear interpolation of an (H, W) image at float pixel coordinates
    (pixel centres at integers); NaN off the image or next to a NaN pixel.

    quad : optional :func:`_quad` of ``image`` (cached by the caller).
    """
    H, W = image.shape
    r0, c0 = np.floor(rows), np.floor(cols)
    fr, fc = rows - r0, cols - c0
    # cells are indexed in the image bordered by one NaN pixel: a cell that leaves the image
    # holds a NaN corner, so its value is NaN without an inside test (0 * NaN is NaN); far
    # positions and NaN (fmax sends NaN to the lower bound) clamp onto that border
    i = np.fmin(np.fmax(r0, -1.0), H - 1).astype(np.intp)
    j = np.fmin(np.fmax(c0, -1.0), W - 1).astype(np.intp)
    i *= W + 1
    i += j
    i += W + 2
    q = (quad if quad is not None else _quad(image))[i]  # the cell's four corners, one gather
    gr, gc = 1 - fr, 1 - fc
    return gr * gc * q[..., 0] + gr * fc * q[..., 1] + fr * gc * q[..., 2] + fr * fc * q[..., 3]


def _quad(image: np.ndarray) -> np.ndarray:
    """((H + 1) (W + 1), 4) the corners (i, j), (i, j + 1), (i + 1, j),
    (i + 1, j + 1) of every cell ``(i + 1) (W + 1) + j + 1``, i in [-1, H - 1],
    j in [-1, W - 1], of the image bordered by NaN (a cell with a corner off
    the image holds NaN there)."""
    H, W = image.shape
    p = np.full((H + 2, W + 2), np.nan)
    p[1:-1, 1:-1] = image
    return np.stack([p[:-1, :-1], p[:-1, 1:], p[1:, :-1], p[1:, 1:]], axis=-1).reshape(-1, 4)


def project_along(scene: PlannerScene, points: np.ndarray, approach: np.ndarray,
                  iterations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Project world points on the observed surface along their approach.

    points : (k, N, 3) float64 world points, metres (the ring about each axis).
    approach : (k, 3) unit approach of each ring (into the surface).
    Returns ``(projected, rows, cols, on)``: (k, N, 3) the points ``x + t a``
    whose camera depth equals the bilinear depth image at their projection
    (NaN where the image has no depth there), and (k, N) int the nearest
    pixel of each, with (k, N) bool ``on`` = inside the image.

    The fixed-point step ``t += (D - z) / a_z`` (``D`` interpolated depth,
    ``z`` and ``a_z`` the point's camera depth and the approach's camera-z
    component) converges when the surface is steeper to the camera than to
    the approach; the ring starts on the disc's fitted plane, so on a planar
    surface it is already there.
    """
    intr = scene.intrinsics
    R, t0 = scene.camera_pose[:3, :3], scene.camera_pose[:3, 3]
    a_cam = np.asarray(approach, np.float64) @ R  # (k, 3) approach in camera axes
    # floor on a_z: an approach nearly across the optical axis would make huge steps
    rate = np.maximum(a_cam[:, 2:3], 0.2)
    x = np.asarray(points, np.float64).copy()
    depth_img = scene.depth
    if "depth_quad" not in scene._cache:
        scene._cache["depth_quad"] = _quad(depth_img)
    quad = scene._cache["depth_quad"]

    def to_camera(x):  # (x - t0) @ R as one (k N, 3) product: the same numbers, one BLAS call
        return ((x - t0).reshape(-1, 3) @ R).reshape(x.shape)

    for _ in range(max(1, int(iterations))):
        cam = to_camera(x)
        z = cam[..., 2]
        cols = intr.fx * cam[..., 0] / z + intr.cx
        rows = intr.fy * cam[..., 1] / z + intr.cy
        d = _bilinear(depth_img, rows, cols, quad)
        x = x + ((d - z) / rate)[..., None] * approach[:, None, :]
    cam = to_camera(x)
    with np.errstate(invalid="ignore"):
        cols = intr.fx * cam[..., 0] / cam[..., 2] + intr.cx
        rows = intr.fy * cam[..., 1] / cam[..., 2] + intr.cy
    H, W = depth_img.shape
    fin = np.isfinite(rows) & np.isfinite(cols)
    ri = np.rint(np.where(fin, rows, -1)).astype(np.intp)
    ci = np.rint(np.where(fin, cols, -1)).astype(np.intp)
    on = fin & (ri >= 0) & (ri < H) & (ci >= 0) & (ci < W)
    return x, ri, ci, on


def _suction_memo(scene: PlannerScene, stats: SegmentStats, gripper: SuctionGripper):
    """The scene's memo of suction evaluations for ``stats`` and ``gripper``:
    ``(slot, store)``, ``slot`` (H * W,) int row of each pixel in ``store``
    (-1 = not evaluated), ``store`` the evaluated rows' quality, position and
    approach. An evaluation does not read the gripper's name, so cups that
    differ only by name (``suction_a`` and ``suction_b``) share one memo."""
    memo = scene._cache.setdefault("reference_suction", {})
    cup = dataclasses.replace(gripper, name="")
    entry = memo.get(cup)
    if entry is None or entry[0] is not stats:
        H, W = scene.shape
        store = {"quality": np.zeros(0), "position": np.zeros((0, 3)), "approach": np.zeros((0, 3))}
        entry = memo[cup] = (stats, np.full(H * W, -1, np.int64), store)
    return entry[1], entry[2]


def _plan_suction(scene, stats, allowed, gripper: SuctionGripper, rng) -> list[Grasp]:
    s = scene.settings
    H, W = scene.shape
    pool = np.flatnonzero(allowed)
    if pool.size == 0:
        return []
    n0 = s.cem.n_seed_samples
    pick = pool[rng.choice(pool.size, size=n0, replace=pool.size < n0)]
    seeds = np.stack(np.divmod(pick, W), axis=1).astype(np.float64)
    evals = []
    # the rounds, and re-plans of the same heap, revisit pixels: each pixel is evaluated
    # once per scene, segment image and cup (an evaluation depends on its pixel alone, so
    # its row is the same in any batch; masks only decide which pixels may score)
    slot, store = _suction_memo(scene, stats, gripper)

    def score(x: np.ndarray) -> np.ndarray:
        px = np.rint(x).astype(np.int64)
        inside = (px[:, 0] >= 0) & (px[:, 0] < H) & (px[:, 1] >= 0) & (px[:, 1] < W)
        px = np.minimum(np.maximum(px, 0), [H - 1, W - 1])
        ok = inside & allowed[px[:, 0], px[:, 1]]
        key = px[:, 0] * W + px[:, 1]
        new = np.unique(key[slot[key] < 0])
        if new.size:
            ev = evaluate_suction(scene, stats, gripper, np.stack(np.divmod(new, W), axis=1), s.suction)
            slot[new] = len(store["quality"]) + np.arange(new.size)
            for name in store:
                store[name] = np.concatenate([store[name], getattr(ev, name)])
        at = slot[key]
        q = np.where(ok, store["quality"][at], 0.0)
        evals.append((q, px, store["position"][at], store["approach"][at]))
        return q

    cross_entropy(seeds, score, np.array([1.0, 1.0]), rng, s.cem)
    q = np.concatenate([e[0] for e in evals])
    pix = np.concatenate([e[1] for e in evals])
    pos = np.concatenate([e[2] for e in evals])
    app = np.concatenate([e[3] for e in evals])
    valid = np.flatnonzero(q > 0)
    order = valid[np.argsort(-q[valid], kind="stable")]
    out = []
    for i in _dedup(pix, order, s.dedup_radius, s.max_candidates):
        px = (int(pix[i, 0]), int(pix[i, 1]))
        out.append(Grasp(gripper=gripper.name, position=tuple(float(v) for v in pos[i]),
                         approach=tuple(float(v) for v in app[i]), quality=float(q[i]), pixel=px,
                         segment=_segment_of(stats, px)))
    return out
