"""EGAD's measures, its CPPN shapes, its MAP-Elites search, the ``egad``
set rebuilt from the shipped genomes, and the earlier ``egad_prisms`` set."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from sfo_repro.objects import cppn, egad, egad_prisms, evolve, geometry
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


# ------------------------------------------------------------ CPPN


def test_activations_match_pytorch_neat_hand_values():
    x = np.array([-1.0, 0.0, 0.3, 2.0])
    a = cppn.ACTIVATIONS
    np.testing.assert_allclose(a["sigmoid"](x), 1 / (1 + np.exp(-5 * x)), rtol=0, atol=0)
    assert a["sigmoid"](np.array(0.0)) == 0.5
    assert a["sigmoid"](np.array(0.2)) == pytest.approx(1 / (1 + np.exp(-1.0)), abs=1e-15)  # 0.7310585786
    assert a["gauss"](np.array(0.0)) == 1.0
    assert a["gauss"](np.array(1.0)) == pytest.approx(np.exp(-5.0), abs=1e-15)  # 0.006737947
    assert a["sin"](np.array(np.pi / 2)) == 1.0  # sin(x), not neat-python's sin(5x)
    assert a["sin"](np.array(0.3)) == pytest.approx(0.29552020666, abs=1e-11)
    np.testing.assert_array_equal(a["identity"](x), x)
    assert set(a) == set(cppn.neat_config().genome_config.activation_options)


def test_workspace_inputs():
    w = cppn.workspace(5)
    assert list(w) == list(cppn.INPUT_NAMES)
    assert w["x"][0, 2, 3] == -1.0 and w["x"][4, 0, 0] == 1.0 and w["x"][2, 1, 1] == 0.0
    assert w["y"][1, 3, 0] == 0.5 and w["z"][0, 0, 1] == -0.5
    assert w["rxyz"][0, 0, 0] == pytest.approx(np.sqrt(3), abs=1e-15)
    assert w["rxy"][4, 4, 2] == pytest.approx(np.sqrt(2), abs=1e-15) and w["ryz"][2, 2, 2] == 0.0
    assert not w["b"].any()


def _hand_genome():
    """output 0 = sigmoid(1.5 * (2 x + 1 * h) - 0.2), h = 7 = gauss(0.5 rxyz + 0.1);
    node 9 (identity, bias 3) feeds nothing; a disabled link from y."""
    import neat

    gc = cppn.neat_config().genome_config
    g = cppn.genome_from_dict({
        "key": 0,
        "nodes": [[0, -0.2, 1.5, "sigmoid", "sum"], [7, 0.1, 1.0, "gauss", "sum"], [9, 3.0, 1.0, "identity", "sum"]],
        "connections": [[-8, 0, 2.0, True, 1], [7, 0, 1.0, True, 2], [-2, 7, 0.5, True, 3], [-7, 0, 5.0, False, 4]],
    }, gc)
    assert isinstance(g, neat.DefaultGenome)
    return g, gc


def test_query_hand_made_network():
    g, gc = _hand_genome()
    w = cppn.workspace(4)
    h = np.exp(-5 * (0.5 * w["rxyz"] + 0.1) ** 2)
    want = 1 / (1 + np.exp(-5 * (1.5 * (2 * w["x"] + h) - 0.2)))
    np.testing.assert_allclose(cppn.query(g, gc, w), want, rtol=0, atol=1e-15)
    assert np.array_equal(cppn.voxels(g, gc, w), want > 0.5)


def test_node_without_inputs_is_its_bias():
    gc = cppn.neat_config().genome_config
    g = cppn.genome_from_dict({"key": 1, "nodes": [[0, 0.7, 1.0, "sigmoid", "sum"]], "connections": []}, gc)
    out = cppn.query(g, gc, cppn.workspace(3))
    assert out.shape == (3, 3, 3) and (out == 0.7).all()  # pytorch-neat: no activation


def test_genome_json_roundtrip_is_exact():
    import random

    import neat

    gc = cppn.neat_config().genome_config
    gc.innovation_tracker = neat.InnovationTracker()
    random.seed(3)
    g = neat.DefaultGenome(5)
    g.configure_new(gc)
    for _ in range(8):
        g.mutate(gc)
    d = cppn.genome_to_dict(g)
    back = cppn.genome_from_dict(json.loads(json.dumps(d)), gc)
    assert cppn.genome_to_dict(back) == d
    w = cppn.workspace(6)
    assert np.array_equal(cppn.query(back, gc, w), cppn.query(g, gc, w))


def test_voxel_clean_up_fills_and_opens():
    vox = np.zeros((12, 12, 12), bool)
    vox[2:10, 2:10, 2:10] = True
    vox[5, 5, 5] = False  # an internal cavity: filled orthographically
    vox[0, 11, 0] = True  # a lone voxel: removed by the opening
    out = cppn.process_voxels(vox)
    assert out[5, 5, 5] and not out[0, 11, 0]
    assert out[3:9, 3:9, 3:9].all()


def test_voxels_to_mesh_one_watertight_component_at_egad_size():
    i = np.indices((25, 25, 25)) - 12.0
    vox = (np.sqrt((i**2).sum(0)) < 8) | ((np.abs(i[0]) < 3) & (np.abs(i[1]) < 3) & (np.abs(i[2] - 10) < 2))
    vox[0, 0, 0] = vox[0, 0, 1] = vox[0, 1, 0] = vox[1, 0, 0] = True  # a small separate blob
    m = cppn.voxels_to_mesh(cppn.process_voxels(vox))
    assert m.is_watertight and m.is_winding_consistent and m.volume > 0
    assert len(m.split(only_watertight=False)) == 1
    assert m.extents.max() == pytest.approx(0.1, abs=1e-12)
    np.testing.assert_allclose(m.center_mass, 0, atol=1e-12)
    scale, shift = m.metadata["voxel_to_mesh"]
    centre = np.array([12.0, 12.0, 12.0]) * scale + shift  # the sphere's centre voxel
    t, hit = geometry.line_hits(centre[None], np.array([[1.0, 0.0, 0.0]]), m.triangles)
    assert (t[hit] > 0).sum() % 2 == 1  # inside: an odd number of crossings along a ray
    with pytest.raises(cppn.EmptyShapeError):
        cppn.voxels_to_mesh(np.zeros((5, 5, 5), bool))


# ------------------------------------------------------------ Dex-Net difficulty


def test_objects_sized_for_the_egad_environments_dex_net_jaw():
    from sfo_repro.environments import get_env

    assert cppn.CPPN.gripper_width == get_env("egad").grippers[0].max_opening == 0.05
    assert cppn.CPPN.gripper_fraction == 0.8 and cppn.CPPN.extent == 0.1


def test_prepare_for_gripper_on_boxes():
    for ext, want in (([0.1, 0.05, 0.02], [0.05, 0.025, 0.01]), ([0.1, 0.09, 0.095], [0.04 / 0.09 * 0.1, 0.04, 0.04 / 0.09 * 0.095])):
        m = trimesh.creation.box(extents=ext)
        m.metadata["voxel_to_mesh"] = (1.0, np.zeros(3))
        cppn.prepare_for_gripper(m)
        np.testing.assert_allclose(m.extents, want, rtol=1e-9)


def test_difficulty_settings_are_egads():
    s = geometry.DEXNET
    assert (s.target_scale, s.gripper_width, s.target_num_grasps, s.sampling_mu) == (0.04, 0.047, 100, 0.75)
    assert (s.mu, s.cone_faces, s.torque_scaling, s.finger_radius) == (0.5, 8, 100.0, 0.005)
    assert (s.q_min, s.q_max, s.levels) == (0.0005, 0.004, 25)


def test_dexnet_quality_on_box_faces():
    com = np.zeros(3)
    q = geometry.dexnet_quality([-0.02, 0, 0], [-1, 0, 0], [0.02, 0, 0], [1, 0, 0], com)
    assert q > 0
    q_off = geometry.dexnet_quality([-0.02, 0.015, 0], [-1, 0, 0], [0.02, 0.015, 0], [1, 0, 0], com)
    assert 0 < q_off < q
    # 30 deg off the normal slips at mu = 0.5 (26.6 deg): quality 0
    n = np.array([-np.cos(np.deg2rad(30)), np.sin(np.deg2rad(30)), 0])
    assert geometry.dexnet_quality([-0.02, 0, 0], n, [0.02, 0, 0], [1, 0, 0], com) == 0.0
    # without torsion from soft fingers two point contacts cannot resist spin about the axis
    assert geometry.dexnet_quality([-0.02, 0, 0], [-1, 0, 0], [0.02, 0, 0], [1, 0, 0], com,
                                   geometry.DexnetDifficultySettings(finger_radius=0.0)) == 0.0


def test_difficulty_score_and_cell_formula():
    score = geometry.difficulty_score
    assert score(0.0) == 0 and score(0.0005) == 0 and score(0.004) == 100 and score(1.0) == 100
    assert score(0.00226) == 50 and score(0.00121) == 20
    assert score(0.00225) == 49  # (0.00175 / 0.0035) * 100 = 49.99999... in floats: EGAD's int() truncates
    assert [geometry.difficulty_cell(x) for x in (0, 3, 4, 50, 99, 100)] == [0, 0, 1, 12, 24, 24]


def test_egad_difficulty_on_a_box_is_seeded_and_rescaled():
    box = trimesh.creation.box(extents=[0.1, 0.06, 0.05])
    box = trimesh.remesh.subdivide_to_size(box.vertices, box.faces, 0.01)
    v, f = np.asarray(box[0]), np.asarray(box[1])
    np.testing.assert_allclose((geometry.dexnet_rescale(v).max(0) - geometry.dexnet_rescale(v).min(0)).min(), 0.04)
    a = geometry.egad_difficulty(v, f, np.random.default_rng(1))
    b = geometry.egad_difficulty(v, f, np.random.default_rng(1))
    assert a == b and a.n_grasps == 100
    # a box is easy: its faces give force closure in most sampled grasps
    assert a.q75 > 0 and a.cell == geometry.difficulty_cell(a.score)
    # scale-free: Dex-Net rescales first
    c = geometry.egad_difficulty(v * 3.0, f, np.random.default_rng(1))
    assert c.score == a.score and c.q75 == pytest.approx(a.q75, rel=1e-9)


# ------------------------------------------------------------ MAP-Elites


def _rec(key, c, d, desc):
    return {"key": list(key), "complexity_cell": c, "difficulty_cell": d, "d2": list(desc), "diversity": 0.0}


def test_search_settings_are_egads():
    s = evolve.SEARCH
    assert (s.complexity_dims, s.difficulty_dims, s.cell_size, s.neighbours, s.div_threshold) == (25, 25, 4, 10, 0.0)
    cfg = cppn.neat_config()
    assert cfg.pop_size == 100 and cfg.genome_config.num_inputs == 8
    assert cfg.genome_config.input_keys == list(range(-8, 0)) and cfg.genome_config.feed_forward
    assert cfg.genome_config.initial_connection == "partial_direct" and cfg.genome_config.connection_fraction == 0.1


def test_d2_descriptor_is_a_seeded_distribution():
    m = trimesh.creation.box(extents=[0.05] * 3)
    a = evolve.d2_descriptor(m.vertices, m.faces, np.random.default_rng(0))
    b = evolve.d2_descriptor(m.vertices, m.faces, np.random.default_rng(0))
    assert np.array_equal(a, b) and a.sum() == pytest.approx(1.0) and a.shape == (evolve.SEARCH.d2_bins,)
    # no two points of a 5 cm cube are farther apart than its diagonal
    edges = np.linspace(0, np.sqrt(3) * 0.1, evolve.SEARCH.d2_bins + 1)
    assert a[edges[:-1] > 0.05 * np.sqrt(3)].sum() == 0
    assert evolve.descriptor_distance(a[None], a[None])[0, 0] == 0.0


def test_pool_keeps_at_most_four_per_cell_dropping_the_least_diverse():
    rng = np.random.default_rng(0)
    new = []
    for i in range(6):
        h = rng.random(8)
        new.append(_rec((0, i), 3, 0, h / h.sum()))
    dup = dict(new[0], key=[0, 6])  # identical to mesh 0: the least diverse pair
    new.append(dup)
    pool = evolve.update_pool([], new)
    assert len(pool) == 4 and all(r["diversity"] > 0 for r in pool)
    # no pool before this generation: everything had diversity 1 and entered; then the
    # least diverse were dropped one at a time, so one of the duplicate pair went first
    keys = {tuple(r["key"]) for r in pool}
    assert not {(0, 0), (0, 6)} <= keys
    again = evolve.update_pool([], [dict(r) for r in new])
    assert [r["key"] for r in again] == [r["key"] for r in pool]


def test_diversity_is_mean_distance_to_nearest_neighbours():
    d = np.eye(4)  # four descriptors, pairwise half-L1 distance 1
    pool = evolve.update_pool([], [_rec((0, i), i, 0, d[i]) for i in range(4)])
    assert [r["diversity"] for r in pool] == [1.0] * 4
    new = _rec((1, 0), 0, 1, [0.5, 0.5, 0, 0])  # 0.5 from the first two, 1.0 from the others
    out = evolve.update_pool(pool, [new], evolve.SearchSettings(neighbours=2))
    r = next(r for r in out if r["key"] == [1, 0])
    assert r["diversity"] == pytest.approx(0.5)


def test_select_objects_hardest_row_then_top_up():
    pool = [_rec((0, i), 0, 0, [1, 0]) for i in range(5)] + [_rec((1, i), 1, d, [0, 1]) for i, d in enumerate((0, 2, 1, 5, 7))]
    for k, r in enumerate(pool):
        r["diversity"] = 1.0 - 0.01 * k
    chosen, short = evolve.select_objects(pool, evolve.SearchSettings(complexity_dims=3))
    assert [r["key"] for r in chosen[:4]] == [[0, 0], [0, 1], [0, 2], [0, 3]]
    assert [r["difficulty_cell"] for r in chosen[4:]] == [0, 1, 2, 5]
    assert short == {1: {"row0": 1, "taken": 4}, 2: {"row0": 0, "taken": 0}}


def test_search_resumes_exactly(tmp_path):
    one = tmp_path / "a.json"
    evolve.run_search(one, 2, progress=False, pop_size=8)
    two = tmp_path / "b.json"
    evolve.run_search(two, 1, progress=False, pop_size=8)
    evolve.run_search(two, 2, progress=False, pop_size=8)
    a, b = json.loads(one.read_text()), json.loads(two.read_text())
    for s in (a, b):
        for h in s["history"]:
            h.pop("seconds")
    assert a == b and a["generation"] == 2


# ------------------------------------------------------------ the egad set


@pytest.fixture(scope="module")
def egad_set():
    return egad.build_egad_set()


@pytest.fixture(scope="module")
def genome_file():
    return egad.read_genomes()


def test_egad_set_is_the_hardest_row_four_per_level(egad_set, genome_file):
    short = {int(k): v for k, v in genome_file["shortfall"].items()}
    want = sum(short.get(c, {"taken": 4})["taken"] for c in range(25))
    assert len(egad_set) == want == len(genome_file["objects"])
    assert [o.id for o in egad_set.objects] == list(range(len(egad_set)))
    for c in range(25):
        objs = [o for o in egad_set.objects if o.complexity_level == c]
        row0 = [o for o in objs if o.extra["difficulty_cell"] == 0]
        assert len(objs) == short.get(c, {"taken": 4})["taken"]
        assert len(row0) == short.get(c, {"row0": 4})["row0"]


def test_every_egad_object_is_one_watertight_connected_mesh(egad_set):
    w, frac = cppn.CPPN.gripper_width, cppn.CPPN.gripper_fraction
    for o in egad_set.objects:
        m = trimesh.Trimesh(o.vertices, o.faces, process=False)
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0, o.name
        assert len(m.split(only_watertight=False)) == 1, o.name
        # prepare_meshes: largest OBB side = W, unless that left the smallest above 0.8 W
        e = np.sort(m.bounding_box_oriented.primitive.extents)
        assert e[-1] <= w * (1 + 1e-9) and e[0] <= frac * w * (1 + 1e-9)
        assert e[-1] == pytest.approx(w, rel=1e-9) or e[0] == pytest.approx(frac * w, rel=1e-9)
        assert o.friction == geometry.DEXNET.mu and o.mass > 0
        assert 1 <= len(o.parts) <= egad.EGAD.max_parts
        for v, f in o.parts:
            p = trimesh.Trimesh(v, f, process=False)
            assert p.is_convex and p.is_watertight


def _read_obj(path):
    v, f = [], []
    for line in path.read_text().splitlines():
        t = line.split()
        if t and t[0] == "v":
            v.append([float(x) for x in t[1:4]])
        elif t and t[0] == "f":
            f.append([int(x) - 1 for x in t[1:4]])
    return np.array(v), np.array(f, np.int64)


def test_measures_recomputed_on_the_exported_mesh(egad_set, tmp_path, monkeypatch):
    """Complexity and difficulty are measured on exactly the exported OBJ:
    the file holds the model's mesh bit for bit, so measuring the file and
    measuring the model (``egad.recompute_measures``) give equal numbers on this
    machine. The values the search stored for each genome may come from
    another CPU: complexity agrees with them to 1e-6, but the difficulty (the
    75th percentile of 100 sampled grasps) is chaotic in the last bits of the
    mesh (an AVX-512 Xeon gave the AMD search's score for 74 of 100 objects;
    numpy's baseline code paths for 37 within one point, some 67 points
    apart), so the stored difficulty is not compared (environment.md,
    "Object sets")."""
    from sfo_repro.cli import main
    from sfo_repro.objects import sets
    from sfo_repro.objects.evolve import mesh_rng

    monkeypatch.setattr(sets, "_MEMO", {"egad": egad_set})
    assert main(["objects", "export", "--set", "egad", "--out", str(tmp_path)]) == 0
    for o in egad_set.objects:
        v, f = _read_obj(tmp_path / f"{o.name}.obj")
        assert np.array_equal(v, o.vertices) and np.array_equal(f, o.faces)
        h = geometry.mesh_complexity(v, f)
        assert h == o.extra["complexity"], o.name  # the build measured the same mesh here
        assert geometry.complexity_level(h) == o.complexity_level
        assert h == pytest.approx(o.extra["search_complexity"], rel=1e-6), o.name
        gen, idx = o.extra["search_key"]
        d = geometry.egad_difficulty(v, f, mesh_rng(o.extra["search_seed"], gen, idx, 0))
        h_model, ours = egad.recompute_measures(o)
        assert h_model == h and (d.q75, d.score, d.cell) == (ours.q75, ours.score, ours.cell), o.name


def test_egad_rebuild_is_deterministic(egad_set):
    again = egad.build_egad_set()
    assert again.hash == egad_set.hash


def test_cache_file_name_follows_the_genome_file(tmp_path):
    from sfo_repro.objects import sets

    a = tmp_path / "a.json"
    a.write_text("{}")
    b = tmp_path / "b.json"
    b.write_text('{"x": 1}')
    assert egad.genome_file_digest(a) != egad.genome_file_digest(b)
    assert sets.cache_path("egad").name == f"egad-v{sets.GENERATOR_VERSION}-{egad.genome_file_digest()}.npz"
    assert sets.cache_path("sfo").name == f"sfo-v{sets.GENERATOR_VERSION}.npz"


def test_registry_names_and_unknown_name():
    from sfo_repro.errors import UserInputError
    from sfo_repro.objects import sets

    assert sets.SET_NAMES == ("sfo", "egad", "egad_prisms") == tuple(sets.BUILDERS)
    with pytest.raises(UserInputError, match="unknown object set 'egadd'"):
        sets.build_object_set("egadd")


# ------------------------------------------------------------ the egad_prisms set


@pytest.fixture(scope="module")
def prisms_set():
    return egad_prisms.build_egad_prisms_set(workers=2)


def test_prisms_count_and_levels(prisms_set):
    assert len(prisms_set) == 100
    levels = [o.complexity_level for o in prisms_set.objects]
    assert sorted(levels) == sorted(list(range(25)) * 4)
    assert [o.id for o in prisms_set.objects] == list(range(100))
    assert prisms_set.objects[7].name == "egadprism-007"


def test_prisms_objects_measured_as_recorded(prisms_set):
    for o in prisms_set.objects:
        h = geometric_complexity(o.parts)
        assert h == pytest.approx(o.extra["complexity"], abs=1e-9)
        assert complexity_level(h) == o.complexity_level
        assert o.extents.max() == pytest.approx(0.1, abs=1e-12)
        assert o.mass > 0 and o.friction == GRASP.mu
        assert o.extra["params"]["pieces"] and 0 <= o.extra["params"]["knob"] <= 1
        for v, f in o.parts:
            m = trimesh.Trimesh(v, f, process=False)
            assert m.is_convex and m.is_watertight


def test_prisms_selected_are_hardest_of_pool(prisms_set):
    for lv in range(25):
        objs = [o for o in prisms_set.objects if o.complexity_level == lv]
        pool = objs[0].extra["pool_difficulties"]
        assert len(pool) == egad_prisms.EGAD.pool_per_level > egad_prisms.EGAD.per_level
        ranked = sorted(pool, key=lambda r: (r[1], r[2], r[0]))[:4]
        assert [o.extra["candidate"] for o in objs] == [r[0] for r in ranked]
        assert [o.difficulty for o in objs] == [r[1] for r in ranked]
        worst_kept = max(o.difficulty for o in objs)
        assert all(r[1] >= worst_kept for r in pool if r[0] not in {o.extra["candidate"] for o in objs})


def test_prisms_difficulty_reproducible(prisms_set):
    o = prisms_set.objects[50]
    knob = o.extra["params"]["knob"] if o.extra["params"]["aimed"] else None
    cand = egad_prisms.make_candidate(o.extra["candidate"], knob)
    assert cand.complexity == pytest.approx(o.extra["complexity"], abs=0)
    assert egad_prisms._difficulty(cand)[0] == o.difficulty


def test_prisms_cache_roundtrip(prisms_set, tmp_path):
    save_object_set(prisms_set, tmp_path / "e.npz")
    assert read_object_set(tmp_path / "e.npz").hash == prisms_set.hash
    assert make_set("egad_prisms", prisms_set.objects).hash == prisms_set.hash


# ------------------------------------------------------------ CLI


def test_cli_evolve_help_and_options(capsys):
    from sfo_repro.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["objects", "evolve", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for opt in ("--generations", "--seed", "--out", "--workers", "resum"):
        assert opt in out


def test_cli_evolve_zero_generations_writes_an_empty_choice(tmp_path, capsys):
    from sfo_repro.cli import main

    assert main(["objects", "evolve", "--generations", "0", "--out", str(tmp_path), "--no-progress"]) == 0
    rec = json.loads((tmp_path / "egad_genomes.json").read_text())
    state = json.loads((tmp_path / "checkpoint.json").read_text())
    assert rec["generations"] == 0 and rec["objects"] == [] and len(rec["shortfall"]) == 25
    assert state["seed"] == evolve.EGAD_SEED and len(state["population"]) == 100
    # another seed on the same checkpoint is refused, in one line
    capsys.readouterr()
    assert main(["objects", "evolve", "--generations", "0", "--seed", "7", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "seed" in err


def test_an_identical_mesh_never_enters_the_pool_twice():
    d = np.eye(4)
    first = [dict(_rec((0, i), i, 0, d[i]), mesh_digest=f"m{i}") for i in range(3)]
    # the same mesh as record (0, 0) from another genome: its D2 (own stream) differs a little
    twin_now = dict(_rec((0, 3), 0, 0, [0.9, 0.1, 0, 0]), mesh_digest="m0")
    pool = evolve.update_pool([], first + [twin_now])
    assert sorted(tuple(r["key"]) for r in pool) == [(0, 0), (0, 1), (0, 2)]
    twin_later = dict(_rec((1, 0), 5, 0, [0, 0, 0.2, 0.8]), mesh_digest="m2")
    new = dict(_rec((1, 1), 5, 0, [0, 0, 0, 1]), mesh_digest="m9")
    out = evolve.update_pool(pool, [twin_later, new])
    keys = sorted(tuple(r["key"]) for r in out)
    assert (1, 0) not in keys and (1, 1) in keys
    # records without a digest (the shipped genome file's) are taken as distinct, as before
    plain = evolve.update_pool([], [_rec((0, 0), 0, 0, d[0]), _rec((0, 1), 0, 0, d[0])])
    assert len(plain) == 2


def test_mesh_digest_is_equal_for_equal_meshes_only():
    m = trimesh.creation.box(extents=[0.05] * 3)
    assert evolve.mesh_digest(m.vertices, m.faces) == evolve.mesh_digest(m.vertices.copy(), m.faces.copy())
    assert evolve.mesh_digest(m.vertices * 1.001, m.faces) != evolve.mesh_digest(m.vertices, m.faces)
