"""Estimated perception: Euclidean clustering recovers separated objects,
tracking keeps identities across a removal, and the cache policy masks a
re-seen object for the failed gripper only."""

import numpy as np
import pytest

from scenes import Cylinder, box_on_floor, render
from sfo_repro.perception import PERCEPTIONS, EstimatedPerception, make_perception
from sfo_repro.perception.embedding import Matcher
from sfo_repro.perception.estimated import SegmentFeatures, TrackingSettings, assign, match_cost
from sfo_repro.perception.segmentation import SegmentationSettings, cluster_points, segment_depth
from sfo_repro.planner import PlannerSettings, prepare
from sfo_repro.policies import CachePolicy, StepView
from sfo_repro.records import Feedback, Grasp

GRIPPERS = ("a", "b")

SEPARATED = [
    box_on_floor((0.06, 0.04, 0.03), (-0.08, 0.05), yaw=0.3),
    box_on_floor((0.05, 0.05, 0.02), (0.07, 0.06)),
    box_on_floor((0.08, 0.03, 0.04), (0.0, -0.06), yaw=-0.5),
    Cylinder((0.1, -0.05), 0.025, 0.05),
]


def _partition(labels, truth, on):
    """Set of frozensets of pixel indices, one per label (restricted to ``on``)."""
    flat = np.flatnonzero(on)
    lab = labels.reshape(-1)[flat]
    return {frozenset(flat[lab == v].tolist()) for v in np.unique(lab)}


def test_segmentation_recovers_separated_objects_exactly():
    obs = render(SEPARATED)
    labels = segment_depth(obs)
    obj = prepare(obs).object
    truth = np.where(obj, obs.segmentation, -1)
    assert set(np.unique(labels)) == {-1, 0, 1, 2, 3}
    assert np.array_equal(labels >= 0, obj)  # every object pixel is labelled, nothing else
    assert _partition(labels, truth, obj) == _partition(truth, truth, obj)
    # numbered in raster order of first pixels
    firsts = [np.flatnonzero(labels.reshape(-1) == v)[0] for v in range(4)]
    assert firsts == sorted(firsts)


def test_segmentation_reads_calibration_from_planner_settings():
    obs = render(SEPARATED)
    # a floor calibrated 2.2 cm higher hides the 2 cm box and shortens the others
    labels = segment_depth(obs, planner=PlannerSettings(floor_z=0.022))
    assert len(np.unique(labels[labels >= 0])) == 3
    assert not np.any((labels >= 0) & (obs.segmentation == 1))


def test_stacked_box_splits_by_depth_step_and_touching_boxes_merge():
    # a 2 cm step between a small box on a big one: two segments
    base = box_on_floor((0.10, 0.10, 0.02), (0.0, 0.0))
    top = box_on_floor((0.04, 0.04, 0.02), (0.0, 0.0))
    top = type(top)((0.0, 0.0, 0.03), top.size, top.rotation)
    obs = render([base, top])
    labels = segment_depth(obs)
    assert len(np.unique(labels[labels >= 0])) == 2
    # two equal boxes side by side, touching: one segment (Euclidean clustering's limit)
    obs = render([box_on_floor((0.04, 0.04, 0.03), (-0.02, 0.0)), box_on_floor((0.04, 0.04, 0.03), (0.02, 0.0))])
    labels = segment_depth(obs)
    assert len(np.unique(labels[labels >= 0])) == 1


def test_neighbour_threshold_is_metric():
    # a two-pixel ramp: points 5 mm apart join at d = 7 mm, split at d = 4 mm
    pts = np.zeros((1, 2, 3))
    pts[0, 1] = (0.003, 0.0, 0.004)
    on = np.ones((1, 2), bool)
    joined = cluster_points(pts, on, SegmentationSettings(neighbour_distance=0.007, min_pixels=1))
    split = cluster_points(pts, on, SegmentationSettings(neighbour_distance=0.004, min_pixels=1, absorb_passes=0))
    assert joined.tolist() == [[0, 0]] and split.tolist() == [[0, 1]]


