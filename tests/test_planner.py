import dataclasses

import numpy as np
import pytest

from scenes import box_on_floor, render
from sfo_repro.grippers import ParallelJaw, SuctionGripper
from sfo_repro.planner import PlannerSettings, plan, plan_grasps, prepare
from sfo_repro.planner.cem import CemSettings, cross_entropy, fit_mixture, sample_mixture
from sfo_repro.planner.core import segment_stats
from sfo_repro.planner.suction import evaluate_suction

CUP = SuctionGripper("cup")
JAW = ParallelJaw("jaw")  # 50 mm opening, friction 0.5
BOTH = (CUP, JAW)
PIXEL = 0.5 / 166.7  # metres per pixel on the floor


def rng(seed=0):
    return np.random.default_rng(seed)


@pytest.fixture(scope="module")
def narrow_box():
    """3 x 8 x 4 cm box at the origin (narrow along world x)."""
    return render([box_on_floor((0.03, 0.08, 0.04))])


def all_grasps(result):
    return [g for gs in result.values() for g in gs]


# --- suction ---------------------------------------------------------------------------------


def test_best_suction_is_top_face_centre_straight_down(narrow_box):
    best = plan_grasps(narrow_box, [CUP], rng())["cup"][0]
    x, y, z = best.position
    assert np.hypot(x, y) < 0.004  # within ~1 pixel of the face centre
    assert z == pytest.approx(0.04, abs=1e-4)
    assert np.degrees(np.arccos(-best.approach[2])) < 2.0
    assert 0.9 < best.quality <= 1.0


def test_no_suction_on_floor_and_no_disc_over_an_edge():
    obs = render([box_on_floor((0.06, 0.05, 0.03), xy=(0.05, -0.03))])
    grasps = plan_grasps(obs, [CUP], rng(1))["cup"]
    assert len(grasps) >= 3
    r = CUP.cup_diameter / 2
    for g in grasps:
        x, y, z = g.position
        assert z == pytest.approx(0.03, abs=1e-4)  # the top face, never the floor
        # the whole cup footprint lies on the top face (one pixel of slack for the sampling)
        assert abs(x - 0.05) <= 0.03 - r + PIXEL
        assert abs(y + 0.03) <= 0.025 - r + PIXEL


def test_suction_disc_over_an_edge_is_rejected_even_where_the_floor_is_occluded():
    # box far right: the floor just beyond its +x edge is hidden from the camera
    obs = render([box_on_floor((0.06, 0.06, 0.05), xy=(0.14, 0.0))])
    scene = prepare(obs)
    stats = segment_stats(scene, None)
    P = scene.points
    top = scene.object & (P[..., 2] > 0.049)
    rows, cols = np.nonzero(top)
    row = int(np.median(rows))
    inner = cols.max() - 1  # 2 pixels (about 5 mm) inside the far +x edge
    centre = int(np.median(cols))
    q = evaluate_suction(scene, stats, CUP, np.array([[row, inner], [row, cols.min() + 1], [row, centre]])).quality
    assert q[0] == 0.0 and q[1] == 0.0
    assert q[2] > 0.5


def test_tilted_surface_scores_lower_than_flat():
    analytic = PlannerSettings(ranking="analytic")  # the formula's own factors
    flat = plan_grasps(render([box_on_floor((0.06, 0.06, 0.03))]), [CUP], rng(), settings=analytic)["cup"][0]
    tilted = plan_grasps(render([box_on_floor((0.06, 0.06, 0.03), tilt=np.radians(20))]), [CUP], rng(),
                         settings=analytic)["cup"][0]
    angle = np.degrees(np.arccos(-tilted.approach[2]))
    assert angle == pytest.approx(20.0, abs=1.0)
    # the approach-angle factor alone caps the tilted face at 1 - 20/45
    assert tilted.quality <= 1 - 19.0 / 45 + 1e-9
    assert tilted.quality < flat.quality


# --- parallel jaw ----------------------------------------------------------------------------


def test_jaw_closes_across_the_narrow_side(narrow_box):
    grasps = plan_grasps(narrow_box, [JAW], rng())["jaw"]
    assert grasps
    best = grasps[0]
    assert abs(best.axis[0]) > np.cos(np.radians(3))
    assert best.axis[2] == 0.0 and best.approach == (0.0, 0.0, -1.0)
    assert best.width == pytest.approx(0.03, abs=1.5 * PIXEL)
    # mid-height of a 4 cm box: 0.04 - clip(0.5 * 0.04, 0.015, 0.03)
    assert best.position[2] == pytest.approx(0.02, abs=1e-4)
    assert np.hypot(*best.position[:2]) < 2.5 * PIXEL  # near the centre (the centroid term), within 2.5 px
    for g in grasps:  # closing along the 8 cm side never fits a 5 cm jaw
        assert abs(g.axis[0]) >= np.cos(np.arctan(JAW.friction)) - 1e-9
        assert g.width + 2 * 0.004 <= JAW.max_opening


