"""Planar top-down parallel-jaw grasps (as Dex-Net 4.0's), analytic quality,
vectorised over candidates.

A candidate is a centre pixel ``c`` and an image-plane closing direction
``u`` (an angle ``phi``; ``u`` and ``-u`` are the same grasp). Evaluation:

1. ``z_top`` = height of the centre pixel above the floor, ``D =
   finger_depth - palm_margin`` the deepest grip the palm allows. The rule's
   height is ``z_0 = max(z_top - offset, floor_margin)`` with
   ``offset = clip(depth_fraction * z_top, min_depth_offset,
   min(max_depth_offset, D))``: the fingers reach half-way down the
   object, never less than Dex-Net's 15 mm nor more than its 50 mm (or the
   gripper's finger length less the margin), and never into the floor.
2. Along the line ``c + s u`` (steps of ``line_step`` pixels), everything
   higher than the grasp height that is connected to the centre is what the
   jaw squeezes; each contact lies half a step before the first sample at or
   below it on its side.
3. Palm: the simulator's palm (``finger_depth`` above the fingertips) must
   clear the highest observed point ``h_palm`` between the open fingers' inner
   faces (contacts plus ``width_margin + pre_open_gap`` each side, ``finger_width``
   wide), unknown depth counting as infinitely high. The grasp height is
   raised to ``z_g = max(z_0, h_palm - D)`` and the contacts are found again
   at ``z_g`` (step 2); the grasp is rejected unless, at the new contacts,
   ``h_palm <= z_g + D`` still holds and ``z_g < z_top`` (the centre is
   still squeezed). ``width`` = horizontal distance between the contacts;
   rejected if a side has no contact within the search length or
   ``width + 2 * pre_open_gap > max_opening``. The grasp reports the
   planned width ``min(width + 2 width_margin, max_opening - 2 pre_open_gap)``.
4. Friction cone on 3-D normals: each contact's outward normal has the
   horizontal direction normal to the outline at ``z_g``, whose tangent joins
   the contacts found (as in step 2) on two lines ``contour_offset`` pixels
   either side of the closing line (where one of them finds none, the
   negated, smoothed (``gradient_sigma``) Sobel gradient of the height map at
   the contact, the last sample above and the first below summed), and a tilt ``tau = arctan(1 / m)`` above the
   horizontal, with ``m`` the observed slope across the contact (height drop
   over horizontal run from the last pixel above ``z_g`` to the next) when
   the surface is resolved there (drop at most twice the rise one pixel
   further in plus ``jump_tolerance``), and ``m = inf`` (a vertical wall)
   at a jump the camera cannot resolve. The angle ``alpha = arccos(cos tau (n_h . u))`` to the closing
   line must be at most ``arctan(min(gripper.friction,
   assumed_object_friction))``: the simulator's cone uses ``min(gripper,
   object)`` friction and the object's is hidden, so the planner assumes a
   conservative 0.5 for it (the low end of Dex-Net's 0.5-1.0 parallel-jaw
   friction range, and the coefficient of Dex-Net's and EGAD's analytic
   metrics).
5. Collision: each finger sweeps a ``finger_width``-wide strip from the
   contact out to ``width_margin + pre_open_gap + finger_thickness`` beyond
   it; anything in either strip higher than ``z_g`` (or off the image, or
   without depth) is a collision and rejects the grasp.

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

Implementation: one compiled pass per candidate (:func:`_jaw_rows`, through
:func:`sfo_repro.jit.kernel`) runs steps 1-5 up to the friction cone, reading
only the samples each step needs; the cone's angles and the quality are then
numpy expressions on the few candidates that reach them. The numpy
implementation this replaced is kept as the specification in
``tests/reference_jaw.py``. The two agree bit for bit when the camera looks
straight down (the simulator's camera: its rotation's zero entries make the
camera-to-world products exact in any summation order), and to rounding
otherwise (``tests/test_jaw_kernel.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from sfo_repro.grippers import ParallelJaw
from sfo_repro.jit import kernel
from sfo_repro.planner.settings import JawSettings

if TYPE_CHECKING:  # pragma: no cover
    from sfo_repro.planner.scene import PlannerScene, SegmentStats


@dataclass(frozen=True)
class JawEval:
    """Jaw evaluations of n candidates.

    quality : (n,) in [0, 1]. pixel : (n, 2) int. position : (n, 3) grasp
    centres, world, metres. axis : (n, 3) unit horizontal closing axes.
    width : (n,) contact distance, metres. angle : (n,) worst contact-normal
    angle to the closing line, radians. clearance : (n,) metres.
    planned_width : (n,) metres, the width the grasp reports (``Grasp.width``):
    ``min(width + 2 width_margin, max_opening - 2 pre_open_gap)``.

    A candidate rejected before its contacts were placed (centre off the
    objects, no squeeze, palm collision) has quality 0, NaN in the float
    fields and its rounded, clipped centre as ``pixel``.
    """

    quality: np.ndarray
    pixel: np.ndarray
    position: np.ndarray
    axis: np.ndarray
    width: np.ndarray
    angle: np.ndarray
    clearance: np.ndarray
    planned_width: np.ndarray


def search_length_px(scene: PlannerScene, gripper: ParallelJaw, settings: JawSettings) -> float:
    """Half-length of the closing line, pixels: a full opening plus a finger
    on either side of the centre, at the smallest object depth."""
    f = max(scene.intrinsics.fx, scene.intrinsics.fy)
    return (gripper.max_opening + gripper.pre_open_gap + gripper.finger_thickness) * f / scene.min_depth + 2.0


def evaluate_jaw(scene: PlannerScene, stats: SegmentStats, allowed: np.ndarray, gripper: ParallelJaw,
                 centres: np.ndarray, phi: np.ndarray, settings: JawSettings = JawSettings(),
                 offsets: np.ndarray | None = None) -> JawEval:
    """Score planar jaw grasps.

    centres : (n, 2) float (row, col) pixels. phi : (n,) radians, image-plane
        closing direction ``u = (sin phi, cos phi)`` in (row, col).
    offsets : (n,) metres, each grasp's depth offset below the centre's top
        surface in place of step 1's rule (NaN: the rule), or None (the rule
        for all; the planner's default). The floor margin and the palm's
        raise (step 3) apply either way.
    allowed : (H, W) bool, pixels a grasp may be centred on (object and not
        masked).
    Returns a :class:`JawEval`; the rule is in the module docstring.

    Steps 1-5 run in one compiled pass per candidate (:func:`_jaw_rows`); the
    contact tilts, friction-cone angles, the centroid term and the product
    are then numpy expressions on the candidates that reach the friction
    cone (numpy's ``arctan2`` and ``arccos`` are its own SIMD versions, which
    libm, and so a kernel, does not reproduce bit for bit). A row's numbers
    do not depend on the other rows of the batch.
    """
    centres = np.ascontiguousarray(centres, np.float64).reshape(-1, 2)
    phi = np.asarray(phi, np.float64).reshape(-1)
    n = len(centres)
    u = np.stack([np.sin(phi), np.cos(phi)], axis=1)  # (row, col)
    H, W = allowed.shape
    centre_px = np.minimum(np.maximum(np.rint(centres), 0), [H - 1, W - 1]).astype(np.int64)
    out = JawEval(quality=np.zeros(n), pixel=centre_px,
                  position=np.full((n, 3), np.nan), axis=np.full((n, 3), np.nan), width=np.full(n, np.nan),
                  angle=np.full(n, np.nan), clearance=np.full(n, np.nan), planned_width=np.full(n, np.nan))
    if n == 0:
        return out
    maps = _Maps(scene.blocking_height, scene.height, scene.depth, scene.object, allowed, scene.grad_row,
                 scene.grad_col, scene.points, scene.camera_pose)
    cone_ok = np.zeros(n, np.bool_)
    slope, dot = np.empty((n, 2)), np.empty((n, 2))
    offsets = np.full(n, np.nan) if offsets is None else np.ascontiguousarray(offsets, np.float64).reshape(n)
    _jaw_rows(centres, u, offsets, maps, _constants(scene, gripper, settings), out.pixel, out.position, out.axis, out.width,
              out.clearance, out.planned_width, cone_ok, slope, dot)

    # the friction cone on the grasps every other check admits (step 4), then the quality
    f = np.flatnonzero(cone_ok)
    if f.size == 0:
        return out
    cos = np.cos(np.arctan2(1.0, slope[f])) * dot[f]  # the normals' tilts, then their angles' cosines
    # clipped to [-1, 1], NaN -> -1 (np.nan_to_num's result after the clip)
    a = np.arccos(np.minimum(np.maximum(np.where(np.isnan(cos), -1.0, cos), -1.0), 1.0))
    worst = np.maximum(a[:, 0], a[:, 1])
    cone = np.arctan(min(gripper.friction, settings.assumed_object_friction))
    q_fc = np.minimum(np.maximum(1.0 - worst / cone, 0.0), 1.0)
    q_centroid = stats.centroid_term(out.pixel[f], out.position[f, :2])
    q_clear = np.minimum(np.maximum(out.clearance[f] / settings.clearance_scale, 0.0), 1.0)
    out.angle[f] = worst
    # (no NaN to zero: where worst <= cone the three factors are finite, the clearance positive)
    out.quality[f] = np.where(worst <= cone, q_fc * q_centroid * q_clear, 0.0)
    return out


class _Maps(NamedTuple):
    """The scene's maps a kernel reads (see :class:`PlannerScene`), ``allowed``
    and the (4, 4) camera pose."""

    blocking: np.ndarray
    height: np.ndarray
    depth: np.ndarray
    object: np.ndarray
    allowed: np.ndarray
    grad_row: np.ndarray
    grad_col: np.ndarray
    points: np.ndarray
    pose: np.ndarray


class _Constants(NamedTuple):
    """The scalars of one evaluation (the camera, the gripper, the settings)."""

    f_mean: float  # mean focal length, pixels
    fx: float
    fy: float
    cx: float
    cy: float
    min_depth: float
    floor_z: float
    reach: float  # deepest grip the palm allows, finger_depth - palm_margin
    depth_fraction: float
    min_offset: float
    max_offset: float  # min(max_depth_offset, reach)
    floor_margin: float
    step: float  # line_step
    width_margin: float
    jump_tolerance: float
    contour_offset: float
    finger_width: float
    pre_open_gap: float
    finger_thickness: float
    max_opening: float
    inward_steps: int  # samples per pixel, round(1 / line_step)
    half: int  # samples of the closing line either side of the centre


def _constants(scene: PlannerScene, gripper: ParallelJaw, settings: JawSettings) -> _Constants:
    intr = scene.intrinsics
    reach = gripper.finger_depth - settings.palm_margin
    return _Constants(
        0.5 * (intr.fx + intr.fy), float(intr.fx), float(intr.fy), float(intr.cx), float(intr.cy),
        float(scene.min_depth), float(scene.floor_z), reach, settings.depth_fraction, settings.min_depth_offset,
        min(settings.max_depth_offset, reach), settings.floor_margin, settings.line_step, settings.width_margin,
        settings.jump_tolerance, settings.contour_offset, gripper.finger_width, gripper.pre_open_gap,
        gripper.finger_thickness, gripper.max_opening, int(round(1.0 / settings.line_step)),
        int(np.ceil(search_length_px(scene, gripper, settings) / settings.line_step)))


#: finger-strip samples (step 5): fractions of the way out along the closing line, and
#: of the finger width across it
_ALONG, _ACROSS = np.linspace(0.0, 1.0, 4), np.linspace(-0.5, 0.5, 3)


# ----------------------------------------------------------------------------- kernels
# They repeat the numpy expressions of tests/reference_jaw.py operation for operation
# (same operands, same order), so the coordinates rounded to look maps up are the same
# bits and so are the decisions. A closing line is ``ln = (r0, c0, u0, u1)``: the
# centre (row, col) and the closing direction u.


@kernel
def _read(image, r, c, outside):
    """Nearest pixel of ``image`` at float (row, col) ``(r, c)``; ``outside``
    off the image (and for NaN coordinates)."""
    rr, cc = np.rint(r), np.rint(c)
    if rr >= 0 and rr < image.shape[0] and cc >= 0 and cc < image.shape[1]:
        return image[int(rr), int(cc)]
    return outside


@kernel
def _read_point(points, r, c):
    """The world point ``(x, y, z)`` of the nearest pixel; NaN off the image."""
    rr, cc = np.rint(r), np.rint(c)
    if rr >= 0 and rr < points.shape[0] and cc >= 0 and cc < points.shape[1]:
        i, j = int(rr), int(cc)
        return (points[i, j, 0], points[i, j, 1], points[i, j, 2])
    return (np.nan, np.nan, np.nan)


@kernel
def _sample(image, ln, step, d_r, d_c, j, outside):
    """:func:`_read` at sample ``j`` (signed, from the centre) of the closing
    line ``ln`` shifted by ``d``: at ``(r0 + s u0) + d_r, (c0 + s u1) +
    d_c``, ``s = j step``."""
    s = j * step
    return _read(image, (ln[0] + s * ln[2]) + d_r, (ln[1] + s * ln[3]) + d_c, outside)


@kernel
def _line_height(line, count, blocking, ln, step, side, k):
    """Height of sample ``k`` outward on ``side`` (0: ``+u``, 1: ``-u``) of
    the closing line itself, read once per candidate: ``line[side,
    :count[side]]`` holds the samples read so far."""
    while count[side] <= k:
        j = count[side]
        line[side, j] = _sample(blocking, ln, step, 0.0, 0.0, j if side == 0 else -j, np.inf)
        count[side] = j + 1
    return line[side, k]


@kernel
def _first_below(line, count, blocking, ln, step, half, side, z):
    """Step 2's contact on ``side`` of the closing line at grasp height
    ``z``: whether a sample ``k = 0 .. half`` outward is at or below ``z``,
    and the first one's ``k`` (0 when there is none)."""
    for k in range(half + 1):
        if _line_height(line, count, blocking, ln, step, side, k) <= z:
            return True, k
    return False, 0


