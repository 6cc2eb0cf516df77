"""SFO coding: type balance, placement patches (adjacent, 30 %, per object
and gripper, heap-independent), physical emulation."""

from collections import Counter, deque

import numpy as np
import pytest
import trimesh

from sfo_repro.environments import get_env
from sfo_repro.objects.model import make_object
from sfo_repro.records import HiddenProperties
from sfo_repro.sim.coding import PHYSICAL_POROUS_IDS, code_heap, face_adjacency, grow_patch, placement_patch


def ball(i, subdivisions=2):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.03)
    return make_object(i, f"ball{i}", "icosphere", [(m.vertices, m.faces)], 0.1, 0.5)


def two_parts(i):
    """A big sphere and a small cube: the cube holds < 30 % of the faces."""
    a = trimesh.creation.icosphere(subdivisions=2, radius=0.03)
    b = trimesh.creation.box((0.02, 0.02, 0.02))
    b.apply_translation((0.045, 0.0, 0.0))
    return make_object(i, f"tp{i}", "test", [(a.vertices, a.faces), (b.vertices, b.faces)], 0.1, 0.5)


OBJECTS = [ball(i) if i % 2 else two_parts(i) for i in range(12)]


def connected(faces_set, adjacency):
    indptr, indices = adjacency
    faces_set = set(faces_set)
    start = next(iter(faces_set))
    seen, queue = {start}, deque([start])
    while queue:
        f = queue.popleft()
        for g in indices[indptr[f]:indptr[f + 1]]:
            g = int(g)
            if g in faces_set and g not in seen:
                seen.add(g)
                queue.append(g)
    return seen == faces_set


def test_face_adjacency_of_a_closed_mesh():
    m = trimesh.creation.icosphere(subdivisions=2)
    indptr, indices = face_adjacency(m.vertices, m.faces)
    assert (np.diff(indptr) == 3).all()  # a closed manifold: 3 neighbours per face
    ref = {tuple(sorted(p)) for p in m.face_adjacency.tolist()}
    ours = {tuple(sorted((f, int(g)))) for f in range(len(m.faces)) for g in indices[indptr[f]:indptr[f + 1]]}
    assert ours == ref


def test_face_adjacency_merges_duplicated_vertices():
    m = trimesh.creation.box((0.1, 0.1, 0.1))
    v = m.vertices[m.faces].reshape(-1, 3)  # every face with its own 3 vertices
    f = np.arange(len(v)).reshape(-1, 3)
    indptr, _ = face_adjacency(v, f)
    assert (np.diff(indptr) == 3).all()


def _adjacency_by_unique(vertices, faces, decimals=6):
    """The plain statement of face adjacency (the spec the fast version must equal):
    merge vertices equal after rounding, then faces sharing an edge are adjacent."""
    _, vid = np.unique(np.round(np.asarray(vertices, float), decimals), axis=0, return_inverse=True)
    f = vid.reshape(-1)[np.asarray(faces, np.int64)]
    nbrs = [set() for _ in range(len(faces))]
    by_edge = {}
    for i, tri in enumerate(f):
        for a, b in ((tri[0], tri[1]), (tri[1], tri[2]), (tri[2], tri[0])):
            if a != b:
                by_edge.setdefault((min(a, b), max(a, b)), []).append(i)
    for owners in by_edge.values():
        for a, b in zip(owners[:-1], owners[1:]):  # a non-manifold edge chains its faces
            if a != b:
                nbrs[a].add(b)
                nbrs[b].add(a)
    return nbrs


@pytest.mark.parametrize("mesh", [trimesh.creation.icosphere(2), trimesh.creation.cylinder(0.02, 0.05, sections=9),
                                  trimesh.creation.box((0.03, 0.02, 0.01))])
def test_face_adjacency_equals_the_plain_statement(mesh):
    # duplicate every face's vertices (as unmerged OBJ parts are) and put -0.0 where 0.0 is
    v = np.asarray(mesh.vertices, float)[np.asarray(mesh.faces).reshape(-1)].copy()
    v[np.isclose(v, 0.0)] = -0.0
    faces = np.arange(len(v)).reshape(-1, 3)
    indptr, nb = face_adjacency(v, faces)
    want = _adjacency_by_unique(v, faces)
    got = [set(nb[indptr[i]:indptr[i + 1]].tolist()) for i in range(len(faces))]
    assert got == want
    assert all(len(s) == 3 for s in got)  # closed meshes: three neighbours per face


