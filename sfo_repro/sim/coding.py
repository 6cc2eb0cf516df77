"""Sequential-failure coding: the hidden properties of the objects in a heap.

The paper (Sec. VI-A) codes synthetic objects so that they behave like SFOs;
the planner never sees these properties, only the outcome model does.

==========  =====================================================================
coding      rule (``n`` = objects placed in the heap, 12 normally)
==========  =====================================================================
type        each object fully ungraspable by one gripper; a random half
            (``n // 2``, 6) by the first gripper, the rest by the second
            (balanced; drawn per heap from ``rng``).
placement   every object gets, per gripper, one patch of *adjacent* faces
            covering ``round(0.3 * n_faces)`` of its union mesh's faces; a
            grasp contacting a patch face gets reward 0.
both        a random ``n // 2`` (6) coded as ``type`` (3 per gripper), the
            rest as ``placement``.
physical    emulation of the paper's physical set (the 12 objects chosen by
            :mod:`sfo_repro.objects.physical_set`): objects whose set id is in
            :data:`PHYSICAL_POROUS_IDS` are porous (suction always fails,
            ``porous_surface``; they are also ``ungraspable_by`` every suction
            gripper), every other object is placement-coded.
none        nothing hidden.
==========  =====================================================================

Placement patches are heap-independent ("deterministic for each object"): the
patch of object ``id`` for gripper ``g`` is grown from a seed face drawn by a
generator built from ``SeedSequence([root_seed, id, crc32(g)])``, so the
same object carries the same patch in every heap of a run, and the two
grippers get different patches. ``root_seed`` is a run-level constant
(default 0), not the trial's seed.

Patch growth: breadth-first over edge adjacency of the union mesh (vertices
merged by position, so faces of one part sharing an edge are adjacent),
neighbours visited in increasing face index, stopping at exactly the target
count. The union mesh of a multi-part object is not edge-connected across
parts; if the frontier empties before the target count, growth jumps to the
unvisited face whose centroid is nearest to the patch (the patch stays one
geometric region) and continues from there.
"""

from __future__ import annotations

import zlib
from collections import OrderedDict, deque
from collections.abc import Sequence


import numpy as np
from scipy.spatial import cKDTree

from sfo_repro.environments import EnvSpec
from sfo_repro.objects.model import ObjectModel
from sfo_repro.objects.physical_set import load_physical_set
from sfo_repro.records import HiddenProperties
from sfo_repro.sim.settings import CodingSettings

#: The fixed 12 objects of the ``physical`` emulation (set ids), in drop order.
#: The paper's physical set has 6 gripper-type SFOs (porous / fabric objects)
#: and 6 gripper-placement SFOs; ours are chosen by the paper's rule
#: (:mod:`sfo_repro.objects.physical_set`, shipped in ``physical_set.json``).
_PHYSICAL_SET = load_physical_set()
PHYSICAL_OBJECT_IDS: tuple[int, ...] = _PHYSICAL_SET.object_ids
PHYSICAL_POROUS_IDS: frozenset[int] = _PHYSICAL_SET.porous_ids

CODINGS = ("type", "placement", "both", "physical", "none")


#: The default coding settings (``SimSettings().coding``; one owner: :class:`~sfo_repro.sim.settings.CodingSettings`).
CODING = CodingSettings()

#: Face adjacencies kept (least recently used go first): two heaps' worth. An
#: unbounded cache grew by ~30 KiB per object ever seen (60 MiB for SFO's 1,929).
ADJACENCY_CACHE_SIZE = 24
_adjacency_cache: "OrderedDict[ObjectModel, tuple[np.ndarray, np.ndarray]]" = OrderedDict()