@kernel
def _first_below_shifted(blocking, ln, step, d_r, d_c, half, side, z):
    """:func:`_first_below` on the closing line shifted by ``d`` (step 4's
    outline lines), read as it goes."""
    for k in range(half + 1):
        if _sample(blocking, ln, step, d_r, d_c, k if side == 0 else -k, np.inf) <= z:
            return True, k
    return False, 0


@kernel
def _strip_max(strip, s_count, line, count, blocking, ln, step, e_r, e_c, side, k):
    """Highest palm-strip sample over ``0 .. k`` outward on ``side``: the
    strip is the closing line and the lines shifted by ``+-e`` (its edges,
    half a finger width either side); ``strip[side, :s_count[side]]`` holds
    the running maxima computed so far."""
    while s_count[side] <= k:
        j = s_count[side]
        sj = j if side == 0 else -j
        h = max(_line_height(line, count, blocking, ln, step, side, j),
                _sample(blocking, ln, step, -e_r, -e_c, sj, np.inf))
        h = max(h, _sample(blocking, ln, step, e_r, e_c, sj, np.inf))
        strip[side, j] = h if j == 0 else max(strip[side, j - 1], h)
        s_count[side] = j + 1
    return strip[side, k]


@kernel
def _palm_height(strip, s_count, line, count, blocking, ln, step, e_r, e_c, half, gap, first_p, first_m):
    """Step 3's ``h_palm``: the highest palm-strip sample between the open
    fingers' inner faces (contacts ``first_p``, ``first_m`` plus ``gap``
    samples), i.e. samples ``floor(lo) .. ceil(hi)`` about the centre."""
    lo = half - ((first_m - 0.5) + gap)
    hi = half + ((first_p - 0.5) + gap)
    k_hi = int(min(max(np.ceil(hi) - half, 0.0), float(half)))
    k_lo = int(min(max(half - np.floor(lo), 0.0), float(half)))
    return max(_strip_max(strip, s_count, line, count, blocking, ln, step, e_r, e_c, 0, k_hi),
               _strip_max(strip, s_count, line, count, blocking, ln, step, e_r, e_c, 1, k_lo))


