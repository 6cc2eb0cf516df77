"""The numpy parallel-jaw evaluation and antipodal seeding that
``sfo_repro.planner.jaw``'s compiled kernels replace, kept verbatim as their
specification (tests/test_jaw_kernel.py checks the kernels against it). Not
used by the library.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sfo_repro.grippers import ParallelJaw
from sfo_repro.planner.jaw import JawEval, JawSettings, search_length_px

if TYPE_CHECKING:  # pragma: no cover
    from sfo_repro.planner.core import PlannerScene, SegmentStats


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

    def read_points(self, scene: PlannerScene) -> np.ndarray:
        """(..., 3) world points of the scene there; NaN off the image."""
        return np.where(self.inside[..., None], scene.points.reshape(-1, 3)[self.index], np.nan)


def _lookup(image: np.ndarray, rows: np.ndarray, cols: np.ndarray, outside) -> np.ndarray:
    """Nearest-pixel lookup of float coordinates; ``outside`` off the image."""
    return _At(image.shape[:2], rows, cols).read(image, outside)


def _scene_lookup(scene: PlannerScene, name: str, rows: np.ndarray, cols: np.ndarray, outside: float) -> np.ndarray:
    """:func:`_lookup` of the scene's map ``name`` (the same values): the
    nearest pixel's indices are clamped to the border of the scene's padded
    copy of the map (:meth:`PlannerScene.padded`), which holds ``outside``."""
    H, W = scene.shape
    image = scene.padded(name, outside)
    r = np.rint(rows).astype(np.intp)
    c = np.rint(cols).astype(np.intp)
    np.minimum(np.maximum(r, -1, out=r), H, out=r)  # np.clip, without its overhead
    np.minimum(np.maximum(c, -1, out=c), W, out=c)
    r *= W + 2
    r += c
    r += W + 3
    return image.ravel()[r]


class _LineReader:
    """:func:`_scene_lookup` along (n, M) sample lines ``rows + d_rows``,
    ``cols + d_cols`` (the same values), reusing its index buffers for the
    several lines read around one set of closing lines.

    monotone : every row of ``rows`` and of ``cols`` is monotone along its
        last axis (straight sample lines), so the extremes of a row, also
        after adding a per-row offset and rounding, are its two end samples:
        the on-the-map check reads those alone.
    """

    def __init__(self, scene: PlannerScene, rows: np.ndarray, cols: np.ndarray, monotone: bool = False):
        self.scene, self.rows, self.cols, self.monotone = scene, rows, cols, monotone
        self.fr, self.fc = np.empty_like(rows), np.empty_like(cols)
        self.ir = np.empty(rows.shape, np.intp)

    def _within(self, fr: np.ndarray, fc: np.ndarray, H: int, W: int, B: int) -> bool:
        """Whether every rounded sample lies on the map or its ``B`` border (False for NaN)."""
        if not fr.size:
            return False
        if self.monotone and fr.shape[-1] > 1:
            fr, fc = fr[..., [0, -1]], fc[..., [0, -1]]
        return bool(fr.min() >= -B and fr.max() <= H - 1 + B and fc.min() >= -B and fc.max() <= W - 1 + B)

    def read(self, name: str, outside: float, d_rows=None, d_cols=None) -> np.ndarray:
        H, W = self.scene.shape
        fr, fc, ir = self.fr, self.fc, self.ir
        if d_rows is None:
            np.rint(self.rows, out=fr)
            np.rint(self.cols, out=fc)
        else:
            np.rint(np.add(self.rows, d_rows, out=fr), out=fr)
            np.rint(np.add(self.cols, d_cols, out=fc), out=fc)
        B = _LINE_BORDER
        if self._within(fr, fc, H, W, B):
            # every sample lands on the map or its wide border: no clamping; the flat index
            # (integer-valued floats, exact) is formed before the one conversion to integers
            fr *= W + 2 * B
            fr += fc
            fr += B * (W + 2 * B) + B
            np.copyto(ir, fr, casting="unsafe")
            return np.take(self.scene.padded(name, outside, B).ravel(), ir)
        ic = np.empty(fc.shape, np.intp)
        np.copyto(ir, fr, casting="unsafe")  # fr.astype(np.intp)
        np.copyto(ic, fc, casting="unsafe")
        np.minimum(np.maximum(ir, -1, out=ir), H, out=ir)
        np.minimum(np.maximum(ic, -1, out=ic), W, out=ic)
        ir *= W + 2
        ir += ic
        ir += W + 3
        return np.take(self.scene.padded(name, outside).ravel(), ir)


#: pixels of ``outside`` around the maps that :class:`_LineReader` reads without clamping
_LINE_BORDER = 64


def _first_below(h: np.ndarray, z: np.ndarray, half: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For (n, M) heights along lines centred at sample ``half``: whether
    each side (``+``: samples ``half, half + 1, ...``; ``-``: ``half, half - 1,
    ...``) has a sample at or below ``z`` (n,), and the first such sample's
    index from the centre (0 when there is none)."""
    below = h <= z[:, None]
    rows = np.arange(len(h))
    plus, minus = below[:, half:], below[:, half::-1]
    first_p, first_m = np.argmax(plus, axis=1), np.argmax(minus, axis=1)
    return plus[rows, first_p], first_p, minus[rows, first_m], first_m


