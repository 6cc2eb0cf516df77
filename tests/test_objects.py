"""The sfo set, the cache/hash/registry and the ``objects`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from sfo_repro.cli import main
from sfo_repro.errors import UserInputError
from sfo_repro.objects import geometry, sets, sfo
from sfo_repro.objects.sets import PHYSICAL, load_object_set, object_set_hash, read_object_set, save_object_set

# a cheap but representative subset: blobs (incl. the broken one, a hull
# fallback and a many-group blob) and two cycles of every generated kind
IDS = [0, 1, 2, 38, 168, 295, 350, 999] + list(range(1000, 1000 + 2 * len(sfo.KINDS))) + [1928]


@pytest.fixture(scope="module")
def subset():
    return sfo.build_sfo_set(ids=IDS)


def test_count_and_ids():
    assert sfo.SFO.count == 1929
    assert (sfo.SFO.n_blobs, sfo.SFO.n_generated) == (1000, 929)
    with pytest.raises(IndexError):
        sfo.build_sfo_object(1929)


def test_names_sources_and_kinds(subset):
    by_id = {o.id: o for o in subset.objects}
    assert [o.id for o in subset.objects] == IDS
    assert by_id[0].name == "sfo-0000"
    assert by_id[1928].name == "sfo-1928"
    assert by_id[1].source == "random_urdfs/001"
    assert by_id[168].extra["substitute_for"] == "random_urdfs/168"  # all-NaN OBJ in pybullet_data
    assert by_id[350].extra["parts_from"] == "hull"  # 34 sliver groups
    assert by_id[0].extra["parts_from"] == "obj_groups" and len(by_id[0].parts) == 5
    kinds = {by_id[i].extra["kind"] for i in range(1000, 1000 + len(sfo.KINDS))}
    assert kinds == set(sfo.KINDS)
    assert by_id[1000 + sfo.KINDS.index("mug")].source == "trimesh:mug"
    assert len(by_id[1000 + sfo.KINDS.index("dumbbell")].parts) == 3


def test_every_part_convex_closed_and_solid(subset):
    for o in subset.objects:
        assert 1 <= len(o.parts) <= sfo.SFO.max_blob_parts
        for v, f in o.parts:
            assert v.dtype == np.float64 and f.dtype == np.int64
            m = trimesh.Trimesh(v, f, process=False)
            assert m.is_convex and m.is_watertight and m.volume > 1e-9, o.name
            geometry.check_part(v, f, full=True)


def test_extents_mass_friction_and_centre(subset):
    for o in subset.objects:
        ext = o.extents.max()
        assert 0.04 <= ext <= 0.15
        assert PHYSICAL.mass_range[0] <= o.mass <= PHYSICAL.mass_range[1]
        assert PHYSICAL.friction_range[0] <= o.friction <= PHYSICAL.friction_range[1]
        vol = geometry.total_volume(o.parts)
        assert o.mass == pytest.approx(np.clip(vol * o.extra["density"], *PHYSICAL.mass_range))
        vols, cents = geometry.part_volumes_and_centres(o.parts)
        com = (vols[:, None] * cents).sum(0) / vols.sum()
        assert np.abs(com).max() < 1e-9  # origin at the centre of mass


def test_union_mesh_is_subdivided_parts(subset):
    max_edge = geometry.MESH.union_max_edge
    for o in subset.objects:
        tri = o.vertices[o.faces]
        edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2)
        assert edges.max() <= max_edge + 1e-12
        # same surface: same area and the same extents as the parts
        area = lambda v, f: 0.5 * np.linalg.norm(np.cross(v[f][:, 1] - v[f][:, 0], v[f][:, 2] - v[f][:, 0]), axis=1).sum()
        assert area(o.vertices, o.faces) == pytest.approx(sum(area(v, f) for v, f in o.parts), rel=1e-9)
        allp = np.concatenate([v for v, _ in o.parts])
        np.testing.assert_allclose(o.vertices.min(0), allp.min(0), atol=1e-12)
        np.testing.assert_allclose(o.vertices.max(0), allp.max(0), atol=1e-12)


def test_determinism_and_prefix_consistency(subset):
    again = sfo.build_sfo_set(ids=IDS)
    assert again.hash == subset.hash
    prefix = sfo.build_sfo_set(limit=3)
    assert [o.id for o in prefix.objects] == [0, 1, 2]
    for a, b in zip(prefix.objects, subset.objects[:3]):
        assert np.array_equal(a.vertices, b.vertices) and a.mass == b.mass


def test_hash_sensitive_to_every_field(subset):
    objs = list(subset.objects[:3])
    h = object_set_hash("sfo", objs)
    o = objs[0]
    moved = sets.ObjectModel(**{**o.__dict__, "parts": ((o.parts[0][0] + 1e-12, o.parts[0][1]),) + o.parts[1:]})
    heavier = sets.ObjectModel(**{**o.__dict__, "mass": o.mass + 1e-9})
    assert object_set_hash("sfo", [moved] + objs[1:]) != h
    assert object_set_hash("sfo", [heavier] + objs[1:]) != h
    assert object_set_hash("egad", objs) != h
    assert object_set_hash("sfo", objs[::-1]) != h


def test_cache_roundtrip_same_hash(subset, tmp_path):
    path = tmp_path / "x.npz"
    save_object_set(subset, path)
    back = read_object_set(path)
    assert back.hash == subset.hash
    assert [p.name for p in tmp_path.iterdir()] == ["x.npz"]  # temp file replaced
    for a, b in zip(back.objects, subset.objects):
        assert a.faces.dtype == np.int64 and np.array_equal(a.faces, b.faces)
        assert a.extra == json.loads(json.dumps(b.extra))


def test_corrupt_cache_detected(subset, tmp_path):
    path = tmp_path / "x.npz"
    save_object_set(sets.make_set("sfo", subset.objects[:2]), path)
    data = dict(np.load(path))
    data["part_v"] = data["part_v"] + 1e-6
    np.savez(path, **data)
    with pytest.raises(ValueError, match="hash"):
        read_object_set(path)


def test_load_object_set_caches_and_memoises(subset, tmp_path, monkeypatch):
    monkeypatch.setenv("SFO_REPRO_CACHE", str(tmp_path))
    monkeypatch.setattr(sets, "_MEMO", {})
    calls = []

    def fake_build(name, progress=True):
        calls.append(name)
        return subset

    monkeypatch.setattr(sets, "build_object_set", fake_build)
    first = load_object_set("sfo", progress=False)
    assert first is load_object_set("sfo")  # memoised
    assert sets.cache_path("sfo").name == f"sfo-v{sets.GENERATOR_VERSION}.npz"
    assert sets.cache_path("sfo").parent == tmp_path / "objects"
    monkeypatch.setattr(sets, "_MEMO", {})
    assert load_object_set("sfo").hash == subset.hash  # from disk
    assert calls == ["sfo"]


def test_unknown_set_raises():
    with pytest.raises(UserInputError, match="unknown object set"):
        load_object_set("ycb")


# ------------------------------------------------------------------ CLI


@pytest.fixture
def small_registry(subset, monkeypatch):
    monkeypatch.setattr(sets, "_MEMO", {"sfo": subset})
    return subset


def test_cli_info_json(small_registry, capsys):
    assert main(["objects", "info", "--set", "sfo", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"set", "count", "hash", "objects"}
    assert out["set"] == "sfo" and out["count"] == len(IDS) and out["hash"] == small_registry.hash
    rec = out["objects"][0]
    assert {"id", "name", "source", "complexity_level", "difficulty", "mass", "friction", "extent_m"} <= set(rec)
    assert len(rec["extent_m"]) == 3 and rec["name"] == "sfo-0000"


def test_cli_info_summary(small_registry, capsys):
    assert main(["objects", "info", "--set", "sfo"]) == 0
    assert small_registry.hash in capsys.readouterr().out


def test_cli_unknown_set_exit_2(capsys):
    assert main(["objects", "info", "--set", "nope"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown object set 'nope'" in err


def test_cli_export_and_refuse_overwrite(small_registry, tmp_path, capsys):
    out = tmp_path / "meshes"
    assert main(["objects", "export", "--set", "sfo", "--out", str(out)]) == 0
    files = sorted(p.name for p in out.iterdir())
    assert files == sorted([f"{o.name}.obj" for o in small_registry.objects] + ["properties.csv"])
    o = small_registry.objects[0]
    text = (out / f"{o.name}.obj").read_text()
    assert text.count("\no part_") == len(o.parts)
    assert text.count("\nv ") == sum(len(v) for v, _ in o.parts)
    rows = (out / "properties.csv").read_text().splitlines()
    assert len(rows) == len(IDS) + 1 and rows[1].startswith("0,sfo-0000,random_urdfs/000,")
    before = (out / "properties.csv").stat().st_mtime_ns
    capsys.readouterr()
    assert main(["objects", "export", "--set", "sfo", "--out", str(out)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert (out / "properties.csv").stat().st_mtime_ns == before


def test_cli_export_not_a_folder(small_registry, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["objects", "export", "--set", "sfo", "--out", str(f)]) == 2
    assert "not a folder" in capsys.readouterr().err