@kernel
def _horizontal(pose, a, b):
    """World-xy unit direction of the camera-frame vector ``(a, b, 0)`` (as
    ``(cam @ R.T)[:2]`` normalised, ``R`` the pose's rotation) and its norm
    before normalising."""
    x = (a * pose[0, 0] + b * pose[0, 1]) + 0.0 * pose[0, 2]
    y = (a * pose[1, 0] + b * pose[1, 1]) + 0.0 * pose[1, 2]
    norm = np.sqrt(x * x + y * y)
    d = norm if norm > 0 else 1.0
    return x / d, y / d, norm


@kernel
def _contact(maps, k, ln, sign, first):
    """Steps 3-4 at the contact on side ``sign`` (+-1) whose first sample at
    or below the grasp height is ``first``: the contact's world point (the
    boundary half a step before that sample, deprojected at the depth of the
    last sample above), that depth (NaN off the image), the outward
    horizontal normal from the smoothed gradient (at the last sample above
    and the first below, summed) and whether the gradient is non-zero, and
    the observed slope across the contact (``inf`` for a wall the camera does
    not resolve), whose ``arctan2(1, slope)`` is the normal's tilt.

    Returns ``(x, y, depth, n_x, n_y, has_normal, slope)``."""
    r0, c0, u0, u1 = ln
    last = (max(first - 1, 0) * k.step) * sign
    nxt = (first * k.step) * sign
    r_last, c_last = r0 + last * u0, c0 + last * u1
    r_next, c_next = r0 + nxt * u0, c0 + nxt * u1
    d = _read(maps.depth, r_last, c_last, np.nan)
    dist = (first - 0.5) * k.step
    r_b, c_b = r0 + (sign * dist) * u0, c0 + (sign * dist) * u1
    cam0, cam1 = (c_b - k.cx) * d / k.fx, (r_b - k.cy) * d / k.fy
    pose = maps.pose
    x = ((cam0 * pose[0, 0] + cam1 * pose[0, 1]) + d * pose[0, 2]) + pose[0, 3]
    y = ((cam0 * pose[1, 0] + cam1 * pose[1, 1]) + d * pose[1, 2]) + pose[1, 3]
    g_row = _read(maps.grad_row, r_last, c_last, 0.0) + _read(maps.grad_row, r_next, c_next, 0.0)
    g_col = _read(maps.grad_col, r_last, c_last, 0.0) + _read(maps.grad_col, r_next, c_next, 0.0)
    up_x, up_y, norm = _horizontal(pose, g_col * k.fx, g_row * k.fy)
    # the wall's tilt: on a surface the camera resolves (the drop across the contact no
    # more than twice the rise one pixel further in, plus jump_tolerance) the slope
    # across the contact; a jump is a wall the depth cannot resolve, read as vertical.
    # "Further in" goes past the centre if the contact is next to it.
    inward = ((first - 1 - k.inward_steps) * k.step) * sign
    pl = _read_point(maps.points, r_last, c_last)
    pi = _read_point(maps.points, r0 + inward * u0, c0 + inward * u1)
    pn = _read_point(maps.points, r_next, c_next)
    rise_in = pi[2] - pl[2]
    rise_in = 0.0 if np.isnan(rise_in) else max(rise_in, 0.0)
    drop = pl[2] - pn[2]
    run = abs((pl[0] - pn[0]) * up_x + (pl[1] - pn[1]) * up_y)
    slope = np.inf
    if np.isfinite(drop) and drop <= 2.0 * rise_in + k.jump_tolerance and run > 0:
        slope = max(drop, 0.0) / run
    return x, y, d, -up_x, -up_y, norm > 1e-9, slope


