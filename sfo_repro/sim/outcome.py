"""Ground truth of one executed grasp.

Everything is read from the geometry at the current poses (rays cast by
``Scene.cast_rays``: on the convex collision parts, or on the objects' own
meshes under ``SimSettings.outcome.geometry == "mesh"``) and from the hidden
properties the planner never sees. The grasp given here is the *executed*
one (execution noise already applied by the simulator).

A failure carries exactly one label; when several causes hold, the first in
the priority order below wins. The order puts geometry that prevents contact
first, then the coded SFO properties (whatever else happens, a coded object
fails for its code), then the seal / friction physics.

Suction (:class:`~sfo_repro.grippers.SuctionGripper`)
-----------------------------------------------------
Rays along the approach ``a`` through the grasp point (the *axis ray*) and
through ``cup.ring_points`` points on the cup's ring (radius
``cup_diameter / 2`` about the axis, in the plane normal to ``a``). The
target is the body the axis ray hits first; ``c`` its hit point.

1. ``missed_object`` -- the axis ray hits the bin or nothing.
2. ``grasp_interference`` -- the cup's descent is blocked: a ring ray first
   hits another body (object or bin) more than ``interference_clearance``
   above the contact plane (the plane through ``c`` normal to ``a``).
3. ``porous_surface`` -- the target is porous (``HiddenProperties.porous``).
4. ``gripper_type`` -- the gripper is in the target's ``ungraspable_by``.
5. ``gripper_placement`` -- the face of the target's union mesh under ``c``
   (all ring contacts too if ``placement_ring_contacts``) is in
   ``bad_faces[gripper]``.
6. ``edge_contact`` -- some ring ray misses the target (hits another body
   at or below the contact plane, the bin, or nothing): the ring has a hole.
7. ``uneven_surface`` -- Dex-Net 3.0's spring model
   (:func:`sfo_repro.contact.suction_stretch`, shared with the planner): with
   ring contacts ``q_i``, the perimeter springs ``|q_{i+1} - q_i|`` (rest
   ``2 r sin(pi/N)``) and the cone springs from the apex ``c - a h`` (``h =
   cup.cone_height_ratio * cup_diameter``; rest ``sqrt(r^2 + h^2)``) must
   all stay within the world's seal tolerance (relative) of their rest
   length: ``SimSettings.seal_limit(cup.seal_tolerance)``, the cup's own
   10 % unless ``SimSettings.outcome.seal_tolerance`` overrides it.
8. ``broken_seal`` -- the weight ``m g`` exceeds ``vacuum_force``, or the
   gravity torque about the contact ``m g |(com - c)_xy|`` exceeds
   ``torque_limit``.

Parallel jaw (:class:`~sfo_repro.grippers.ParallelJaw`)
-------------------------------------------------------
The grasp centre ``p`` is the point between the fingertips; the jaw is
pre-opened to ``min(max_opening, grasp.width + 2 jaw.pre_open_gap)`` (to
``max_opening`` if the grasp has no width) and descends along ``a`` until
the fingertips reach ``p``'s height; ``b`` is the closing axis (made normal
to ``a``).
The target is the first object the axis ray meets no deeper than
``jaw_target_depth`` below ``p``, else the object nearest the centre hit by
the two closing rays (all bodies) from the open fingers to ``p``.

1. ``missed_object`` -- no target, or the target does not cross the closing
   line at ``p`` (target-only rays along ``b`` from both sides miss it): the
   jaw closes on air.
2. ``width_exceeded`` -- the target's width along ``b`` on the closing line
   (outermost contacts ``h+``, ``h-``) exceeds ``max_opening``.
3. ``grasp_interference`` -- a finger's descent (6 rays per finger over its
   ``jaw.finger_thickness`` x ``finger_width`` footprint, outside the opening)
   hits any body more than ``interference_clearance`` above grasp height
   (a planned width smaller than the true one lands a finger on the target), or
   the palm (rays between the fingers) hits any body more than
   ``finger_depth + interference_clearance`` above grasp height (the finger
   length).
4. ``gripper_type`` -- the gripper is in the target's ``ungraspable_by``.
5. ``gripper_placement`` -- the face under ``h+`` or ``h-`` is in
   ``bad_faces[gripper]``.
6. ``insufficient_friction`` -- a contact normal is outside the friction
   cone: its angle to the closing line exceeds
   ``arctan(min(gripper friction, object friction))``, the object's as the
   world has it (``SimSettings.object_friction``: shifted by
   ``object_friction_shift``).

Porosity does not affect a jaw. Success in either case: the object leaves
the bin (the simulator removes it and lets the heap re-settle).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree

from sfo_repro.contact import ring_offsets, suction_stretch
from sfo_repro.grippers import Gripper, ParallelJaw, SuctionGripper
from sfo_repro.objects.model import ObjectModel
from sfo_repro.records import Grasp, HiddenProperties, Outcome
from sfo_repro.sim.settings import SimSettings

#: ``RayHits.slot`` values that are not heap slots.
BIN = -1
NOTHING = -2

SUCTION_PRIORITY = (
    "missed_object", "grasp_interference", "porous_surface", "gripper_type", "gripper_placement",
    "edge_contact", "uneven_surface", "broken_seal",
)
JAW_PRIORITY = (
    "missed_object", "width_exceeded", "grasp_interference", "gripper_type", "gripper_placement",
    "insufficient_friction",
)


@dataclass(frozen=True, eq=False)
class RayHits:
    """First hits of a batch of rays.

    slot : (n,) int64, heap slot hit, ``BIN`` or ``NOTHING``.
    fraction : (n,) float64 in [0, 1], hit distance / ray length (1 if none).
    point : (n, 3) float64 world hit points, metres (the ray's end if none).
    normal : (n, 3) float64 unit surface normals at the hits (0 if none).
    """

    slot: np.ndarray
    fraction: np.ndarray
    point: np.ndarray
    normal: np.ndarray


class Scene(Protocol):
    """What the outcome model reads from the world (the Simulator)."""

    settings: SimSettings

    def cast_rays(self, starts: np.ndarray, ends: np.ndarray, slot: int | None = None) -> RayHits: ...
    def model(self, slot: int) -> ObjectModel: ...
    def hidden(self, slot: int) -> HiddenProperties: ...
    def pose(self, slot: int) -> tuple[np.ndarray, np.ndarray]: ...
    def face_locator(self, slot: int) -> "FaceLocator": ...


def quat_to_matrix(q) -> np.ndarray:
    """(4,) quaternion x, y, z, w -> (3, 3) rotation matrix."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def rotate(rotvec: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate (3,) ``v`` by the rotation vector ``rotvec`` (Rodrigues)."""
    theta = float(np.linalg.norm(rotvec))
    if theta == 0.0:
        return np.asarray(v, dtype=np.float64).copy()
    k = rotvec / theta
    return v * np.cos(theta) + np.cross(k, v) * np.sin(theta) + k * np.dot(k, v) * (1 - np.cos(theta))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if not n > 0:
        raise ValueError("zero-length direction")
    return v / n


def _point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distances from (3,) ``p`` to (m, 3, 3) triangles (exact)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    ok = nn > 1e-30
    safe = np.where(ok, nn, 1.0)
    t = np.einsum("ij,ij->i", p - a, n) / safe
    proj = p - t[:, None] * n
    # barycentric inside test on the projection
    def side(e0, e1):
        return np.einsum("ij,ij->i", np.cross(e1 - e0, proj - e0), n)
    inside = ok & (side(a, b) >= 0) & (side(b, c) >= 0) & (side(c, a) >= 0)
    d_plane = np.abs(t) * np.sqrt(safe)

    def seg(e0, e1):
        d = e1 - e0
        dd = np.maximum(np.einsum("ij,ij->i", d, d), 1e-30)
        s = np.clip(np.einsum("ij,ij->i", p - e0, d) / dd, 0.0, 1.0)
        return np.linalg.norm(p - (e0 + s[:, None] * d), axis=1)

    d_edge = np.minimum(np.minimum(seg(a, b), seg(b, c)), seg(c, a))
    return np.where(inside, d_plane, d_edge)


class FaceLocator:
    """Nearest face of a mesh to object-frame points (exact).

    Candidates are the faces whose centroid lies within ``d0 + R`` of the
    point, with ``d0`` the distance to the nearest centroid and ``R`` the
    largest centroid-to-vertex distance: no face outside can be nearer.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray):
        self._tri = np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)]
        centroids = self._tri.mean(axis=1)
        self._radius = float(np.max(np.linalg.norm(self._tri - centroids[:, None, :], axis=2)))
        self._tree = cKDTree(centroids)

    def nearest(self, points: np.ndarray) -> np.ndarray:
        """(k, 3) object-frame points, metres -> (k,) int64 face indices."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.empty(len(pts), dtype=np.int64)
        for i, q in enumerate(pts):
            d0, _ = self._tree.query(q)
            cand = np.asarray(self._tree.query_ball_point(q, d0 + self._radius + 1e-12), dtype=np.int64)
            cand.sort()  # ties resolve to the lowest index, whatever the tree's order
            d = _point_triangle_distance(q, self._tri[cand])
            out[i] = cand[int(np.argmin(d))]
        return out


def contacted_faces(scene: Scene, slot: int, world_points: np.ndarray) -> np.ndarray:
    """Faces of ``slot``'s union mesh nearest to (k, 3) world points."""
    pos, quat = scene.pose(slot)
    R = quat_to_matrix(quat)
    local = (np.asarray(world_points, dtype=np.float64).reshape(-1, 3) - pos) @ R
    return scene.face_locator(slot).nearest(local)


def _fail(mode: str, slot: int | None, grasp: Grasp) -> Outcome:
    return Outcome(success=False, failure_mode=mode, object_id=slot, executed=grasp)


def _placement_hit(scene: Scene, slot: int, gripper: str, points: np.ndarray) -> bool:
    bad = scene.hidden(slot).bad_faces.get(gripper)
    if not bad:
        return False
    return any(int(f) in bad for f in contacted_faces(scene, slot, points))


def evaluate_suction(scene: Scene, grasp: Grasp, cup: SuctionGripper) -> Outcome:
    """Outcome of a suction grasp (priority order in the module docstring)."""
    s = scene.settings
    p0 = np.asarray(grasp.position, dtype=np.float64)
    a = _unit(grasp.approach)
    origins = np.vstack([p0, p0 + ring_offsets(a, cup)])
    L = s.outcome.ray_standoff
    hits = scene.cast_rays(origins - a * L, origins + a * L)
    target = int(hits.slot[0])
    if target < 0:
        return _fail("missed_object", None, grasp)
    c = hits.point[0]
    ring_slot, ring_pt = hits.slot[1:], hits.point[1:]
    height = (c - ring_pt) @ a  # > 0: the hit lies above the contact plane
    other = ring_slot != target
    blocked = other & (ring_slot != NOTHING) & (height > s.outcome.interference_clearance)
    if blocked.any():
        return _fail("grasp_interference", target, grasp)
    hidden = scene.hidden(target)
    if hidden.porous:
        return _fail("porous_surface", target, grasp)
    if cup.name in hidden.ungraspable_by:
        return _fail("gripper_type", target, grasp)
    contacts = np.vstack([c, ring_pt[~other]]) if s.outcome.placement_ring_contacts else c[None, :]
    if _placement_hit(scene, target, cup.name, contacts):
        return _fail("gripper_placement", target, grasp)
    if other.any():
        return _fail("edge_contact", target, grasp)
    if float(suction_stretch(c, ring_pt, a, cup)) > s.seal_limit(cup.seal_tolerance):
        return _fail("uneven_surface", target, grasp)
    model = scene.model(target)
    weight = model.mass * s.physics.gravity
    com, _ = scene.pose(target)
    lever = float(np.linalg.norm((np.asarray(com) - c)[:2]))
    if weight > cup.vacuum_force or weight * lever > cup.torque_limit:
        return _fail("broken_seal", target, grasp)
    return Outcome(success=True, failure_mode=None, object_id=target, executed=grasp)


def evaluate_jaw(scene: Scene, grasp: Grasp, jaw: ParallelJaw) -> Outcome:
    """Outcome of a parallel-jaw grasp (priority order in the module docstring)."""
    s = scene.settings
    if grasp.axis is None:
        raise ValueError("a parallel-jaw grasp needs a closing axis")
    p0 = np.asarray(grasp.position, dtype=np.float64)
    a = _unit(grasp.approach)
    b = np.asarray(grasp.axis, dtype=np.float64)
    b = _unit(b - np.dot(b, a) * a)
    w_dir = np.cross(a, b)
    opening = jaw.max_opening if grasp.width is None else min(jaw.max_opening, grasp.width + 2 * jaw.pre_open_gap)
    half = opening / 2
    L = s.outcome.ray_standoff

    # target: axis ray first, then the closing rays from the open fingers
    axis_hit = scene.cast_rays((p0 - a * L)[None], (p0 + a * s.outcome.jaw_target_depth)[None])
    target = int(axis_hit.slot[0])
    if target < 0:
        closing = scene.cast_rays(np.vstack([p0 + b * half, p0 - b * half]), np.vstack([p0, p0]))
        cand = [(float(closing.fraction[i]), int(closing.slot[i])) for i in range(2) if closing.slot[i] >= 0]
        if not cand:
            return _fail("missed_object", None, grasp)
        target = max(cand)[1]  # the one reached last, i.e. nearest the centre

    P = s.outcome.jaw_probe_half_span
    probe = scene.cast_rays(np.vstack([p0 + b * P, p0 - b * P]), np.vstack([p0 - b * P, p0 + b * P]), slot=target)
    if (probe.slot != target).any():
        return _fail("missed_object", target, grasp)
    h_plus, h_minus = probe.point[0], probe.point[1]
    width = float(np.dot(h_plus - h_minus, b))
    if width > jaw.max_opening:
        return _fail("width_exceeded", target, grasp)

    if jaw_descent_blocked(scene, p0, a, b, w_dir, jaw, half):
        return _fail("grasp_interference", target, grasp)
    hidden = scene.hidden(target)
    if jaw.name in hidden.ungraspable_by:
        return _fail("gripper_type", target, grasp)
    if _placement_hit(scene, target, jaw.name, np.vstack([h_plus, h_minus])):
        return _fail("gripper_placement", target, grasp)
    mu = min(jaw.friction, s.object_friction(scene.model(target).friction))
    cone = np.arctan(mu)
    ang_plus = np.arccos(np.clip(np.dot(probe.normal[0], b), -1.0, 1.0))
    ang_minus = np.arccos(np.clip(np.dot(probe.normal[1], -b), -1.0, 1.0))
    if max(ang_plus, ang_minus) > cone:
        return _fail("insufficient_friction", target, grasp)
    return Outcome(success=True, failure_mode=None, object_id=target, executed=grasp)


def jaw_descent_blocked(scene: Scene, p0, a, b, w_dir, jaw: ParallelJaw, half: float) -> bool:
    """Whether a finger or the palm hits something on the way down.

    Finger rays end at grasp height and block when they hit more than
    ``interference_clearance`` above it; palm rays (between the fingers) end
    ``finger_depth + interference_clearance`` above grasp height and block
    on any hit (the clearance absorbs Bullet's 1 mm margin when a planner
    grasps exactly ``finger_depth`` below the top).
    """
    s = scene.settings
    t = jaw.finger_thickness
    across = np.array([-0.5, 0.0, 0.5]) * jaw.finger_width
    ends = []
    for sign in (1.0, -1.0):
        for along in (half, half + t):
            for w in across:
                ends.append(p0 + sign * along * b + w * w_dir)
    fingers = np.array(ends)
    L = s.outcome.ray_standoff
    hits = scene.cast_rays(fingers - a * L, fingers)
    height = (fingers - hits.point) @ a
    if ((hits.slot != NOTHING) & (height > s.outcome.interference_clearance)).any():
        return True
    palm_pts = np.array([p0 + x * b + w * w_dir for x in np.linspace(-half, half, 5) for w in across])
    palm_ends = palm_pts - a * (jaw.finger_depth + s.outcome.interference_clearance)
    palm = scene.cast_rays(palm_pts - a * L, palm_ends)
    return bool((palm.slot != NOTHING).any())


def evaluate(scene: Scene, grasp: Grasp, gripper: Gripper) -> Outcome:
    """Ground-truth outcome of an executed grasp with ``gripper``."""
    if grasp.gripper != gripper.name:
        raise ValueError(f"grasp planned for {grasp.gripper!r} executed with {gripper.name!r}")
    if gripper.kind == "suction":
        return evaluate_suction(scene, grasp, gripper)
    if gripper.kind == "jaw":
        return evaluate_jaw(scene, grasp, gripper)
    raise ValueError(f"unknown gripper kind {gripper.kind!r}")
