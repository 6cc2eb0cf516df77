"""Mesh helpers shared by the object sets: convex parts, the union mesh,
mass properties, EGAD's angular-deficit complexity, and an analytic
parallel-jaw (antipodal) grasp quality.

Conventions: vertices ``(n, 3) float64`` metres, faces ``(m, 3) int64``
counter-clockwise seen from outside (outward normals). A *part* is the closed
surface of a convex solid; an object is a tuple of parts.

The union mesh
--------------
The simulator codes "30 % of adjacent faces give reward 0" by face *count*, so
the union mesh (what :attr:`ObjectModel.vertices` / ``faces`` hold) must have
faces of roughly uniform size. :func:`union_mesh` therefore subdivides each
part's surface until no edge is longer than ``MeshSettings.union_max_edge``
(10 mm) with :func:`trimesh.remesh.subdivide_to_size`, and concatenates the
results. Subdivision splits each planar triangle into coplanar ones, so the
union mesh is the *same surface* as the parts; the parts themselves stay
coarse, because the physics engine's cost grows with their vertex count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

Part = tuple[np.ndarray, np.ndarray]


@dataclass(frozen=True)
class MeshSettings:
    """Tolerances and sizes of the mesh helpers.

    union_max_edge : longest edge of the union mesh's faces, metres. 10 mm
        gives faces smaller than the 15 mm circle-policy mask and the 20 mm
        suction cup while keeping the whole sfo set's union meshes in memory
        at ~100 MB (about 2000 faces per object on average).
    min_part_volume : a part with less volume (m^3) is degenerate (refused).
    min_part_extent : a part thinner than this along any hull axis is refused
        (metres); 1 mm = far below anything a gripper could see.
    """

    union_max_edge: float = 0.010
    min_part_volume: float = 1e-9
    min_part_extent: float = 1e-3


MESH = MeshSettings()


class DegeneratePartError(ValueError):
    """A part is flat, empty or otherwise not a proper convex solid."""


def convex_part(points: np.ndarray) -> Part:
    """The convex hull of ``points`` as a clean part.

    points : (n, 3) float, metres (n >= 4, not coplanar).
    Returns ``(vertices (k, 3) float64, faces (m, 3) int64)``: only the hull's
    extreme points, outward winding, watertight.

    Raises :class:`DegeneratePartError` for flat or tiny point sets.
    """
    import trimesh

    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 4:
        raise DegeneratePartError(f"a convex part needs >= 4 points, got {len(pts)}")
    try:
        hull = trimesh.convex.convex_hull(pts)
    except Exception as exc:  # qhull refuses coplanar input
        raise DegeneratePartError(f"convex hull failed: {exc}") from None
    v = np.ascontiguousarray(hull.vertices, dtype=np.float64)
    f = np.ascontiguousarray(hull.faces, dtype=np.int64)
    check_part(v, f)
    return v, f


def check_part(vertices: np.ndarray, faces: np.ndarray, full: bool = False) -> None:
    """Raise :class:`DegeneratePartError` unless the part is a solid of
    non-negligible size: volume above ``MESH.min_part_volume`` with outward
    winding and thickness (over its face-normal directions) above
    ``MESH.min_part_extent``. ``full`` also checks that it is closed and
    convex (costly; :func:`convex_part` output is both by construction)."""
    vertices = np.asarray(vertices, np.float64)
    vols, _ = part_volumes_and_centres([(vertices, faces)])
    if not vols[0] > MESH.min_part_volume:
        raise DegeneratePartError(f"part volume {vols[0]:.3g} m^3 is degenerate or inside-out")
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n = n[np.linalg.norm(n, axis=1) > 0]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    proj = vertices @ n.T
    if (proj.max(0) - proj.min(0)).min() < MESH.min_part_extent:
        raise DegeneratePartError("part is flatter than the minimum thickness")
    if full:
        import trimesh

        m = trimesh.Trimesh(vertices, faces, process=False)
        if not (m.is_watertight and m.is_winding_consistent):
            raise DegeneratePartError("part is not closed")
        if not m.is_convex:
            raise DegeneratePartError("part is not convex")


def part_volumes_and_centres(parts: list[Part] | tuple[Part, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Volumes ``(k,) m^3`` and centres of mass ``(k, 3) m`` of the parts
    (uniform density), by the divergence theorem over each part's triangles."""
    vols, cents = [], []
    for v, f in parts:
        tri = v[f]
        # signed volume of the tetrahedra (origin, a, b, c)
        d = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
        vol = d.sum()
        vols.append(vol)
        cents.append((d[:, None] * tri.sum(1) / 4.0).sum(0) / vol)
    return np.array(vols), np.array(cents).reshape(-1, 3)