@kernel
def _finger_height(blocking, k, ln, sign, first, d):
    """Step 5: the highest point under the finger on side ``sign``, its strip
    from half a step past the contact (first sample ``first``, depth ``d``)
    out to the gap plus the finger's thickness, full finger width."""
    r0, c0, u0, u1 = ln
    p0, p1 = u1, -u0
    dist = (first - 0.5) * k.step
    ppm = k.f_mean / (d if np.isfinite(d) else k.min_depth)  # pixels per metre
    start = dist + 0.5 * k.step
    reach_px = dist + ((k.width_margin + k.pre_open_gap) + k.finger_thickness) * ppm
    h_max = -np.inf
    for ka in range(len(_ALONG)):
        a = start + (reach_px - start) * _ALONG[ka]
        for kb in range(len(_ACROSS)):
            b = (k.finger_width * ppm) * _ACROSS[kb]
            h_max = max(h_max, _read(blocking, (r0 + (sign * a) * u0) + b * p0, (c0 + (sign * a) * u1) + b * p1,
                                     np.inf))
    return h_max


@kernel
def _contact_dot(pose, k, ln, uw_x, uw_y, sign, use_outline, f_a, f_b, n_x, n_y):
    """Step 4's ``n_h . (sign u)`` at the contact on side ``sign``: the
    horizontal normal ``n_h`` is the outline's, normal to the tangent that
    joins the contacts (first samples ``f_a``, ``f_b``) on the lines
    ``+-contour_offset`` across the closing line, turned outward, when
    ``use_outline``; else the gradient's ``(n_x, n_y)``. ``(uw_x, uw_y)`` is
    ``u`` in the world."""
    if use_outline:
        u0, u1 = ln[2], ln[3]
        s_ab = (f_a - 0.5) * k.step - (f_b - 0.5) * k.step
        t_row = (sign * s_ab) * u0 + (2 * k.contour_offset) * u1
        t_col = (sign * s_ab) * u1 + (2 * k.contour_offset) * -u0
        t_x, t_y, _ = _horizontal(pose, t_col / k.fx, t_row / k.fy)
        n_x, n_y = t_y, -t_x
        if (n_x * sign) * uw_x + (n_y * sign) * uw_y < 0:
            n_x, n_y = -n_x, -n_y
    if sign > 0:
        return n_x * uw_x + n_y * uw_y
    return n_x * -uw_x + n_y * -uw_y


