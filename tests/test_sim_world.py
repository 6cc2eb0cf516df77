"""The simulated world: camera geometry, heap invariants, determinism."""

import json

import numpy as np
import pytest
import trimesh

from sfo_repro.environments import get_env
from sfo_repro.errors import PlacementError
from sfo_repro.objects.model import make_object
from sfo_repro.records import HiddenProperties
from sfo_repro.sim import Heap, SimSettings, Simulator, choose_objects, generate_heap
from sfo_repro.sim.camera import camera_pose, intrinsics, noise_field, noisy_depth, zbuffer_to_depth
from sfo_repro.sim.settings import DEPTH_NOISE_MODELS, settings_with

UP = (0.0, 0.0, 0.0, 1.0)


def box(i, ext, mass=0.1):
    m = trimesh.creation.box(ext)
    return make_object(i, f"box{i}", "trimesh:box", [(m.vertices, m.faces)], mass, 0.5)


def dumbbell(i):
    """Two convex parts (a capsule and a cube): a compound body."""
    a = trimesh.creation.capsule(0.04, 0.012, count=[8, 8])
    b = trimesh.creation.box((0.025, 0.025, 0.025))
    b.apply_translation((0.03, 0.0, 0.0))
    return make_object(i, f"db{i}", "test:dumbbell", [(a.vertices, a.faces), (b.vertices, b.faces)], 0.08, 0.6)


def object_set(n=16):
    rng = np.random.default_rng(123)
    return [dumbbell(i) if i % 3 == 0 else box(i, rng.uniform(0.02, 0.07, 3)) for i in range(n)]


OBJECTS = object_set()
ENV = get_env("both")


def make_heap(sim, seed=0, env=ENV):
    ids = choose_objects(env, len(OBJECTS), np.random.default_rng(seed))
    return generate_heap(sim, env, OBJECTS, ids, np.random.default_rng(seed + 1000))


def one_box_heap(ext, pos, quat=UP):
    return Heap(env="test", object_ids=(0,), poses=((pos, quat),), hidden=(HiddenProperties(),))


@pytest.fixture(scope="module")
def sim():
    with Simulator() as s:
        yield s


# ---------------------------------------------------------------------- camera


def test_zbuffer_conversion_endpoints():
    d = zbuffer_to_depth(np.array([0.0, 1.0]), 0.1, 1.0)
    np.testing.assert_allclose(d, [0.1, 1.0], rtol=1e-6)
    assert d.dtype == np.float32


