"""Synthetic scenes for the planner tests: boxes and vertical cylinders on a
floor, seen by a pinhole camera looking straight down, ray-cast in numpy.

Conventions are the simulator's: world z-up, metres, floor at z = 0, camera
``camera_height`` above the floor, camera-to-world rotation diag(1, -1, -1)
(image column -> world +x, image row -> world -y).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from sfo_repro.records import CameraIntrinsics, Observation

#: Default test camera: 160 x 120 pixels, about 3 mm per pixel on the floor.
WIDTH, HEIGHT = 160, 120
FOCAL = 166.7
CAMERA_HEIGHT = 0.5


@dataclass(frozen=True)
class Box:
    """An oriented box. centre : (3,) metres; size : (3,) full edge lengths,
    metres; rotation : (3, 3) box-to-world."""

    centre: tuple[float, float, float]
    size: tuple[float, float, float]
    rotation: np.ndarray | None = None


@dataclass(frozen=True)
class Cylinder:
    """A vertical cylinder standing on ``base_z``. centre_xy : (2,) metres."""

    centre_xy: tuple[float, float]
    radius: float
    height: float
    base_z: float = 0.0


def rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def box_on_floor(size, xy=(0.0, 0.0), yaw: float = 0.0, tilt: float = 0.0) -> Box:
    """A box resting on the floor (``tilt`` about its own x axis, radians; the
    lowest corner then touches the floor)."""
    R = rot_z(yaw) @ rot_x(tilt)
    half = np.asarray(size, float) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
    lowest = (corners @ R.T)[:, 2].min()
    return Box((float(xy[0]), float(xy[1]), float(-lowest)), tuple(float(s) for s in size), R)


def camera(width: int = WIDTH, height: int = HEIGHT, focal: float = FOCAL, camera_height: float = CAMERA_HEIGHT):
    """(intrinsics, (4, 4) camera-to-world pose) of the straight-down camera."""
    intr = CameraIntrinsics(width, height, focal, focal, (width - 1) / 2, (height - 1) / 2)
    pose = np.eye(4)
    pose[:3, :3] = np.diag([1.0, -1.0, -1.0])
    pose[2, 3] = camera_height
    return intr, pose


def _rays(intr: CameraIntrinsics, pose: np.ndarray):
    rows, cols = np.indices((intr.height, intr.width), dtype=np.float64)
    d_cam = np.stack([(cols - intr.cx) / intr.fx, (rows - intr.cy) / intr.fy, np.ones_like(rows)], axis=-1)
    # d_cam has unit optical-axis component, so the ray parameter t is the depth
    return pose[:3, 3], d_cam @ pose[:3, :3].T


def _hit_box(o, d, box: Box) -> np.ndarray:
    R = np.eye(3) if box.rotation is None else np.asarray(box.rotation, float)
    half = np.asarray(box.size, float) / 2
    o_b = (o - np.asarray(box.centre, float)) @ R
    d_b = d @ R
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - o_b) / d_b
        t2 = (half - o_b) / d_b
    near = np.nanmax(np.minimum(t1, t2), axis=-1)
    far = np.nanmin(np.maximum(t1, t2), axis=-1)
    return np.where((near <= far) & (far > 0), near, np.inf)


def _hit_cylinder(o, d, cyl: Cylinder) -> np.ndarray:
    cx, cy = cyl.centre_xy
    top = cyl.base_z + cyl.height
    ox, oy = o[0] - cx, o[1] - cy
    dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        t_top = (top - o[2]) / dz
    x, y = ox + t_top * dx, oy + t_top * dy
    cap = np.where(x * x + y * y <= cyl.radius**2, t_top, np.inf)
    a = dx * dx + dy * dy
    b = 2 * (ox * dx + oy * dy)
    c = ox * ox + oy * oy - cyl.radius**2
    disc = b * b - 4 * a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(np.where(disc >= 0, disc, np.nan))) / (2 * a)
    z = o[2] + t_side * dz
    side = np.where((disc >= 0) & (z >= cyl.base_z) & (z <= top) & (t_side > 0), t_side, np.inf)
    return np.minimum(cap, side)


def render(primitives=(), *, intr: CameraIntrinsics | None = None, pose: np.ndarray | None = None,
           floor_z: float = 0.0, noise: float = 0.0, rng: np.random.Generator | None = None) -> Observation:
    """Ray-cast the primitives over the floor.

    Returns an Observation with float32 depth (metres along the optical axis)
    and int32 segmentation (primitive index, -1 for the floor). ``noise`` is a
    Gaussian depth standard deviation, metres (needs ``rng``).
    """
    if intr is None or pose is None:
        intr, pose = camera()
    o, d = _rays(intr, pose)
    with np.errstate(divide="ignore"):
        t_best = (floor_z - o[2]) / d[..., 2]
    seg = np.full(t_best.shape, -1, dtype=np.int32)
    for i, p in enumerate(primitives):
        t = _hit_box(o, d, p) if isinstance(p, Box) else _hit_cylinder(o, d, p)
        closer = t < t_best
        t_best = np.where(closer, t, t_best)
        seg[closer] = i
    depth = t_best
    if noise:
        depth = depth + rng.normal(0.0, noise, depth.shape)
    return Observation(depth=depth.astype(np.float32), intrinsics=intr, camera_pose=pose, segmentation=seg)


def border_boxes():
    """Boxes cut by the image border, one of them in the corner, and a cylinder, seen
    by a smaller image (96 x 72 pixels: x in +-0.144 m, y in +-0.108 m, inside the bin
    where pixels count as object): closing lines and finger strips run off the image."""
    intr, pose = camera(width=96, height=72)
    return render([box_on_floor((0.04, 0.03, 0.03), xy=(0.14, 0.0), yaw=0.3),
                   box_on_floor((0.03, 0.05, 0.05), xy=(-0.135, 0.10), yaw=0.7),
                   box_on_floor((0.06, 0.03, 0.02), xy=(0.0, -0.105)),
                   Cylinder((0.06, 0.10), 0.02, 0.04)], intr=intr, pose=pose)


def with_holes(obs, g):
    """``obs`` with depth missing (NaN, and 0) in small patches on and beside the
    objects: unknown space under palms, strips and contacts."""
    depth = obs.depth.copy()
    rows, cols = np.nonzero(obs.segmentation >= 0)
    for k in g.choice(len(rows), 25, replace=False):
        r, c = rows[k] + g.integers(-4, 5), cols[k] + g.integers(-4, 5)
        depth[max(r - 1, 0):r + 2, max(c - 1, 0):c + 1] = np.nan if k % 2 else 0.0
    return dataclasses.replace(obs, depth=depth)
