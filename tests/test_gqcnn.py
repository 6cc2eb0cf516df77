"""The grasp-quality network (not the default ranking): its crops, its numpy
forward pass against torch, deterministic training, the label study's
sources, and planning with it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sfo_repro.planner import gqcnn as G

torch = pytest.importorskip("torch")


def _tiny_settings():
    return G.GqcnnSettings(crop_size=16, channels=(4, 4, 4), kernels=(3, 3, 3), hidden=8, scalar_hidden=4)


def _samples(kind: str, n: int, settings, seed: int = 0):
    from sfo_repro.studies.gqcnn_labels import GraspSamples

    g = np.random.default_rng(seed)
    S = settings.crop_size
    k = len(G.SCALARS[kind])
    return GraspSamples(
        crops=g.normal(0, 1, (n, 1, S, S)).astype(np.float32), scalars=g.uniform(0.3, 0.5, (n, k)),
        robust=g.uniform(0, 1, n), world_successes=g.integers(0, 5, n), analytic=g.uniform(0, 1, n),
        heap=np.arange(n) // 4, state=np.zeros(n, np.int64), gripper=np.array([kind] * n),
        meta={"spreads": {"threshold": 0.5}, "world_draws": 4, "env": "plain", "heaps": n // 4, "seed": 1,
              "object_set": "sfo"})


# ------------------------------------------------------------------- crops


def test_jaw_crop_of_a_turned_image_is_the_same_crop():
    g = np.random.default_rng(1)
    img = g.uniform(0.3, 0.5, (40, 50))
    img[3, 4] = np.nan
    H, W = img.shape
    r, c, angle = 17.3, 22.6, 0.7
    a = G.crop_depth(img, (r, c), angle, 16, fill=0.5)
    # np.rot90 (counter-clockwise): pixel (r, c) -> (W - 1 - c, r), a direction (dr, dc) -> (-dc, dr)
    b = G.crop_depth(np.rot90(img), (W - 1 - c, r), angle - np.pi / 2, 16, fill=0.5)
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9)


def test_suction_crop_of_a_turned_image_is_the_turned_crop():
    g = np.random.default_rng(2)
    img = g.uniform(0.3, 0.5, (40, 50))
    H, W = img.shape
    r, c = 12.0, 31.0
    a = G.crop_depth(img, (r, c), 0.0, 16, fill=0.5)
    b = G.crop_depth(np.rot90(img), (W - 1 - c, r), 0.0, 16, fill=0.5)
    np.testing.assert_allclose(b, np.rot90(a), rtol=0, atol=1e-9)


def test_crop_reads_pixels_and_fills_outside():
    img = np.arange(30.0).reshape(5, 6)
    crop = G.crop_depth(img, (2.5, 2.5), 0.0, 2, fill=-1.0)  # offsets -0.5, +0.5: the pixels themselves
    np.testing.assert_array_equal(crop, img[2:4, 2:4])
    out = G.crop_depth(img, (-5.0, -5.0), 0.0, 2, fill=-1.0)
    np.testing.assert_array_equal(out, -np.ones((2, 2)))


# ----------------------------------------------------------------- network


@pytest.mark.parametrize("kind", G.KINDS)
def test_numpy_forward_equals_torch(kind):
    from sfo_repro.studies.train_gqcnn import build_network

    settings = G.GqcnnSettings()
    torch.manual_seed(3)
    net = build_network(settings, len(G.SCALARS[kind])).eval()
    g = np.random.default_rng(4)
    crops = g.normal(0, 1, (7, 1, settings.crop_size, settings.crop_size)).astype(np.float32)
    z = g.normal(0, 1, (7, len(G.SCALARS[kind]))).astype(np.float32)
    with torch.no_grad():
        want = net(torch.from_numpy(crops), torch.from_numpy(z)).numpy().astype(np.float64)
    params = {k: v.detach().numpy() for k, v in net.state_dict().items()}
    got = G.forward(params, crops, z)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    assert np.ptp(got) > 1e-3  # a real comparison, not of constants


def test_training_is_deterministic_for_a_seed():
    from sfo_repro.studies.train_gqcnn import GqcnnTrainConfig, train_kind

    settings = _tiny_settings()
    config = GqcnnTrainConfig(epochs=2, batch_size=8)
    for kind in G.KINDS:
        data = _samples(kind, 40, settings)
        a1, _ = train_kind(data, kind, config, settings, progress=False)
        a2, _ = train_kind(data, kind, config, settings, progress=False)
        assert sorted(a1) == sorted(a2)
        for k in a1:
            np.testing.assert_array_equal(a1[k], a2[k])
        a3, _ = train_kind(data, kind, dataclasses.replace(config, seed=1), settings, progress=False)
        assert any(not np.array_equal(a1[k], a3[k]) for k in a1)


def test_saved_weights_round_trip(tmp_path):
    from sfo_repro.studies.train_gqcnn import GqcnnTrainConfig, train_kind

    settings = _tiny_settings()
    data = _samples("jaw", 24, settings)
    arrays, _ = train_kind(data, "jaw", GqcnnTrainConfig(epochs=1, batch_size=8), settings, progress=False)
    record = {"format": G.GQCNN_FORMAT, "settings": dataclasses.asdict(settings)}
    G.save_gqcnn(tmp_path, arrays, record)
    model = G.load_gqcnn(tmp_path)
    direct = G.model_from_arrays(arrays, record)
    np.testing.assert_array_equal(model.probability("jaw", data.crops, data.scalars),
                                  direct.probability("jaw", data.crops, data.scalars))
    with np.load(tmp_path / G.WEIGHTS_FILE, allow_pickle=False) as z:
        assert all(z[k].dtype == np.float32 for k in z.files)


def test_weighted_auc():
    from sfo_repro.studies.train_gqcnn import weighted_auc

    s = np.array([0.1, 0.2, 0.3, 0.4])
    assert weighted_auc(s, [0, 0, 1, 1], [1, 1, 0, 0]) == 1.0
    assert weighted_auc(s, [1, 1, 0, 0], [0, 0, 1, 1]) == 0.0
    assert weighted_auc(np.zeros(4), [1, 0, 1, 0], [0, 1, 0, 1]) == 0.5
    # counts act as repeated samples
    assert weighted_auc(s[:2], [0, 2], [1, 1]) == pytest.approx(weighted_auc(s[[0, 1, 1, 1]], [0, 1, 1, 0], [1, 0, 0, 1]))


# --------------------------------------------------------- the label study


def test_label_study_refuses_egad_coded_and_evaluation_seeds():
    from sfo_repro.studies import gqcnn_labels as L

    for seed in sorted(L.EVALUATION_SEEDS | L.OTHER_STUDY_SEEDS):
        with pytest.raises(ValueError):
            L.check_training_source("plain", seed)
    for env in ("egad", "egad_prisms", "both", "type", "placement", "physical"):
        with pytest.raises(ValueError):
            L.check_training_source(env, L.GQCNN_SEED)
    L.check_training_source("plain", L.GQCNN_SEED)
    assert L.GQCNN_SEED not in L.EVALUATION_SEEDS and L.GQCNN_HELDOUT_SEED not in L.EVALUATION_SEEDS
    assert L.GQCNN_SEED != L.GQCNN_HELDOUT_SEED


def test_label_study_draws_plain_heaps_of_its_own_seed(monkeypatch):
    """What ``collect`` actually loads and generates, recorded at the calls."""
    import sfo_repro.objects.sets as sets
    import sfo_repro.run as run
    from sfo_repro.studies import gqcnn_labels as L

    loaded, heaps = [], []

    class Stop(Exception):
        pass

    def fake_load(name, **kw):
        loaded.append(name)
        return type("Set", (), {"objects": ()})()

    def fake_heap(sim, cfg, trial, objects):
        heaps.append((cfg.env, cfg.seed, trial))
        raise Stop

    monkeypatch.setattr(sets, "load_object_set", fake_load)
    monkeypatch.setattr(run, "make_heap", fake_heap)
    with pytest.raises(Stop):
        L.collect(3, seed=L.GQCNN_SEED, progress=False)
    assert loaded == ["sfo"]
    assert heaps == [("plain", L.GQCNN_SEED, 0)]
    with pytest.raises(ValueError):
        L.collect(3, seed=21, progress=False)
    with pytest.raises(ValueError):
        L.collect(3, seed=L.GQCNN_SEED, env_name="egad", progress=False)
    assert loaded == ["sfo"] and len(heaps) == 1  # refused before loading anything


def test_robust_perturbation_spreads():
    from sfo_repro.records import Grasp
    from sfo_repro.studies.gqcnn_labels import RobustSpreads, robust_perturb

    g = Grasp(gripper="jaw", position=(0.0, 0.0, 0.1), approach=(0.0, 0.0, -1.0), quality=1.0, pixel=(0, 0),
              axis=(1.0, 0.0, 0.0), width=0.03)
    rng = np.random.default_rng(0)
    draws = [robust_perturb(g, RobustSpreads(), rng) for _ in range(4000)]
    pos = np.array([d[0].position for d in draws])
    mu = np.array([d[1] for d in draws])
    # grasp 5 mm and object 10 mm per axis: sqrt(125) mm
    np.testing.assert_allclose(pos.std(axis=0), np.sqrt(0.005 ** 2 + 0.01 ** 2), rtol=0.05)
    assert mu.min() >= 0.0
    assert 0.25 < np.std(mu) < 0.34  # sigma ~0.32 (a variance of 0.1, floored at 0), not 0.1
    assert abs(np.mean(mu) - 0.5) < 0.05


# --------------------------------------------------------------- planning


shipped = pytest.mark.skipif(not (G.weights_dir() / G.WEIGHTS_FILE).exists(), reason="no shipped gqcnn weights")


@shipped
def test_gqcnn_ranking_reorders_the_pool_by_probability(box_and_cylinder):
    from sfo_repro.grippers import ParallelJaw, SuctionGripper
    from sfo_repro.planner import PlannerSettings, plan, prepare

    grippers = (SuctionGripper("suction"), ParallelJaw("jaw"))
    s = dataclasses.replace(PlannerSettings(), ranking="gqcnn")
    scene = prepare(box_and_cylinder, s)
    model = G.load_gqcnn()
    out = plan(scene, grippers, None)
    again = plan(prepare(box_and_cylinder, s), grippers, None)
    assert out == again  # deterministic per image
    analytic = plan(prepare(box_and_cylinder, dataclasses.replace(s, ranking="analytic")), grippers, None,
                    limit=model.settings.pool)
    for g in grippers:
        q = [c.quality for c in out[g.name]]
        assert q == sorted(q, reverse=True)
        assert len(out[g.name]) == min(s.max_candidates, len(analytic[g.name]))
        pool = {c.pixel for c in analytic[g.name]}
        assert {c.pixel for c in out[g.name]} <= pool
        if out[g.name]:
            p = model.score(scene, analytic[g.name], g)
            assert max(q) == pytest.approx(float(p.max()), abs=0)


@shipped
def test_gqcnn_weights_key_the_run_description():
    from sfo_repro.run import RunConfig

    base = RunConfig(env="plain")
    on = dataclasses.replace(base, planner=dataclasses.replace(base.planner, ranking="gqcnn"))
    assert on.describe("x")["planner_data_digest"] == G.gqcnn_digest()
    assert base.describe("x").get("planner_data_digest") != G.gqcnn_digest()
    assert on.digest("x") != base.digest("x")


def test_weights_are_small():
    for f in (G.WEIGHTS_FILE, G.RECORD_FILE):
        p = G.weights_dir() / f
        if p.exists():
            assert p.stat().st_size < 2 * 1024 * 1024
