"""Planar top-down parallel-jaw grasps (as Dex-Net 4.0's), analytic quality,
vectorised over candidates.

A candidate is a centre pixel ``c`` and an image-plane closing direction
``u`` (an angle ``phi``; ``u`` and ``-u`` are the same grasp). Evaluation:

1. ``z_top`` = height of the centre pixel above the floor. The grasp height is
   ``z_g = max(z_top - offset, floor_margin)`` with
   ``offset = clip(depth_fraction * z_top, min_depth_offset,
   min(max_depth_offset, finger_depth))``: the fingers reach half-way down the
   object, never less than Dex-Net's 15 mm nor more than its 50 mm (or the
   gripper's finger length), and never into the floor. A candidate with
   ``z_g >= z_top`` (a sliver thinner than the margin) is rejected.
2. Along the line ``c + s u`` (steps of ``line_step`` pixels), everything
   higher than ``z_g`` that is connected to the centre is what the jaw
   squeezes; each contact lies half a step before the first sample below
   ``z_g`` on its side. ``width`` = horizontal distance between the contacts.
   Rejected if no such sample exists within the search length or
   ``width + 2 * finger_gap > max_opening`` (the jaw pre-opens to the width
   plus a gap on each side).
3. Friction cone: each contact's outward image-plane normal is the negated
   (smoothed, see ``gradient_sigma``) Sobel gradient of the height map at the
   contact (the last sample above and
   the first below summed); its angle to the closing line must be at most
   ``arctan(friction)``.
4. Collision: each finger sweeps a ``finger_width``-wide strip from the
   contact out to ``finger_gap + finger_thickness`` beyond it; anything in
   either strip higher than ``z_g`` (or off the image, or without depth) is a
   collision and rejects the grasp.

Quality, each factor and the product in [0, 1] (0 = rejected):

.. math::

    q = \\mathrm{clip}(1 - \\max(\\alpha_+, \\alpha_-) / \\arctan\\mu, 0, 1)
        \\cdot \\mathrm{clip}(1 - d / (k\\, r_{seg}), 0, 1)
        \\cdot \\mathrm{clip}((z_g - h_{finger}) / s_c, 0, 1)

with ``alpha`` the contact normals' angles to the closing line, ``d`` the
horizontal distance from the grasp centre to the centre pixel's segment
centroid, ``h_finger`` the highest point under the finger strips and
``s_c = clearance_scale``.

The grasp's ``pixel`` is the image point midway between the contacts (on the
top surface above the grasp centre); it must be an unmasked object pixel.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sfo_repro.grippers import ParallelJaw

if TYPE_CHECKING:  # pragma: no cover
    from sfo_repro.planner.core import PlannerScene, SegmentStats


@dataclass(frozen=True)
class JawSettings:
    """Constants of the parallel-jaw quality.

    depth_fraction : grasp depth as a fraction of the object's height (0.5:
        squeeze at mid-height, where a box's sides are sure to be).
    min_depth_offset, max_depth_offset : metres, Dex-Net's depth-offset range
        [0.015, 0.05].
    floor_margin : metres; the fingertips stay this far above the floor.
    finger_gap : metres between a contact and the finger's inner face when the
        jaw lands (pre-shaped opening = width + 2 gaps).
    finger_thickness : metres, finger size along the closing axis.
    clearance_scale : metres of finger clearance (z_g above the highest point
        under the fingers) that scores 1.
    edge_step : metres; a height drop larger than this between neighbouring
        pixels is a depth edge (seed sampling).
    line_step : pixels between samples along the closing line.
    angle_scale : pixels per unit of the (cos 2 phi, sin 2 phi) embedding of the
        axis angle in the cross-entropy search space (6 px: a 90 deg turn of
        the axis weighs like a 12 px shift of the centre).
    gradient_sigma : pixels, Gaussian smoothing of the height map before its
        Sobel gradient (2 px: on a box turned 10-80 deg the best grasp's axis
        is then within about 2.5 deg of the true edge normal; raw Sobel
        normals snap to the pixel lattice and were off by up to 12 deg).
    position_floor, angle_floor : variance floors of the mixture, px^2 and
        embedding units^2 (before ``angle_scale``).
    """

    depth_fraction: float = 0.5
    min_depth_offset: float = 0.015
    max_depth_offset: float = 0.05
    floor_margin: float = 0.005
    finger_gap: float = 0.004
    finger_thickness: float = 0.006
    clearance_scale: float = 0.01
    edge_step: float = 0.005
    line_step: float = 0.5
    angle_scale: float = 6.0
    gradient_sigma: float = 2.0
    position_floor: float = 1.0
    angle_floor: float = 0.01


@dataclass(frozen=True)
class JawEval:
    """Jaw evaluations of n candidates.

    quality : (n,) in [0, 1]. pixel : (n, 2) int. position : (n, 3) grasp
    centres, world, metres. axis : (n, 3) unit horizontal closing axes.
    width : (n,) contact distance, metres. angle : (n,) worst contact-normal
    angle to the closing line, radians. clearance : (n,) metres.
    """

    quality: np.ndarray
    pixel: np.ndarray
    position: np.ndarray
    axis: np.ndarray
    width: np.ndarray
    angle: np.ndarray
    clearance: np.ndarray


class _At:
    """Nearest-pixel positions of float (row, col) coordinates, computed once
    and read from several images."""

    def __init__(self, shape: tuple[int, int], rows: np.ndarray, cols: np.ndarray):
        H, W = shape
        r = np.rint(rows).astype(np.intp)
        c = np.rint(cols).astype(np.intp)
        self.inside = (r >= 0) & (r < H) & (c >= 0) & (c < W)
        self.index = np.where(self.inside, r * W + c, 0)

    def read(self, image: np.ndarray, outside) -> np.ndarray:
        """Values of ``image`` there; ``outside`` off the image."""
        return np.where(self.inside, image.ravel()[self.index], outside)


def _lookup(image: np.ndarray, rows: np.ndarray, cols: np.ndarray, outside) -> np.ndarray:
    """Nearest-pixel lookup of float coordinates; ``outside`` off the image."""
    return _At(image.shape[:2], rows, cols).read(image, outside)


def search_length_px(scene: PlannerScene, gripper: ParallelJaw, settings: JawSettings) -> float:
    """Half-length of the closing line, pixels: a full opening plus a finger
    on either side of the centre, at the smallest object depth."""
    f = max(scene.intrinsics.fx, scene.intrinsics.fy)
    return (gripper.max_opening + settings.finger_gap + settings.finger_thickness) * f / scene.min_depth + 2.0


def _world_direction(scene: PlannerScene, d_row: np.ndarray, d_col: np.ndarray) -> np.ndarray:
    """(n, 2) unit world-xy directions of image displacements (or of image
    gradients, after the caller swaps in focal-length weights)."""
    intr = scene.intrinsics
    cam = np.stack([d_col / intr.fx, d_row / intr.fy, np.zeros_like(d_row)], axis=-1)
    xy = (cam @ scene.camera_pose[:3, :3].T)[..., :2]
    norm = np.linalg.norm(xy, axis=-1, keepdims=True)
    return xy / np.where(norm > 0, norm, 1.0)


def _gradient_direction(scene: PlannerScene, g_row: np.ndarray, g_col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-xy unit uphill directions of image-plane height gradients, and
    whether the gradient is non-zero."""
    intr = scene.intrinsics
    cam = np.stack([g_col * intr.fx, g_row * intr.fy, np.zeros_like(g_row)], axis=-1)
    xy = (cam @ scene.camera_pose[:3, :3].T)[..., :2]
    norm = np.linalg.norm(xy, axis=-1, keepdims=True)
    return xy / np.where(norm > 0, norm, 1.0), norm[..., 0] > 1e-9


