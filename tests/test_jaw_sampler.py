"""gqcnn's antipodal depth-image jaw sampler (``planner.jaw.sampler =
"antipodal_depth"``, not the default): its pairs, grasps and depth offsets,
and that the default planner does not see it."""

import dataclasses

import numpy as np
import pytest
from scenes import Cylinder, box_on_floor, render
from scipy import ndimage

from sfo_repro.grippers import ParallelJaw
from sfo_repro.planner import PlannerSettings, plan, prepare
from sfo_repro.planner import jaw as J
from sfo_repro.planner.core import segment_stats

JAW = ParallelJaw("jaw")
ON = dataclasses.replace(PlannerSettings(), jaw=dataclasses.replace(PlannerSettings().jaw, sampler="antipodal_depth"))


def _heap():
    """A 30 x 80 x 40 mm box along world y, a cylinder and a turned box, apart."""
    return render([box_on_floor((0.030, 0.080, 0.040), xy=(-0.05, 0.0)),
                   Cylinder((0.05, 0.03), 0.015, 0.05),
                   box_on_floor((0.025, 0.060, 0.03), xy=(0.05, -0.05), yaw=np.radians(30))])


def _normals(scene, a):
    """The specification's normals, recomputed: the gradient direction of the
    Gaussian-smoothed depth (missing depth as the deepest), and the edge map."""
    d = scene.depth
    smooth = ndimage.gaussian_filter(np.where(np.isfinite(d), d, np.nanmax(d)), a.gradient_sigma)
    g = np.stack(np.gradient(smooth), axis=-1)
    mag = np.linalg.norm(g, axis=-1)
    return g / np.where(mag > 0, mag, 1.0)[..., None], mag > a.depth_grad_thresh


def test_every_pair_lies_inside_both_friction_cones_at_friction_1():
    scene = prepare(_heap(), ON)
    a = ON.jaw.antipodal
    assert a.friction_coef == 1.0
    p1, p2 = J.antipodal_depth_pairs(scene, JAW, scene.object, ON.jaw)
    assert len(p1) > 50
    n, edge = _normals(scene, a)
    assert edge[p1[:, 0], p1[:, 1]].all() and edge[p2[:, 0], p2[:, 1]].all() and scene.object[p1[:, 0], p1[:, 1]].all()
    v = (p1 - p2).astype(float)
    dist = np.linalg.norm(v, axis=1)
    v /= dist[:, None]
    cos45 = np.cos(np.arctan(1.0))
    assert ((n[p1[:, 0], p1[:, 1]] * v).sum(1) > cos45 - 1e-12).all()
    assert ((n[p2[:, 0], p2[:, 1]] * -v).sum(1) > cos45 - 1e-12).all()
    width_px = JAW.max_opening * max(scene.intrinsics.fx, scene.intrinsics.fy) / scene.min_depth
    assert (dist > 0).all() and (dist < width_px).all()
    # no pair twice, either way round
    keys = {tuple(sorted((tuple(a_), tuple(b_)))) for a_, b_ in zip(p1.tolist(), p2.tolist())}
    assert len(keys) == len(p1)


def test_an_80_mm_box_is_only_paired_across_its_30_mm_width():
    """The box's long sides are 80 mm apart lengthwise, beyond the 50 mm
    opening: every pair on it closes across the box (image columns = world x)."""
    scene = prepare(render([box_on_floor((0.030, 0.080, 0.040))]), ON)
    p1, p2 = J.antipodal_depth_pairs(scene, JAW, scene.object, ON.jaw)
    assert len(p1) > 20
    d = (p2 - p1).astype(float)
    assert (np.abs(d[:, 1]) >= np.abs(d[:, 0])).all()  # within 45 deg of the x axis
    x1, x2 = scene.points[p1[:, 0], p1[:, 1]], scene.points[p2[:, 0], p2[:, 1]]
    assert (np.linalg.norm(x1 - x2, axis=1) < 0.030 + 0.01).all()


def test_grasps_keep_the_opening_and_the_depth_offset_range_and_repeat():
    scene = prepare(_heap(), ON)
    a = ON.jaw.antipodal
    c, phi, off = J.antipodal_depth_grasps(scene, JAW, scene.object, np.random.default_rng(5), ON.jaw)
    k = a.depth_samples_per_grasp
    assert 0 < len(c) <= a.samples and len(c) == len(phi) == len(off)
    hi = min(a.max_depth_offset, JAW.finger_depth - ON.jaw.palm_margin)
    assert hi < a.max_depth_offset  # the fingers' reach (27 mm) caps Dex-Net's 50 mm here
    assert (off >= a.min_depth_offset).all() and (off <= hi).all()
    # each pair gives k grasps at one centre and angle, at distinct depths (the last pair
    # may be cut at ``samples``)
    full = len(c) // k * k
    assert (c[:full].reshape(-1, k, 2) == c[:full:k, None, :]).all()
    assert (phi[:full].reshape(-1, k) == phi[:full:k, None]).all()
    assert (np.ptp(off[:full].reshape(-1, k), axis=1) > 0).all()
    # the pair behind every grasp: contacts' world points at most the opening apart
    p1, p2 = J.antipodal_depth_pairs(scene, JAW, scene.object, ON.jaw)
    centre = (p1 + p2) // 2
    ang = np.arctan2(*(p2 - p1).T.astype(float))
    width = np.linalg.norm(scene.points[p1[:, 0], p1[:, 1]] - scene.points[p2[:, 0], p2[:, 1]], axis=1)
    for ci, pi in zip(c[::k], phi[::k]):
        m = (centre == ci).all(axis=1) & (ang == pi)
        assert m.any() and (width[m] <= JAW.max_opening).any()
    # deterministic per image and generator state; the generator decides which pairs and depths
    again = J.antipodal_depth_grasps(scene, JAW, scene.object, np.random.default_rng(5), ON.jaw)
    assert all(np.array_equal(x, y) for x, y in zip((c, phi, off), again))
    other = J.antipodal_depth_grasps(scene, JAW, scene.object, np.random.default_rng(6), ON.jaw)
    assert not np.array_equal(off, other[2])