def test_camera_pose_convention():
    s = SimSettings()
    T = camera_pose(s)
    np.testing.assert_array_equal(T[:3, :3], np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_array_equal(T[:3, 3], [0.0, 0.0, 0.5])
    K = intrinsics(s)
    assert (K.width, K.height, K.cx, K.cy) == (160, 120, 80.0, 59.0)
    assert K.fx == K.fy == pytest.approx(60 / np.tan(np.radians(25)))


def test_depth_of_floor_and_box_top(sim):
    ext = (0.08, 0.06, 0.05)
    sim.load(one_box_heap(ext, (0.05, -0.03, 0.025)), [box(0, ext)])  # geometric top at 5 cm
    obs = sim.observe()
    assert obs.depth.dtype == np.float32 and obs.depth.shape == (120, 160)
    assert obs.segmentation.dtype == np.int32
    on = obs.segmentation == 0
    np.testing.assert_allclose(obs.depth[on], 0.45, atol=1e-3)
    wp = obs.world_points()
    floor = (obs.segmentation == -1) & (np.abs(wp[..., 0]) < 0.19) & (np.abs(wp[..., 1]) < 0.14)
    assert floor.sum() > 5000
    np.testing.assert_allclose(obs.depth[floor], 0.5, atol=1e-4)
    # box pixels deproject onto the box top (within one pixel, 3.5 mm at 0.45 m)
    px = 0.45 / intrinsics(sim.settings).fx
    assert np.all(np.abs(wp[on][:, 0] - 0.05) <= 0.04 + px) and np.all(np.abs(wp[on][:, 1] + 0.03) <= 0.03 + px)
    np.testing.assert_allclose(wp[on][:, 2], 0.05, atol=1e-3)


def test_segmentation_matches_intrinsics_for_thin_plates(sim):
    """Pixels whose ray hits a plate according to the intrinsics and the
    camera pose are the ones segmented; a principal point off by half a pixel
    in either direction would flip whole rims."""
    ext = (0.1, 0.07, 0.001)
    top = 0.1
    K = intrinsics(sim.settings)
    rows, cols = np.indices((K.height, K.width), dtype=float)
    z = sim.settings.camera.camera_height - top
    rng = np.random.default_rng(5)
    mismatch = {(0.0, 0.0): 0, (0.5, 0.0): 0, (-0.5, 0.0): 0, (0.0, 0.5): 0, (0.0, -0.5): 0}
    n_inside = 0
    for _ in range(8):
        x0, y0 = rng.uniform(-0.08, 0.08), rng.uniform(-0.05, 0.05)
        sim.load(one_box_heap(ext, (x0, y0, top - 0.0005)), [box(0, ext)])
        seg = sim.observe().segmentation == 0
        for (dc, dr) in mismatch:
            X = (cols - K.cx - dc) * z / K.fx
            Y = -(rows - K.cy - dr) * z / K.fy
            inside = (np.abs(X - x0) < ext[0] / 2) & (np.abs(Y - y0) < ext[1] / 2)
            mismatch[(dc, dr)] += int((inside != seg).sum())
            n_inside += int(inside.sum()) if (dc, dr) == (0.0, 0.0) else 0
    assert n_inside > 8 * 700
    assert mismatch[(0.0, 0.0)] <= 0.005 * n_inside
    for key, m in mismatch.items():
        if key != (0.0, 0.0):
            assert m > mismatch[(0.0, 0.0)] + 40, key


def test_observation_cache_returns_copies(sim):
    ext = (0.05, 0.05, 0.05)
    sim.load(one_box_heap(ext, (0.0, 0.0, 0.026)), [box(0, ext)])
    a = sim.observe()
    a.depth[:] = 0
    b = sim.observe()
    assert b.depth.min() > 0.3


def test_depth_noise_needs_rng_and_is_reproducible():
    ext = (0.05, 0.05, 0.05)
    with Simulator(settings_with(depth_noise_std=0.001)) as s:
        s.load(one_box_heap(ext, (0.0, 0.0, 0.026)), [box(0, ext)])
        with pytest.raises(ValueError):
            s.observe()
        a = s.observe(np.random.default_rng(3)).depth
        b = s.observe(np.random.default_rng(3)).depth
        np.testing.assert_array_equal(a, b)
        assert a.dtype == np.float32 and 0.0008 < np.std(a[25:45, 100:120] - 0.5) < 0.0012


# ------------------------------------------------- depth noise (physical emulation)


def robot_box_heap(ext, pos, env="physical"):
    return Heap(env=env, object_ids=(0,), poses=((pos, UP),), hidden=(HiddenProperties(),))


@pytest.mark.parametrize("model", [m for m in DEPTH_NOISE_MODELS if m != "none"])
def test_noise_on_two_observations_of_an_unchanged_heap_differ(model):
    ext = (0.05, 0.05, 0.05)
    with Simulator(settings_with(depth_noise_model=model, depth_noise_gp_rate=1.0)) as s:
        s.load(robot_box_heap(ext, (0.0, 0.0, 0.026)), [box(0, ext)])
        assert s.noisy
        v = s.version
        a = s.observe(np.random.default_rng(1)).depth
        b = s.observe(np.random.default_rng(2)).depth
        c = s.observe(np.random.default_rng(1)).depth
        exact = s.observe().depth  # no generator: the true image
        assert s.version == v  # observing changes nothing
        assert (a != b).mean() > 0.99
        np.testing.assert_array_equal(a, c)
        assert a.dtype == np.float32 and not np.array_equal(a, exact)
        # the segmentation is the true one whatever the noise
        np.testing.assert_array_equal(s.observe(np.random.default_rng(1)).segmentation, s.observe().segmentation)


def test_noise_off_two_observations_are_equal():
    ext = (0.05, 0.05, 0.05)
    for settings, env in ((settings_with(depth_noise_model="none"), "physical"),
                          (settings_with(depth_noise_model="gqcnn_gp"), "both")):  # "both" is no robot world
        with Simulator(settings) as s:
            s.load(robot_box_heap(ext, (0.0, 0.0, 0.026), env=env), [box(0, ext)])
            assert not s.noisy
            np.testing.assert_array_equal(s.observe(np.random.default_rng(1)).depth,
                                          s.observe(np.random.default_rng(2)).depth)


def test_default_world_effects_only_in_robot_envs():
    s = SimSettings()
    assert s.robot.robot_envs == ("physical",) and s.robot_world("physical") and not s.robot_world("plain")
    assert s.robot.depth_noise_model == "none" and s.robot.contact_disturbance
    assert settings_with(robot_envs="physical,plain").robot.robot_envs == ("physical", "plain")
    assert settings_with(depth_noise_model="gqcnn").digest() != s.digest()
    assert settings_with(contact_disturbance=False).digest() != s.digest()
    with pytest.raises(ValueError):
        settings_with(depth_noise_model="kinect")


def test_noise_field_is_coarse_and_smooth():
    sigma, k = 0.005, 4
    f = noise_field((120, 160), sigma, k, np.random.default_rng(0))
    assert f.shape == (120, 160)
    # interpolating 30 x 40 iid values keeps most of their spread and makes neighbours move together
    assert 0.6 * sigma < f.std() < sigma
    neighbour = np.corrcoef(f[:, :-1].ravel(), f[:, 1:].ravel())[0, 1]
    assert neighbour > 0.9
    iid = np.random.default_rng(0).normal(0, sigma, (120, 160))
    assert abs(np.corrcoef(iid[:, :-1].ravel(), iid[:, 1:].ravel())[0, 1]) < 0.05


def test_gqcnn_noise_scales_the_whole_image():
    depth = np.full((8, 12), 0.5, dtype=np.float32)
    s = settings_with(depth_noise_model="gqcnn", depth_noise_gp_rate=0.0)  # the Gamma factor alone
    out = noisy_depth(depth, s, np.random.default_rng(4))
    factor = np.random.default_rng(4).gamma(1000.0, 1 / 1000.0)
    np.testing.assert_allclose(out, np.float32(0.5 * factor), rtol=1e-6)
    assert np.ptp(out) == 0.0
    np.testing.assert_array_equal(noisy_depth(depth, SimSettings(), np.random.default_rng(4)), depth)


# ------------------------------------------------------------------------ heaps


def test_heap_invariants(sim):
    heap = make_heap(sim, seed=1)
    assert heap.n_objects + len(heap.left_out) == 12 and heap.n_objects >= 10
    assert sim.remaining == tuple(range(heap.n_objects))
    s = sim.settings
    for pos, quat in heap.poses:
        assert abs(pos[0]) < s.bin.bin_inner_x / 2 and abs(pos[1]) < s.bin.bin_inner_y / 2
        assert 0 < pos[2] < s.bin.bin_wall_height
        assert abs(np.linalg.norm(quat) - 1) < 1e-6
    obs = sim.observe()
    seg, depth = obs.segmentation, obs.depth
    visible = set(np.unique(seg)) - {-1}
    assert visible <= set(range(heap.n_objects)) and len(visible) >= heap.n_objects - 2  # a few may be buried
    assert depth[seg >= 0].max() < 0.4995  # objects are above the floor
    wp = obs.world_points()
    over_floor = (seg == -1) & (np.abs(wp[..., 0]) < 0.196) & (np.abs(wp[..., 1]) < 0.146)
    np.testing.assert_allclose(depth[over_floor], 0.5, atol=1e-4)
    bg = depth[seg == -1]
    assert bg.min() >= 0.38 - 1e-4 and bg.max() <= 0.5 + 1e-4  # wall tops .. floor / table


def test_same_seed_same_heap_exactly(sim):
    a = make_heap(sim, seed=2)
    make_heap(sim, seed=3)  # something else ran in this client in between
    b = make_heap(sim, seed=2)
    with Simulator() as fresh:
        c = make_heap(fresh, seed=2)
    assert a == b == c
    assert make_heap(sim, seed=4) != a


def test_heap_json_round_trip_is_exact(sim):
    heap = make_heap(sim, seed=5)
    back = Heap.from_dict(json.loads(json.dumps(heap.to_dict())))
    assert back == heap and back.to_dict() == heap.to_dict()
    assert heap.settings_digest == sim.settings.digest()


def test_load_gives_identical_observations(sim):
    heap = make_heap(sim, seed=6)
    after_gen = sim.observe()
    sim.load(heap, OBJECTS)
    first = sim.observe()
    make_heap(sim, seed=7)
    sim.observe()
    sim.load(heap, list(reversed(OBJECTS)))  # any order of the object sequence
    second = sim.observe()
    for o in (first, second):
        np.testing.assert_array_equal(o.depth, after_gen.depth)
        np.testing.assert_array_equal(o.segmentation, after_gen.segmentation)


def test_two_simulators_do_not_interfere():
    with Simulator() as a, Simulator() as b:
        ha = make_heap(a, seed=8)
        hb = make_heap(b, seed=9)
        da = a.observe().depth
        b.step(50)
        np.testing.assert_array_equal(a.observe().depth, da)
        with Simulator() as c:
            assert make_heap(c, seed=8) == ha and make_heap(c, seed=9) == hb


def test_pick_resettles_and_stays_deterministic(sim):
    from sfo_repro.records import Grasp

    heap = make_heap(sim, seed=10)
    cups = {g.name: g for g in ENV.grippers}
    runs = []
    for _ in range(2):
        sim.load(heap, OBJECTS)
        rng = np.random.default_rng(0)
        log = []
        for slot in range(heap.n_objects):  # try each object's central pixel with both cups
            obs = sim.observe()
            rr, cc = np.nonzero(obs.segmentation == slot)
            if not len(rr):
                continue
            r, c = int(np.median(rr)), int(np.median(cc))
            x, y, z = obs.world_points()[r, c]
            for name, cup in cups.items():
                out = sim.execute(Grasp(name, (x, y, z), (0.0, 0.0, -1.0), 1.0, (r, c)), cup, rng)
                log.append(out)
                if out.success:
                    assert slot not in sim.remaining
                    assert sim.heap_at_rest()
                    break
        runs.append((log, sim.remaining, [sim.pose(k)[0].tobytes() for k in sim.remaining], sim.observe().depth))
    assert any(o.success for o in runs[0][0])
    assert runs[0][:3] == runs[1][:3]
    np.testing.assert_array_equal(runs[0][3], runs[1][3])


def test_choose_objects():
    rng = np.random.default_rng(0)
    ids = choose_objects(get_env("type"), 1929, rng)
    assert len(ids) == len(set(ids)) == 12 and all(0 <= i < 1929 for i in ids)
    from sfo_repro.objects.physical_set import load_physical_set

    assert choose_objects(get_env("physical"), 1929) == load_physical_set().object_ids  # the shipped selection
    with pytest.raises(ValueError):
        choose_objects(get_env("type"), 11, rng)


def test_objects_dropped_outside_are_redropped_or_left_out():
    # a 0.35 m cube is wider than the bin (0.30 m): it can never end inside
    plank = box(0, (0.35, 0.35, 0.35), mass=1.0)
    small = box(1, (0.03, 0.03, 0.03))
    with Simulator() as s:
        heap = generate_heap(s, get_env("plain"), [plank, small], (0, 1), np.random.default_rng(0))
        assert heap.object_ids == (1,) and heap.left_out == (0,)
        with pytest.raises(PlacementError):
            generate_heap(s, get_env("plain"), [plank], (0,), np.random.default_rng(0))


def test_same_heap_in_another_process(sim, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import json, sys; sys.path.insert(0, sys.argv[1]);"
        "from test_sim_world import make_heap; from sfo_repro.sim import Simulator;"
        "s = Simulator(); h = make_heap(s, seed=11);"
        "open(sys.argv[2], 'w').write(json.dumps({'heap': h.to_dict(), 'depth': s.observe().depth.tobytes().hex()}))"
    )
    out = tmp_path / "heap.json"
    subprocess.run([sys.executable, "-c", code, str(Path(__file__).parent), str(out)], check=True, capture_output=True)
    theirs = json.loads(out.read_text())
    ours = make_heap(sim, seed=11)
    assert Heap.from_dict(theirs["heap"]) == ours
    assert bytes.fromhex(theirs["depth"]) == sim.observe().depth.tobytes()


def test_render_cli_refuses_bad_input(tmp_path, capsys):
    from sfo_repro.cli import main

    out = tmp_path / "heap.png"
    assert main(["render", "--env", "nope", "--out", str(out)]) == 2
    assert "unknown environment" in capsys.readouterr().err
    assert main(["render", "--env", "type", "--out", str(tmp_path / "missing" / "x.png")]) == 2
    out.write_bytes(b"keep me")
    assert main(["render", "--env", "type", "--out", str(out)]) == 2
    assert "--force" in capsys.readouterr().err and out.read_bytes() == b"keep me"
    with pytest.raises(SystemExit) as exc:
        main(["render", "--env", "type", "--seed", "-1", "--out", str(out)])
    assert exc.value.code == 2


def test_placement_does_not_depend_on_the_coding(sim):
    """type, placement and both drop the same objects at the same poses; the
    heap of one is the placement of another coded anew (what HeapCache shares)."""
    from sfo_repro.sim.heap import code_placement, placement_of

    ids = choose_objects(ENV, len(OBJECTS), np.random.default_rng(12))
    heaps = {e: generate_heap(sim, get_env(e), OBJECTS, ids, np.random.default_rng(13),
                              coding_rng=np.random.default_rng(14), root_seed=2) for e in ("both", "type")}
    assert heaps["both"].poses == heaps["type"].poses and heaps["both"].hidden != heaps["type"].hidden
    placement = json.loads(json.dumps(placement_of(heaps["both"].to_dict())))
    assert code_placement(get_env("type"), OBJECTS, placement, np.random.default_rng(14), root_seed=2) == heaps["type"]


def test_heap_cache_round_trip_and_bad_entries(tmp_path):
    from sfo_repro.sim.heap import HeapCache, placement_of, read_heap_dict

    cache = HeapCache(tmp_path / "heaps")
    env = get_env("both")
    heap = {"object_ids": [3, 1], "poses": [[[0.1, 0.2, 0.03], [0.0, 0.0, 0.0, 1.0]], [[0.0, 0.0, 0.01], list(UP)]],
            "left_out": [7], "settings_digest": SimSettings().digest(), "sim_version": Heap(env="x", object_ids=(),
                                                                                             poses=(), hidden=()).sim_version}
    assert cache.get(env, "h", 0, 5) is None
    cache.put(env, "h", 0, 5, heap)
    assert cache.get(env, "h", 0, 5) == placement_of(heap)
    assert cache.get_heap(env, "h", 0, 5) is None  # not a full heap (no coding): refused
    full = Heap(env="both", object_ids=(3,), poses=(((0.1, 0.2, 0.03), UP),),
                                 hidden=(HiddenProperties(),), settings_digest=SimSettings().digest()).to_dict()
    cache.put(env, "h", 0, 6, full)
    assert cache.get_heap(env, "h", 0, 6) == full and cache.get_heap(get_env("type"), "h", 0, 6) is None
    # the same placement for every SFO environment; another trial, seed or object set is another entry
    assert cache.path(get_env("type"), "h", 0, 5) == cache.path(env, "h", 0, 5)
    assert len({cache.path(env, "h", 0, 6), cache.path(env, "h", 1, 5), cache.path(env, "g", 0, 5),
                cache.path(get_env("physical"), "h", 0, 5), cache.path(env, "h", 0, 5)}) == 5
    assert cache.path(get_env("type"), "h", 0, 5, coded=True) != cache.path(env, "h", 0, 5, coded=True)
    path, _ = cache.path(env, "h", 0, 5)
    text = path.read_text()
    for bad in (text[: len(text) // 2], "", "[]", text.replace(SimSettings().digest(), "0" * 16)):
        path.write_text(bad)
        assert cache.get(env, "h", 0, 5) is None
    assert read_heap_dict(path) is None and read_heap_dict(tmp_path / "missing.json") is None


def test_reloading_an_untouched_heap_keeps_the_world(sim):
    heap = make_heap(sim, seed=15)
    version, uids = sim.version, dict(sim._slot_uid)
    sim.load(heap, OBJECTS)  # nothing happened since generation ended with this load
    assert sim.version == version and sim._slot_uid == uids
    sim.step(1)
    sim.load(heap, OBJECTS)  # the world moved: rebuilt
    assert sim.version > version + 1
    with Simulator(reuse_load=False) as naive:
        h = make_heap(naive, seed=15)
        v = naive.version
        naive.load(h, OBJECTS)
        assert naive.version > v and h == heap


def test_runner_draws_depth_noise_per_attempt_and_keeps_common_random_numbers():
    """With noise on, a physical trial replays exactly, and attempt 1 of two
    policies on one heap sees the same noisy image (stream depth/1), hence plans
    the same grasp."""
    from dataclasses import asdict

    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.perception import make_perception
    from sfo_repro.policies import make_policy
    from sfo_repro.run import RunConfig, make_episode, make_heap, run_trial

    objects = load_object_set("sfo")
    config = RunConfig("physical", seed=0)

    def rows(sim, heap, policy):
        episode = make_episode(sim, config, objects.objects, make_perception("oracle"), max_failures=4)
        out, _ = run_trial(episode, heap, make_policy(policy), seed=config.seed, trial=0, timing=config.timing)
        return [{k: v for k, v in asdict(r).items() if k != "wall_s"} for r in out]

    with Simulator(settings_with(depth_noise_model="gqcnn_gp")) as sim:
        heap = make_heap(sim, config, 0, objects)
        a, b, c = rows(sim, heap, "markov"), rows(sim, heap, "markov"), rows(sim, heap, "cluster")
    assert a == b and len(a) >= 1
    keys = ("gripper", "x", "y", "z", "quality", "success", "failure_mode")
    assert {k: a[0][k] for k in keys} == {k: c[0][k] for k in keys}


def test_pybullet_prints_no_banner():
    """pybullet's build-date line (at import, connect, disconnect) reaches neither stdout nor stderr:
    a pool worker's stderr lands in the notebook that started it."""
    import subprocess
    import sys

    code = ("from sfo_repro.sim._bullet import connect_direct, disconnect\n"
            "c = connect_direct(); disconnect(c); c = connect_direct(); print('done')\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout == "done\n" and res.stderr == ""