def evaluate_jaw(scene: PlannerScene, stats: SegmentStats, allowed: np.ndarray, gripper: ParallelJaw,
                 centres: np.ndarray, phi: np.ndarray, settings: JawSettings = JawSettings()) -> JawEval:
    """Score planar jaw grasps.

    centres : (n, 2) float (row, col) pixels. phi : (n,) radians, image-plane
        closing direction ``u = (sin phi, cos phi)`` in (row, col).
    allowed : (H, W) bool, pixels a grasp may be centred on (object and not
        masked).
    Returns a :class:`JawEval`; the rule is in the module docstring.
    """
    centres = np.asarray(centres, np.float64).reshape(-1, 2)
    phi = np.asarray(phi, np.float64).reshape(-1)
    n = len(centres)
    intr = scene.intrinsics
    f_mean = 0.5 * (intr.fx + intr.fy)
    u = np.stack([np.sin(phi), np.cos(phi)], axis=1)  # (row, col)
    u_perp = np.stack([u[:, 1], -u[:, 0]], axis=1)

    at_centre = _At(scene.shape, centres[:, 0], centres[:, 1])
    z_top = at_centre.read(scene.height, np.nan)
    centre_ok = at_centre.read(scene.object, False) & np.isfinite(z_top)
    z_top = np.where(centre_ok, z_top, 0.0)
    max_off = min(settings.max_depth_offset, gripper.finger_depth)
    offset = np.clip(settings.depth_fraction * z_top, settings.min_depth_offset, max_off)
    z_g = np.maximum(z_top - offset, settings.floor_margin)
    ok = centre_ok & (z_g < z_top)

    half = int(np.ceil(search_length_px(scene, gripper, settings) / settings.line_step))
    s = np.arange(-half, half + 1) * settings.line_step  # (M,)
    rows = centres[:, 0:1] + s[None, :] * u[:, 0:1]
    cols = centres[:, 1:2] + s[None, :] * u[:, 1:2]
    h_line = _lookup(scene.blocking_height, rows, cols, np.inf)
    below = h_line <= z_g[:, None]

    def contact(side_below: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        has = side_below.any(axis=1)
        first = np.argmax(side_below, axis=1)  # index of the first sample below z_g
        return has, first

    has_p, first_p = contact(below[:, half:])
    has_m, first_m = contact(below[:, half::-1])
    ok &= has_p & has_m
    s_p = (first_p - 0.5) * settings.line_step  # pixels from the centre, > 0
    s_m = (first_m - 0.5) * settings.line_step

    # contact points: the boundary pixel coordinates, deprojected at the depth of the
    # last sample above z_g (the top edge seen by the camera)
    def contact_point(sign: float, dist: np.ndarray, first: np.ndarray):
        last = np.maximum(first - 1, 0) * settings.line_step * sign
        nxt = first * settings.line_step * sign
        r_last, c_last = centres[:, 0] + last * u[:, 0], centres[:, 1] + last * u[:, 1]
        r_next, c_next = centres[:, 0] + nxt * u[:, 0], centres[:, 1] + nxt * u[:, 1]
        at_last = _At(scene.shape, r_last, c_last)
        at_next = _At(scene.shape, r_next, c_next)
        depth = at_last.read(scene.depth, np.nan)
        r_b, c_b = centres[:, 0] + sign * dist * u[:, 0], centres[:, 1] + sign * dist * u[:, 1]
        cam = np.stack([(c_b - intr.cx) * depth / intr.fx, (r_b - intr.cy) * depth / intr.fy, depth], axis=1)
        world = cam @ scene.camera_pose[:3, :3].T + scene.camera_pose[:3, 3]
        g_row = at_last.read(scene.grad_row, 0.0) + at_next.read(scene.grad_row, 0.0)
        g_col = at_last.read(scene.grad_col, 0.0) + at_next.read(scene.grad_col, 0.0)
        uphill, has_normal = _gradient_direction(scene, g_row, g_col)
        return world, -uphill, has_normal, depth

    p_plus, n_plus, hn_p, depth_p = contact_point(1.0, s_p, first_p)
    p_minus, n_minus, hn_m, depth_m = contact_point(-1.0, s_m, first_m)
    ok &= hn_p & hn_m & np.isfinite(depth_p) & np.isfinite(depth_m)

    chord = p_plus[:, :2] - p_minus[:, :2]
    width = np.linalg.norm(chord, axis=1)
    axis_xy = chord / np.where(width > 0, width, 1.0)[:, None]
    ok &= (width > 0) & (width + 2 * settings.finger_gap <= gripper.max_opening)

    u_world = _world_direction(scene, u[:, 0], u[:, 1])
    cone = np.arctan(gripper.friction)
    a_p = np.arccos(np.clip(np.sum(n_plus * u_world, axis=1), -1.0, 1.0))
    a_m = np.arccos(np.clip(np.sum(n_minus * -u_world, axis=1), -1.0, 1.0))
    worst = np.maximum(a_p, a_m)
    ok &= worst <= cone

    # finger strips: from half a step past each contact out to gap + thickness, full finger width
    along = np.linspace(0.0, 1.0, 4)[None, :]
    across = np.linspace(-0.5, 0.5, 3)[None, :]
    h_max = np.full(n, -np.inf)
    for sign, dist, depth in ((1.0, s_p, depth_p), (-1.0, s_m, depth_m)):
        ppm = f_mean / np.where(np.isfinite(depth), depth, scene.min_depth)  # pixels per metre
        start = dist + 0.5 * settings.line_step
        reach = dist + (settings.finger_gap + settings.finger_thickness) * ppm
        a = (start[:, None] + (reach - start)[:, None] * along)[:, :, None]  # (n, 4, 1)
        b = (gripper.finger_width * ppm)[:, None, None] * across[:, None, :]  # (n, 1, 3)
        fr = centres[:, 0, None, None] + sign * a * u[:, 0, None, None] + b * u_perp[:, 0, None, None]
        fc = centres[:, 1, None, None] + sign * a * u[:, 1, None, None] + b * u_perp[:, 1, None, None]
        h = _lookup(scene.blocking_height, fr, fc, np.inf)
        h_max = np.maximum(h_max, h.reshape(n, -1).max(axis=1))
    clearance = z_g - h_max
    ok &= clearance > 0

    mid = 0.5 * (s_p - s_m)
    mid_r, mid_c = centres[:, 0] + mid * u[:, 0], centres[:, 1] + mid * u[:, 1]
    pixel = np.stack([np.rint(mid_r), np.rint(mid_c)], axis=1).astype(np.int64)
    ok &= _lookup(allowed, mid_r, mid_c, False)
    H, W = allowed.shape
    pixel = np.clip(pixel, 0, [H - 1, W - 1])

    centre_xy = 0.5 * (p_plus[:, :2] + p_minus[:, :2])
    position = np.concatenate([centre_xy, (z_g + scene.floor_z)[:, None]], axis=1)
    axis = np.concatenate([axis_xy, np.zeros((n, 1))], axis=1)

    q_fc = np.clip(1.0 - worst / cone, 0.0, 1.0)
    q_centroid = stats.centroid_term(pixel, centre_xy)
    q_clear = np.clip(clearance / settings.clearance_scale, 0.0, 1.0)
    with np.errstate(invalid="ignore"):
        quality = np.where(ok, q_fc * q_centroid * q_clear, 0.0)
    quality = np.nan_to_num(quality, nan=0.0)
    return JawEval(quality=quality, pixel=pixel, position=position, axis=axis, width=width, angle=worst,
                   clearance=clearance)


def antipodal_seeds(scene: PlannerScene, gripper: ParallelJaw, n: int, rng: np.random.Generator,
                    settings: JawSettings = JawSettings()) -> tuple[np.ndarray, np.ndarray]:
    """Dex-Net-style antipodal seeds from depth edges.

    Draws ``n`` edge pixels uniformly (with replacement when there are fewer),
    marches from each along its inward (uphill) gradient until the height
    drops by more than ``edge_step`` below the start, and returns the
    midpoints and closing angles of the marches that found an opposite edge
    within the search length: ``(centres (k, 2) float, phi (k,) radians)``,
    ``k <= n``.
    """
    edges = np.flatnonzero(scene.edge)
    if edges.size == 0 or n <= 0:
        return np.zeros((0, 2)), np.zeros(0)
    pick = edges[rng.choice(edges.size, size=n, replace=edges.size < n)]
    r0, c0 = np.divmod(pick, scene.edge.shape[1])
    g_r, g_c = scene.grad_row[r0, c0], scene.grad_col[r0, c0]
    norm = np.hypot(g_r, g_c)
    good = norm > 0
    u_r, u_c = g_r / np.where(good, norm, 1.0), g_c / np.where(good, norm, 1.0)
    steps = np.arange(1, int(np.ceil(search_length_px(scene, gripper, settings) / settings.line_step)) + 1)
    s = steps * settings.line_step
    rows = r0[:, None] + s[None, :] * u_r[:, None]
    cols = c0[:, None] + s[None, :] * u_c[:, None]
    h = _lookup(scene.blocking_height, rows, cols, -np.inf)
    drop = h < (scene.height[r0, c0] - settings.edge_step)[:, None]
    found = drop.any(axis=1) & good
    last = (np.argmax(drop, axis=1)) * settings.line_step  # distance to the last sample before the drop
    half = 0.5 * last
    centres = np.stack([r0 + half * u_r, c0 + half * u_c], axis=1)[found]
    phi = np.arctan2(u_r, u_c)[found]
    return centres, phi
