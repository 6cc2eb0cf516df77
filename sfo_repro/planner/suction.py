"""Analytic suction quality (a Dex-Net 3.0 / 4.0 stand-in), vectorised over
candidate pixels.

For a candidate pixel with world point ``p``:

* the *disc* is every pixel whose world point lies within
  ``cup_diameter / 2`` of ``p`` horizontally (the cup's footprint projected
  along the vertical, which is the camera's viewing direction);
* the disc is rejected (the cup would hang over an edge and could not seal)
  when it, or the cup's footprint in pixels around the contact pixel
  (radius ``cup_diameter / 2 * f / depth``), holds any floor / background
  pixel or pixel without a valid depth, or runs off the image. The pixel
  footprint catches edges whose neighbouring floor is occluded from the
  camera, where no floor point falls inside the metric disc;
* a plane is fitted to the disc's points (smallest principal axis of their
  covariance); ``rms`` is the root-mean-square residual, metres, and the
  surface normal ``n`` is the plane's normal turned toward the camera
  (``n_z > 0``); the approach is ``-n``, into the surface;
* the seal: the cup's ``ring_points`` ring about the approach axis through
  ``p`` (:func:`sfo_repro.contact.ring_offsets`, the simulator's placement)
  is projected on the *observed* surface along the approach: each ring point
  ``x_i + t a`` is moved along ``a`` until its camera depth equals the
  bilinearly interpolated depth image at its projection (``seal_iterations``
  Newton steps on ``t``; exact on a plane). The ring is rejected when a
  projected point falls off the image, on a pixel without depth, or on a
  pixel of another segment (the ring would have a hole) and when the
  shared spring model's stretch :func:`sfo_repro.contact.suction_stretch`
  of the projected ring about ``c = p`` exceeds ``cup.seal_tolerance``;

.. math::

    q = \\underbrace{\\mathrm{clip}(1 - \\mathrm{rms} / s_p, 0, 1)}_{\\text{planarity}}
        \\cdot \\underbrace{\\mathrm{clip}(1 - \\theta / \\theta_{max}, 0, 1)}_{\\text{approach angle}}
        \\cdot \\underbrace{\\mathrm{clip}(1 - d / (k\\, r_{seg}), 0, 1)}_{\\text{centroid}}
        \\cdot \\underbrace{\\mathrm{clip}(1 - \\sigma / \\sigma_{max}, 0, 1)}_{\\text{seal margin}}

with ``theta = arccos(n_z)`` the approach angle from vertical,
``s_p = planarity_scale``, ``theta_max = max_approach_angle``, ``d`` the
horizontal distance of ``p`` to its segment's centroid and ``k r_seg`` the
segment's size (see :class:`sfo_repro.planner.core.SegmentStats`),
``sigma`` the projected ring's stretch and ``sigma_max = cup.seal_tolerance``.
Each factor and ``q`` lie in [0, 1]; rejected discs get ``q = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sfo_repro.contact import ring_offsets, suction_stretch
from sfo_repro.grippers import SuctionGripper

if TYPE_CHECKING:  # pragma: no cover
    from sfo_repro.planner.core import PlannerScene, SegmentStats


@dataclass(frozen=True)
class SuctionSettings:
    """Constants of the suction quality.

    planarity_scale : metres; a disc whose plane-fit RMS residual reaches this
        scores 0 on planarity (2 mm: across the seam of a 5 mm step the 20 mm
        cup's plane fit leaves about 1.2 mm RMS, planarity 0.4, and a 1 cm step
        about 2 mm, planarity ~0; a 3 cm radius cylinder leaves about
        a^2 / (8 R) = 0.4 mm, planarity 0.8; depth noise of 0.5 mm costs 0.25).
    max_approach_angle : radians; approach angle from vertical that scores 0
        (45 deg: the wrist of a top-down picker cannot tilt much further, and
        a cup on a 45 deg face tends to slide off).
    min_disc_points : a disc with fewer valid points has no reliable plane.
    seal_iterations : fixed-point steps of the ring's projection along the
        approach (3; see :func:`project_along`).
    """

    planarity_scale: float = 0.002
    max_approach_angle: float = float(np.deg2rad(45.0))
    min_disc_points: int = 6
    seal_iterations: int = 3


@dataclass(frozen=True)
class SuctionEval:
    """Suction evaluations of n candidate pixels.

    quality : (n,) in [0, 1] (0 = rejected). pixel : (n, 2) int (row, col).
    position : (n, 3) contact points, world, metres. approach : (n, 3) unit
    vectors into the surface. rms : (n,) plane-fit residual, metres (inf when
    rejected before the fit). angle : (n,) radians from vertical.
    stretch : (n,) the projected ring's spring stretch (inf when rejected
    before the ring was projected or the ring has a hole).
    """

    quality: np.ndarray
    pixel: np.ndarray
    position: np.ndarray
    approach: np.ndarray
    rms: np.ndarray
    angle: np.ndarray
    stretch: np.ndarray


_EYE_EVALS, _EYE_EVECS = np.linalg.eigh(np.eye(3))


def disc_offsets(scene: PlannerScene, gripper: SuctionGripper) -> np.ndarray:
    """(m, 2) int pixel offsets that cover the cup's disc at the smallest
    object depth of the scene (the largest the disc can look)."""
    f = max(scene.intrinsics.fx, scene.intrinsics.fy)
    radius_px = int(np.ceil(0.5 * gripper.cup_diameter * f / scene.min_depth))
    d = np.arange(-radius_px, radius_px + 1)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    keep = dr * dr + dc * dc <= radius_px * radius_px
    return np.stack([dr[keep], dc[keep]], axis=1)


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