@kernel
def _jaw_rows(centres, u, offsets, maps, k, pixel, position, axis, width, clearance, planned, cone_ok, slope, dot):
    """Steps 1-5 of the module docstring for each candidate row, up to the
    friction cone. For the rows whose squeeze and palm check pass, writes
    ``pixel``, ``position``, ``axis``, ``width``, ``clearance`` and
    ``planned`` (other rows are left alone); for those that also pass every
    other check, sets ``cone_ok`` and the two contacts' ``slope`` (tilt
    ``arctan2(1, slope)``) and ``dot`` (horizontal normal . outward closing
    direction), columns (+ side, - side). ``offsets`` : (n,) metres, each
    row's depth offset below ``z_top``, NaN for step 1's rule. ``maps`` :
    :class:`_Maps`; ``k`` : :class:`_Constants`."""
    H, W = maps.object.shape
    half, step, blocking = k.half, k.step, maps.blocking
    # per candidate: the closing line's samples and the palm strip's running maxima,
    # outward on each side, filled as far as a step asks for them
    line, strip = np.empty((2, half + 1)), np.empty((2, half + 1))
    count, s_count = np.zeros(2, np.int64), np.zeros(2, np.int64)
    for i in range(len(centres)):
        r0, c0, u0, u1 = centres[i, 0], centres[i, 1], u[i, 0], u[i, 1]
        ln = (r0, c0, u0, u1)
        p0, p1 = u1, -u0  # u_perp
        # step 1: the centre pixel and the rule's grasp height
        rr, rc = np.rint(r0), np.rint(c0)
        if not (rr >= 0 and rr < H and rc >= 0 and rc < W):
            continue
        z_top = maps.height[int(rr), int(rc)]
        if not (maps.object[int(rr), int(rc)] and np.isfinite(z_top)):
            continue
        centre_depth = maps.depth[int(rr), int(rc)]
        if not np.isfinite(centre_depth):
            centre_depth = k.min_depth
        offset = offsets[i]
        if np.isnan(offset):
            offset = min(max(k.depth_fraction * z_top, k.min_offset), k.max_offset)
        z_rule = max(z_top - offset, k.floor_margin)

        # steps 2-3: contacts, then raise the grasp until the palm clears and squeeze again
        count[:] = 0
        s_count[:] = 0
        ppm_c = k.f_mean / centre_depth  # pixels per metre at the centre's depth
        edge = (0.5 * k.finger_width) * ppm_c  # the palm strip's half width, pixels
        e_r, e_c = edge * p0, edge * p1
        gap = (k.width_margin + k.pre_open_gap) * ppm_c / step  # samples, >= 0
        _, first_p = _first_below(line, count, blocking, ln, step, half, 0, z_rule)
        _, first_m = _first_below(line, count, blocking, ln, step, half, 1, z_rule)
        palm = _palm_height(strip, s_count, line, count, blocking, ln, step, e_r, e_c, half, gap, first_p, first_m)
        z_g = max(z_rule, palm - k.reach)
        if not z_g < z_top:
            continue
        has_p, first_p = _first_below(line, count, blocking, ln, step, half, 0, z_g)
        has_m, first_m = _first_below(line, count, blocking, ln, step, half, 1, z_g)
        if not (has_p and has_m and first_p > 0 and first_m > 0):
            continue
        palm = _palm_height(strip, s_count, line, count, blocking, ln, step, e_r, e_c, half, gap, first_p, first_m)
        if not palm <= z_g + k.reach + 1e-9:
            continue

        # steps 3-4 at the two contacts, the width
        xp, yp, d_p, np_x, np_y, hn_p, slope_p = _contact(maps, k, ln, 1.0, first_p)
        xm, ym, d_m, nm_x, nm_y, hn_m, slope_m = _contact(maps, k, ln, -1.0, first_m)
        ok = hn_p and hn_m and np.isfinite(d_p) and np.isfinite(d_m)
        ch_x, ch_y = xp - xm, yp - ym
        wd = np.sqrt(ch_x * ch_x + ch_y * ch_y)
        ok = ok and wd > 0 and wd + 2 * k.pre_open_gap <= k.max_opening
        cap, want = k.max_opening - 2 * k.pre_open_gap, wd + 2 * k.width_margin
        planned[i] = want if (np.isnan(want) or want <= cap) else cap
        # step 5: anything under the fingers higher than z_g collides
        clear = z_g - max(max(-np.inf, _finger_height(blocking, k, ln, 1.0, first_p, d_p)),
                          _finger_height(blocking, k, ln, -1.0, first_m, d_m))
        ok = ok and clear > 0
        # the grasp's pixel: midway between the contacts, an allowed pixel
        mid = 0.5 * ((first_p - 0.5) * step - (first_m - 0.5) * step)
        mid_r, mid_c = r0 + mid * u0, c0 + mid * u1
        ok = ok and _read(maps.allowed, mid_r, mid_c, False)
        pixel[i, 0] = int(min(max(np.rint(mid_r), 0.0), H - 1.0))
        pixel[i, 1] = int(min(max(np.rint(mid_c), 0.0), W - 1.0))
        position[i, 0], position[i, 1], position[i, 2] = 0.5 * (xp + xm), 0.5 * (yp + ym), z_g + k.floor_z
        wd_safe = wd if wd > 0 else 1.0
        axis[i, 0], axis[i, 1], axis[i, 2] = ch_x / wd_safe, ch_y / wd_safe, 0.0
        width[i], clearance[i] = wd, clear
        if not ok:
            continue

        # step 4's horizontal normals: the outline's where both lines +-contour_offset
        # across the closing line find contacts, else the smoothed gradient's
        uw_x, uw_y, _ = _horizontal(maps.pose, u1 / k.fx, u0 / k.fy)  # u in the world
        d_r, d_c = k.contour_offset * p0, k.contour_offset * p1
        a_p, fa_p = _first_below_shifted(blocking, ln, step, d_r, d_c, half, 0, z_g)
        a_m, fa_m = _first_below_shifted(blocking, ln, step, d_r, d_c, half, 1, z_g)
        d_r, d_c = -k.contour_offset * p0, -k.contour_offset * p1
        b_p, fb_p = _first_below_shifted(blocking, ln, step, d_r, d_c, half, 0, z_g)
        b_m, fb_m = _first_below_shifted(blocking, ln, step, d_r, d_c, half, 1, z_g)
        dot[i, 0] = _contact_dot(maps.pose, k, ln, uw_x, uw_y, 1.0, a_p and b_p and fa_p > 0 and fb_p > 0,
                                 fa_p, fb_p, np_x, np_y)
        dot[i, 1] = _contact_dot(maps.pose, k, ln, uw_x, uw_y, -1.0, a_m and b_m and fa_m > 0 and fb_m > 0,
                                 fa_m, fb_m, nm_x, nm_y)
        slope[i, 0], slope[i, 1] = slope_p, slope_m
        cone_ok[i] = True