def test_assignment_respects_gate():
    inf = np.inf
    cost = np.array([[1.0, inf], [inf, inf], [0.5, 2.0]])
    assert assign(cost) == [(0, 0), (2, 1)]
    assert assign(np.full((2, 2), inf)) == []


def test_match_cost_hand_computed():
    s = TrackingSettings()
    t = SegmentFeatures(np.array([0]), np.array([[0.0, 0.0, 0.0]]), np.array([1e-3]))
    g = SegmentFeatures(np.array([0, 1]), np.array([[0.01, 0.0, 0.0], [0.06, 0.0, 0.0]]), np.array([1.5e-3, 1e-3]))
    c = match_cost(t, g, s)
    assert c[0, 0] == pytest.approx(0.01 / 0.02 + 1.0)  # half the position scale + one size scale
    assert c[0, 1] == np.inf  # beyond the 5 cm gate


def test_tracking_keeps_identities_across_a_removal():
    perception = EstimatedPerception(embedder=None)
    first = perception.view(render(SEPARATED), (), GRIPPERS)
    def ids(view, slot):  # track ids over the object's pixels (its lowest 5 mm are floor to the planner)
        return set(np.unique(view.segments[(view.observation.segmentation == slot) & (view.segments >= 0)]).tolist())

    ids_before = {k: ids(first, k) for k in range(4)}
    assert all(len(v) == 1 for v in ids_before.values())
    # the box in slot 2 is picked; the others stay (the cylinder shifts 5 mm)
    moved = SEPARATED[:2] + [Cylinder((0.105, -0.05), 0.025, 0.05)]
    second = perception.view(render(moved), (), GRIPPERS)
    for slot in (0, 1):
        assert ids(second, slot) == ids_before[slot]
    assert ids(second, 2) == ids_before[3]
    assert second.identities == {i: i for i in np.unique(second.segments) if i >= 0}
    assert second.embeddings is None
    # a new object gets a new id, never a retired one
    third = perception.view(render(moved + [box_on_floor((0.04, 0.04, 0.015), (-0.1, -0.01))]), (), GRIPPERS)
    new_ids = ids(third, 3)
    assert len(new_ids) == 1 and new_ids.isdisjoint(set(range(4)))
    perception.reset()
    again = perception.view(render(SEPARATED), (), GRIPPERS)
    assert np.array_equal(again.segments, first.segments)


def test_a_scene_prepared_by_the_caller_gives_the_same_view():
    """The runner passes its planner scene to view(); a scene prepared with
    other settings is not used (the view prepares its own)."""
    obs = render(SEPARATED)
    plain = EstimatedPerception(embedder=None).view(obs, (), GRIPPERS)
    shared = EstimatedPerception(embedder=None).view(obs, (), GRIPPERS, scene=prepare(obs))
    np.testing.assert_array_equal(plain.segments, shared.segments)
    assert plain.identities == shared.identities
    other = prepare(obs, PlannerSettings(object_threshold=0.03))
    mismatched = EstimatedPerception(embedder=None).view(obs, (), GRIPPERS, scene=other)
    np.testing.assert_array_equal(plain.segments, mismatched.segments)


def test_registry_and_lazy_torch():
    import sys

    assert PERCEPTIONS == ("oracle", "estimated")
    p = make_perception("estimated")
    assert isinstance(p, EstimatedPerception) and p.name == "estimated"
    if "torch" not in sys.modules:  # constructing it must not import torch
        make_perception("estimated")
        assert "torch" not in sys.modules


# ----------------------------------------------------------------- cache policy


