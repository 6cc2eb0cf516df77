"""Contact models shared by the simulator and the planner (pure NumPy).

Dex-Net 4.0's GQ-CNN was trained on Dex-Net 3.0's analytic suction labels, so
the simulator's ground truth (:mod:`sfo_repro.sim.outcome`, on the true
geometry) and the planner's analytic quality (:mod:`sfo_repro.planner`, on
the observed point cloud) use one seal model, defined here once.

Suction seal (Dex-Net 3.0's spring model)
-----------------------------------------
The cup's contact ring is ``N = cup.ring_points`` points at radius
``r = cup_diameter / 2`` about the approach axis ``a``, in the plane normal to
``a`` (:func:`ring_offsets`). Projected on the surface along the approach
they give contacts ``q_i``; ``c`` is the axis' contact. Two families of
springs join them:

* perimeter springs ``|q_{i+1} - q_i|``, rest length ``2 r sin(pi / N)``;
* cone springs ``|q_i - (c - a h)|`` to the apex ``h = cone_height_ratio *
  cup_diameter`` above the contact, rest length ``sqrt(r^2 + h^2)``.

The *stretch* is the largest relative deviation of any spring from its rest
length, in [0, inf); a seal forms when it is at most ``cup.seal_tolerance``.
A flat surface under a normal approach has stretch 0; a plane tilted by
``theta`` under a vertical approach has stretch
``max(sqrt(r^2 + (h + r tan theta)^2) / sqrt(r^2 + h^2),
sqrt(1 + tan^2 theta cos^2(pi / N))) - 1`` (for even ``N``), 10 % at about
14 deg for the default cup.
"""

from __future__ import annotations

import numpy as np

from sfo_repro.grippers import SuctionGripper


def perpendicular_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``u, v`` with ``(u, v, a)`` right-handed orthonormal.

    a : (..., 3) float64 unit vectors; ``u`` and ``v`` have the same shape.
    ``u`` is fixed by ``a`` alone (``x_hat x a``, or ``y_hat x a`` when ``a``
    is within ~26 deg of the x axis), so the simulator and the planner place
    the ring's points identically.
    """
    a = np.asarray(a, dtype=np.float64)
    near_x = np.abs(a[..., 0:1]) >= 0.9
    helper = np.where(near_x, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    u = _cross(helper, a)
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    return u, _cross(a, u)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of (..., 3) arrays, the same operations in the same order
    (so the same bits) without its generic-axis overhead."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def ring_offsets(a: np.ndarray, cup: SuctionGripper) -> np.ndarray:
    """(..., N, 3) float64 offsets, metres, of the cup's ring points from its axis.

    a : (..., 3) unit approaches. Point ``i`` lies at angle ``2 pi i / N`` from
    ``u`` of :func:`perpendicular_basis`, radius ``cup_diameter / 2``.
    """
    u, v = perpendicular_basis(a)
    n = int(cup.ring_points)
    ang = 2 * np.pi * np.arange(n) / n
    cos, sin = np.cos(ang)[:, None], np.sin(ang)[:, None]
    return 0.5 * cup.cup_diameter * (cos * u[..., None, :] + sin * v[..., None, :])


def suction_stretch(c: np.ndarray, ring: np.ndarray, a: np.ndarray, cup: SuctionGripper) -> np.ndarray:
    """Largest relative deviation of the cup's springs from rest length.

    c : (..., 3) float64 contact of the axis, metres.
    ring : (..., N, 3) float64 ring contacts in ring order, metres.
    a : (..., 3) float64 unit approach (into the surface).
    Returns (...) float64 stretch >= 0 (a 0-d array for single inputs; NaN
    where a contact is NaN). See the module docstring for the springs.
    """
    c = np.asarray(c, dtype=np.float64)
    ring = np.asarray(ring, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64)
    n = ring.shape[-2]
    r = 0.5 * cup.cup_diameter
    h = cup.cone_height_ratio * cup.cup_diameter
    nxt = np.concatenate([ring[..., 1:, :], ring[..., :1, :]], axis=-2)  # np.roll(ring, -1, axis=-2)
    perim = np.linalg.norm(nxt - ring, axis=-1) / (2 * r * np.sin(np.pi / n))
    apex = c - a * h
    cone = np.linalg.norm(ring - apex[..., None, :], axis=-1) / np.hypot(r, h)
    return np.maximum(np.abs(perim - 1).max(axis=-1), np.abs(cone - 1).max(axis=-1))
