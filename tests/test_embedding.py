"""The learned embedding: crops, metrics, deterministic training, the shipped
weights, and the command's refusal to overwrite."""

import dataclasses
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from scenes import box_on_floor, render
from sfo_repro.cli import main
from sfo_repro.perception import embedding as E
from sfo_repro.studies import train_embedding as T
from sfo_repro.perception.segmentation import label_segments, segment_depth
from sfo_repro.planner import prepare


def test_crop_is_centred_masked_and_mean_free():
    height = np.zeros((30, 40))
    labels = np.full((30, 40), -1)
    labels[10:14, 20:26] = 3  # 4 x 6 pixels, centroid (11.5, 22.5) -> rounds to (12, 22)
    height[10:14, 20:26] = np.linspace(0.01, 0.03, 6)
    s = E.EmbeddingSettings(crop_size=16, height_scale=0.01)
    crop = E.crop_segment(height, labels, 3, s)
    assert crop.shape == (2, 16, 16) and crop.dtype == np.float32
    assert crop[0].sum() == 24
    # window starts at (12 - 8, 22 - 8) = (4, 14): the segment sits at rows 6..9, cols 6..11
    assert np.array_equal(np.argwhere(crop[0] > 0).min(0), [6, 6]) and np.array_equal(np.argwhere(crop[0] > 0).max(0), [9, 11])
    assert crop[1][crop[0] > 0].mean() == pytest.approx(0.0, abs=1e-6)
    assert crop[1][0, 6 + 5] == pytest.approx(0.0) and crop[1][6, 11] == pytest.approx(1.0)  # (0.03 - 0.02) / 0.01
    assert np.all(crop[1][crop[0] == 0] == 0)


def test_crop_at_image_border_is_clipped_not_shifted():
    height = np.ones((10, 10)) * 0.02
    labels = np.full((10, 10), -1)
    labels[0:2, 0:2] = 0
    crop = E.crop_segment(height, labels, 0, E.EmbeddingSettings(crop_size=8))
    # centroid (0.5, 0.5) rounds to (0, 0) (banker's rounding); the window starts at (-4, -4)
    assert crop[0].sum() == 4 and crop[0, 4, 4] == 1 and crop[0, 5, 5] == 1


def test_pair_auc_and_epsilon_hand_computed():
    d = np.array([0.1, 0.4, 0.2, 0.3, 0.9])
    same = np.array([True, True, False, False, False])
    # positives 0.1, 0.4 vs negatives 0.2, 0.3, 0.9: 0.1 beats 3, 0.4 beats 1 -> 4/6
    assert T.pair_auc(d, same) == pytest.approx(4 / 6)
    # 3 negatives: floor(0.34 * 3) = 1 -> the second smallest negative, 0.3 (one false match below it)
    assert T.choose_epsilon(d, same, 0.34) == pytest.approx(0.3)
    assert T.choose_epsilon(d, same, 0.0) == pytest.approx(0.2)


def test_label_segments_iou_and_rates():
    truth = np.full((4, 6), -1)
    truth[:, 0:3] = 7
    truth[:, 3:6] = 9
    labels = np.full((4, 6), -1)
    labels[:, 0:2] = 0  # 8 of object 7's 12 pixels: IoU 8/12
    labels[:, 2:6] = 1  # 4 of 7 + all 12 of 9: IoU with 9 = 12/16
    assign, stats = label_segments(labels, truth, 0.5)
    assert assign == {0: 7, 1: 9}
    assert stats["ious"] == pytest.approx([8 / 12, 12 / 16])
    assert stats["over"] == 1 and stats["under"] == 1


def _toy_dataset(n_objects=6, views=4, size=16, seed=0):
    rng = np.random.default_rng(seed)
    crops, labels, heaps = [], [], []
    for g in range(n_objects):
        h, w = 3 + g % 4, 4 + g // 2
        for v in range(views):
            c = np.zeros((2, size, size), np.float32)
            r0, c0 = rng.integers(2, size - 9, size=2)
            c[0, r0:r0 + h, c0:c0 + w] = 1
            c[1, r0:r0 + h, c0:c0 + w] = rng.normal(0, 0.1, (h, w))
            crops.append(c)
            labels.append(g)
            heaps.append(v)
    split = np.array([0 if g < 4 else (1 if g == 4 else 2) for g in labels], np.int8)
    return T.CropDataset(np.stack(crops), np.array(labels), np.array(heaps), split, {})


