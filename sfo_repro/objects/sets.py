"""Object-set registry: build, hash, cache on disk, load.

``load_object_set("sfo")`` / ``load_object_set("egad")`` return an
:class:`~sfo_repro.objects.model.ObjectSet`. The first call on a machine
generates the set (deterministically: every random draw comes from a
generator seeded by a documented constant) and writes it to
``cache_dir() / "objects" / "<name>-v<GENERATOR_VERSION>.npz"``; later calls
read that file; within one process the set is memoised.

The hash (:func:`object_set_hash`) is the hex SHA-256 of every part's and
union mesh's arrays and every property, in a canonical order (documented
there), so equal hashes mean equal sets, on any machine. A cache file whose
recomputed hash does not match the hash stored with it is rebuilt.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sfo_repro.errors import UserInputError
from sfo_repro.objects import geometry
from sfo_repro.objects.model import ObjectModel, ObjectSet

#: Bump whenever a generator's output changes: the cache file name carries it,
#: so a stale cache is never read.
GENERATOR_VERSION = 1

#: Names :func:`load_object_set` accepts.
SET_NAMES = ("sfo", "egad")


@dataclass(frozen=True)
class PhysicalSettings:
    """How mass and friction are drawn (the paper gives none).

    density_range : kg/m^3, uniform; 150 - 900 spans foam-filled packaging to
        solid plastic (the physical SFOs: a shirt, stuffed toys, 3D prints).
    mass_range : kg; mass = volume x density clipped to it. 0.8 kg stays within
        what a 20 mm suction cup or a parallel jaw lifts; 0.02 kg keeps tiny
        objects from being dropped by numerical noise in the simulator.
    friction_range : Coulomb coefficient, uniform; Dex-Net 4.0's parallel-jaw
        range is 0.5 - 1.0, widened down to 0.4 for slippery packaging.
    """

    density_range: tuple[float, float] = (150.0, 900.0)
    mass_range: tuple[float, float] = (0.02, 0.8)
    friction_range: tuple[float, float] = (0.4, 1.0)


PHYSICAL = PhysicalSettings()


def object_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of object (or candidate) ``index`` of a set seeded with
    ``seed``: independent of build order, so a prefix of a set equals the
    full set's first objects and workers may build in any order."""
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(index,)))


def assemble_object(
    id: int,
    name: str,
    source: str,
    parts,
    *,
    largest_extent: float,
    density: float,
    friction: float,
    complexity_level: int | None = None,
    difficulty: float | None = None,
    extra: dict | None = None,
    physical: PhysicalSettings = PHYSICAL,
) -> ObjectModel:
    """Scale, centre and package convex parts as an :class:`ObjectModel`.

    parts : convex parts in any frame and scale; scaled uniformly so the
        union's largest axis-aligned extent is ``largest_extent`` metres,
        shifted so the origin is the centre of mass (uniform density).
    Mass = (sum of part volumes) x ``density`` clipped to
    ``physical.mass_range``. The union mesh is subdivided
    (:func:`geometry.union_mesh`). ``extra`` gains ``volume_m3`` and
    ``density``.
    """
    parts = geometry.scale_parts(parts, largest_extent)
    parts = geometry.centre_parts(parts)
    for v, f in parts:
        geometry.check_part(v, f)
    volume = geometry.total_volume(parts)
    mass = float(np.clip(volume * density, *physical.mass_range))
    v, f = geometry.union_mesh(parts)
    info = dict(extra or {})
    info.update(volume_m3=float(volume), density=float(density))
    return ObjectModel(
        id=int(id), name=name, source=source, parts=tuple(parts), vertices=v, faces=f,
        mass=mass, friction=float(friction), complexity_level=complexity_level,
        difficulty=None if difficulty is None else float(difficulty), extra=info,
    )


# ----------------------------------------------------------------------------
# hash
# ----------------------------------------------------------------------------


def _properties(obj: ObjectModel) -> dict:
    return {
        "id": obj.id, "name": obj.name, "source": obj.source, "mass": obj.mass,
        "friction": obj.friction, "complexity_level": obj.complexity_level,
        "difficulty": obj.difficulty, "extra": obj.extra,
    }


def object_set_hash(name: str, objects) -> str:
    """Hex SHA-256 of a set.

    Canonical order: the set name; then per object in id order its properties
    as JSON (sorted keys, floats by ``repr``), the number of parts, each part's
    vertices (float64 little-endian, C order) and faces (int64 little-endian)
    each preceded by its shape, then the union mesh's vertices and faces.
    """
    h = hashlib.sha256()
    h.update(f"set:{name}\n".encode())

    def arr(a, dtype):
        a = np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<"))
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())

    for obj in objects:
        h.update(json.dumps(_properties(obj), sort_keys=True).encode())
        h.update(f"parts:{len(obj.parts)}".encode())
        for v, f in obj.parts:
            arr(v, np.float64)
            arr(f, np.int64)
        arr(obj.vertices, np.float64)
        arr(obj.faces, np.int64)
    return h.hexdigest()