def test_jaw_axis_follows_a_rotated_box():
    yaw = np.radians(30)
    grasps = plan_grasps(render([box_on_floor((0.03, 0.08, 0.04), yaw=yaw)]), [JAW], rng())["jaw"]
    narrow = np.array([np.cos(yaw), np.sin(yaw)])
    # within 10 deg of the box's narrow side (the unrotated axis is 30 deg off, the long side 90 deg);
    # the exact angle comes from the cross-entropy search and differs by a few degrees between CPUs
    assert abs(np.dot(grasps[0].axis[:2], narrow)) > np.cos(np.radians(10))


def test_thin_object_grasp_height_respects_floor_margin():
    best = plan_grasps(render([box_on_floor((0.03, 0.08, 0.012))]), [JAW], rng())["jaw"][0]
    # 0.012 - 0.015 < 0.005: the fingertips stop at the floor margin
    assert best.position[2] == pytest.approx(0.005, abs=1e-4)


def test_no_jaw_grasp_on_a_box_wider_than_the_opening():
    obs = render([box_on_floor((0.06, 0.07, 0.04))])
    out = plan_grasps(obs, BOTH, rng())
    assert out["jaw"] == []
    assert out["cup"]  # the planner did see the box


@pytest.mark.parametrize("gap, graspable", [(0.0, False), (0.006, False), (0.03, True)])
def test_neighbour_box_blocks_the_fingers(gap, graspable):
    # B sits on A's +x side, as tall as A and too big to grasp itself
    a = box_on_floor((0.03, 0.08, 0.04))
    b = box_on_floor((0.06, 0.08, 0.04), xy=(0.015 + gap + 0.03, 0.0))
    grasps = plan_grasps(render([a, b]), [JAW], rng())["jaw"]
    assert bool(grasps) == graspable
    for g in grasps:
        assert abs(g.position[0]) < 0.01  # on A


def test_lower_neighbour_lets_the_fingers_pass():
    a = box_on_floor((0.03, 0.08, 0.04))
    b = box_on_floor((0.06, 0.08, 0.012), xy=(0.045, 0.0))  # touching, but below the 2 cm grasp height
    grasps = plan_grasps(render([a, b]), [JAW], rng())["jaw"]
    assert grasps and abs(grasps[0].position[0]) < 0.01


# --- masks -----------------------------------------------------------------------------------


