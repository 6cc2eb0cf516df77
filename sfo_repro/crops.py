"""Depth crops around a grasp: the window a grasp-quality network (or a
policy that learns from depth) looks at, and the grasp's place in the image.

Pure numpy on a prepared scene (anything with ``depth``, ``valid``,
``camera_pose``, ``intrinsics`` and a ``_cache`` dict, as
:class:`~sfo_repro.planner.PlannerScene`), so that both the planner's
network (:mod:`sfo_repro.planner.gqcnn`) and the learned policy
(:mod:`sfo_repro.policies.learned`) cut their crops with the one function.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CLIP", "CROP_SIZE", "DEPTH_SCALE", "background_depth", "crop_depth", "grasp_geometry"]

#: gqcnn-style crop constants (the defaults of :class:`~sfo_repro.planner.gqcnn.GqcnnSettings`,
#: whose docstring gives the reasons): a 32-px window, depth relative to the grasp
#: in units of 5 cm, clipped to +-3 units.
CROP_SIZE = 32
DEPTH_SCALE = 0.05
CLIP = 3.0


def crop_depth(depth: np.ndarray, centre, angle: float, size: int, fill: float) -> np.ndarray:
    """Bilinear (size, size) float64 window of ``depth`` centred on ``centre``.

    depth : (H, W) float metres (NaN = missing; read as ``fill``).
    centre : (row, col) float pixels.
    angle : radians; the crop's column direction is the image direction
        ``(d row, d col) = (sin angle, cos angle)``; 0 = an axis-aligned crop.
    fill : the value of missing depth and of positions outside the image.

    Sample ``(i, j)`` lies at ``centre + v_i n + u_j t`` with ``t = (sin a,
    cos a)``, ``n = (cos a, -sin a)`` and offsets ``u_j = j - (size - 1) / 2``
    (symmetric about the centre), so a crop of an image turned by 90 deg
    about the centre, with the angle turned with it, is the same crop.
    """
    img = np.where(np.isfinite(depth), depth, fill).astype(np.float64)
    H, W = img.shape
    off = np.arange(size, dtype=np.float64) - (size - 1) / 2.0
    s, c = np.sin(angle), np.cos(angle)
    # rows of the crop run along n, columns along t
    rr = centre[0] + off[:, None] * c + off[None, :] * s
    cc = centre[1] - off[:, None] * s + off[None, :] * c
    r0 = np.floor(rr)
    c0 = np.floor(cc)
    fr = rr - r0
    fc = cc - c0
    r0 = r0.astype(np.int64)
    c0 = c0.astype(np.int64)
    pad = np.pad(img, 1, mode="constant", constant_values=fill)

    def at(r, q):
        inside = (r >= -1) & (r <= H) & (q >= -1) & (q <= W)
        v = pad[np.clip(r + 1, 0, H + 1), np.clip(q + 1, 0, W + 1)]
        return np.where(inside, v, fill)

    return ((1 - fr) * (1 - fc) * at(r0, c0) + (1 - fr) * fc * at(r0, c0 + 1)
            + fr * (1 - fc) * at(r0 + 1, c0) + fr * fc * at(r0 + 1, c0 + 1))


def _camera_points(scene, world: np.ndarray) -> np.ndarray:
    """(n, 3) world points -> (n, 3) camera-frame points."""
    pose = np.asarray(scene.camera_pose, np.float64)
    return (np.asarray(world, np.float64) - pose[:3, 3]) @ pose[:3, :3]


def grasp_geometry(scene, grasp) -> tuple[tuple[float, float], float, float]:
    """``(centre (row, col), image angle, grasp depth)`` of a grasp: its
    position projected into the image, the projected closing axis' angle (0
    for suction) and the position's camera-frame depth (metres)."""
    p = np.asarray(grasp.position, np.float64)
    cam = _camera_points(scene, p[None])
    rc = scene.intrinsics.project(cam)[0]
    angle = 0.0
    if grasp.axis is not None:
        q = p + 0.02 * np.asarray(grasp.axis, np.float64)
        rc2 = scene.intrinsics.project(_camera_points(scene, q[None]))[0]
        d = rc2 - rc
        angle = float(np.arctan2(d[0], d[1]))
    return (float(rc[0]), float(rc[1])), angle, float(cam[0, 2])


def background_depth(scene) -> float:
    """The fill of missing depth: the image's largest valid depth."""
    key = "gqcnn_fill"
    if key not in scene._cache:
        d = scene.depth[scene.valid]
        scene._cache[key] = float(d.max()) if d.size else 1.0
    return scene._cache[key]
