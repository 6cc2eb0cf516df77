"""Object-set registry: build, hash, cache on disk, load.

``load_object_set(name)`` for a name in :data:`BUILDERS` (``"sfo"``,
``"egad"``, ``"egad_prisms"``) returns an
:class:`~sfo_repro.objects.model.ObjectSet`. The first call on a machine
generates the set (deterministically: every random draw comes from a
generator seeded by a documented constant) and writes it to
``cache_dir() / "objects" / "<name>-v<GENERATOR_VERSION>.npz"``; later calls
read that file; within one process the set is memoised.

The builders, the physical draws and the hash live in
:mod:`sfo_repro.objects.toolkit` (re-exported here); this module imports the
builder modules directly, and they import only the toolkit.

The hash (:func:`object_set_hash`) is the hex SHA-256 of every part's and
union mesh's arrays and every property, in a canonical order (documented
there), so equal hashes mean equal sets, on any machine. A cache file whose
recomputed hash does not match the hash stored with it is rebuilt.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from sfo_repro.errors import UserInputError
from sfo_repro.objects.egad import build_egad_set, genome_file_digest
from sfo_repro.objects.egad_prisms import build_egad_prisms_set
from sfo_repro.objects.model import ObjectModel, ObjectSet
from sfo_repro.objects.sfo import build_sfo_set
from sfo_repro.objects.toolkit import (  # noqa: F401  (re-exported: the builders' toolkit)
    PHYSICAL,
    PhysicalSettings,
    _properties,
    assemble_object,
    make_set,
    object_rng,
    object_set_hash,
)

#: Bump whenever a generator's output changes: the cache file name carries it,
#: so a stale cache is never read. 2: ``egad`` is built from CPPN genomes.
GENERATOR_VERSION = 2

#: Set name -> builder (``progress`` keyword, returns the full set).
BUILDERS: dict[str, Callable[..., ObjectSet]] = {
    "sfo": build_sfo_set,
    "egad": build_egad_set,
    "egad_prisms": build_egad_prisms_set,
}

#: Set name -> digest of the data files its builder reads (the cache file
#: name carries it, so a changed genome file is never served from a stale cache).
SOURCE_DIGESTS: dict[str, Callable[[], str]] = {"egad": genome_file_digest}

#: Names :func:`load_object_set` accepts.
SET_NAMES = tuple(BUILDERS)


# ----------------------------------------------------------------------------
# cache file: concatenated arrays + JSON properties in one .npz (no pickle)
# ----------------------------------------------------------------------------


def cache_path(name: str) -> Path:
    """``cache_dir()/objects/<name>-v<GENERATOR_VERSION>[-<data digest>].npz``
    (the digest for sets built from shipped data, :data:`SOURCE_DIGESTS`)."""
    from sfo_repro.paths import cache_dir

    digest = f"-{SOURCE_DIGESTS[name]()}" if name in SOURCE_DIGESTS else ""
    return cache_dir() / "objects" / f"{name}-v{GENERATOR_VERSION}{digest}.npz"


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
    return BUILDERS[name](progress=progress)


def load_object_set(name: str, progress: bool = True) -> ObjectSet:
    """The object set ``name`` (a key of :data:`BUILDERS`): memoised, else read
    from the disk cache, else built (progress bar on stderr) and cached.

    Raises :class:`UserInputError` for an unknown name.
    """
    _check_name(name)
    if name in _MEMO:
        return _MEMO[name]
    path = cache_path(name)
    result = _read_cached(name, path, quiet=True)
    if result is None:
        # one process builds, the others (a run's workers, a second command) wait and read its file
        with _build_lock(name, path):
            result = _read_cached(name, path)
            if result is None:
                result = build_object_set(name, progress=progress)
                try:
                    save_object_set(result, path)
                except OSError as exc:  # a read-only cache must not stop the run
                    print(f"sfo-repro: could not cache object set {name!r} at {path}: {exc}", file=sys.stderr)
    _MEMO[name] = result
    return result


def cached_hash(name: str) -> str | None:
    """The content hash of set ``name`` if it is memoised or in the disk
    cache (read and checked), else ``None``: never builds the set."""
    _check_name(name)
    if name in _MEMO or cache_path(name).exists():
        return load_object_set(name).hash
    return None


def _read_cached(name: str, path: Path, quiet: bool = False) -> ObjectSet | None:
    """The cached set at ``path``, or ``None`` when it is missing or damaged
    (then rebuilt; unless ``quiet``, one line says why)."""
    if not path.exists():
        return None
    try:
        return read_object_set(path)
    except Exception as exc:  # truncated, corrupt or stale: rebuild, say so
        if not quiet:
            print(f"sfo-repro: rebuilding object set {name!r}: {path} is damaged ({type(exc).__name__}: {exc})",
                  file=sys.stderr)
        return None


def _build_lock(name: str, path: Path):
    """The lock its builder holds while building and caching set ``name``
    (a read-only cache folder: no lock, every process builds its own)."""
    import contextlib

    from sfo_repro.paths import file_lock

    lock = path.with_name(f".{path.name}.lock")
    try:
        lock.parent.mkdir(parents=True, exist_ok=True)
        lock.touch()
    except OSError:
        return contextlib.nullcontext()
    return file_lock(lock, waiting=f"sfo-repro: waiting for another process to build object set {name!r}")


def _check_name(name: str) -> None:
    if name not in SET_NAMES:
        raise UserInputError(f"unknown object set {name!r} (choose from {', '.join(SET_NAMES)})")