def test_type_coding_is_balanced():
    env = get_env("type")
    for seed in range(5):
        hidden = code_heap(env, OBJECTS, np.random.default_rng(seed))
        assert all(len(h.ungraspable_by) == 1 and not h.bad_faces and not h.porous for h in hidden)
        counts = Counter(next(iter(h.ungraspable_by)) for h in hidden)
        assert counts == {"suction_a": 6, "suction_b": 6}
    a = code_heap(env, OBJECTS, np.random.default_rng(0))
    assert a == code_heap(env, OBJECTS, np.random.default_rng(0))
    assert a != code_heap(env, OBJECTS, np.random.default_rng(1))


def test_both_coding_three_three_six():
    env = get_env("both")
    hidden = code_heap(env, OBJECTS, np.random.default_rng(4))
    typed = [h for h in hidden if h.ungraspable_by]
    placed = [h for h in hidden if h.bad_faces]
    assert len(typed) == 6 and len(placed) == 6
    assert Counter(next(iter(h.ungraspable_by)) for h in typed) == {"suction_a": 3, "suction_b": 3}
    assert all(not h.bad_faces for h in typed) and all(not h.ungraspable_by for h in placed)
    assert all(set(h.bad_faces) == {"suction_a", "suction_b"} for h in placed)


@pytest.mark.parametrize("obj", [ball(3, subdivisions=3), two_parts(4)])
def test_placement_patch_size_and_adjacency(obj):
    n = len(obj.faces)
    adj = face_adjacency(obj.vertices, obj.faces)
    for g in ("suction_a", "suction_b"):
        patch = placement_patch(obj, g, root_seed=0)
        assert len(patch) == round(0.3 * n)
        assert all(0 <= f < n for f in patch)
        if obj.name.startswith("ball"):
            assert connected(patch, adj)


def test_patch_grows_within_a_part_before_jumping():
    obj = two_parts(0)
    n_sphere = 320  # icosphere(2) faces come first in the union mesh
    adj = face_adjacency(obj.vertices, obj.faces)
    patch = grow_patch(obj.vertices, obj.faces, adj, seed_face=n_sphere, count=round(0.3 * len(obj.faces)))
    assert set(range(n_sphere, len(obj.faces))) <= patch  # the whole cube first (12 faces)
    assert connected(patch - set(range(n_sphere, len(obj.faces))), adj)  # then one region of the sphere


def test_placement_is_per_object_and_gripper_and_heap_independent():
    env = get_env("placement")
    h1 = code_heap(env, OBJECTS, np.random.default_rng(1))
    h2 = code_heap(env, list(reversed(OBJECTS)), np.random.default_rng(2))
    by_id_1 = {o.id: h for o, h in zip(OBJECTS, h1)}
    by_id_2 = {o.id: h for o, h in zip(reversed(OBJECTS), h2)}
    assert by_id_1 == by_id_2
    for h in h1:
        assert h.bad_faces["suction_a"] != h.bad_faces["suction_b"]
    # a different run-level seed moves the patches
    h3 = code_heap(env, OBJECTS, np.random.default_rng(1), root_seed=1)
    assert h3 != h1
    # same shape, different id: different patch
    assert placement_patch(ball(1), "suction_a") != placement_patch(ball(3), "suction_a")


def test_physical_coding():
    env = get_env("physical")
    hidden = code_heap(env, OBJECTS, np.random.default_rng(0))
    for o, h in zip(OBJECTS, hidden):
        if o.id in PHYSICAL_POROUS_IDS:
            assert h.porous and h.ungraspable_by == {"suction"} and not h.bad_faces
        else:
            assert not h.porous and not h.ungraspable_by and set(h.bad_faces) == {"suction", "jaw"}
    assert len(PHYSICAL_POROUS_IDS) == 6
    assert hidden == code_heap(env, OBJECTS, np.random.default_rng(99))  # no randomness


@pytest.mark.parametrize("env", ["egad", "plain"])
def test_uncoded_environments(env):
    assert code_heap(get_env(env), OBJECTS, np.random.default_rng(0)) == tuple(HiddenProperties() for _ in OBJECTS)


def test_odd_heap_type_split():
    env = get_env("type")
    hidden = code_heap(env, OBJECTS[:11], np.random.default_rng(0))
    counts = sorted(Counter(next(iter(h.ungraspable_by)) for h in hidden).values())
    assert counts == [5, 6]