def test_a_mask_removes_its_pixels_from_the_pairs():
    scene = prepare(_heap(), ON)
    allowed = scene.object.copy()
    allowed[:, : scene.shape[1] // 2] = False
    p1, p2 = J.antipodal_depth_pairs(scene, JAW, allowed, ON.jaw)
    assert len(p1) and allowed[p1[:, 0], p1[:, 1]].all() and allowed[p2[:, 0], p2[:, 1]].all()


def test_a_depth_offset_sets_the_grasp_height_and_nan_is_the_rule():
    """On a lone 40 mm tall box the rule squeezes 20 mm below the top (half
    its height); an offset of 16 mm squeezes at 24 mm (the palm, 27 mm above
    the fingertips, clears the top either way)."""
    scene = prepare(render([box_on_floor((0.030, 0.080, 0.040))]))
    stats = segment_stats(scene, None)
    centre = np.array([[scene.intrinsics.cy, scene.intrinsics.cx]] * 3)
    phi = np.zeros(3)
    ev = J.evaluate_jaw(scene, stats, scene.object, JAW, centre, phi, scene.settings.jaw,
                        np.array([np.nan, 0.016, 0.025]))
    z = ev.position[:, 2] - scene.settings.floor_z
    assert z == pytest.approx([0.020, 0.024, 0.015], abs=1e-6)
    assert (ev.quality > 0).all()
    # NaN offsets are the rule, bit for bit, on every field of a mixed batch
    g = np.random.default_rng(1)
    on = np.argwhere(scene.object).astype(float)
    cs = on[g.integers(0, len(on), 200)] + g.uniform(-0.5, 0.5, (200, 2))
    ps = g.uniform(0, np.pi, 200)
    a = J.evaluate_jaw(scene, stats, scene.object, JAW, cs, ps)
    b = J.evaluate_jaw(scene, stats, scene.object, JAW, cs, ps, offsets=np.full(200, np.nan))
    for f in dataclasses.fields(J.JawEval):
        np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name), err_msg=f.name)


def test_the_default_planner_ignores_the_sampler_constants_and_the_option_plans_deterministically():
    obs = _heap()
    grippers = (JAW,)
    base = plan(prepare(obs), grippers, None)
    tweaked = dataclasses.replace(PlannerSettings(), jaw=dataclasses.replace(
        PlannerSettings().jaw, antipodal=dataclasses.replace(PlannerSettings().jaw.antipodal, samples=7,
                                                               friction_coef=0.3)))
    assert plan(prepare(obs, tweaked), grippers, None) == base
    first = plan(prepare(obs, ON), grippers, None)["jaw"]
    assert first and first == plan(prepare(obs, ON), grippers, None)["jaw"]
    for gr in first:
        assert gr.width <= JAW.max_opening - 2 * JAW.pre_open_gap + 1e-12


def test_the_pairs_are_gqcnns_pairs():
    """The compiled pair search against gqcnn's own formulation, written out
    in numpy: all-pairs distances, ``normal_ip < -cos(arctan mu)``, and
    ``arccos`` of both contacts' inner products below ``arctan mu``."""
    scene = prepare(_heap(), ON)
    a = ON.jaw.antipodal
    n, edge = _normals(scene, a)
    pix = np.argwhere(scene.object & edge)
    normals = n[pix[:, 0], pix[:, 1]]
    width_px = JAW.max_opening * max(scene.intrinsics.fx, scene.intrinsics.fy) / scene.min_depth
    i, j = np.triu_indices(len(pix), k=1)
    dist = np.linalg.norm((pix[i] - pix[j]).astype(float), axis=1)
    v = (pix[i] - pix[j]) / dist[:, None]
    alpha = np.arctan(a.friction_coef)
    beta1 = np.arccos(np.clip((normals[i] * v).sum(1), -1, 1))
    beta2 = np.arccos(np.clip((normals[j] * -v).sum(1), -1, 1))
    keep = ((normals[i] * normals[j]).sum(1) < -np.cos(alpha)) & (dist < width_px) & (dist > 0) \
        & (beta1 < alpha) & (beta2 < alpha)
    p1, p2 = J.antipodal_depth_pairs(scene, JAW, scene.object, ON.jaw)
    np.testing.assert_array_equal(p1, pix[i[keep]])
    np.testing.assert_array_equal(p2, pix[j[keep]])
