"""The ``sfo`` set: 1929 synthetic objects (the paper's count).

* ids 0 - 999: pybullet_data's ``random_urdfs/NNN/NNN.obj`` blobs, in the
  order 000 .. 999. Each file holds 5 - 6 ``o convex_k`` groups, each a
  convex piece (a convex decomposition of a concave blob). Bullet's URDF
  importer turns a multi-shape OBJ into a compound of one convex hull per
  shape, so the groups, hulled, are exactly what pybullet simulates; they are
  this object's parts (``extra["parts_from"] = "obj_groups"``, 922 blobs).
  Blobs with more than ``SfoSettings.max_blob_parts`` groups (up to 127
  slivers: costly contact handling) or with a group that is not a
  proper solid after scaling (:func:`geometry.check_part`: sheets thinner
  than 1 mm) use the convex hull of the whole blob as their single part
  (``"hull"``, 77 blobs in all). The URDFs' own scale (0.015), mass
  (0.1 kg) and friction (1.0) are replaced by the draws below.
  ``random_urdfs/168/168.obj`` ships with every vertex NaN (pybullet_data
  5.2.4), so id 168 is a generated ``deformed_sphere`` instead
  (``extra["substitute_for"] = "random_urdfs/168"``), keeping the count.
* ids 1000 - 1928: generated with trimesh, the kind fixed by the id
  (``KINDS[(id - 1000) % len(KINDS)]``): primitives (box, cylinder, capsule,
  icosphere, cone, ellipsoid), compositions of 2 - 4 convex primitives kept
  as separate parts (L, T, cross, dumbbell, mug without a hole, snowman,
  hammer, table), and deformed shapes (smooth random radial perturbation of
  a subdivided sphere or box, then the convex hull).

Every object: largest axis-aligned extent drawn uniformly in
``SfoSettings.extent_range`` (0.04 - 0.15 m); density, mass clip and
friction from :data:`sfo_repro.objects.sets.PHYSICAL`. Object ``i`` draws
everything from ``object_rng(SFO_SEED, i)``, so any prefix or subset of the
set equals the same objects of the full set. Names ``sfo-0042``.

Composition parts touch or overlap slightly (at most ~15 % of the thinner
part) so they read as one object; the overlap is counted twice in the
volume (see :func:`geometry.total_volume`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sfo_repro.objects import geometry
from sfo_repro.objects.geometry import convex_part
from sfo_repro.objects.model import ObjectModel, ObjectSet
from sfo_repro.objects.toolkit import PHYSICAL, assemble_object, make_set, object_rng

#: Seed of every draw in the set (the paper's arXiv number, 2007.10420).
SFO_SEED = 2007_10420


@dataclass(frozen=True)
class SfoSettings:
    """Size of the set and of its objects.

    n_blobs, n_generated : 1000 + 929 = 1929, the paper's count.
    extent_range : metres; largest extent uniform in it (small enough for a
        0.05 m jaw to grasp across the short axis of most objects, large
        enough for a 20 mm suction cup).
    sections : facets around round primitives (24: round to the eye at
        0.15 m, cheap for the physics engine).
    """

    n_blobs: int = 1000
    n_generated: int = 929
    extent_range: tuple[float, float] = (0.04, 0.15)
    sections: int = 24
    max_blob_parts: int = 16

    @property
    def count(self) -> int:
        return self.n_blobs + self.n_generated


SFO = SfoSettings()

#: Generated kinds, cycled by id. Deformed shapes appear twice per cycle: they
#: are the most varied family.
KINDS = (
    "box", "cylinder", "capsule", "icosphere", "cone", "ellipsoid",
    "L", "T", "cross", "dumbbell", "mug", "snowman", "hammer", "table",
    "deformed_sphere", "deformed_box", "deformed_sphere", "deformed_box",
)


#: Blobs whose OBJ has no usable geometry (every vertex NaN), and what replaces them.
BROKEN_BLOBS = frozenset({168})
BLOB_SUBSTITUTE = "deformed_sphere"


def blob_path(index: int) -> Path:
    """``pybullet_data/random_urdfs/NNN/NNN.obj`` (pybullet_data is data only;
    importing it does not import pybullet)."""
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "random_urdfs" / f"{index:03d}" / f"{index:03d}.obj"


def read_obj_groups(path: Path) -> list[np.ndarray]:
    """Vertex sets ``[(n_k, 3) float64]`` of the ``o``/``g`` groups of an OBJ
    file (vertex indices are global in OBJ, so a group's points are the
    vertices its faces use). Non-finite vertices are skipped; a group left
    empty is dropped."""
    verts, groups, cur = [], [], None
    with open(path) as fh:
        for line in fh:
            tok = line.split()
            if not tok:
                continue
            if tok[0] == "v":
                verts.append([float(x) for x in tok[1:4]])
            elif tok[0] in ("o", "g"):
                cur = []
                groups.append(cur)
            elif tok[0] == "f":
                if cur is None:
                    cur = []
                    groups.append(cur)
                cur.extend(int(x.split("/")[0]) for x in tok[1:])
    v = np.asarray(verts, dtype=np.float64)
    out = []
    for idx in groups:
        if idx:
            idx = np.asarray(idx)
            idx = np.where(idx < 0, len(v) + idx, idx - 1)  # OBJ: 1-based, negative = relative
            pts = v[np.unique(idx)]
            pts = pts[np.isfinite(pts).all(1)]
            if len(pts):
                out.append(pts)
    return out


def _blob_parts(index: int, extent: float, use_groups: bool) -> tuple[list, dict]:
    groups = read_obj_groups(blob_path(index))
    allv = np.concatenate(groups)
    # at the final size, so the thinness check is in the object's own metres
    s = extent / np.ptp(allv, axis=0).max()
    extra = {"urdf_scale": 0.015, "obj_groups": len(groups)}
    if use_groups and len(groups) <= SFO.max_blob_parts:
        try:
            return [convex_part(g * s) for g in groups], {**extra, "parts_from": "obj_groups"}
        except geometry.DegeneratePartError:
            pass
    return [convex_part(allv * s)], {**extra, "parts_from": "hull"}


# ---------------------------------------------------------------- primitives


def _box(dims, centre=(0, 0, 0)):
    import trimesh

    return convex_part(trimesh.creation.box(extents=dims).vertices + np.asarray(centre, float))


def _cyl(r, h, centre=(0, 0, 0), axis=2, sections=SFO.sections):
    import trimesh

    v = trimesh.creation.cylinder(radius=r, height=h, sections=sections).vertices
    return convex_part(_along(v, axis) + np.asarray(centre, float))


def _sphere(r, centre=(0, 0, 0), subdiv=2):
    import trimesh

    return convex_part(trimesh.creation.icosphere(subdivisions=subdiv, radius=r).vertices + np.asarray(centre, float))


def _along(v, axis):
    """Rotate a z-axis primitive so its axis is x (0), y (1) or z (2)."""
    return v[:, {0: [2, 1, 0], 1: [0, 2, 1], 2: [0, 1, 2]}[axis]]


def _smooth_field(points, rng, amplitude, n_waves=4):
    """Smooth random scalar field on ``points``: a sum of ``n_waves`` plane
    waves with random directions, wavelengths (1 - 3 object sizes) and
    phases, scaled to peak ``amplitude``."""
    size = np.ptp(points, axis=0).max()
    dirs = rng.normal(size=(n_waves, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    k = 2 * np.pi / (size * rng.uniform(0.5, 1.5, n_waves))
    phase = rng.uniform(0, 2 * np.pi, n_waves)
    w = rng.uniform(0.5, 1.0, n_waves)
    field = (w * np.sin(points @ dirs.T * k + phase)).sum(1)
    return amplitude * field / np.abs(field).max()


def _generated_parts(kind: str, rng: np.random.Generator) -> tuple[list, dict]:
    import trimesh

    u = rng.uniform
    p: dict = {}
    if kind == "box":
        p["dims"] = u(0.25, 1.0, 3).round(6).tolist()
        parts = [_box(p["dims"])]
    elif kind == "cylinder":
        p.update(radius=u(0.15, 0.5), height=u(0.3, 1.0))
        parts = [_cyl(p["radius"], p["height"])]
    elif kind == "capsule":
        p.update(radius=u(0.1, 0.35), height=u(0.2, 0.8))
        parts = [convex_part(trimesh.creation.capsule(height=p["height"], radius=p["radius"], count=[16, 8]).vertices)]
    elif kind == "icosphere":
        parts = [_sphere(0.5)]
    elif kind == "cone":
        p.update(radius=u(0.2, 0.5), height=u(0.3, 1.0))
        parts = [convex_part(trimesh.creation.cone(radius=p["radius"], height=p["height"], sections=SFO.sections).vertices)]
    elif kind == "ellipsoid":
        p["axes"] = u(0.25, 1.0, 3).round(6).tolist()
        parts = [convex_part(trimesh.creation.icosphere(subdivisions=2, radius=1.0).vertices * np.array(p["axes"]))]
    elif kind == "L":
        a, b, t = u(0.5, 1.0), u(0.3, 0.8), u(0.12, 0.3)  # arm lengths, thickness
        w = u(0.15, 0.5)
        p.update(arm_a=a, arm_b=b, thickness=t, width=w)
        parts = [_box([a, w, t], [a / 2, 0, t / 2]), _box([t, w, b], [t / 2, 0, t + b / 2])]
    elif kind == "T":
        a, b, t, w = u(0.5, 1.0), u(0.3, 0.8), u(0.12, 0.3), u(0.15, 0.5)
        p.update(bar=a, stem=b, thickness=t, width=w)
        parts = [_box([a, w, t], [0, 0, b + t / 2]), _box([t, w, b], [0, 0, b / 2])]
    elif kind == "cross":
        n = int(rng.integers(2, 4))  # 2 or 3 bars
        L, t = u(0.6, 1.0), u(0.1, 0.3)
        p.update(bars=n, length=L, thickness=t)
        dims = [[L, t, t], [t, L, t], [t, t, L]]
        parts = [_box(d) for d in dims[:n]]
    elif kind == "dumbbell":
        L, r, R = u(0.4, 0.9), u(0.05, 0.12), u(0.15, 0.3)
        ends = "sphere" if rng.random() < 0.5 else "disc"
        p.update(bar=L, bar_radius=r, end_radius=R, ends=ends)
        if ends == "sphere":
            e = [_sphere(R, (0, 0, s * (L / 2 + 0.85 * R))) for s in (-1, 1)]
        else:
            th = u(0.1, 0.25)
            p["disc_thickness"] = th
            e = [_cyl(R, th, (0, 0, s * (L / 2 + th / 2 - 0.15 * th))) for s in (-1, 1)]
        parts = [_cyl(r, L)] + e
    elif kind == "mug":
        r, h = u(0.25, 0.45), u(0.6, 1.0)
        hw, ht = u(0.12, 0.25), u(0.05, 0.12)  # handle reach and thickness
        p.update(radius=r, height=h, handle_reach=hw, handle_thickness=ht)
        parts = [_cyl(r, h, (0, 0, h / 2)), _box([hw + 0.1 * r, ht, 0.6 * h], [r + hw / 2 - 0.05 * r, 0, h / 2])]
    elif kind == "snowman":
        n = int(rng.integers(2, 4))
        radii = np.sort(u(0.2, 0.45, n))[::-1]
        p.update(balls=n, radii=radii.round(6).tolist())
        z, parts = 0.0, []
        for i, r in enumerate(radii):
            if i:
                z += radii[i - 1] + 0.8 * r
            parts.append(_sphere(r, (0, 0, z)))
    elif kind == "hammer":
        L, r = u(0.6, 1.0), u(0.04, 0.1)
        head = u(0.2, 0.45, 3) * np.array([1.0, 0.5, 0.5])
        head[0] = max(head[0], 3 * r)
        p.update(handle=L, handle_radius=r, head=head.round(6).tolist())
        parts = [_cyl(r, L, (0, 0, L / 2)), _box(head, (0, 0, L + head[2] / 2 - 0.1 * head[2]))]
    elif kind == "table":
        w, d, t, hgt = u(0.6, 1.0), u(0.4, 0.8), u(0.06, 0.15), u(0.2, 0.6)
        leg = u(0.06, 0.12)
        p.update(width=w, depth=d, top=t, height=hgt, leg=leg, legs=2)
        # two slab legs keep it at 3 parts (4 thin legs are physics-costly)
        parts = [_box([w, d, t], [0, 0, hgt + t / 2])] + [
            _box([leg, d * 0.9, hgt + 0.1 * t], [s * (w / 2 - leg), 0, (hgt + 0.1 * t) / 2]) for s in (-1, 1)
        ]
    elif kind in ("deformed_sphere", "deformed_box"):
        amp = u(0.08, 0.35)
        axes = u(0.4, 1.0, 3)
        p.update(amplitude=amp, axes=axes.round(6).tolist())
        if kind == "deformed_sphere":
            v = trimesh.creation.icosphere(subdivisions=2, radius=1.0).vertices
        else:
            b = trimesh.creation.box(extents=[2.0, 2.0, 2.0])
            v, _ = trimesh.remesh.subdivide_to_size(b.vertices, b.faces, max_edge=0.5)
        v = v * axes
        radial = v / np.linalg.norm(v, axis=1, keepdims=True)
        v = v + radial * _smooth_field(v, rng, amp)[:, None] * np.linalg.norm(v, axis=1, keepdims=True)
        parts = [convex_part(v)]
    else:  # pragma: no cover - KINDS and this function are kept in step
        raise ValueError(f"unknown kind {kind!r}")
    p = {k: (float(x) if isinstance(x, (float, np.floating)) else x) for k, x in p.items()}
    return parts, p


def build_sfo_object(index: int) -> ObjectModel:
    """Object ``index`` (0 .. 1928) of the ``sfo`` set."""
    if not 0 <= index < SFO.count:
        raise IndexError(f"sfo object ids are 0 .. {SFO.count - 1}, got {index}")
    rng = object_rng(SFO_SEED, index)
    extent = rng.uniform(*SFO.extent_range)
    density = rng.uniform(*PHYSICAL.density_range)
    friction = rng.uniform(*PHYSICAL.friction_range)
    if index < SFO.n_blobs:
        source = f"random_urdfs/{index:03d}"
        if index in BROKEN_BLOBS:
            parts, params = _generated_parts(BLOB_SUBSTITUTE, rng)
            extra = {"kind": BLOB_SUBSTITUTE, "params": params, "substitute_for": source}
            return _assemble(index, f"trimesh:{BLOB_SUBSTITUTE}", parts, extent, density, friction, extra)
        parts, extra = _blob_parts(index, extent, use_groups=True)
        if extra["parts_from"] == "obj_groups":
            try:
                return _assemble(index, source, parts, extent, density, friction, {**extra, "kind": "blob"})
            except geometry.DegeneratePartError:  # a group became too thin after scaling
                parts, extra = _blob_parts(index, extent, use_groups=False)
        return _assemble(index, source, parts, extent, density, friction, {**extra, "kind": "blob"})
    kind = KINDS[(index - SFO.n_blobs) % len(KINDS)]
    params = _generated_parts(kind, rng)
    return _assemble(index, f"trimesh:{kind}", params[0], extent, density, friction, {"kind": kind, "params": params[1]})


def _assemble(index, source, parts, extent, density, friction, extra):
    return assemble_object(
        index, f"sfo-{index:04d}", source, parts,
        largest_extent=extent, density=density, friction=friction, extra=extra,
    )


def build_sfo_set(limit: int | None = None, ids=None, progress: bool = False) -> ObjectSet:
    """Build the ``sfo`` set, or part of it.

    limit : only ids ``0 .. limit - 1`` (a quick prefix for tests).
    ids : explicit ids instead (ascending recommended); overrides ``limit``.
    A partial set is named ``"sfo"`` too; its hash covers only its objects.
    """
    if ids is None:
        ids = range(SFO.count if limit is None else min(int(limit), SFO.count))
    ids = list(ids)
    it = ids
    if progress:
        import sys

        from sfo_repro.progress import tqdm

        it = tqdm(ids, desc="building sfo objects", unit="obj", file=sys.stderr)
    return make_set("sfo", [build_sfo_object(i) for i in it])