TINY = replace(E.TrainConfig(), epochs=2, batch_objects=4,
               settings=E.EmbeddingSettings(crop_size=16, channels=(4, 8), embedding_dim=4, head_hidden=4))


def test_training_is_deterministic_for_a_seed():
    data = _toy_dataset()
    a, rec_a = T.train(data, TINY, progress=False)
    b, rec_b = T.train(data, TINY, progress=False)
    assert sorted(a) == sorted(b)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert rec_a["loss_per_epoch"] == rec_b["loss_per_epoch"] and rec_a["epsilon"] == rec_b["epsilon"]
    c, _ = T.train(data, replace(TINY, seed=1), progress=False)
    assert not all(np.array_equal(a[k], c[k]) for k in a)


def test_saved_weights_round_trip(tmp_path):
    data = _toy_dataset()
    arrays, record = T.train(data, TINY, progress=False)
    E.save_weights(tmp_path, arrays, record)
    emb = E.load_embedder(tmp_path)
    m = E.load_matcher(tmp_path)
    e = emb.embed(data.crops[:3])
    assert e.shape == (3, 4) and np.allclose(np.linalg.norm(e, axis=1), 1.0, atol=1e-5)
    assert m.epsilon == record["epsilon"] and m.k == TINY.k
    assert m.distance(np.zeros(4), np.zeros(4))[0, 0] == pytest.approx(record["distance_at_zero"])


def test_shipped_weights_load_and_embed_a_crop():
    d = E.weights_dir()
    assert (d / E.WEIGHTS_FILE).stat().st_size < 1_000_000
    record = json.loads((d / E.CONFIG_FILE).read_text())
    assert record["format"] == E.WEIGHTS_FORMAT and "held_out" in record["metrics"]
    emb, m = E.load_embedder(), E.load_matcher()
    obs = render([box_on_floor((0.06, 0.04, 0.03), (0.0, 0.0), yaw=0.4)])
    labels = segment_depth(obs)
    out = emb.embed_segments(prepare(obs).height, labels)
    assert list(out) == [0]
    e = out[0]
    assert e.shape == (emb.settings.embedding_dim,) and np.linalg.norm(e) == pytest.approx(1.0, abs=1e-5)
    assert np.array_equal(emb.embed_segments(prepare(obs).height, labels)[0], e)
    # an unchanged segment re-seen is the closest possible match, and matches
    assert m.distance(e, e)[0, 0] == pytest.approx(record["distance_at_zero"])
    assert m.matches(e[None], e[None]) == [[0]]