def total_volume(parts) -> float:
    """Sum of the parts' volumes, m^3. Overlaps between parts count twice;
    the generators keep overlaps small (documented where they occur)."""
    return float(part_volumes_and_centres(parts)[0].sum())


def centre_parts(parts) -> tuple[Part, ...]:
    """Shift parts so the origin is their combined centre of mass (uniform
    density, volume-weighted part centroids, as :func:`make_object` does)."""
    vols, cents = part_volumes_and_centres(parts)
    com = (vols[:, None] * cents).sum(0) / vols.sum()
    return tuple((np.ascontiguousarray(v - com), np.ascontiguousarray(f, dtype=np.int64)) for v, f in parts)


def scale_parts(parts, largest_extent: float) -> tuple[Part, ...]:
    """Scale parts uniformly (about the origin) so the axis-aligned extent of
    their union is ``largest_extent`` metres along its longest axis."""
    allv = np.concatenate([v for v, _ in parts])
    ext = (allv.max(0) - allv.min(0)).max()
    s = largest_extent / ext
    return tuple((v * s, f) for v, f in parts)


def concatenate(parts) -> Part:
    """The parts as one mesh (vertices not merged across parts)."""
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    vertices = np.ascontiguousarray(np.concatenate([v for v, _ in parts]), dtype=np.float64)
    faces = np.ascontiguousarray(np.concatenate([f + o for (_, f), o in zip(parts, offsets)]), dtype=np.int64)
    return vertices, faces