def _toy_matcher(epsilon=0.5):
    """Distance = sigmoid(20 * (sum |diff| - 0.5)): same object below ~0.5 L1."""
    D = 3
    w1 = np.full((1, D), np.log(np.expm1(1.0)))  # softplus -> 1
    # softplus(L1 + 10) ~ L1 + 10 (to 5e-5), so logit ~ 20 (L1 + 10) - 210 = 20 (L1 - 0.5)
    return Matcher(w1=w1, b1=np.array([10.0]), w2=np.array([np.log(np.expm1(20.0))]), b2=-210.0, epsilon=epsilon, k=5)


def _emb_view(embs, seg_layout):
    H, W = 20, 30
    seg = np.full((H, W), -1)
    for sid, (r, c) in seg_layout.items():
        seg[r:r + 5, c:c + 5] = sid
    rows, cols = np.indices((H, W))
    pts = np.stack([cols * 0.005, -rows * 0.005, np.full((H, W), 0.02)], axis=-1)
    return StepView(None, seg, pts, {s: s for s in seg_layout}, GRIPPERS,
                    embeddings={s: np.asarray(e, np.float32) for s, e in embs.items()})


def _grasp(view, gripper, segment):
    r, c = np.argwhere(view.segments == segment)[0]
    return Grasp(gripper, tuple(view.world_points[r, c]), (0.0, 0.0, -1.0), 0.9, (int(r), int(c)), segment=segment)


def test_toy_matcher_distance():
    m = _toy_matcher()
    d = m.distance(np.zeros(3), np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [1.0, 0.0, 0.0]]))[0]
    assert d[0] < d[1] < 0.5 < d[2]
    assert m.matches(np.zeros((1, 3)), np.array([[1.0, 0, 0], [0.1, 0, 0]])) == [[1]]


def test_cache_masks_reseen_object_for_failed_gripper_only():
    pol = CachePolicy(matcher=_toy_matcher())
    x, y, z = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]
    view = _emb_view({0: x, 1: y}, {0: (2, 2), 1: (10, 20)})
    pol.update(Feedback(_grasp(view, "a", 0), False, view))
    # next heap state: the object is re-seen under a new segment id, slightly changed, elsewhere
    later = _emb_view({5: [0.95, 0.05, 0.0], 6: y, 7: z}, {5: (12, 2), 6: (10, 20), 7: (2, 20)})
    m = pol.masks(later)
    assert set(m) == {"a"}
    assert np.array_equal(m["a"], later.segments == 5)
    # a pick of that object by the other gripper empties the cache
    pol.update(Feedback(_grasp(later, "b", 5), True, later))
    assert pol.masks(later) == {} and pol.cache == []


def test_cache_persists_across_heaps_only_when_asked():
    x = [1.0, 0.0, 0.0]
    view = _emb_view({0: x}, {0: (2, 2)})
    for persist, expect in ((False, set()), (True, {"b"})):
        pol = CachePolicy(persist=persist, matcher=_toy_matcher())
        pol.update(Feedback(_grasp(view, "b", 0), False, view))
        pol.reset()
        assert set(pol.masks(_emb_view({3: x}, {3: (10, 10)}))) == expect


def test_cache_without_embeddings_keeps_identity_rule():
    # embeddings None (oracle): identity-keyed, the matcher is never touched
    pol = CachePolicy(matcher="unused")
    view = _emb_view({}, {0: (2, 2), 1: (10, 20)})
    view = StepView(None, view.segments, view.world_points, {0: 100, 1: 101}, GRIPPERS)
    pol.update(Feedback(_grasp(view, "a", 1), False, view))
    assert pol.state() == {"masked": {"a": [101]}}
    assert np.array_equal(pol.masks(view)["a"], view.segments == 1)


def test_pinned_choices():
    from sfo_repro.perception.estimated import TrackingSettings as T
    from sfo_repro.perception.segmentation import SegmentationSettings as S

    assert (S().neighbour_distance, S().min_pixels, S().absorb_passes) == (0.007, 10, 3)
    t = T()
    assert (t.position_scale, t.embedding_scale, t.gate_distance, t.gate_cost, t.max_missed) == (0.02, 0.5, 0.05, 4.0, 2)
    assert t.size_scale == pytest.approx(np.log(1.5))


