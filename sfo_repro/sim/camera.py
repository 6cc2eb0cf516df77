"""The overhead depth camera: intrinsics, pose, and rendering one Observation.

Convention (the planner relies on it): the camera hangs ``camera_height``
above the floor looking straight down; camera x = world +x, camera y = world
-y, camera z = world -z, so the camera-to-world transform is
``R = diag(1, -1, -1)``, ``t = (0, 0, camera_height)``. Image rows increase
toward world -y, columns toward world +x.

Intrinsics match pybullet's TinyRenderer exactly (measured, and pinned by
``tests/test_sim_world.py``): ``fx = fy = (H / 2) / tan(fov_y / 2)``; the
renderer samples pixel ``(row, col)`` at normalised device coordinates
``x = 2 col / W - 1`` and ``y = 1 - 2 (row + 1) / H`` (it rasterises at pixel
corners and flips the image vertically), so the principal point is
``cx = W / 2``, ``cy = H / 2 - 1``.

Depth: pybullet returns the OpenGL z-buffer ``b`` in [0, 1]; the metric depth
along the optical axis is ``far * near / (far - (far - near) * b)``.
"""

from __future__ import annotations

import numpy as np
from sfo_repro.sim._bullet import p

from sfo_repro.records import CameraIntrinsics, Observation
from sfo_repro.sim.settings import SimSettings


def intrinsics(settings: SimSettings) -> CameraIntrinsics:
    """The camera's pinhole intrinsics (pixels)."""
    W, H = settings.image_width, settings.image_height
    f = settings.fy
    return CameraIntrinsics(width=W, height=H, fx=f, fy=f, cx=W / 2.0, cy=H / 2.0 - 1.0)


def camera_pose(settings: SimSettings) -> np.ndarray:
    """(4, 4) float64 camera-to-world transform."""
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[2, 3] = settings.camera_height
    return T


def zbuffer_to_depth(zbuffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL z-buffer values in [0, 1] -> metres along the optical axis.

    zbuffer : (H, W) float. Returns (H, W) float32.
    """
    b = np.asarray(zbuffer, dtype=np.float64)
    return (far * near / (far - (far - near) * b)).astype(np.float32)


def _matrices(settings: SimSettings):
    h = settings.camera_height
    # up = world +y makes the image's "up" world +y, i.e. rows grow toward -y.
    view = p.computeViewMatrix(cameraEyePosition=[0, 0, h], cameraTargetPosition=[0, 0, 0], cameraUpVector=[0, 1, 0])
    proj = p.computeProjectionMatrixFOV(
        fov=settings.fov_y_deg, aspect=settings.image_width / settings.image_height,
        nearVal=settings.near, farVal=settings.far,
    )
    return view, proj


def render(client: int, settings: SimSettings, uid_to_slot: np.ndarray) -> Observation:
    """Render depth and ground-truth segmentation (no noise).

    client : pybullet client id.
    uid_to_slot : (k,) int32; ``uid_to_slot[uid]`` is the heap slot of body
        ``uid`` or -1 (bin, removed bodies). Pixels showing nothing are -1.
    """
    view, proj = _matrices(settings)
    W, H = settings.image_width, settings.image_height
    _, _, _, zbuf, seg = p.getCameraImage(
        W, H, viewMatrix=view, projectionMatrix=proj, renderer=p.ER_TINY_RENDERER, physicsClientId=client,
    )
    depth = zbuffer_to_depth(np.reshape(zbuf, (H, W)), settings.near, settings.far)
    uids = np.reshape(np.asarray(seg, dtype=np.int64), (H, W))
    lookup = np.concatenate([np.asarray(uid_to_slot, dtype=np.int32), [-1]])
    # uid -1 (nothing) indexes the appended -1; unknown uids map to -1 too.
    uids = np.where((uids >= 0) & (uids < len(uid_to_slot)), uids, -1)
    segmentation = lookup[uids].astype(np.int32)
    return Observation(depth=depth, intrinsics=intrinsics(settings), camera_pose=camera_pose(settings), segmentation=segmentation)