def union_mesh(parts, max_edge: float = MESH.union_max_edge) -> Part:
    """Subdivided union mesh (see the module docstring).

    Returns ``(vertices (n, 3) float64 m, faces (m, 3) int64)``; every face has
    all edges <= ``max_edge`` metres and lies on a part's surface.
    """
    import trimesh

    sub = []
    for v, f in parts:
        sv, sf = trimesh.remesh.subdivide_to_size(v, f, max_edge=max_edge, max_iter=20)
        sub.append((np.asarray(sv, np.float64), np.asarray(sf, np.int64)))
    return concatenate(sub)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """(3, 3) uniformly random rotation matrix (from a unit quaternion)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


# ----------------------------------------------------------------------------
# EGAD geometric complexity
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class ComplexitySettings:
    """EGAD's complexity measure (Morrison et al. 2020): Shannon entropy of a
    ``bins``-bin histogram of per-vertex angular deficits over
    ``[-2 pi, 2 pi]``; level = ``int(clip(H - 1, 0, 4) / 4 * 25)``, clipped
    to ``0 .. levels - 1``."""

    bins: int = 512
    levels: int = 25
    entropy_offset: float = 1.0  # bits below which everything is level 0
    entropy_span: float = 4.0  # bits spanned by the 25 levels
    round_decimals: int = 9  # deficits rounded to 1e-9 rad before binning


COMPLEXITY = ComplexitySettings()


def corner_angles(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) float64 interior angle (radians) of each face at each corner."""
    tri = vertices[faces]
    out = np.empty(faces.shape, dtype=np.float64)
    for k in range(3):
        a = tri[:, (k + 1) % 3] - tri[:, k]
        b = tri[:, (k + 2) % 3] - tri[:, k]
        cos = np.einsum("ij,ij->i", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
        out[:, k] = np.arccos(np.clip(cos, -1.0, 1.0))
    return out


def angular_deficits(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Angular deficit ``2 pi - sum of incident corner angles`` of every vertex
    that some face uses, radians, in vertex order ``(k,) float64``.

    Vertices are taken as given: vertices of different parts of a
    concatenated mesh are different vertices even where they coincide in
    space (each part is a closed surface of its own). Unreferenced vertices
    are skipped.
    """
    faces = np.asarray(faces, dtype=np.int64)
    ang = corner_angles(np.asarray(vertices, np.float64), faces)
    n = len(vertices)
    total = np.bincount(faces.ravel(), weights=ang.ravel(), minlength=n)
    used = np.bincount(faces.ravel(), minlength=n) > 0
    return (2.0 * np.pi - total)[used]


def deficit_entropy(deficits: np.ndarray, settings: ComplexitySettings = COMPLEXITY) -> float:
    """Shannon entropy (bits) of the ``settings.bins``-bin histogram of
    ``deficits`` (radians) over ``[-2 pi, 2 pi]``, deficits first rounded to
    ``settings.round_decimals`` decimals."""
    # Rounding to 1e-9 rad first puts values that are equal in exact
    # arithmetic in one bin even when they sit on a bin edge (a cube's pi/2
    # is edge 320 of 512, and float noise would split the 8 corners 4/4).
    d = np.round(np.asarray(deficits, np.float64), settings.round_decimals)
    counts, _ = np.histogram(d, bins=settings.bins, range=(-2 * np.pi, 2 * np.pi))
    p = counts[counts > 0] / counts.sum()
    return float(max(0.0, -(p * np.log2(p)).sum()))


def geometric_complexity(parts, settings: ComplexitySettings = COMPLEXITY) -> float:
    """EGAD complexity (bits) of the union of the parts' (unsubdivided)
    surfaces: the deficits of every part's vertices, pooled; a point where
    several parts meet counts once per part (see :func:`angular_deficits`)."""
    d = np.concatenate([angular_deficits(v, f) for v, f in parts])
    return deficit_entropy(d, settings)


def complexity_level(entropy_bits: float, settings: ComplexitySettings = COMPLEXITY) -> int:
    """``int(clip(H - 1, 0, 4) / 4 * 25)`` clipped to ``0 .. 24``."""
    x = np.clip(entropy_bits - settings.entropy_offset, 0.0, settings.entropy_span)
    return int(min(int(x / settings.entropy_span * settings.levels), settings.levels - 1))


# ----------------------------------------------------------------------------
# Antipodal parallel-jaw grasp quality
# ----------------------------------------------------------------------------


@dataclass(frozen=True)
class GraspQualitySettings:
    """The analytic parallel-jaw quality used for EGAD's grasp difficulty.

    mu : Coulomb friction at the contacts (0.5, the low end of Dex-Net 4.0's
        parallel-jaw range 0.5 - 1.0).
    cone_edges : friction-cone discretisation (8 edges, as Dex-Net).
    patch_radius : soft-finger contact radius, metres. Two point contacts
        cannot resist torque about the grasp axis, so every two-point
        grasp would score 0; a soft finger adds torsional friction
        ``mu * patch_radius`` (per unit normal force) about the normal.
    max_width : widest grasp, metres (0.1 m, EGAD's object size); wider is
        infeasible, quality 0.
    n_grasps : grasp axes sampled per object (EGAD: about 100).
    percentile : difficulty = this percentile of the qualities (75, Wang et
        al. 2019); lower = harder.
    """

    mu: float = 0.5
    cone_edges: int = 8
    patch_radius: float = 0.005
    max_width: float = 0.1
    n_grasps: int = 100
    percentile: float = 75.0


GRASP = GraspQualitySettings()


def contact_wrenches(point, normal, centre, torque_scale, settings: GraspQualitySettings = GRASP) -> np.ndarray:
    """Primitive wrenches of one soft-finger contact, ``(cone_edges + 2, 6)``.

    point, normal : (3,) contact and *outward* surface normal. Forces push
    into the object (along ``-normal``) and lie on the friction-cone edges;
    torques about ``centre`` are divided by ``torque_scale`` (metres) so
    force and torque are comparable (Ferrari-Canny with a length scale).
    """
    n = -np.asarray(normal, float) / np.linalg.norm(normal)
    t1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(t1) < 1e-6:
        t1 = np.cross(n, [0.0, 1.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    th = 2 * np.pi * np.arange(settings.cone_edges) / settings.cone_edges
    forces = n + settings.mu * (np.cos(th)[:, None] * t1 + np.sin(th)[:, None] * t2)
    r = np.asarray(point, float) - np.asarray(centre, float)
    torques = np.cross(r, forces) / torque_scale
    tors = settings.mu * settings.patch_radius / torque_scale
    # torsional friction: a normal push plus a spin about the normal
    soft = np.array([np.r_[n, np.cross(r, n) / torque_scale + s * tors * n] for s in (1.0, -1.0)])
    return np.vstack([np.hstack([forces, torques]), soft])


def ferrari_canny(wrenches: np.ndarray) -> float:
    """Radius of the largest origin-centred ball inside the convex hull of
    ``wrenches`` ``(k, 6)``; 0 if the origin is not strictly inside (or the
    hull is flat)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = ConvexHull(wrenches)
    except (QhullError, ValueError):
        return 0.0
    offs = hull.equations[:, -1]  # n . x + off <= 0 inside, |n| = 1
    return float(max(0.0, (-offs).min()))


def antipodal_quality(c1, n1, c2, n2, centre, torque_scale, settings: GraspQualitySettings = GRASP) -> float:
    """Quality of a parallel-jaw grasp with contacts ``c1, c2`` (outward
    normals ``n1, n2``): 0 if wider than ``max_width`` or if the jaw axis
    leaves either friction cone, else the Ferrari-Canny epsilon of the two
    soft-finger contacts (dimensionless; forces per unit normal force)."""
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    axis = c2 - c1
    width = np.linalg.norm(axis)
    if width > settings.max_width or width < 1e-9:
        return 0.0
    axis /= width
    cos_max = np.cos(np.arctan(settings.mu))
    # jaw 1 pushes along +axis into the object, jaw 2 along -axis
    if np.dot(axis, -np.asarray(n1) / np.linalg.norm(n1)) < cos_max:
        return 0.0
    if np.dot(-axis, -np.asarray(n2) / np.linalg.norm(n2)) < cos_max:
        return 0.0
    w = np.vstack([contact_wrenches(c1, n1, centre, torque_scale, settings), contact_wrenches(c2, n2, centre, torque_scale, settings)])
    return ferrari_canny(w)


def line_hits(origins: np.ndarray, dirs: np.ndarray, tri: np.ndarray, eps: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Moller-Trumbore for whole lines (both directions).

    origins, dirs : (r, 3); tri : (m, 3, 3) triangle corners.
    Returns ``t (r, m)`` (hit = origin + t dir; NaN where the line misses)
    and nothing else is needed; the second value is the hit mask (r, m).
    """
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    p = np.cross(dirs[:, None, :], e2[None])  # (r, m, 3)
    det = np.einsum("rmk,mk->rm", p, e1)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origins[:, None, :] - tri[None, :, 0]
    u = np.einsum("rmk,rmk->rm", s, p) * inv
    q = np.cross(s, e1[None])
    v = np.einsum("rk,rmk->rm", dirs, q) * inv
    t = np.einsum("mk,rmk->rm", e2, q) * inv
    tol = 1e-9
    hit = ok & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol)
    return np.where(hit, t, np.nan), hit


def sample_surface(vertices, faces, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted uniform surface samples: points ``(count, 3)`` and the
    index of the face each lies on ``(count,)``."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    fi = rng.choice(len(faces), size=count, p=area / area.sum())
    r = rng.random((count, 2))
    flip = r.sum(1) > 1
    r[flip] = 1 - r[flip]
    t = tri[fi]
    pts = t[:, 0] + r[:, :1] * (t[:, 1] - t[:, 0]) + r[:, 1:] * (t[:, 2] - t[:, 0])
    return pts, fi


def grasp_qualities(parts, rng: np.random.Generator, settings: GraspQualitySettings = GRASP) -> np.ndarray:
    """Qualities ``(n_grasps,)`` of antipodal grasps sampled on the object.

    A point is drawn on the parts' surfaces (area-weighted); the jaw line
    runs through it along the inward normal. The jaws close from outside,
    so the contacts are the line's first and last intersections with any
    part (internal surfaces of overlapping parts never touch a jaw), with
    those faces' normals. The centre of mass is the origin of the parts'
    frame when they come from :func:`centre_parts`; torques are scaled by
    the largest vertex distance from it.
    """
    v, f = concatenate(parts)
    tri = v[f]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    vols, cents = part_volumes_and_centres(parts)
    com = (vols[:, None] * cents).sum(0) / vols.sum()
    scale = np.linalg.norm(v - com, axis=1).max()
    pts, fi = sample_surface(v, f, settings.n_grasps, rng)
    dirs = -normals[fi]
    t, hit = line_hits(pts, dirs, tri)
    out = np.zeros(settings.n_grasps)
    for i in range(settings.n_grasps):
        if not hit[i].any():
            continue
        ti = t[i]
        j1, j2 = np.nanargmin(ti), np.nanargmax(ti)
        c1, c2 = pts[i] + ti[j1] * dirs[i], pts[i] + ti[j2] * dirs[i]
        out[i] = antipodal_quality(c1, normals[j1], c2, normals[j2], com, scale, settings)
    return out


def grasp_difficulty(qualities: np.ndarray, settings: GraspQualitySettings = GRASP) -> float:
    """``settings.percentile``-th percentile of the grasp qualities (linear
    interpolation); lower = harder."""
    return float(np.percentile(qualities, settings.percentile))