def make_set(name: str, objects) -> ObjectSet:
    """An :class:`ObjectSet` with its hash computed."""
    objects = tuple(objects)
    return ObjectSet(name=name, objects=objects, hash=object_set_hash(name, objects))


# ----------------------------------------------------------------------------
# cache file: concatenated arrays + JSON properties in one .npz (no pickle)
# ----------------------------------------------------------------------------


def cache_path(name: str) -> Path:
    """``cache_dir()/objects/<name>-v<GENERATOR_VERSION>.npz``."""
    from sfo_repro.paths import cache_dir

    return cache_dir() / "objects" / f"{name}-v{GENERATOR_VERSION}.npz"


def save_object_set(object_set: ObjectSet, path: Path) -> None:
    """Write ``object_set`` to ``path`` atomically (temp file + os.replace)."""
    objs = object_set.objects
    parts = [p for o in objs for p in o.parts]
    arrays = {
        "part_counts": np.array([len(o.parts) for o in objs], np.int64),
        "part_nv": np.array([len(v) for v, _ in parts], np.int64),
        "part_nf": np.array([len(f) for _, f in parts], np.int64),
        "part_v": np.concatenate([v for v, _ in parts]),
        "part_f": np.concatenate([f for _, f in parts]).astype(np.int32),
        "union_nv": np.array([len(o.vertices) for o in objs], np.int64),
        "union_nf": np.array([len(o.faces) for o in objs], np.int64),
        "union_v": np.concatenate([o.vertices for o in objs]),
        "union_f": np.concatenate([o.faces for o in objs]).astype(np.int32),
        "meta": np.frombuffer(json.dumps({
            "name": object_set.name, "hash": object_set.hash, "version": GENERATOR_VERSION,
            "objects": [_properties(o) for o in objs],
        }).encode(), dtype=np.uint8),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_object_set(path: Path) -> ObjectSet:
    """Read a file written by :func:`save_object_set`; ``ValueError`` if it is
    corrupt or its recomputed hash differs from the stored one."""
    with np.load(path, allow_pickle=False) as z:
        a = {k: z[k] for k in z.files}
    meta = json.loads(a["meta"].tobytes().decode())

    def split(flat, counts):
        return np.split(flat, np.cumsum(counts)[:-1]) if len(counts) else []

    pv, pf = split(a["part_v"], a["part_nv"]), split(a["part_f"], a["part_nf"])
    uv, uf = split(a["union_v"], a["union_nv"]), split(a["union_f"], a["union_nf"])
    objects, k = [], 0
    for i, props in enumerate(meta["objects"]):
        n = int(a["part_counts"][i])
        parts = tuple((np.ascontiguousarray(pv[j]), np.ascontiguousarray(pf[j], dtype=np.int64)) for j in range(k, k + n))
        k += n
        objects.append(ObjectModel(
            id=props["id"], name=props["name"], source=props["source"], parts=parts,
            vertices=np.ascontiguousarray(uv[i]), faces=np.ascontiguousarray(uf[i], dtype=np.int64),
            mass=props["mass"], friction=props["friction"], complexity_level=props["complexity_level"],
            difficulty=props["difficulty"], extra=props["extra"],
        ))
    result = make_set(meta["name"], objects)
    if result.hash != meta["hash"]:
        raise ValueError(f"{path}: stored hash does not match its contents")
    return result


# ----------------------------------------------------------------------------
# registry
# ----------------------------------------------------------------------------

_MEMO: dict[str, ObjectSet] = {}


def build_object_set(name: str, progress: bool = True) -> ObjectSet:
    """Generate the full set ``name`` from scratch (no cache)."""
    _check_name(name)
    if name == "sfo":
        from sfo_repro.objects.sfo import build_sfo_set

        return build_sfo_set(progress=progress)
    from sfo_repro.objects.egad import build_egad_set

    return build_egad_set(progress=progress)


def load_object_set(name: str, progress: bool = True) -> ObjectSet:
    """The object set ``name`` (``"sfo"`` or ``"egad"``): memoised, else read
    from the disk cache, else built (progress bar on stderr) and cached.

    Raises :class:`UserInputError` for an unknown name.
    """
    _check_name(name)
    if name in _MEMO:
        return _MEMO[name]
    path = cache_path(name)
    result = None
    if path.exists():
        try:
            result = read_object_set(path)
        except Exception as exc:  # corrupt or stale: rebuild, say so
            print(f"sfo-repro: rebuilding object set {name!r} ({exc})", file=sys.stderr)
    if result is None:
        result = build_object_set(name, progress=progress)
        try:
            save_object_set(result, path)
        except OSError as exc:  # a read-only cache must not stop the run
            print(f"sfo-repro: could not cache object set {name!r} at {path}: {exc}", file=sys.stderr)
    _MEMO[name] = result
    return result


def _check_name(name: str) -> None:
    if name not in SET_NAMES:
        raise UserInputError(f"unknown object set {name!r} (choose from {', '.join(SET_NAMES)})")