def random_mask(g, shape):
    coarse = g.random((shape[0] // 8 + 1, shape[1] // 8 + 1)) < 0.5
    return np.kron(coarse, np.ones((8, 8), bool))[: shape[0], : shape[1]]


def test_masked_pixels_are_never_returned(heap):
    scene = prepare(heap)
    shape = heap.depth.shape
    seen = 0
    for seed in range(12):
        g = rng(100 + seed)
        masks = {"cup": random_mask(g, shape), "jaw": random_mask(g, shape)}
        out = plan(scene, BOTH, g, masks=masks)
        for name, grasps in out.items():
            for grasp in grasps:
                assert not masks[name][grasp.pixel]
                seen += 1
    assert seen > 50


def test_mask_over_every_object_pixel_leaves_nothing(heap):
    scene = prepare(heap)
    out = plan(scene, BOTH, rng(), masks={"cup": scene.object, "jaw": scene.object.copy()})
    assert out == {"cup": [], "jaw": []}


def test_masks_are_per_gripper(heap):
    scene = prepare(heap)
    order = (JAW, CUP)  # the jaw draws from the generator first
    free = plan(scene, order, rng(3))
    masked = plan(scene, order, rng(3), masks={"cup": scene.object})
    assert masked["cup"] == []
    assert masked["jaw"] == free["jaw"] and free["jaw"]


def test_bad_masks_are_refused(narrow_box):
    with pytest.raises(ValueError):
        plan_grasps(narrow_box, BOTH, rng(), masks={"cup": np.zeros((3, 3), bool)})
    with pytest.raises(ValueError):
        plan_grasps(narrow_box, BOTH, rng(), masks={"nobody": np.zeros(narrow_box.depth.shape, bool)})


# --- general ---------------------------------------------------------------------------------


def test_empty_bin_gives_empty_lists():
    assert plan_grasps(render([]), BOTH, rng()) == {"cup": [], "jaw": []}


def test_qualities_ranking_count_and_spacing(heap):
    settings = PlannerSettings()
    out = plan_grasps(heap, BOTH, rng())
    for name, grasps in out.items():
        assert 0 < len(grasps) <= settings.max_candidates
        q = [g.quality for g in grasps]
        assert all(0.0 < v <= 1.0 for v in q)
        assert q == sorted(q, reverse=True)
        px = np.array([g.pixel for g in grasps], float)
        d = np.hypot(*(px[:, None, :] - px[None, :, :]).transpose(2, 0, 1))
        assert (d[np.triu_indices(len(px), 1)] > settings.dedup_radius).all()
        for g in grasps:
            assert g.gripper == name
            assert np.linalg.norm(g.approach) == pytest.approx(1.0)


def test_planning_is_deterministic_per_call_as_gqcnn(heap):
    # Dex-Net 4.0's deterministic policies: one image gives one ranking, whatever the
    # attempt's generator (it is not read, nor consumed)
    g = rng(8)
    state = g.bit_generator.state
    a = plan_grasps(heap, BOTH, rng(7))
    assert plan_grasps(heap, BOTH, g) == a and plan_grasps(heap, BOTH, None) == a
    assert g.bit_generator.state == state
    # another fixed seed is another (fixed) ranking
    assert plan_grasps(heap, BOTH, None, settings=PlannerSettings(seed=1)) != a


def test_nondeterministic_planning_draws_per_gripper_streams(heap):
    s = PlannerSettings(deterministic=False)
    a = plan_grasps(heap, BOTH, rng(7), settings=s)
    assert plan_grasps(heap, BOTH, rng(7), settings=s) == a
    assert plan_grasps(heap, BOTH, rng(8), settings=s) != a
    # the parent generator's own stream is untouched (the tie coin draws from it next)
    g, ref = rng(7), rng(7)
    plan_grasps(heap, BOTH, g, settings=s)
    assert g.random() == ref.random()
    # each gripper its own stream: the first gripper's candidates do not depend on the others
    first = BOTH[0].name
    assert plan_grasps(heap, BOTH[:1], rng(7), settings=s)[first] == a[first]
    with pytest.raises(ValueError):
        plan_grasps(heap, BOTH, None, settings=s)


def test_identical_grippers_get_identical_candidates(heap):
    # two cups that differ only by name, unmasked: the same grasps (their tie is the policy's coin)
    a, b = SuctionGripper("suction_a"), SuctionGripper("suction_b")
    out = plan(prepare(heap), (a, b), None)
    assert out["suction_a"] and [dataclasses.replace(g, gripper="suction_b") for g in out["suction_a"]] == out["suction_b"]


def test_prepare_then_plan_equals_one_call(heap):
    assert plan(prepare(heap), BOTH, rng(4)) == plan_grasps(heap, BOTH, rng(4))


def test_planner_ignores_ground_truth_segmentation(heap):
    blind = dataclasses.replace(heap, segmentation=None)
    assert plan_grasps(blind, BOTH, rng(2)) == plan_grasps(heap, BOTH, rng(2))


def test_segment_ids_are_copied(heap):
    segments = np.where(heap.segmentation >= 0, heap.segmentation + 40, -1)
    out = plan_grasps(heap, BOTH, rng(), segments=segments)
    grasps = all_grasps(out)
    assert grasps
    for g in grasps:
        sid = segments[g.pixel]
        assert g.segment == (int(sid) if sid >= 0 else None)
    assert any(g.segment is not None for g in grasps)


def test_default_segments_are_connected_components():
    obs = render([box_on_floor((0.05, 0.05, 0.03), xy=(-0.08, 0.0)), box_on_floor((0.05, 0.05, 0.03), xy=(0.08, 0.0))])
    grasps = plan_grasps(obs, [CUP], rng())["cup"]
    by_side = {int(np.sign(g.position[0])): g.segment for g in grasps}
    assert set(by_side) == {-1, 1}
    assert {by_side[-1], by_side[1]} == {0, 1}
    for g in grasps:
        assert g.segment == by_side[int(np.sign(g.position[0]))]


def test_unlabelled_object_pixels_report_no_segment(narrow_box):
    segments = np.full(narrow_box.depth.shape, -1)
    grasps = all_grasps(plan_grasps(narrow_box, BOTH, rng(), segments=segments))
    assert grasps and all(g.segment is None for g in grasps)


# --- cross-entropy ---------------------------------------------------------------------------


def test_mixture_fit_recovers_two_clusters():
    g = rng(0)
    x = np.concatenate([g.normal([0, 0], 0.5, (200, 2)), g.normal([20, 5], 0.5, (200, 2))])
    mix = fit_mixture(x, 2, np.array([1e-3, 1e-3]), rng(1))
    means = mix.means[np.argsort(mix.means[:, 0])]
    assert np.allclose(means, [[0, 0], [20, 5]], atol=0.2)
    assert np.allclose(mix.weights, 0.5, atol=0.05)


def test_mixture_of_one_point_has_the_covariance_floor():
    mix = fit_mixture(np.array([[3.0, 4.0]]), 3, np.array([2.0, 0.5]), rng())
    assert mix.means.shape == (1, 2)
    assert np.allclose(mix.covariances[0], np.diag([2.0, 0.5]))
    draws = sample_mixture(mix, 4000, rng())
    assert np.allclose(draws.var(axis=0), [2.0, 0.5], rtol=0.1)


@pytest.mark.parametrize("D", [2, 3, 4])
def test_log_density_equals_the_textbook_formula(D):
    # the 2-D closed form and the LAPACK path against the definition, component by component
    from sfo_repro.planner.cem import _log_gauss

    g = rng(D)
    x = g.normal(0, 30, (40, D))
    means = g.normal(0, 30, (3, D))
    A = g.normal(0, 2, (3, D, D))
    covs = A @ A.transpose(0, 2, 1) + np.eye(D)
    got = _log_gauss(x, means, covs)
    assert got.shape == (3, 40)
    for k in range(3):
        d = x - means[k]
        maha = np.sum(d @ np.linalg.inv(covs[k]) * d, axis=1)
        want = -0.5 * (maha + np.log(np.linalg.det(covs[k])) + D * np.log(2 * np.pi))
        assert np.allclose(got[k], want, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("D", [2, 4])
def test_mixture_fit_is_deterministic_and_a_valid_mixture(D):
    x = rng(7).normal(0, 5, (63, D))
    floor = np.full(D, 0.5)
    a, b = fit_mixture(x, 3, floor, rng(2)), fit_mixture(x, 3, floor, rng(2))
    for name in ("weights", "means", "covariances"):
        assert np.array_equal(getattr(a, name), getattr(b, name))
    assert a.weights.sum() == pytest.approx(1.0, abs=1e-12) and (a.weights > 0).all()
    assert np.allclose(a.covariances, a.covariances.transpose(0, 2, 1), atol=1e-12)
    # every component keeps at least the floor: covariance - floor is positive semi-definite
    assert (np.linalg.eigvalsh(a.covariances - np.diag(floor)) > -1e-9).all()


def test_cross_entropy_concentrates_on_the_optimum():
    target = np.array([30.0, -10.0])

    def score(x):
        return np.exp(-np.sum((x - target) ** 2, axis=1) / 50.0)

    seeds = rng(0).uniform(-50, 50, (250, 2))
    settings = CemSettings()
    x, q = cross_entropy(seeds, score, np.array([0.5, 0.5]), rng(1), settings)
    assert len(x) == settings.n_seed_samples + settings.n_iterations * settings.n_gmm_samples
    last = x[-settings.n_gmm_samples:]
    assert np.linalg.norm(np.median(last, axis=0) - target) < 3.0
    x2, q2 = cross_entropy(seeds, score, np.array([0.5, 0.5]), rng(1), settings)
    assert np.array_equal(x, x2) and np.array_equal(q, q2)


def test_suction_centroid_term_matches_hand_value():
    # flat 8 x 8 cm face at the origin: RMS radius a / sqrt(6), size k = 2 times that
    obs = render([box_on_floor((0.08, 0.08, 0.02))])
    scene = prepare(obs)
    stats = segment_stats(scene, None)
    row, col = 59, 79 + 10
    q = evaluate_suction(scene, stats, CUP, np.array([[row, col]])).quality[0]
    x, y = scene.points[row, col, :2]
    expected = 1 - np.hypot(x, y) / (2 * 0.08 / np.sqrt(6))
    assert q == pytest.approx(expected, abs=0.03)


@pytest.mark.parametrize("step, worst", [(0.005, 0.25), (0.010, 0.01)])
def test_suction_across_a_step_loses_planarity(step, worst):
    # two touching boxes, one `step` taller: the cup straddling the seam is not flat
    low = box_on_floor((0.06, 0.08, 0.030), xy=(-0.03, 0.0))
    high = box_on_floor((0.06, 0.08, 0.030 + step), xy=(0.03, 0.0))
    scene = prepare(render([low, high]))
    stats = segment_stats(scene, None)
    ev = evaluate_suction(scene, stats, CUP, np.array([[59, 80], [59, 68]]))
    assert ev.rms[0] > step / 6 and ev.quality[0] < worst
    # away from the seam: flat, vertical, only the centroid term (the two boxes are one
    # connected component centred on the seam) lowers the score
    assert ev.rms[1] < 1e-4 and ev.angle[1] < 1e-3 and ev.quality[1] > 0.5


# --- shared analytic checks on the observed surface -------------------------------------------


def test_suction_rejects_an_observed_ring_stretched_past_the_seal_tolerance():
    # a 3 mm step under the cup: the old factors (planarity, angle) pass it, the seal does not
    low = box_on_floor((0.06, 0.08, 0.030), xy=(-0.03, 0.0))
    high = box_on_floor((0.06, 0.08, 0.033), xy=(0.03, 0.0))
    scene = prepare(render([low, high]))
    stats = segment_stats(scene, None)
    ev = evaluate_suction(scene, stats, CUP, np.array([[59, 80], [59, 68]]))
    assert ev.rms[0] < PlannerSettings().suction.planarity_scale  # planarity alone would accept
    assert ev.stretch[0] > CUP.seal_tolerance and ev.quality[0] == 0.0
    # on the flat face the projected ring is unstretched and the seal factor ~1
    assert ev.stretch[1] < 1e-3 and ev.quality[1] > 0.5


def test_suction_seal_margin_lowers_quality_on_a_tilted_face():
    # a face tilted 20 deg: the fitted approach is normal to it, so the ring seals
    obs = render([box_on_floor((0.08, 0.08, 0.03), tilt=np.radians(20.0))])
    scene = prepare(obs)
    stats = segment_stats(scene, None)
    ev = evaluate_suction(scene, stats, CUP, np.array([[59, 79]]))
    assert ev.stretch[0] < 0.2 * CUP.seal_tolerance and ev.quality[0] > 0


def _palm_scene(tower_top):
    # a 40 mm wide, 20 mm tall base with an 8 mm square tower standing on it at x = +10 mm
    base = box_on_floor((0.040, 0.08, 0.020))
    tower = box_on_floor((0.008, 0.008, tower_top - 0.020), xy=(0.010, 0.0))
    tower = dataclasses.replace(tower, centre=(0.010, 0.0, 0.020 + (tower_top - 0.020) / 2))
    return prepare(render([base, tower]))


def _eval_at(scene, x, y):
    from sfo_repro.planner.jaw import evaluate_jaw

    col = scene.intrinsics.cx + x * scene.intrinsics.fx / 0.48
    row = scene.intrinsics.cy - y * scene.intrinsics.fy / 0.48
    stats = segment_stats(scene, None)
    # phi = 0: closing along image columns = world x, across the base
    return evaluate_jaw(scene, stats, scene.object, JAW, np.array([[row, col]]), np.array([0.0]))


def test_jaw_is_raised_until_the_palm_clears_a_taller_part_between_the_contacts():
    scene = _palm_scene(tower_top=0.035)
    ev = _eval_at(scene, -0.010, 0.0)
    assert ev.quality[0] > 0
    z_g = ev.position[0, 2]
    margin = PlannerSettings().jaw.palm_margin
    # the rule alone gives 20 - 15 = 5 mm; the palm (finger_depth above) needs 35 - 27 = 8 mm
    assert z_g == pytest.approx(0.035 - (JAW.finger_depth - margin), abs=1e-6)
    assert ev.width[0] == pytest.approx(0.040, abs=1.5 * PIXEL)  # still squeezing the base


def test_jaw_is_rejected_when_the_raised_grasp_would_miss_its_centre():
    scene = _palm_scene(tower_top=0.080)
    assert _eval_at(scene, -0.010, 0.0).quality[0] == 0.0


# --- calibration of the jaw model (conservative friction, robust quality) --------------------


def _jaw_at_centre(obs, gripper, settings):
    from sfo_repro.planner import JawSettings  # noqa: F401  (settings is a JawSettings)
    from sfo_repro.planner.jaw import evaluate_jaw

    scene = prepare(obs)
    stats = segment_stats(scene, None)
    centre = np.array([[scene.intrinsics.cy, scene.intrinsics.cx]])
    return evaluate_jaw(scene, stats, scene.object, gripper, centre, np.array([0.0]), settings)


def test_jaw_planner_assumes_object_friction_0_5():
    from sfo_repro.planner import JawSettings

    assert JawSettings().assumed_object_friction == 0.5
    # a box turned 20 deg: the contacts are observed at 26.57 deg (the outline's pixel staircase),
    # the edge of a 0.5 cone; grippy 0.8 pads do not widen the cone the planner trusts
    obs = render([box_on_floor((0.03, 0.08, 0.04), yaw=np.radians(20.0))])
    grippy = ParallelJaw("grippy", friction=0.8)
    ev = _jaw_at_centre(obs, grippy, JawSettings())
    assert np.degrees(ev.angle[0]) == pytest.approx(np.degrees(np.arctan(0.5)), abs=0.01)
    assert ev.quality[0] == pytest.approx(0.0, abs=1e-9)
    trusting = _jaw_at_centre(obs, grippy, JawSettings(assumed_object_friction=1.0))
    stickier = _jaw_at_centre(obs, ParallelJaw("sticky", friction=1.0), JawSettings(assumed_object_friction=1.0))
    assert trusting.quality[0] > 0.25
    # only the cone changed: q_fc = 1 - angle / arctan(mu), the other factors are equal
    a = ev.angle[0]
    ratio = (1 - a / np.arctan(1.0)) / (1 - a / np.arctan(0.8))
    assert stickier.quality[0] / trusting.quality[0] == pytest.approx(ratio, rel=1e-9)


def test_jaw_contact_beside_the_centre_keeps_its_observed_slope():
    from sfo_repro.planner import JawSettings
    from sfo_repro.planner.jaw import evaluate_jaw

    # a slab tilted 55 deg about world x: its top is a steep slope the camera resolves. A grasp
    # centred on the slope with the palm forcing the grasp height up to the centre puts the lower
    # contact next to the centre; its tilt must count (it used to read as a vertical wall)
    obs = render([box_on_floor((0.03, 0.10, 0.01), tilt=np.radians(55.0))])
    scene = prepare(obs)
    stats = segment_stats(scene, None)
    rows, cols = np.nonzero(scene.object)
    col = float(np.median(cols))
    qs = []
    for row in range(rows.min() + 2, rows.max() - 1):
        ev = evaluate_jaw(scene, stats, scene.object, JAW, np.array([[row, col]]), np.array([np.pi / 2]), JawSettings())
        qs.append((ev.quality[0], ev.angle[0]))
    # closing up the slope: a 55 deg face leans 35 deg from the closing line, outside the 26.6 deg cone
    assert all(q == 0.0 for q, _ in qs)


def test_robust_jaw_quality_reranks_and_keeps_every_candidate(narrow_box):
    from sfo_repro.planner import JawSettings

    assert JawSettings().robust_samples == 8 and JawSettings().robust_pool == 40
    assert JawSettings().robust_position_std == 0.002
    assert JawSettings().robust_angle_std == pytest.approx(np.radians(2.0))
    nominal = plan_grasps(narrow_box, [JAW], rng(), settings=PlannerSettings(jaw=JawSettings(robust_samples=0)))["jaw"]
    robust = plan_grasps(narrow_box, [JAW], rng())["jaw"]
    assert nominal and robust
    # a 2 deg turn costs the friction factor: the robust best lies below the nominal best
    assert robust[0].quality < nominal[0].quality
    assert all(0 < g.quality <= 1 for g in robust)
    assert [g.quality for g in robust] == sorted((g.quality for g in robust), reverse=True)
    # same seed, same result
    again = plan_grasps(narrow_box, [JAW], rng())["jaw"]
    assert [g.position for g in again] == [g.position for g in robust]


# --- pinned behaviour and the speed-ups' invariants ------------------------------------------


def test_candidates_find_both_objects(box_and_cylinder):
    # properties, not one CPU's values (a pinned list failed on other CPUs): both grippers find
    # grasps on both objects of the scene, ranked best first, on top surfaces
    out = plan(prepare(box_and_cylinder), BOTH, None)
    for name in ("cup", "jaw"):
        grasps = out[name]
        assert grasps, name
        q = [g.quality for g in grasps]
        assert q == sorted(q, reverse=True) and all(0 < v <= 1 for v in q)
    assert {g.segment for g in out["cup"]} == {0, 1}
    assert out["cup"][0].quality > 0.8  # a flat top near its centroid: high probability


def test_suction_evaluation_is_per_pixel(heap):
    # the planner evaluates each pixel once per scene and reuses the row: that is exact
    # only if a pixel's row does not depend on the batch it is evaluated in
    scene = prepare(heap)
    stats = segment_stats(scene, None)
    pixels = np.argwhere(scene.object)[::7]
    full = evaluate_suction(scene, stats, CUP, pixels)
    part = evaluate_suction(scene, stats, CUP, pixels[::-3])
    for name in ("quality", "pixel", "position", "approach", "rms", "angle", "stretch"):
        assert np.array_equal(getattr(full, name)[::-3], getattr(part, name), equal_nan=True), name
    assert (full.quality > 0).sum() > 10
    # the padded-map indexing (every pixel on the image) and the clamped one (used when a
    # pixel is not) agree, at the image border too
    H, W = scene.shape
    edge = np.array([[0, 0], [H - 1, W - 1], [0, W // 2], [H // 2, 0], [H - 1, 3], [2, W - 1]])
    pixels = np.concatenate([pixels, edge])
    padded = evaluate_suction(scene, stats, CUP, pixels)
    clamped = evaluate_suction(scene, stats, CUP, np.concatenate([pixels, [[-1, 5]]]))  # -1 wraps, as before
    for name in ("quality", "pixel", "position", "approach", "rms", "angle", "stretch"):
        assert np.array_equal(getattr(padded, name), getattr(clamped, name)[:-1], equal_nan=True), name


def test_replanning_a_scene_equals_planning_a_fresh_one(heap):
    # re-plans reuse the scene's caches (segment statistics, suction evaluations)
    scene = prepare(heap)
    mask = np.zeros(scene.shape, bool)
    mask[40:80, 50:110] = True
    segments = np.where(heap.segmentation >= 0, heap.segmentation, -1)
    first = plan(scene, BOTH, rng(1), masks={"cup": mask})
    for seed, masks, seg in ((2, None, None), (1, {"cup": mask}, None), (3, {"jaw": mask}, segments), (2, None, None)):
        assert plan(scene, BOTH, rng(seed), masks=masks, segments=seg) == plan(
            prepare(heap), BOTH, rng(seed), masks=masks, segments=seg)
    assert plan(scene, BOTH, rng(1), masks={"cup": mask}) == first


def test_line_reader_equals_the_plain_lookup_on_and_far_off_the_image(heap):
    from reference_jaw import _LineReader, _lookup

    scene = prepare(heap)
    g = rng(11)
    for spread in (1.0, 10.0):  # within the reader's border (no clamping), and far beyond it
        rows = g.uniform(-50, 170, (7, 9)) * spread
        cols = g.uniform(-50, 210, (7, 9)) * spread
        if spread > 1:
            rows[0, :3] = [np.nan, np.inf, -1e300]
        d_r, d_c = g.normal(0, 2, (7, 1)), g.normal(0, 2, (7, 1))
        with np.errstate(invalid="ignore"):
            reader = _LineReader(scene, rows, cols)
            for outside in (np.inf, -np.inf):
                assert np.array_equal(reader.read("blocking_height", outside),
                                      _lookup(scene.blocking_height, rows, cols, outside))
                assert np.array_equal(reader.read("blocking_height", outside, d_r, d_c),
                                      _lookup(scene.blocking_height, rows + d_r, cols + d_c, outside))
    empty = _LineReader(scene, np.zeros((0, 5)), np.zeros((0, 5)))
    assert empty.read("blocking_height", np.inf).shape == (0, 5)
    # straight lines (``monotone``: the on-map check reads the end samples only), partly
    # within the reader's border and partly far off it
    for spread in (1.0, 10.0):
        c = g.uniform([-50, -50], [170, 210], (7, 2)) * spread
        phi = g.uniform(0, 2 * np.pi, 7)
        s = np.arange(-40, 41) * 0.5
        rows, cols = c[:, 0:1] + s * np.sin(phi)[:, None], c[:, 1:2] + s * np.cos(phi)[:, None]
        reader = _LineReader(scene, rows, cols, monotone=True)
        d_r, d_c = g.normal(0, 2, (7, 1)), g.normal(0, 2, (7, 1))
        assert np.array_equal(reader.read("blocking_height", np.inf), _lookup(scene.blocking_height, rows, cols, np.inf))
        assert np.array_equal(reader.read("blocking_height", np.inf, d_r, d_c),
                              _lookup(scene.blocking_height, rows + d_r, cols + d_c, np.inf))


def test_jaw_candidates_rejected_early_report_quality_0_and_no_geometry(heap):
    from sfo_repro.planner.jaw import evaluate_jaw

    scene = prepare(heap)
    stats = segment_stats(scene, None)
    floor = np.argwhere(~scene.object & scene.valid)[:5].astype(float)  # centres off the objects
    on = np.argwhere(scene.object)[::10].astype(float)
    centres = np.concatenate([floor, on])
    phi = rng(4).uniform(0, np.pi, len(centres))
    ev = evaluate_jaw(scene, stats, scene.object, JAW, centres, phi)
    assert (ev.quality[:5] == 0).all() and np.isnan(ev.position[:5]).all() and np.isnan(ev.width[:5]).all()
    assert np.array_equal(ev.pixel[:5], floor.astype(np.int64))
    # a row's result does not depend on the batch (the steps run on subsets of rows)
    alone = [evaluate_jaw(scene, stats, scene.object, JAW, centres[i:i + 1], phi[i:i + 1]) for i in range(len(centres))]
    assert np.array_equal(ev.quality, np.concatenate([a.quality for a in alone]))
    assert (ev.quality > 0).sum() >= 2


def test_cups_that_differ_only_by_name_share_evaluations_exactly(heap):
    # the two-suction environments' suction_a and suction_b share the scene's memo; planning
    # them together equals planning each on a fresh scene from the same generator stream
    a, b = SuctionGripper("suction_a"), SuctionGripper("suction_b")
    together = plan(prepare(heap), (a, b), rng(5))
    g = rng(5)
    apart = {**plan(prepare(heap), (a,), g), **plan(prepare(heap), (b,), g)}
    assert together == apart
    assert together["suction_a"] and together["suction_b"]


# --- the bin's walls, the calibrated scale, the no-grasp diagnostic --------------------------


def test_wall_faces_are_not_object_pixels():
    # a box standing against the bin's +x wall: pixels on the footprint's boundary (where the
    # walls' inner faces lie) are not object pixels; the box's own pixels, inside, still are
    from sfo_repro.workcell import BIN_INNER_X

    hx = BIN_INNER_X / 2
    wall = box_on_floor((0.01, 0.2, 0.12), xy=(hx + 0.005, 0.0))  # the wall, its face at x = hx
    near = box_on_floor((0.04, 0.04, 0.03), xy=(hx - 0.03, 0.0))
    obs = render([wall, near])
    for margin, walls_seen in ((0.0, True), (PlannerSettings().wall_margin, False)):
        scene = prepare(obs, PlannerSettings(wall_margin=margin))
        x = scene.points[..., 0]
        on_face = scene.object & (np.abs(np.abs(x) - hx) < 1e-6)
        assert on_face.any() == walls_seen
        assert (scene.object & (obs.segmentation == 1)).sum() > 0.9 * (obs.segmentation == 1).sum()


def test_calibrated_ranking_is_the_map_of_the_analytic_one(heap):
    from sfo_repro.planner.calibration import load_calibration

    cal = load_calibration()
    analytic = plan_grasps(heap, BOTH, None, settings=PlannerSettings(ranking="analytic"))
    calibrated = plan_grasps(heap, BOTH, None)
    for g in BOTH:
        a, c = analytic[g.name], calibrated[g.name]
        assert [x.pixel for x in a] == [x.pixel for x in c]  # monotone: the gripper's own order is kept
        assert [x.quality for x in c] == [float(v) for v in cal.probability(g.kind, [x.quality for x in a])]
        assert all(0 < x.quality < 1 for x in c)
    with pytest.raises(ValueError):
        plan_grasps(heap, BOTH, None, settings=PlannerSettings(ranking="nonsense"))


def test_platt_fit_recovers_a_known_map_and_never_decreases():
    from sfo_repro.planner.calibration import Platt, fit_platt, reliability_table

    g = rng(0)
    q = g.uniform(0, 1, 20000)
    truth = Platt(-1.5, 3.0)
    y = g.random(len(q)) < truth(q)
    fit = fit_platt(q, y)
    assert fit.a == pytest.approx(-1.5, abs=0.15) and fit.b == pytest.approx(3.0, abs=0.25)
    # an anti-correlated label set gives the constant success rate, not a decreasing map
    flat = fit_platt(q, g.random(len(q)) < 1 - q)
    assert flat.b == 0.0 and flat(0.3) == pytest.approx(0.5, abs=0.02)
    table = reliability_table(q, y)
    assert sum(b["n"] for b in table) == len(q) and sum(b["successes"] for b in table) == int(y.sum())


def test_shipped_calibration_is_for_both_kinds_and_has_a_digest():
    from sfo_repro.planner.calibration import CALIBRATION_ENV, calibration_digest, load_calibration

    rec = load_calibration().record
    assert rec["env"] == CALIBRATION_ENV == "plain" and set(rec["maps"]) == {"suction", "jaw"}
    assert all(m["b"] >= 0 and m["n"] > 100 for m in rec["maps"].values())
    assert len(calibration_digest()) == 16 and calibration_digest() == calibration_digest()


def test_calibration_seed_is_no_evaluation_seed():
    import json

    from sfo_repro.planner.calibration import CALIBRATION_SEED
    from sfo_repro.paths import notebooks_dir

    for path in notebooks_dir().glob("*.ipynb"):
        assert f"seed: int = {CALIBRATION_SEED}" not in path.read_text(), path
    assert CALIBRATION_SEED not in (0, 5, 21)
    assert json  # (the notebooks' parameters are literals, read as text)


def test_diagnose_names_a_rule_for_every_object_pixel(box_and_cylinder):
    from sfo_repro.planner.diagnose import SUCTION_RULES, diagnose

    out = diagnose(box_and_cylinder, BOTH)
    assert len(out["objects"]) == 2
    for rec in out["objects"]:
        assert set(rec["cup"]) <= set(SUCTION_RULES) and sum(rec["cup"].values()) == rec["object_pixels"]
        assert sum(rec["jaw"].values()) == rec["object_pixels"]
    # the flat box top takes the cup; the floor around both objects rejects their rims
    assert out["objects"][0]["cup"].get("accepted", 0) > 0 and out["totals"]["cup"].get("disc_floor", 0) > 0


def test_planner_modules_import_leaves_first_and_without_pybullet():
    # cem -> settings -> scene -> suction / jaw -> core: no module imports a later one, even for
    # types, and nothing drags in the simulator (sfo_repro.sim imports pybullet)
    import ast
    import subprocess
    import sys
    from pathlib import Path

    import sfo_repro.planner as pkg

    order = ["cem", "settings", "scene", "suction", "jaw", "calibration", "core"]
    root = Path(pkg.__file__).parent
    for i, name in enumerate(order):
        tree = ast.parse((root / f"{name}.py").read_text())
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        later = {f"sfo_repro.planner.{m}" for m in order[i + 1:]}
        assert not imported & later, (name, imported & later)
        assert not any(m.startswith("sfo_repro.sim") for m in imported), name
    code = "import sys, sfo_repro.planner; assert 'pybullet' not in sys.modules and 'sfo_repro.sim' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)