def test_importing_the_perception_does_not_import_torch():
    code = ("import sys, sfo_repro.perception, sfo_repro.perception.embedding, sfo_repro.policies; "
            "sfo_repro.perception.make_perception('estimated'); print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_command_refuses_to_overwrite(tmp_path, capsys):
    (tmp_path / E.CONFIG_FILE).write_text("{}")
    assert main(["train-embedding", "--out", str(tmp_path), "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err
    assert main(["train-embedding", "--out", str(tmp_path / "new"), "--objects", "5", "--quiet"]) == 2


def test_rendered_dataset_is_deterministic_and_split_by_object():
    cfg = replace(E.TrainConfig(), seed=4, n_objects=15, views_per_object=1)  # 2 heaps
    a = T.render_dataset(cfg, progress=False)
    b = T.render_dataset(cfg, progress=False)
    assert len(a.labels) > 0 and np.array_equal(a.crops, b.crops) and np.array_equal(a.labels, b.labels)
    assert a.crops.shape[1:] == (2, 48, 48)
    # every object lies in exactly one split; 15 objects -> 2 validation, 3 held-out (rounded)
    for g in np.unique(a.labels):
        assert len(set(a.split[a.labels == g].tolist())) == 1
    assert 0 < a.segmentation["mean_iou"] <= 1
    # the held-out objects are the dataset's split 2 (notebook 08 re-renders them)
    held = T.held_out_objects(cfg, 1929)
    assert len(held) == 3 and set(a.labels[a.split == 2].tolist()) <= set(held.tolist())
    assert not set(a.labels[a.split != 2].tolist()) & set(held.tolist())


def test_pinned_choices():
    s, c = E.EmbeddingSettings(), E.TrainConfig()
    assert (s.crop_size, s.height_scale, s.channels, s.embedding_dim, s.head_hidden) == (48, 0.05, (16, 32, 64), 16, 16)
    assert (c.k, c.max_false_match, c.n_objects, c.views_per_object, c.epochs, c.split) == (5, 0.02, 300, 8, 60, (0.1, 0.2))
    record = json.loads((E.weights_dir() / E.CONFIG_FILE).read_text())
    assert record["config"]["k"] == c.k and 0 < record["epsilon"] < 1


def test_evaluate_top1_top5_hand_computed():
    # 1-D embeddings: A at 0 and 0.3 with distractors between, B a close pair far away
    x = [0.0, 0.1, 0.2, 0.4, 0.5, 0.65, 0.3, 5.0, 5.1]
    labels = np.array([100, 1, 2, 3, 4, 5, 100, 200, 200])
    emb = np.stack([x, np.zeros(len(x))], axis=1)
    m = E.Matcher(np.ones((1, 2)), np.zeros(1), np.ones(1), 0.0, 0.5, 5)
    out = T.evaluate(emb, labels, np.arange(len(x)), m)
    # scored: the two A's (nearest is a distractor, but the other A is within 5) and the two B's (hit)
    assert out["top1"] == pytest.approx(0.5) and out["top5"] == pytest.approx(1.0)


def test_crop_segments_equals_one_crop_per_segment_bit_for_bit():
    rng = np.random.default_rng(5)
    s = E.EmbeddingSettings(crop_size=8, height_scale=0.01)
    for _ in range(10):
        H, W = rng.integers(3, 20, size=2)
        height = rng.random((H, W)) * 0.05
        height[rng.random((H, W)) < 0.1] = np.nan
        labels = np.where(rng.random((H, W)) < 0.7, rng.integers(0, 6, size=(H, W)), -1)
        labels[labels == 2] = -1  # ids with gaps
        ids, crops = E.crop_segments(height, labels, s)
        assert ids == sorted(int(i) for i in np.unique(labels) if i >= 0)
        want = np.stack([E.crop_segment(height, labels, i, s) for i in ids]) if ids else np.zeros((0, 2, 8, 8), np.float32)
        assert crops.dtype == np.float32 and np.array_equal(crops, want)
    assert E.crop_segments(np.zeros((4, 4)), np.full((4, 4), -1), s)[1].shape == (0, 2, 8, 8)


def test_fast_forward_equals_the_module_bit_for_bit():
    import torch

    emb = E.load_embedder()
    assert E._fast_convs(emb.net) is not None  # the fast path is the one taken
    obs = render([box_on_floor((0.06, 0.04, 0.03), (-0.05, 0.0), yaw=0.4), box_on_floor((0.04, 0.04, 0.05), (0.06, 0.03))])
    _, crops = E.crop_segments(prepare(obs).height, segment_depth(obs), emb.settings)
    rng = np.random.default_rng(0)
    noise = rng.normal(size=(5,) + crops.shape[1:]).astype(np.float32)
    for batch in (crops, crops[:1], noise, np.concatenate([crops, noise])):
        with torch.no_grad():
            want = emb.net(torch.from_numpy(batch)).numpy()
        assert np.array_equal(emb.embed(batch), want)


def test_train_config_reads_back_from_the_shipped_record():
    # the held-out objects of the shipped weights are found again from this config
    c = E.load_train_config()
    record = json.loads((E.weights_dir() / E.CONFIG_FILE).read_text())
    assert isinstance(c.split, tuple) and isinstance(c.settings.channels, tuple)
    assert dataclasses.asdict(c) == {**dataclasses.asdict(E.TrainConfig()), **{
        k: (tuple(v) if isinstance(v, list) else v) for k, v in record["config"].items() if k != "settings"},
        "settings": dataclasses.asdict(c.settings)}
    assert dataclasses.asdict(c.settings)["channels"] == tuple(record["config"]["settings"]["channels"])
