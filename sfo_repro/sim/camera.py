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

Depth noise (:func:`noisy_depth`, the physical emulation): the models of
:data:`~sfo_repro.sim.settings.DEPTH_NOISE_MODELS`, after gqcnn's training
noise (``gqcnn/training/tf/trainer_tf.py``, ``_distort``; parameters from
``cfg/train_dex-net_2.0.yaml``). The field: ``(H // s, W // s)`` iid normal
values of std ``depth_noise_gp_sigma`` (``s = depth_noise_gp_scaling``),
upsampled to ``(H, W)`` by cubic-spline interpolation
(``scipy.ndimage.zoom``, order 3) and added to every pixel (every pixel of
this camera sees a surface). Only the planner's image is noisy; outcomes
are ray-cast on the true geometry.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage
from sfo_repro.sim._bullet import p

from sfo_repro.records import CameraIntrinsics, Observation
from sfo_repro.sim.settings import SimSettings


def intrinsics(settings: SimSettings) -> CameraIntrinsics:
    """The camera's pinhole intrinsics (pixels)."""
    W, H = settings.camera.image_width, settings.camera.image_height
    f = settings.fy
    return CameraIntrinsics(width=W, height=H, fx=f, fy=f, cx=W / 2.0, cy=H / 2.0 - 1.0)


def camera_pose(settings: SimSettings) -> np.ndarray:
    """(4, 4) float64 camera-to-world transform."""
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[2, 3] = settings.camera.camera_height
    return T


def zbuffer_to_depth(zbuffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL z-buffer values in [0, 1] -> metres along the optical axis.

    zbuffer : (H, W) float. Returns (H, W) float32.
    """
    b = np.asarray(zbuffer, dtype=np.float64)
    return (far * near / (far - (far - near) * b)).astype(np.float32)


def _matrices(settings: SimSettings):
    h = settings.camera.camera_height
    # up = world +y makes the image's "up" world +y, i.e. rows grow toward -y.
    view = p.computeViewMatrix(cameraEyePosition=[0, 0, h], cameraTargetPosition=[0, 0, 0], cameraUpVector=[0, 1, 0])
    proj = p.computeProjectionMatrixFOV(
        fov=settings.camera.fov_y_deg, aspect=settings.camera.image_width / settings.camera.image_height,
        nearVal=settings.camera.near, farVal=settings.camera.far,
    )
    return view, proj


def render(client: int, settings: SimSettings, uid_to_slot: np.ndarray) -> Observation:
    """Render depth and ground-truth segmentation (no noise).

    client : pybullet client id.
    uid_to_slot : (k,) int32; ``uid_to_slot[uid]`` is the heap slot of body
        ``uid`` or -1 (bin, removed bodies). Pixels showing nothing are -1.
    """
    view, proj = _matrices(settings)
    W, H = settings.camera.image_width, settings.camera.image_height
    _, _, _, zbuf, seg = p.getCameraImage(
        W, H, viewMatrix=view, projectionMatrix=proj, renderer=p.ER_TINY_RENDERER, physicsClientId=client,
    )
    depth = zbuffer_to_depth(np.reshape(zbuf, (H, W)), settings.camera.near, settings.camera.far)
    uids = np.reshape(np.asarray(seg, dtype=np.int64), (H, W))
    lookup = np.concatenate([np.asarray(uid_to_slot, dtype=np.int32), [-1]])
    # uid -1 (nothing) indexes the appended -1; unknown uids map to -1 too.
    uids = np.where((uids >= 0) & (uids < len(uid_to_slot)), uids, -1)
    segmentation = lookup[uids].astype(np.int32)
    return Observation(depth=depth, intrinsics=intrinsics(settings), camera_pose=camera_pose(settings), segmentation=segmentation)


def noise_field(shape: tuple[int, int], sigma: float, scaling: float, rng: np.random.Generator) -> np.ndarray:
    """gqcnn's correlated depth noise: (H, W) float64 metres.

    ``(max(H // scaling, 1), max(W // scaling, 1))`` iid N(0, sigma^2)
    values, cubic-spline upsampled to ``shape`` (so neighbouring pixels
    within one coarse cell move together).
    """
    H, W = int(shape[0]), int(shape[1])
    gh, gw = max(int(H / scaling), 1), max(int(W / scaling), 1)
    coarse = rng.normal(0.0, sigma, (gh, gw))
    field = ndimage.zoom(coarse, (H / gh, W / gw), order=3, mode="nearest", grid_mode=True)
    return field[:H, :W]


def noisy_depth(depth: np.ndarray, settings: SimSettings, rng: np.random.Generator) -> np.ndarray:
    """The camera's depth image under ``settings.robot.depth_noise_model``.

    depth : (H, W) float32 exact depth, metres. Returns a new (H, W) float32
    array (a copy of ``depth`` for ``"none"``). Draws, in this order: for
    ``"gqcnn"`` one Gamma factor and one uniform (field or not), then the
    field's ``(H // s) * (W // s)`` normals when it is applied.
    """
    model = settings.robot.depth_noise_model
    d = np.asarray(depth, dtype=np.float64)
    if model == "none":
        return np.array(depth, dtype=np.float32, copy=True)
    field_on = True
    if model == "gqcnn":
        k = settings.robot.depth_noise_gamma_shape
        d = d * rng.gamma(k, 1.0 / k)
        field_on = bool(rng.random() < settings.robot.depth_noise_gp_rate)
    if field_on:
        d = d + noise_field(d.shape, settings.robot.depth_noise_gp_sigma, settings.robot.depth_noise_gp_scaling, rng)
    return d.astype(np.float32)
