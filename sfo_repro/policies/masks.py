"""Masks over the image: boolean ``(H, W)`` arrays, ``True`` = blocked for that
gripper. The planner never proposes a grasp whose pixel is blocked."""

from __future__ import annotations

import numpy as np


def disc_mask(world_points: np.ndarray, centre: np.ndarray, radius: float) -> np.ndarray:
    """Pixels whose world point lies within ``radius`` of ``centre``, measured
    horizontally (x, y): a disc on the heap as seen from the overhead camera.

    world_points : (H, W, 3) float, metres.  centre : (3,) metres.  radius : metres.
    Returns (H, W) bool.

    The paper gives the radius in metres on the heap (0.015 m), not in pixels,
    so the disc is measured in the world; the horizontal distance is used so
    that a disc covers the same area of the heap whatever the surface height.
    """
    d = world_points[..., :2] - np.asarray(centre, dtype=np.float64)[:2]
    return np.einsum("hwc,hwc->hw", d, d) <= radius * radius


def segment_mask(segments: np.ndarray, ids) -> np.ndarray:
    """Pixels whose segment id is in ``ids``. segments : (H, W) int."""
    ids = np.fromiter(ids, dtype=np.int64)
    if ids.size == 0:
        return np.zeros(segments.shape, dtype=bool)
    return np.isin(segments, ids)