def face_adjacency(vertices: np.ndarray, faces: np.ndarray, decimals: int = CODING.merge_decimals) -> tuple[np.ndarray, np.ndarray]:
    """Edge adjacency of a triangle mesh in CSR form.

    vertices : (n, 3) float, metres. faces : (m, 3) int.
    Returns ``(indptr (m + 1,), indices (k,))``: the neighbours of face ``f``
    are ``indices[indptr[f]:indptr[f + 1]]``, sorted ascending.
    """
    faces = np.asarray(faces, dtype=np.int64)
    m = len(faces)
    r = np.round(np.asarray(vertices, float), decimals) + 0.0  # + 0.0: -0.0 and 0.0 are one vertex
    order = np.lexsort(r.T[::-1])
    rs = r[order]
    first = np.ones(len(r), dtype=bool)
    first[1:] = np.any(rs[1:] != rs[:-1], axis=1)
    vid = np.empty(len(r), dtype=np.int64)
    vid[order] = np.cumsum(first) - 1  # merged vertex ids (lexicographic rank of the rounded vertex)
    nv = max(int(vid.max()) + 1, 1) if len(vid) else 1
    edges = np.sort(vid[faces][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(m), 3)
    keep = edges[:, 0] != edges[:, 1]  # degenerate edges join nothing
    code, owner = edges[keep, 0] * nv + edges[keep, 1], owner[keep]  # one int64 per edge, lexicographic order
    order = np.lexsort((owner, code))
    code, owner = code[order], owner[order]
    # consecutive faces on one edge are adjacent (a non-manifold edge chains them)
    same = code[1:] == code[:-1]
    a, b = owner[:-1][same], owner[1:][same]
    ok = a != b
    pairs = np.unique(np.concatenate([a[ok] * m + b[ok], b[ok] * m + a[ok]]))
    indptr = np.zeros(m + 1, dtype=np.int64)
    np.add.at(indptr, pairs // m + 1, 1)
    return np.cumsum(indptr), (pairs % m).astype(np.int64)


def _object_adjacency(obj: ObjectModel, decimals: int = CODING.merge_decimals) -> tuple[np.ndarray, np.ndarray]:
    key = (obj, int(decimals))
    adj = _adjacency_cache.get(key)
    if adj is None:
        adj = _adjacency_cache[key] = face_adjacency(obj.vertices, obj.faces, decimals)
        if len(_adjacency_cache) > ADJACENCY_CACHE_SIZE:
            _adjacency_cache.popitem(last=False)
    else:
        _adjacency_cache.move_to_end(key)
    return adj


def placement_rng(root_seed: int, object_id: int, gripper_name: str) -> np.random.Generator:
    """The generator of one object's placement patch for one gripper."""
    return np.random.default_rng(np.random.SeedSequence([int(root_seed), int(object_id), zlib.crc32(gripper_name.encode())]))


def grow_patch(vertices: np.ndarray, faces: np.ndarray, adjacency: tuple[np.ndarray, np.ndarray], seed_face: int, count: int) -> frozenset[int]:
    """Region growing from ``seed_face`` to exactly ``count`` faces (see the
    module docstring for the rule, including the jump across parts)."""
    indptr, indices = adjacency
    m = len(faces)
    count = int(min(max(count, 0), m))
    if count == 0:
        return frozenset()
    centroids = np.asarray(vertices, float)[np.asarray(faces)].mean(axis=1)
    in_patch = np.zeros(m, dtype=bool)
    queued = np.zeros(m, dtype=bool)
    queue = deque([int(seed_face)])
    queued[seed_face] = True
    n = 0
    while n < count:
        if not queue:
            # frontier empty (part exhausted): jump to the nearest unvisited face
            rest = np.flatnonzero(~queued)
            d, _ = cKDTree(centroids[in_patch]).query(centroids[rest])
            nxt = int(rest[np.argmin(d)])  # argmin: ties go to the lowest index
            queue.append(nxt)
            queued[nxt] = True
        f = queue.popleft()
        in_patch[f] = True
        n += 1
        for g in indices[indptr[f]:indptr[f + 1]]:
            if not queued[g]:
                queued[g] = True
                queue.append(int(g))
    return frozenset(int(i) for i in np.flatnonzero(in_patch))


def placement_patch(obj: ObjectModel, gripper_name: str, root_seed: int = 0, settings: CodingSettings = CODING) -> frozenset[int]:
    """Face indices (into ``obj.faces``) coded reward-0 for ``gripper_name``.

    Deterministic in ``(root_seed, obj.id, gripper_name)``; covers
    ``round(placement_fraction * n_faces)`` faces.
    """
    rng = placement_rng(root_seed, obj.id, gripper_name)
    m = len(obj.faces)
    seed_face = int(rng.integers(m))
    count = int(round(settings.placement_fraction * m))
    return grow_patch(obj.vertices, obj.faces, _object_adjacency(obj, settings.merge_decimals), seed_face, count)


def _placement(obj: ObjectModel, grippers: Sequence[str], root_seed: int, settings: CodingSettings) -> HiddenProperties:
    return HiddenProperties(bad_faces={g: placement_patch(obj, g, root_seed, settings) for g in grippers})


def _balanced_type(slots: np.ndarray, grippers: tuple[str, ...], rng: np.random.Generator) -> dict[int, HiddenProperties]:
    """Split ``slots`` (already in random order) in halves over two grippers;
    an odd one out goes to a gripper drawn from ``rng``."""
    k = len(slots) // 2
    if len(slots) % 2:
        k += int(rng.integers(2))
    out = {}
    for i, s in enumerate(slots):
        out[int(s)] = HiddenProperties(ungraspable_by=frozenset({grippers[0] if i < k else grippers[1]}))
    return out


def code_heap(
    env: EnvSpec,
    objects: Sequence[ObjectModel],
    rng: np.random.Generator,
    *,
    root_seed: int = 0,
    settings: CodingSettings = CODING,
) -> tuple[HiddenProperties, ...]:
    """Hidden properties of each object placed in a heap, in slot order.

    objects : the heap's objects, one per slot.
    rng : draws which objects are type-coded and for which gripper (per heap).
    root_seed : run-level seed of the heap-independent placement patches.
    """
    n = len(objects)
    names = env.gripper_names
    if env.coding == "none":
        return tuple(HiddenProperties() for _ in range(n))
    if env.coding == "placement":
        return tuple(_placement(o, names, root_seed, settings) for o in objects)
    if env.coding == "physical":
        suction = frozenset(g.name for g in env.grippers if g.kind == "suction")
        return tuple(
            HiddenProperties(ungraspable_by=suction, porous=True) if o.id in PHYSICAL_POROUS_IDS
            else _placement(o, names, root_seed, settings)
            for o in objects
        )
    if len(names) != 2:
        raise ValueError(f"{env.coding!r} coding needs exactly two grippers, {env.name!r} has {len(names)}")
    if env.coding == "type":
        coded = _balanced_type(rng.permutation(n), names, rng)
        return tuple(coded[i] for i in range(n))
    if env.coding == "both":
        order = rng.permutation(n)
        n_type = n // 2
        coded = _balanced_type(order[:n_type], names, rng)
        for s in order[n_type:]:
            coded[int(s)] = _placement(objects[int(s)], names, root_seed, settings)
        return tuple(coded[i] for i in range(n))
    raise ValueError(f"unknown coding {env.coding!r} (choose from {', '.join(CODINGS)})")
