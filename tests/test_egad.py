"""EGAD measures (complexity, level, antipodal quality) and the egad set."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from sfo_repro.objects import egad, geometry
from sfo_repro.objects.geometry import (
    GRASP,
    angular_deficits,
    antipodal_quality,
    complexity_level,
    deficit_entropy,
    geometric_complexity,
    grasp_qualities,
)
from sfo_repro.objects.sets import make_set, read_object_set, save_object_set


def _cube(size=0.05, centre=(0, 0, 0)):
    m = trimesh.creation.box(extents=[size] * 3)
    return np.asarray(m.vertices) + centre, np.asarray(m.faces, np.int64)


def _octahedron():
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    return geometry.convex_part(v)


def _tetrahedron(centre):
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) * 0.02 + centre
    return geometry.convex_part(v)


# ------------------------------------------------------------ complexity


def test_cube_deficits_and_zero_entropy():
    v, f = _cube()
    d = angular_deficits(v, f)
    np.testing.assert_allclose(d, np.full(8, np.pi / 2), atol=1e-12)
    # pi/2 lies exactly on a bin edge: all 8 must still share one bin
    assert deficit_entropy(d) == 0.0
    assert geometric_complexity([(v, f)]) == 0.0


def test_regular_octahedron():
    v, f = _octahedron()
    d = angular_deficits(v, f)
    np.testing.assert_allclose(d, np.full(6, 2 * np.pi / 3), atol=1e-12)
    assert d.sum() == pytest.approx(4 * np.pi)  # Gauss-Bonnet, genus 0
    assert deficit_entropy(d) == 0.0


def test_two_values_equal_counts_is_one_bit():
    # a cube (8 x pi/2) and two regular tetrahedra (8 x pi), as separate parts
    parts = [_cube(), _tetrahedron((0.1, 0, 0)), _tetrahedron((-0.1, 0, 0))]
    d = np.concatenate([angular_deficits(v, f) for v, f in parts])
    np.testing.assert_allclose(np.sort(d), np.r_[np.full(8, np.pi / 2), np.full(8, np.pi)], atol=1e-12)
    assert geometric_complexity(parts) == pytest.approx(1.0, abs=1e-12)


def test_entropy_of_distinct_values_and_shared_points():
    assert deficit_entropy(np.linspace(0.1, 3.0, 32)) == pytest.approx(5.0)
    # two cubes touching along a face: coincident vertices count once per part
    parts = [_cube(), _cube(centre=(0.05, 0, 0))]
    assert len(np.concatenate([angular_deficits(v, f) for v, f in parts])) == 16
    assert geometric_complexity(parts) == 0.0


def test_level_formula_breakpoints():
    eps = 1e-9
    assert complexity_level(0.0) == 0
    assert complexity_level(1.0) == 0
    assert complexity_level(1.16 - eps) == 0
    assert complexity_level(1.16 + eps) == 1
    assert complexity_level(3.0) == 12  # int(12.5)
    assert complexity_level(4.84 - eps) == 23
    assert complexity_level(4.84 + eps) == 24
    assert complexity_level(5.0) == 24  # 25 is clipped to 24
    assert complexity_level(9.0) == 24
    levels = [complexity_level(1 + 4 * (k + 0.5) / 25) for k in range(25)]
    assert levels == list(range(25))


# ------------------------------------------------------------ grasp quality


def test_cube_grasp_across_parallel_faces_is_positive():
    q = antipodal_quality([-0.025, 0, 0], [-1, 0, 0], [0.025, 0, 0], [1, 0, 0], np.zeros(3), 0.04)
    assert q > 0
    # off the centre of mass along a face: still force closure, but weaker
    q_off = antipodal_quality([-0.025, 0.02, 0], [-1, 0, 0], [0.025, 0.02, 0], [1, 0, 0], np.zeros(3), 0.04)
    assert 0 < q_off < q


def test_sphere_centre_vs_off_axis():
    r = 0.03
    a = np.array([1.0, 0, 0])
    assert antipodal_quality(-r * a, -a, r * a, a, np.zeros(3), r) > 0
    # a chord at 40 deg from both normals: outside the friction cone (26.6 deg)
    th = np.deg2rad(40)
    p1 = r * np.array([-np.cos(th), np.sin(th), 0])
    p2 = r * np.array([np.cos(th), np.sin(th), 0])
    assert antipodal_quality(p1, p1 / r, p2, p2 / r, np.zeros(3), r) == 0.0
    # within the cone (20 deg): positive
    th = np.deg2rad(20)
    p1 = r * np.array([-np.cos(th), np.sin(th), 0])
    p2 = r * np.array([np.cos(th), np.sin(th), 0])
    assert antipodal_quality(p1, p1 / r, p2, p2 / r, np.zeros(3), r) > 0


def test_wider_than_gripper_is_infeasible():
    w = GRASP.max_width / 2 + 1e-3
    assert antipodal_quality([-w, 0, 0], [-1, 0, 0], [w, 0, 0], [1, 0, 0], np.zeros(3), w) == 0.0


def test_sampled_grasps_on_cube_all_in_force_closure():
    q = grasp_qualities([_cube()], np.random.default_rng(0))
    assert q.shape == (GRASP.n_grasps,) and (q > 0).all()
    again = grasp_qualities([_cube()], np.random.default_rng(0))
    assert np.array_equal(q, again)


def test_line_hits_moller_trumbore():
    v, f = _cube(0.05)
    t, hit = geometry.line_hits(np.zeros((1, 3)), np.array([[1.0, 0, 0]]), v[f])
    ts = np.unique(np.round(t[hit], 12))
    np.testing.assert_allclose(ts, [-0.025, 0.025])


# ------------------------------------------------------------ the set


@pytest.fixture(scope="module")
def egad_set():
    return egad.build_egad_set(workers=2)


def test_egad_count_and_levels(egad_set):
    assert len(egad_set) == 100
    levels = [o.complexity_level for o in egad_set.objects]
    assert sorted(levels) == sorted(list(range(25)) * 4)
    assert [o.id for o in egad_set.objects] == list(range(100))
    assert egad_set.objects[7].name == "egad-007"


def test_egad_objects_measured_as_recorded(egad_set):
    for o in egad_set.objects:
        h = geometric_complexity(o.parts)
        assert h == pytest.approx(o.extra["complexity"], abs=1e-9)
        assert complexity_level(h) == o.complexity_level
        assert o.extents.max() == pytest.approx(0.1, abs=1e-12)
        assert o.mass > 0 and o.friction == GRASP.mu
        assert o.extra["params"]["pieces"] and 0 <= o.extra["params"]["knob"] <= 1
        for v, f in o.parts:
            m = trimesh.Trimesh(v, f, process=False)
            assert m.is_convex and m.is_watertight


def test_egad_selected_are_hardest_of_pool(egad_set):
    for lv in range(25):
        objs = [o for o in egad_set.objects if o.complexity_level == lv]
        pool = objs[0].extra["pool_difficulties"]
        assert len(pool) == egad.EGAD.pool_per_level > egad.EGAD.per_level
        ranked = sorted(pool, key=lambda r: (r[1], r[2], r[0]))[:4]
        assert [o.extra["candidate"] for o in objs] == [r[0] for r in ranked]
        assert [o.difficulty for o in objs] == [r[1] for r in ranked]
        worst_kept = max(o.difficulty for o in objs)
        assert all(r[1] >= worst_kept for r in pool if r[0] not in {o.extra["candidate"] for o in objs})


def test_egad_difficulty_reproducible(egad_set):
    o = egad_set.objects[50]
    knob = o.extra["params"]["knob"] if o.extra["params"]["aimed"] else None
    cand = egad.make_candidate(o.extra["candidate"], knob)
    assert cand.complexity == pytest.approx(o.extra["complexity"], abs=0)
    assert egad._difficulty(cand)[0] == o.difficulty


def test_egad_cache_roundtrip(egad_set, tmp_path):
    save_object_set(egad_set, tmp_path / "e.npz")
    assert read_object_set(tmp_path / "e.npz").hash == egad_set.hash
    assert make_set("egad", egad_set.objects).hash == egad_set.hash