def test_sfo_environments_share_their_heaps_so_both_stands_for_them():
    """Notebook 08 scores segmentation on ``both``'s heaps for type and
    placement too: heap i has the same objects and settled poses in all three
    (the coding changes only hidden outcomes)."""
    from sfo_repro.objects.sets import load_object_set
    from sfo_repro.report.perception import SEGMENTATION_ENVS
    from sfo_repro.run import RunConfig, make_heap
    from sfo_repro.sim import Simulator

    assert SEGMENTATION_ENVS == ("both", "egad", "physical")
    objects = load_object_set("sfo")
    with Simulator() as sim:
        heaps = [make_heap(sim, RunConfig(env, seed=0), 0, objects) for env in ("type", "placement", "both")]
    for h in heaps[1:]:
        assert h.object_ids == heaps[0].object_ids
        assert np.array_equal(np.asarray(h.poses[0][0]), np.asarray(heaps[0].poses[0][0]))
        assert all(np.allclose(np.asarray(a[0]), np.asarray(b[0])) for a, b in zip(h.poses, heaps[0].poses))


def _absorb_whole_image(labels, points, object_mask, passes):
    """The specification of fragment absorption: whole-image passes (the
    original implementation, kept here to pin the fast one to it)."""
    labels = labels.copy()
    H, W = labels.shape
    for _ in range(passes):
        todo = object_mask & (labels < 0)
        if not todo.any():
            break
        best_d = np.full((H, W), np.inf)
        best_l = np.full((H, W), -1, np.int64)
        for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0)):
            nl = np.full((H, W), -1, np.int64)
            npt = np.full((H, W, 3), np.nan)
            src = np.s_[max(dr, 0):H + min(dr, 0), max(dc, 0):W + min(dc, 0)]
            dst = np.s_[max(-dr, 0):H + min(-dr, 0), max(-dc, 0):W + min(-dc, 0)]
            nl[dst] = labels[src]
            npt[dst] = points[src]
            with np.errstate(invalid="ignore"):
                d = np.sqrt(np.sum((points - npt) ** 2, axis=-1))
            better = todo & (nl >= 0) & (d < best_d)
            best_d[better] = d[better]
            best_l[better] = nl[better]
        grow = todo & (best_l >= 0)
        if not grow.any():
            break
        labels[grow] = best_l[grow]
    return labels


def test_fragment_absorption_equals_whole_image_passes():
    from sfo_repro.perception.segmentation import _absorb_fragments

    rng = np.random.default_rng(3)
    for trial in range(20):
        H, W = rng.integers(1, 14, size=2)
        # coarse integer coordinates make equal distances (ties by direction order) common
        points = rng.integers(0, 3, size=(H, W, 3)).astype(np.float64) * 0.002
        points[rng.random((H, W)) < 0.1] = np.nan
        mask = rng.random((H, W)) < 0.8
        labels = np.where(mask & (rng.random((H, W)) < 0.4), rng.integers(0, 4, size=(H, W)), -1)
        for passes in (0, 1, 3, 10):
            assert np.array_equal(_absorb_fragments(labels, points, mask, passes),
                                  _absorb_whole_image(labels, points, mask, passes)), (trial, passes)


def test_segmentation_of_a_rendered_heap_equals_whole_image_absorption():
    scene = prepare(render(SEPARATED + [box_on_floor((0.03, 0.03, 0.06), (-0.1, -0.08), yaw=0.8)]))
    raw = cluster_points(scene.points, scene.object, SegmentationSettings(absorb_passes=0))
    fast = cluster_points(scene.points, scene.object)
    assert np.array_equal(fast, _absorb_whole_image(raw, scene.points, scene.object, SegmentationSettings().absorb_passes))