def _world_direction(scene: PlannerScene, d_row: np.ndarray, d_col: np.ndarray) -> np.ndarray:
    """(n, 2) unit world-xy directions of image displacements (or of image
    gradients, after the caller swaps in focal-length weights)."""
    intr = scene.intrinsics
    cam = np.stack([d_col / intr.fx, d_row / intr.fy, np.zeros_like(d_row)], axis=-1)
    xy = (cam @ scene.camera_pose[:3, :3].T)[..., :2]
    norm = np.sqrt((xy * xy).sum(axis=-1, keepdims=True))  # np.linalg.norm's arithmetic
    return xy / np.where(norm > 0, norm, 1.0)


def _gradient_direction(scene: PlannerScene, g_row: np.ndarray, g_col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World-xy unit uphill directions of image-plane height gradients, and
    whether the gradient is non-zero."""
    intr = scene.intrinsics
    cam = np.stack([g_col * intr.fx, g_row * intr.fy, np.zeros_like(g_row)], axis=-1)
    xy = (cam @ scene.camera_pose[:3, :3].T)[..., :2]
    norm = np.sqrt((xy * xy).sum(axis=-1, keepdims=True))  # np.linalg.norm's arithmetic
    return xy / np.where(norm > 0, norm, 1.0), norm[..., 0] > 1e-9


def evaluate_jaw(scene: PlannerScene, stats: SegmentStats, allowed: np.ndarray, gripper: ParallelJaw,
                 centres: np.ndarray, phi: np.ndarray, settings: JawSettings = JawSettings()) -> JawEval:
    """Score planar jaw grasps.

    centres : (n, 2) float (row, col) pixels. phi : (n,) radians, image-plane
        closing direction ``u = (sin phi, cos phi)`` in (row, col).
    allowed : (H, W) bool, pixels a grasp may be centred on (object and not
        masked).
    Returns a :class:`JawEval`; the rule is in the module docstring.

    The steps run on the candidates still standing: the closing lines only
    for centres on an object pixel, the contacts, normals and finger strips
    only for grasps whose squeeze and palm check passed (each row is computed
    on its own, so a row's numbers do not depend on the others).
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
    centre_depth = at_centre.read(scene.depth, np.nan)
    centre_depth = np.where(np.isfinite(centre_depth), centre_depth, scene.min_depth)
    reach = gripper.finger_depth - settings.palm_margin  # deepest grip the palm allows
    max_off = min(settings.max_depth_offset, reach)
    offset = np.minimum(np.maximum(settings.depth_fraction * z_top, settings.min_depth_offset), max_off)
    z_rule = np.maximum(z_top - offset, settings.floor_margin)

    H, W = allowed.shape
    centre_px = np.minimum(np.maximum(np.rint(centres), 0), [H - 1, W - 1]).astype(np.int64)
    out = JawEval(quality=np.zeros(n), pixel=centre_px,
                  position=np.full((n, 3), np.nan), axis=np.full((n, 3), np.nan), width=np.full(n, np.nan),
                  angle=np.full(n, np.nan), clearance=np.full(n, np.nan), planned_width=np.full(n, np.nan))
    a = np.flatnonzero(centre_ok)
    if a.size == 0:
        return out
    squeezed = _squeeze(scene, gripper, settings, centres[a], u[a], u_perp[a], z_top[a], z_rule[a],
                        centre_depth[a], f_mean, reach)
    keep, z_g, first_p, first_m, rows, cols = squeezed
    if keep.size == 0:
        return out
    b = a[keep]
    _grip(scene, stats, allowed, gripper, settings, centres[b], u[b], u_perp[b], z_g, first_p, first_m,
          rows, cols, f_mean, out, b)
    return out


def _squeeze(scene, gripper, settings, centres, u, u_perp, z_top, z_rule, centre_depth, f_mean, reach):
    """Steps 1-3 of the module docstring (grasp height, contacts, palm) for
    centres on object pixels. Returns the positions of the grasps that pass,
    and their grasp heights, contact samples (``first_p``, ``first_m``) and
    closing lines (rows, cols)."""
    half = int(np.ceil(search_length_px(scene, gripper, settings) / settings.line_step))
    s = np.arange(-half, half + 1) * settings.line_step  # (M,)
    rows = centres[:, 0:1] + s[None, :] * u[:, 0:1]
    cols = centres[:, 1:2] + s[None, :] * u[:, 1:2]
    lines = _LineReader(scene, rows, cols, monotone=True)
    h_line = lines.read("blocking_height", np.inf)

    def squeeze(z_g: np.ndarray):
        """Contacts at grasp height z_g: first samples at or below it on each side."""
        has_p, first_p, has_m, first_m = _first_below(h_line, z_g, half)
        return has_p & has_m, first_p, first_m

    # the palm strip's heights, full finger width (three lines across it; the middle one
    # is the closing line itself): independent of the grasp height, so read once, and
    # kept as running maxima outward from the centre (every palm window holds the centre)
    ppm_c = f_mean / centre_depth  # pixels per metre at the centre's depth
    h_strip = h_line
    for w in (-0.5, 0.5):
        off = (w * gripper.finger_width * ppm_c)[:, None]
        h_w = lines.read("blocking_height", np.inf, off * u_perp[:, 0:1], off * u_perp[:, 1:2])
        h_strip = np.maximum(h_strip, h_w, out=None if h_strip is h_line else h_strip)
    up_max = np.maximum.accumulate(h_strip[:, half:], axis=1)  # samples half .. half + k
    down_max = np.maximum.accumulate(h_strip[:, half::-1], axis=1)  # samples half - k .. half
    at_row = np.arange(len(h_line))
    gap = (settings.width_margin + gripper.pre_open_gap) * ppm_c / settings.line_step  # samples, >= 0

    def palm_height(first_p: np.ndarray, first_m: np.ndarray) -> np.ndarray:
        """Highest observed point under the palm: the strip between the open
        fingers' inner faces (contacts plus the pre-open gap), full finger width,
        i.e. the strip's samples ``floor(lo) .. ceil(hi)`` (a window about the
        centre sample, as ``gap >= 0``)."""
        lo = half - (first_m - 0.5 + gap)
        hi = half + (first_p - 0.5 + gap)
        k_hi = np.minimum(np.maximum(np.ceil(hi) - half, 0), half).astype(np.intp)
        k_lo = np.minimum(np.maximum(half - np.floor(lo), 0), half).astype(np.intp)
        return np.maximum(up_max[at_row, k_hi], down_max[at_row, k_lo])

    # the palm sits finger_depth above the fingertips: raise the grasp until it clears
    # the highest point between the fingers, then squeeze again at the new height
    found, first_p, first_m = squeeze(z_rule)
    z_g = np.maximum(z_rule, palm_height(first_p, first_m) - reach)
    ok = z_g < z_top
    found, first_p, first_m = squeeze(z_g)
    ok &= found & (first_p > 0) & (first_m > 0)
    palm = palm_height(first_p, first_m)
    ok &= palm <= z_g + reach + 1e-9
    keep = np.flatnonzero(ok)
    return keep, z_g[keep], first_p[keep], first_m[keep], rows[keep], cols[keep]


def _grip(scene, stats, allowed, gripper, settings, centres, u, u_perp, z_g, first_p, first_m, rows, cols,
          f_mean, out: JawEval, at: np.ndarray) -> None:
    """Steps 3-5 of the module docstring (width, normals, friction, finger
    strips) and the quality, for grasps that passed :func:`_squeeze`; writes
    their rows ``at`` of ``out``."""
    intr = scene.intrinsics
    n = len(centres)
    half = (rows.shape[1] - 1) // 2
    ok = np.ones(n, bool)
    s_p = (first_p - 0.5) * settings.line_step  # pixels from the centre, > 0
    s_m = (first_m - 0.5) * settings.line_step

    # contact points: the boundary pixel coordinates, deprojected at the depth of the
    # last sample above z_g (the top edge seen by the camera)
    # (both sides in one pass: each row is computed on its own, so stacking the two sides
    # gives the same numbers with half the calls)
    def contact_point(sign: np.ndarray, dist: np.ndarray, first: np.ndarray):
        centres, u = centres2, u2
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
        # the wall's tilt: on a surface the camera resolves (the drop across the contact no
        # more than twice the rise one pixel inside, plus jump_tolerance) the slope across
        # the contact; a jump is a wall the depth cannot resolve, read as vertical
        step = int(round(1.0 / settings.line_step))
        # one pixel further in along the inward direction, past the centre if the contact is
        # next to it (clamping at the centre made rise_in 0 there and read every visible
        # slope beside the centre as an unresolved, vertical wall)
        r_in = centres[:, 0] + (first - 1 - step) * settings.line_step * sign * u[:, 0]
        c_in = centres[:, 1] + (first - 1 - step) * settings.line_step * sign * u[:, 1]
        at_in = _At(scene.shape, r_in, c_in)
        p_last = at_last.read_points(scene)
        p_in = at_in.read_points(scene)
        p_next = at_next.read_points(scene)
        with np.errstate(invalid="ignore", divide="ignore"):
            rise_in = np.nan_to_num(np.maximum(p_in[:, 2] - p_last[:, 2], 0.0))
            drop = p_last[:, 2] - p_next[:, 2]
            run = np.abs(np.sum((p_last[:, :2] - p_next[:, :2]) * uphill, axis=1))
            resolved = np.isfinite(drop) & (drop <= 2.0 * rise_in + settings.jump_tolerance) & (run > 0)
            slope = np.where(resolved, np.maximum(drop, 0.0) / np.where(run > 0, run, 1.0), np.inf)
        tilt = np.arctan2(1.0, slope)  # outward normal above the horizontal, radians
        return world, -uphill, tilt, has_normal, depth

    centres2, u2 = np.concatenate([centres, centres]), np.concatenate([u, u])
    sides = contact_point(np.repeat([1.0, -1.0], n), np.concatenate([s_p, s_m]), np.concatenate([first_p, first_m]))
    (p_plus, n_plus, t_plus, hn_p, depth_p), (p_minus, n_minus, t_minus, hn_m, depth_m) = (
        tuple(v[:n] for v in sides), tuple(v[n:] for v in sides))

    ok &= hn_p & hn_m & np.isfinite(depth_p) & np.isfinite(depth_m)

    chord = p_plus[:, :2] - p_minus[:, :2]
    width = np.sqrt((chord * chord).sum(axis=1))  # np.linalg.norm's arithmetic
    axis_xy = chord / np.where(width > 0, width, 1.0)[:, None]
    ok &= (width > 0) & (width + 2 * gripper.pre_open_gap <= gripper.max_opening)
    planned = np.minimum(width + 2 * settings.width_margin, gripper.max_opening - 2 * gripper.pre_open_gap)

    # finger strips: from half a step past each contact out to gap + thickness, full finger width
    along = np.linspace(0.0, 1.0, 4)[None, :]
    across = np.linspace(-0.5, 0.5, 3)[None, :]
    # (both fingers in one pass, rows [0, n) the + side, [n, 2 n) the - side)
    sign = np.repeat([1.0, -1.0], n)[:, None, None]
    dist, depth = np.concatenate([s_p, s_m]), np.concatenate([depth_p, depth_m])
    c2, u_2, up2 = centres2, u2, np.concatenate([u_perp, u_perp])
    ppm = f_mean / np.where(np.isfinite(depth), depth, scene.min_depth)  # pixels per metre
    start = dist + 0.5 * settings.line_step
    reach_px = dist + (settings.width_margin + gripper.pre_open_gap + gripper.finger_thickness) * ppm
    a = (start[:, None] + (reach_px - start)[:, None] * along)[:, :, None]  # (2n, 4, 1)
    b = (gripper.finger_width * ppm)[:, None, None] * across[:, None, :]  # (2n, 1, 3)
    fr = c2[:, 0, None, None] + sign * a * u_2[:, 0, None, None] + b * up2[:, 0, None, None]
    fc = c2[:, 1, None, None] + sign * a * u_2[:, 1, None, None] + b * up2[:, 1, None, None]
    h = _scene_lookup(scene, "blocking_height", fr, fc, np.inf).reshape(2 * n, -1).max(axis=1)
    h_max = np.maximum(np.maximum(np.full(n, -np.inf), h[:n]), h[n:])
    with np.errstate(invalid="ignore"):  # unknown depth under the palm made z_g infinite
        clearance = z_g - h_max
    ok &= clearance > 0

    mid = 0.5 * (s_p - s_m)
    mid_r, mid_c = centres[:, 0] + mid * u[:, 0], centres[:, 1] + mid * u[:, 1]
    pixel = np.stack([np.rint(mid_r), np.rint(mid_c)], axis=1).astype(np.int64)
    ok &= _lookup(allowed, mid_r, mid_c, False)
    H, W = allowed.shape
    pixel = np.minimum(np.maximum(pixel, 0), [H - 1, W - 1])

    centre_xy = 0.5 * (p_plus[:, :2] + p_minus[:, :2])
    position = np.concatenate([centre_xy, (z_g + scene.floor_z)[:, None]], axis=1)
    axis = np.concatenate([axis_xy, np.zeros((n, 1))], axis=1)

    # the friction cone last, on the grasps every other check admits (the outline's
    # normals read two more closing lines; most rejections come earlier)
    worst = np.full(n, np.nan)
    f = np.flatnonzero(ok)
    if f.size:
        worst[f] = _worst_contact_angle(scene, settings, centres[f], u[f], u_perp[f], z_g[f], rows[f], cols[f],
                                        n_plus[f], n_minus[f], t_plus[f], t_minus[f], half)
    cone = np.arctan(min(gripper.friction, settings.assumed_object_friction))
    with np.errstate(invalid="ignore"):
        ok &= worst <= cone

    q_fc = np.minimum(np.maximum(1.0 - worst / cone, 0.0), 1.0)
    q_centroid = stats.centroid_term(pixel, centre_xy)
    q_clear = np.minimum(np.maximum(clearance / settings.clearance_scale, 0.0), 1.0)
    with np.errstate(invalid="ignore"):
        quality = np.where(ok, q_fc * q_centroid * q_clear, 0.0)
    out.quality[at] = np.nan_to_num(quality, nan=0.0)
    out.pixel[at], out.position[at], out.axis[at], out.width[at] = pixel, position, axis, width
    out.angle[at], out.clearance[at], out.planned_width[at] = worst, clearance, planned


def _worst_contact_angle(scene, settings, centres, u, u_perp, z_g, rows, cols, n_plus, n_minus, t_plus, t_minus,
                         half) -> np.ndarray:
    """(n,) the larger angle of the two contacts' 3-D normals to the closing
    line (step 4 of the module docstring); ``n_plus``, ``n_minus`` the
    gradient's horizontal normals, replaced by the outline's where both offset
    lines find contacts."""
    # horizontal normals from the outline: the contacts on two lines offset by
    # +-contour_offset pixels across the closing line give the local tangent (a
    # symmetric difference, exact to second order on a round outline); the smoothed
    # gradient stands in where an offset line finds no contact (a corner)
    u_world = _world_direction(scene, u[:, 0], u[:, 1])
    d = settings.contour_offset
    lines = _LineReader(scene, rows, cols, monotone=True)
    side_first = {}
    for off in (d, -d):
        h_off = lines.read("blocking_height", np.inf, off * u_perp[:, 0:1], off * u_perp[:, 1:2])
        has_p, f_p, has_m, f_m = _first_below(h_off, z_g, half)
        side_first[off] = ((has_p, f_p), (has_m, f_m))
    for k, (sign, normal) in enumerate(((1.0, n_plus), (-1.0, n_minus))):
        (has_a, f_a), (has_b, f_b) = side_first[d][k], side_first[-d][k]
        s_a, s_b = (f_a - 0.5) * settings.line_step, (f_b - 0.5) * settings.line_step
        t_row = sign * (s_a - s_b) * u[:, 0] + 2 * d * u_perp[:, 0]
        t_col = sign * (s_a - s_b) * u[:, 1] + 2 * d * u_perp[:, 1]
        tangent = _world_direction(scene, t_row, t_col)
        outline = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1)
        outline *= np.where(np.sum(outline * sign * u_world, axis=1) < 0, -1.0, 1.0)[:, None]
        use = has_a & has_b & (f_a > 0) & (f_b > 0)
        normal[:] = np.where(use[:, None], outline, normal)

    # friction cone on 3-D normals (horizontal part from the gradient, tilt from the
    # profile); the object's friction is hidden, so the contact's coefficient is the pads'
    # bounded by a conservative guess for the object (the simulator takes the minimum)
    cos_p = np.cos(t_plus) * np.sum(n_plus * u_world, axis=1)
    cos_m = np.cos(t_minus) * np.sum(n_minus * -u_world, axis=1)
    # clipped to [-1, 1], NaN -> -1 (np.nan_to_num's result after the clip)
    a_p = np.arccos(np.minimum(np.maximum(np.where(np.isnan(cos_p), -1.0, cos_p), -1.0), 1.0))
    a_m = np.arccos(np.minimum(np.maximum(np.where(np.isnan(cos_m), -1.0, cos_m), -1.0), 1.0))
    return np.maximum(a_p, a_m)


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
    h = _scene_lookup(scene, "blocking_height", rows, cols, -np.inf)
    drop = h < (scene.height[r0, c0] - settings.edge_step)[:, None]
    found = drop.any(axis=1) & good
    last = (np.argmax(drop, axis=1)) * settings.line_step  # distance to the last sample before the drop
    half = 0.5 * last
    centres = np.stack([r0 + half * u_r, c0 + half * u_c], axis=1)[found]
    phi = np.arctan2(u_r, u_c)[found]
    return centres, phi