def antipodal_seeds(scene: PlannerScene, gripper: ParallelJaw, n: int, rng: np.random.Generator,
                    settings: JawSettings = JawSettings()) -> tuple[np.ndarray, np.ndarray]:
    """Dex-Net-style antipodal seeds from depth edges.

    Draws ``n`` edge pixels uniformly (with replacement when there are fewer),
    marches from each along its inward (uphill) gradient until the height
    drops by more than ``edge_step`` below the start, and returns the
    midpoints and closing angles of the marches that found an opposite edge
    within the search length: ``(centres (k, 2) float, phi (k,) radians)``,
    ``k <= n``. (The one draw, ``rng.choice``, is numpy's; the march is
    :func:`_march`.)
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
    n_steps = int(np.ceil(search_length_px(scene, gripper, settings) / settings.line_step))
    found = good.copy()
    last = np.zeros(len(pick))
    _march(r0, c0, u_r, u_c, scene.blocking_height, scene.height, settings.edge_step, settings.line_step, n_steps,
           found, last)
    half = 0.5 * last
    centres = np.stack([r0 + half * u_r, c0 + half * u_c], axis=1)[found]
    phi = np.arctan2(u_r, u_c)[found]
    return centres, phi


@kernel
def _march(r0, c0, u_r, u_c, blocking, height, edge_step, step, n_steps, found, last):
    """The antipodal march from each seed pixel ``(r0, c0)`` (int) along
    ``u``: samples ``k step``, ``k = 1 .. n_steps``, until the first whose
    height (``-inf`` off the image) is more than ``edge_step`` below the
    seed's. Clears ``found`` for the marches without one; ``last`` = the
    distance to the sample before it (``(k - 1) step``)."""
    for i in range(len(r0)):
        if not found[i]:
            continue
        floor = height[r0[i], c0[i]] - edge_step
        found[i] = False
        for k in range(1, n_steps + 1):
            s = k * step
            if _read(blocking, r0[i] + s * u_r[i], c0[i] + s * u_c[i], -np.inf) < floor:
                found[i], last[i] = True, (k - 1) * step
                break


def antipodal_depth_grasps(scene: PlannerScene, gripper: ParallelJaw, allowed: np.ndarray, rng: np.random.Generator,
                           settings: JawSettings = JawSettings()) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """gqcnn's antipodal depth-image grasp sampler on the scene's depth image.

    Follows ``AntipodalDepthImageGraspSampler._sample_antipodal_grasps``
    (``gqcnn/grasping/image_grasp_sampler.py`` of BerkeleyAutomation/gqcnn),
    with the constants ``settings.antipodal``
    (:class:`~sfo_repro.planner.settings.AntipodalSamplerSettings`):

    1. the depth image (missing depth read as the deepest observed) smoothed
       by a Gaussian of ``gradient_sigma`` pixels; its ``np.gradient`` per
       pixel; the edge pixels are the ``allowed`` pixels (gqcnn's segmask)
       whose gradient magnitude exceeds ``depth_grad_thresh``;
    2. each edge pixel's 2-D normal is its gradient's direction (towards
       larger depth: out of the object, down its side);
    3. pairs of distinct edge pixels less than the opening apart in pixels
       (``max_opening`` at the smallest object depth) whose normals face each
       other (``n1 . n2 < -cos(arctan mu)``) and whose line lies inside both
       friction cones: ``n1 . v >= cos(arctan mu)`` and ``n2 . (-v) >=
       cos(arctan mu)`` with ``v`` the unit vector from the second pixel to the
       first, ``mu = friction_coef`` (strictly inside, as gqcnn's ``beta <
       alpha``);
    4. ``min(max_rejection_samples, pairs)`` of them drawn without
       replacement, in that random order kept while their two contacts' world
       points lie at most ``max_opening`` apart and the centre
       ``(p1 + p2) // 2`` (integer pixels, as gqcnn) has depth, until
       ``samples`` grasps are made; each pair gives ``depth_samples_per_grasp``
       grasps at depth offsets uniform in ``[min_depth_offset,
       min(max_depth_offset, finger_depth - palm_margin)]``.

    gqcnn's image-border margin (``min_dist_from_boundary``) is not applied:
    the bin lies well inside our image and ``allowed`` keeps to its
    footprint. Returns ``(centres (m, 2) float pixels, phi (m,) closing
    angles, offsets (m,) metres)``, ``m <= samples``, deterministic for one
    scene, mask and generator state. The pairs themselves
    (:func:`antipodal_depth_pairs`) do not depend on the generator.
    """
    a = settings.antipodal
    p1, p2 = antipodal_depth_pairs(scene, gripper, allowed, settings)
    n_pairs = len(p1)
    k = max(int(a.depth_samples_per_grasp), 1)
    if n_pairs == 0 or a.samples <= 0:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    pick = rng.choice(n_pairs, size=min(a.max_rejection_samples, n_pairs), replace=False)
    p1, p2 = p1[pick], p2[pick]
    x1, x2 = scene.points[p1[:, 0], p1[:, 1]], scene.points[p2[:, 0], p2[:, 1]]
    centre = (p1 + p2) // 2
    ok = (np.linalg.norm(x2 - x1, axis=1) <= gripper.max_opening) & np.isfinite(scene.depth[centre[:, 0], centre[:, 1]])
    keep = np.flatnonzero(ok)[:int(np.ceil(a.samples / k))]
    axis = (p2[keep] - p1[keep]).astype(np.float64)
    phi = np.arctan2(axis[:, 0], axis[:, 1])
    hi = min(a.max_depth_offset, gripper.finger_depth - settings.palm_margin)
    offsets = a.min_depth_offset + (hi - a.min_depth_offset) * rng.random((len(keep), k))
    m = min(a.samples, len(keep) * k)
    centres = np.repeat(centre[keep].astype(np.float64), k, axis=0)[:m]
    return centres, np.repeat(phi, k)[:m], offsets.reshape(-1)[:m]


def antipodal_depth_pairs(scene: PlannerScene, gripper: ParallelJaw, allowed: np.ndarray,
                          settings: JawSettings = JawSettings()) -> tuple[np.ndarray, np.ndarray]:
    """Steps 1-3 of :func:`antipodal_depth_grasps`: every antipodal pair of
    edge pixels, ``(p1 (n, 2) int, p2 (n, 2) int)`` (row, col), each
    unordered pair once, in lexicographic order of (index of p1, index of p2)
    among the edge pixels in raster order. Cached on the scene per mask,
    gripper and settings (they depend on nothing else)."""
    from scipy import ndimage

    a = settings.antipodal
    key = ("antipodal_depth", allowed.tobytes(), gripper.max_opening, a)
    cache = scene._cache.setdefault("antipodal_depth", {})
    if key in cache:
        return cache[key]
    depth = scene.depth
    fill = np.nanmax(depth) if np.isfinite(depth).any() else 0.0
    smooth = ndimage.gaussian_filter(np.where(np.isfinite(depth), depth, fill), a.gradient_sigma)
    g_row, g_col = np.gradient(smooth)
    edge = allowed & (np.hypot(g_row, g_col) > a.depth_grad_thresh)
    pix = np.argwhere(edge)
    empty = (np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64))
    if len(pix) < 2:
        cache[key] = empty
        return empty
    # an edge's gradient exceeds the threshold, so it is never zero (gqcnn's (1, 0) fallback never applies)
    normals = np.stack([g_row[edge], g_col[edge]], axis=1) / np.hypot(g_row[edge], g_col[edge])[:, None]
    width_px = gripper.max_opening * max(scene.intrinsics.fx, scene.intrinsics.fy) / scene.min_depth
    cos_cone = float(np.cos(np.arctan(a.friction_coef)))
    count = _antipodal_pairs(pix, normals, width_px, cos_cone, np.zeros((0, 2), np.int64))
    ij = np.empty((count, 2), np.int64)
    _antipodal_pairs(pix, normals, width_px, cos_cone, ij)
    out = (pix[ij[:, 0]], pix[ij[:, 1]])
    cache[key] = out
    return out


@kernel
def _antipodal_pairs(pix, normals, width_px, cos_cone, out):
    """gqcnn's pair test (:func:`antipodal_depth_pairs`) over every pair
    ``i < j`` of the edge pixels ``pix`` (raster order, so a pair's row gap
    only grows with ``j``): distance in pixels in ``(0, width_px)``, normals
    facing (``n_i . n_j < -cos_cone``) and the line inside both cones
    (``n_i . v > cos_cone`` and ``n_j . (-v) > cos_cone``, ``v`` the unit vector
    from ``j`` to ``i``; gqcnn's ``arccos(.) < arctan(mu)``). Writes the pairs
    ``(i, j)`` into ``out`` when it has room (rows in (i, j) order) and returns
    how many there are."""
    n = len(pix)
    w2 = width_px * width_px
    k = 0
    for i in range(n):
        ri, ci = pix[i, 0], pix[i, 1]
        for j in range(i + 1, n):
            dr = ri - pix[j, 0]
            if -dr > width_px:
                break
            dc = ci - pix[j, 1]
            d2 = float(dr * dr + dc * dc)
            if not (d2 > 0.0 and d2 < w2):
                continue
            if normals[i, 0] * normals[j, 0] + normals[i, 1] * normals[j, 1] >= -cos_cone:
                continue
            d = np.sqrt(d2)
            vr, vc = dr / d, dc / d
            if normals[i, 0] * vr + normals[i, 1] * vc <= cos_cone:
                continue
            if -(normals[j, 0] * vr + normals[j, 1] * vc) <= cos_cone:
                continue
            if k < len(out):
                out[k, 0], out[k, 1] = i, j
            k += 1
    return k
